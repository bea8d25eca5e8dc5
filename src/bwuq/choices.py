"""The names of the choices the CLI offers, in one light module (no numba, no scipy), so
that ``bwuq --help`` stays fast and the library and the CLI cannot disagree."""

RESIDUALS = ("pipeline", "equation", "output", "time")  # identify.identify(residual=...)
SAMPLED_RESIDUALS = ("output", "equation", "time")  # posterior.LogPosterior(kind=...)
