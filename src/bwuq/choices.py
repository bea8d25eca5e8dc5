"""The names of the choices the CLI offers, in one light module (no numba, no scipy), so
that ``bwuq --help`` stays fast and the library and the CLI cannot disagree."""

RESIDUALS = ("pipeline", "equation", "output", "time")  # identify.identify(residual=...)
SAMPLED_RESIDUALS = ("output", "equation", "time")  # posterior.LogPosterior(kind=...)
WEIGHTS = ("unit", "sqrt-amplitude", "amplitude", "noise")  # residuals.weights(scheme=...), eq. 18
CONSTRAINTS = ("none", "beta>gamma", "beta=gamma", "beta<gamma", "no-gamma")  # fitting.Parameterization
NOISE_MODELS = ("none", "additive", "multiplicative")  # simulation: eqs. 19-22
CONTROLS = ("displacement", "force")  # the prescribed signal of a test
STARTS = ("paper", "linear")  # pipeline.identify(starts=...)
Z0 = ("rest", "fit")  # the time-domain residual's z(0)
OFFSETS = ("auto", "none", "global", "per-test")  # force offsets (bwuq.data.offsets.plan_offsets)
