"""Compiled numerics: :mod:`bwuq.numerics.generic`, the kernels of any registered model class,
specialised at compile time for each (Bouc-Wen's hand-tuned kernels are :mod:`bwuq.numerics.kernels`)."""
