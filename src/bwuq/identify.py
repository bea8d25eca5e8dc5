"""Levenberg-Marquardt identification from several starts, eqs. (14) and (18).

``scipy.optimize.least_squares(method="lm")`` minimises ``r.r`` over the free vector
theta of a :class:`Parameterization` (formula 1 or 2, eqs. 24-25, and a constraint),
with the analytic Jacobian chained through ``dp/dtheta``.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
from scipy.optimize import least_squares

from .errors import ModelError
from .model import CONSTRAINTS, NAMES, BoucWen
from .residuals import Experiment, Residual

# The paper's four starting guesses (b, alpha, beta, gamma, n), before scaling to the data.
PAPER_STARTS = ((0.1, 0.1, 0.1, 0.1, 1.0), (1.0, 1.0, 1.0, 1.0, 1.0),
                (5.0, 5.0, 5.0, 5.0, 1.0), (10.0, 10.0, 10.0, 10.0, 1.0))
PENALTY = 1e30  # residual entries where the model has no steady state


@dataclasses.dataclass(frozen=True)
class Parameterization:
    """Map from the free vector theta to p = (b, alpha, beta, gamma, n, c).

    Formula 1: slots (b, alpha, beta, gamma, n); formula 2: (b, alpha, beta1, gamma1, n)
    with beta = beta1 alpha^(1-n), gamma = gamma1 alpha^(1-n) (eqs. 24-25). Constraints
    act on the formula's own (beta, gamma) slots: ``beta>gamma`` uses beta = gamma + d^2,
    ``beta<gamma`` gamma = beta + d^2, ``beta=gamma`` one shared value, ``no-gamma``
    (Ozdemir's model) gamma = 0. ``viscous`` appends c.
    """

    formula: int = 1
    constraint: str = "none"
    viscous: bool = False

    def __post_init__(self):
        if self.formula not in (1, 2):
            raise ModelError(f"formula must be 1 or 2, not {self.formula!r}")
        if self.constraint not in CONSTRAINTS:
            raise ModelError(f"unknown constraint {self.constraint!r}; choose from {', '.join(CONSTRAINTS)}")

    @property
    def names(self) -> tuple[str, ...]:
        bn, gn = ("beta", "gamma") if self.formula == 1 else ("beta1", "gamma1")
        slots = {"none": (bn, gn), "beta>gamma": ("d", gn), "beta<gamma": (bn, "d"),
                 "beta=gamma": (bn,), "no-gamma": (bn,)}[self.constraint]
        return ("b", "alpha") + slots + ("n",) + (("c",) if self.viscous else ())

    def _slots(self, th):
        """(beta', gamma') of the formula and d(beta', gamma')/d(slot values)."""
        c = self.constraint
        if c == "none":
            return th[2], th[3], np.eye(2)
        if c == "beta>gamma":
            return th[3] + th[2] ** 2, th[3], np.array([[2 * th[2], 1.0], [0.0, 1.0]])
        if c == "beta<gamma":
            return th[2], th[2] + th[3] ** 2, np.array([[1.0, 0.0], [1.0, 2 * th[3]]])
        if c == "beta=gamma":
            return th[2], th[2], np.array([[1.0], [1.0]])
        return th[2], 0.0, np.array([[1.0], [0.0]])

    def to_p(self, theta):
        """p and dp/dtheta (6 x k)."""
        th = np.asarray(theta, dtype=float)
        k = th.size
        ns = 2 if self.constraint in ("none", "beta>gamma", "beta<gamma") else 1
        # alpha and n enter as logarithms: LM cannot step them through zero
        b, alpha, n = th[0], np.exp(th[1]), np.exp(th[2 + ns])
        c = th[3 + ns] if self.viscous else 0.0
        bs, gs, dslot = self._slots(th)
        T = np.zeros((6, k))
        T[0, 0] = 1.0
        T[1, 1] = alpha
        T[4, 2 + ns] = n
        if self.viscous:
            T[5, 3 + ns] = 1.0
        if self.formula == 1:
            beta, gamma = bs, gs
            T[2:4, 2 : 2 + ns] = dslot
        else:
            la = th[1]
            f = np.exp((1.0 - n) * la)
            beta, gamma = bs * f, gs * f
            T[2:4, 2 : 2 + ns] = f * dslot
            T[2, 1], T[3, 1] = bs * (1 - n) * f, gs * (1 - n) * f
            T[2, 2 + ns], T[3, 2 + ns] = -bs * f * la * n, -gs * f * la * n
        return np.array([b, alpha, beta, gamma, n, c]), T

    def from_params(self, params: BoucWen) -> np.ndarray:
        """theta for given parameters (projected onto the constraint where needed)."""
        if self.formula == 1:
            bs, gs = params.beta, params.gamma
        else:
            _, _, bs, gs, _ = params.to_formula2()
        slots = {"none": [bs, gs], "beta>gamma": [np.sqrt(max(bs - gs, 1e-6 * abs(bs) + 1e-12)), gs],
                 "beta<gamma": [bs, np.sqrt(max(gs - bs, 1e-6 * abs(gs) + 1e-12))],
                 "beta=gamma": [0.5 * (bs + gs)], "no-gamma": [bs]}[self.constraint]
        if params.alpha <= 0:
            raise ModelError(f"a start needs alpha > 0 (got {params.alpha})")
        th = [params.b, np.log(params.alpha), *slots, np.log(params.n)] + ([params.c] if self.viscous else [])
        return np.array(th, dtype=float)

    def params(self, theta) -> BoucWen:
        return BoucWen.from_array(self.to_p(theta)[0])


@dataclasses.dataclass(frozen=True)
class StartResult:
    start: dict
    params: BoucWen | None
    cost: float
    status: str  # converged | runaway | not-converged | failed
    message: str
    nfev: int
    theta: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class Fit:
    """Outcome of an identification: the best start, its uncertainty, every start."""

    params: BoucWen
    standard_errors: dict
    correlation: np.ndarray
    names: tuple[str, ...]
    cost: float
    converged: bool
    starts: tuple[StartResult, ...]
    settings: dict

    def to_json(self) -> dict:
        keys = self.names
        p = self.params.as_dict(viscous="c" in keys)
        corr = [[None if not np.isfinite(v) else float(v) for v in row] for row in self.correlation]
        return {
            "parameters": p,
            "standard_errors": {k: _num(self.standard_errors[k]) for k in keys},
            "correlation": corr,
            "cost": _num(self.cost),
            "converged": bool(self.converged),
            "starts": [{"start": {k: v for k, v in s.start.items() if k not in ("stage", "index")},
                        "stage": s.start.get("stage"), "index": s.start.get("index"),
                        "parameters": None if s.params is None else s.params.as_dict(viscous="c" in keys),
                        "cost": _num(s.cost), "status": s.status} for s in self.starts],
            "settings": self.settings,
        }


def _num(v):
    return float(v) if np.isfinite(v) else None


def data_scales(exp: Experiment) -> tuple[float, float]:
    """(stiffness scale K, displacement scale X) of the data.

    K is the largest force-to-displacement amplitude ratio over the tests: the stiffest
    (smallest) loop, the closest to the initial stiffness b + alpha. X is the median
    displacement amplitude.
    """
    K = float(np.max(exp.force_amplitude / exp.amplitude))
    return K, float(np.median(exp.amplitude))


def default_starts(exp: Experiment) -> list[BoucWen]:
    """The paper's four guesses scaled to the data: b, alpha by K, beta, gamma by 1/X.

    For unit force and displacement amplitudes they are the paper's values.
    """
    K, X = data_scales(exp)
    return [BoucWen(g[0] * K, g[1] * K, g[2] / X, g[3] / X, g[4]) for g in PAPER_STARTS]


def linear_start(exp: Experiment, viscous: bool = False) -> BoucWen:
    """A start from the linear model m xddot + c xdot + k x = F fitted to every excited
    harmonic (|input| >= 5 % of its largest) of every test by least squares: b = alpha =
    k / 2, a hysteretic term at 1e-3 of alpha (beta = gamma = 5e-4 / X), n = 1, and c
    when ``viscous``. For multisine and other dynamic tests with mass, where the equation
    residual (third derivatives of noisy records) cannot find the basin.
    """
    N = exp.N
    w = exp.omega[:, None] * np.arange(1, N + 1)[None, :]
    X = exp.x[:, 1 : N + 1] - 1j * exp.x[:, N + 1 :]
    F = exp.F[:, 1 : N + 1] - 1j * exp.F[:, N + 1 :]
    U = X if exp.control == "displacement" else F
    band = np.abs(U) >= 0.05 * np.abs(U).max(axis=1, keepdims=True)
    A = np.column_stack([X[band]] + ([1j * w[band] * X[band]] if viscous else []))
    rhs = F[band] + exp.mass * w[band] ** 2 * X[band]
    sol = np.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
    k = float(sol[0])
    if not k > 0:
        raise ModelError(f"the linear fit gives a stiffness k = {k:.4g} <= 0: no linear start")
    _, Xs = data_scales(exp)
    return BoucWen(k / 2, k / 2, 5e-4 / Xs, 5e-4 / Xs, 1.0, c=float(sol[1]) if viscous else 0.0)


def classify(params: BoucWen, cost: float, exp: Experiment, ok: bool) -> str:
    """Flag a start that ran away: non-finite cost, b -> +inf with alpha -> -inf (or alpha -> 0:
    the hysteretic part lost), n at a bound (outside [0.05, 20]). K is the data's stiffness scale."""
    if not np.isfinite(cost) or params is None:
        return "failed"
    K, _ = data_scales(exp)
    if (abs(params.b) > 1e3 * K or abs(params.alpha) > 1e3 * K or params.alpha < 1e-6 * K
            or not (0.05 <= params.n <= 20.0) or cost >= 0.5 * PENALTY):
        return "runaway"
    return "converged" if ok else "not-converged"


def _lm(res: Residual, par: Parameterization, theta0, max_nfev, free=None):
    """LM (eq. 14) over the entries ``free`` of theta (all by default), the rest held."""
    theta0 = np.asarray(theta0, dtype=float)
    free = np.arange(theta0.size) if free is None else np.asarray(free)

    def full(u):
        th = theta0.copy()
        th[free] = u
        return th

    def fun(u):
        p, _ = par.to_p(full(u))
        if not np.all(np.isfinite(p)):
            return np.full(res.size, PENALTY)
        r = res(p)
        return np.where(np.isfinite(r), r, PENALTY)

    def jac(u):
        p, T = par.to_p(full(u))
        if not np.all(np.isfinite(p)):
            return np.zeros((res.size, free.size))
        J = res.jacobian(p) @ T[:, free]
        return np.where(np.isfinite(J), J, 0.0)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sol = least_squares(fun, theta0[free], jac=jac, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                            max_nfev=max_nfev, x_scale="jac")
    return full(sol.x), sol


def run_start(res: Residual, par: Parameterization, start: BoucWen, label: dict, max_nfev=2000,
              staged=True) -> StartResult:
    """LM from one start. ``staged``: first with n held at its start value, then all free.

    Holding n first keeps LM out of the spurious minima (small n, gamma < 0) that some
    starts otherwise reach; the second stage is plain LM on every parameter.
    """
    theta0 = par.from_params(start)
    nfev = 0
    try:
        if staged:
            i_n = par.names.index("n")
            theta0, sol = _lm(res, par, theta0, max_nfev, [i for i in range(theta0.size) if i != i_n])
            nfev = sol.nfev
        theta, sol = _lm(res, par, theta0, max_nfev)
        nfev += sol.nfev
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as e:
        return StartResult(label, None, np.inf, "failed", str(e), nfev)
    try:
        params = par.params(theta)
    except ModelError as e:
        return StartResult(label, None, np.inf, "failed", str(e), nfev)
    cost = float(sol.cost)
    status = classify(params, cost, res.exp, sol.status > 0)
    return StartResult(label, params, cost, status, sol.message, nfev, theta)


def uncertainty(res: Residual, par: Parameterization, theta) -> tuple[dict, np.ndarray]:
    """Standard errors and correlation of (b, alpha, beta, gamma, n[, c]) from J at the optimum.

    Covariance ``s^2 (J^T J)^-1`` in theta, with ``s^2 = r.r / (m - k)``, mapped to the
    reported parameters by dp/dtheta (delta method).
    """
    p, T = par.to_p(theta)
    r, Jp = res.both(p)
    J = Jp @ T
    m, k = J.shape
    s2 = float(r @ r) / max(m - k, 1)
    cov_t = s2 * np.linalg.pinv(J.T @ J)
    keys = NAMES + (("c",) if par.viscous else ())
    idx = [("b", "alpha", "beta", "gamma", "n", "c").index(n) for n in keys]
    cov = (T @ cov_t @ T.T)[np.ix_(idx, idx)]
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(all="ignore"):
        corr = cov / np.outer(sd, sd)
    corr[~np.isfinite(corr)] = np.nan
    return dict(zip(keys, sd)), corr


def identify(exp: Experiment, residual: str = "pipeline", weights: str = "unit", formula: int = 1,
             constraint: str = "none", viscous: bool = False, starts=None, substeps: int = 2,
             max_nfev: int = 2000, N_equation: int | None = None) -> Fit:
    """Identify the Bouc-Wen parameters of one experiment.

    ``residual``: ``"equation"`` or ``"output"`` from every start, or ``"pipeline"`` (the
    default): the equation residual from every start, then output-residual refinement
    from the best of them. Starts that run away are reported but never returned.
    """
    if residual not in ("pipeline", "equation", "output"):
        raise ModelError(f"unknown residual {residual!r}; choose from pipeline, equation, output")
    par = Parameterization(formula, constraint, viscous)
    starts = default_starts(exp) if starts is None else list(starts)
    first = "equation" if residual == "pipeline" else residual
    exp1 = exp if (N_equation is None or first != "equation") else exp.truncated(N_equation)
    res1 = Residual(exp1, first, weights, substeps=substeps)
    results = [run_start(res1, par, s, {"stage": first, "index": i, **s.as_dict()}, max_nfev)
               for i, s in enumerate(starts)]
    final_res = res1
    good = [s for s in results if s.status == "converged"] or [s for s in results if s.status == "not-converged"]
    if residual == "pipeline" and good:
        best = min(good, key=lambda s: s.cost)
        res2 = Residual(exp, "output", weights, substeps=substeps)
        ref = run_start(res2, par, best.params, {"stage": "output", "index": "refine", **best.params.as_dict()}, max_nfev)
        results.append(ref)
        final_res = res2
        good = [s for s in [ref] if s.status in ("converged", "not-converged")]
    settings = {"residual": residual, "weights": weights, "formula": formula, "constraint": constraint,
                "viscous": viscous, "harmonics": exp.N, "samples_per_period": exp.L, "substeps": substeps,
                "harmonics_equation": exp1.N, "control": exp.control, "mass": exp.mass, "tests": exp.M}
    if not good:
        raise IdentificationError("no start converged: " + "; ".join(f"{s.start.get('index')}: {s.status}" for s in results),
                                  results)
    best = min(good, key=lambda s: s.cost)
    se, corr = uncertainty(final_res, par, best.theta)
    names = NAMES + (("c",) if viscous else ())
    return Fit(best.params, se, corr, names, best.cost, best.status == "converged", tuple(results), settings)


class IdentificationError(ModelError):
    """Every start failed or ran away; ``starts`` holds their outcomes."""

    def __init__(self, message, starts):
        super().__init__(message)
        self.starts = starts
