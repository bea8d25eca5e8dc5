"""Bayesian posterior of the Bouc-Wen parameters, sampled by emcee on the compiled residual.

Likelihood (Gaussian, on the harmonic residual of :mod:`bwuq.residuals`): for test j and
harmonic component k, ``r_jk ~ N(0, s_j^2 c_k)`` with ``c_0 = 2`` (the DC term of eq. 8
is twice the mean, so its noise variance is twice that of the others) and ``c_k = 1``.
The scale ``s_j`` is the records' own when the output residual is used and test j holds
>= 2 periods (the period-to-period variance of its harmonics, pooled over k); otherwise
it is unknown and sampled as ``log s_j`` with a log-uniform prior. The equation residual
always samples its scales: its noise is not the records' (derivatives amplify it).

Sampled coordinates: the formula's parameters (b, alpha, beta, gamma, n or, formula 2,
b, alpha, beta1, gamma1, n; eqs. 24-25), c with a viscous term, then the unknown scales.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from .errors import ModelError
from .identify import data_scales
from .model import N_RANGE, BoucWen
from .residuals import Experiment, Residual

PRIOR_KINDS = ("uniform", "normal", "lognormal")


class PriorError(ModelError):
    """A prior specification that cannot be used."""


@dataclasses.dataclass(frozen=True)
class Prior:
    """``uniform(lo, hi)``, ``normal(mu, sd)`` or ``lognormal(mu, sd)`` (of log x)."""

    kind: str
    a: float
    b: float

    def __post_init__(self):
        if self.kind not in PRIOR_KINDS:
            raise PriorError(f"unknown prior {self.kind!r}; choose from {', '.join(PRIOR_KINDS)}")
        if not (math.isfinite(self.a) and math.isfinite(self.b)):
            raise PriorError(f"{self}: arguments must be finite")
        if self.kind == "uniform" and not self.a < self.b:
            raise PriorError(f"{self}: needs lo < hi")
        if self.kind != "uniform" and not self.b > 0:
            raise PriorError(f"{self}: needs sd > 0")

    def __str__(self):
        return f"{self.kind}({self.a:.6g}, {self.b:.6g})"

    def logpdf(self, x: float) -> float:
        if self.kind == "uniform":
            return -math.log(self.b - self.a) if self.a <= x <= self.b else -math.inf
        if self.kind == "normal":
            return -0.5 * ((x - self.a) / self.b) ** 2 - math.log(self.b * math.sqrt(2 * math.pi))
        if x <= 0:
            return -math.inf
        lx = math.log(x)
        return -0.5 * ((lx - self.a) / self.b) ** 2 - lx - math.log(self.b * math.sqrt(2 * math.pi))

    def clip(self, x: float) -> float:
        """x moved inside the support (for starting walkers)."""
        if self.kind == "uniform":
            w = self.b - self.a
            return min(max(x, self.a + 1e-6 * w), self.b - 1e-6 * w)
        if self.kind == "lognormal":
            return max(x, 1e-12)
        return x


_PRIOR_RE = re.compile(r"^\s*(uniform|normal|lognormal)\s*\(\s*([^,()]+?)\s*,\s*([^,()]+?)\s*\)\s*$")


def parse_prior(text) -> Prior:
    """``"uniform(0, 10)"`` -> Prior. Raises PriorError with the reason."""
    if not isinstance(text, str):
        raise PriorError(f"expected a string such as \"uniform(0, 10)\", got {text!r}")
    m = _PRIOR_RE.match(text)
    if not m:
        raise PriorError(f"cannot read {text!r}; expected uniform(lo, hi), normal(mu, sd) or lognormal(mu, sd)")
    try:
        a, b = float(m.group(2)), float(m.group(3))
    except ValueError:
        raise PriorError(f"cannot read the numbers in {text!r}") from None
    return Prior(m.group(1), a, b)


def coordinate_names(formula: int = 1, viscous: bool = False) -> tuple[str, ...]:
    bg = ("beta", "gamma") if formula == 1 else ("beta1", "gamma1")
    return ("b", "alpha", *bg, "n") + (("c",) if viscous else ())


def to_coordinates(params: BoucWen, formula: int, viscous: bool) -> np.ndarray:
    q = list(params.to_formula2()) if formula == 2 else [params.b, params.alpha, params.beta, params.gamma, params.n]
    return np.array(q + ([params.c] if viscous else []), dtype=float)


def to_params_array(q, formula: int, viscous: bool) -> np.ndarray:
    """Sampled coordinates -> p = (b, alpha, beta, gamma, n, c) (eqs. 24-25 for formula 2)."""
    b, alpha, beta, gamma, n = q[0], q[1], q[2], q[3], q[4]
    if formula == 2:
        f = alpha ** (1.0 - n) if alpha > 0 else math.nan
        beta, gamma = beta * f, gamma * f
    return np.array([b, alpha, beta, gamma, n, q[5] if viscous else 0.0, 0.0])


def default_priors(exp: Experiment, lm: BoucWen, formula: int = 1, viscous: bool = False) -> dict[str, Prior]:
    """Bounded uniform defaults scaled to the data (K stiffness, see identify.data_scales):

    b ~ U(-10 K, 10 K), alpha ~ U(0, 100 K), beta, gamma (or beta1, gamma1) ~ U(-B, B) with
    B = 100 (|beta_LM| + |gamma_LM|) or 100 K / F when that is zero (F the median force
    amplitude), n ~ U(0.05, 6), c ~ U(-10 K / w, 10 K / w) with w the median test frequency.
    """
    K, _ = data_scales(exp)
    q = to_coordinates(lm, formula, False)
    B = 100.0 * (abs(q[2]) + abs(q[3]))
    if not B > 0:
        B = 100.0 * K / float(np.median(exp.force_amplitude))
    names = coordinate_names(formula, viscous)
    pri = {names[0]: Prior("uniform", -10 * K, 10 * K), names[1]: Prior("uniform", 0.0, 100 * K),
           names[2]: Prior("uniform", -B, B), names[3]: Prior("uniform", -B, B),
           names[4]: Prior("uniform", *N_RANGE)}
    if viscous:
        w = float(np.median(exp.omega))
        pri["c"] = Prior("uniform", -10 * K / w, 10 * K / w)
    return pri


def priors_from_manifest(table: dict, defaults: dict[str, Prior]) -> dict[str, Prior]:
    """Defaults overridden by the manifest's [priors] table; PriorError names the entry."""
    out = dict(defaults)
    for name, text in (table or {}).items():
        if name not in defaults:
            raise PriorError(f"[priors] {name}: not a sampled parameter (expected one of {', '.join(defaults)})")
        try:
            out[name] = parse_prior(text)
        except PriorError as e:
            raise PriorError(f"[priors] {name}: {e}") from None
    return out


class LogPosterior:
    """log p(theta | records) for emcee: picklable, and a function of theta alone.

    ``theta`` = the formula's coordinates then ``log s_j`` for each test whose noise
    scale is sampled. The residual is anchored at the LM optimum (see Residual.anchor).
    """

    def __init__(self, exp: Experiment, lm: BoucWen, kind: str = "output", formula: int = 1,
                 viscous: bool = False, priors: dict[str, Prior] | None = None, substeps: int = 2):
        self.exp, self.kind, self.formula, self.viscous = exp, kind, formula, viscous
        self.names = coordinate_names(formula, viscous)
        self.priors = priors or default_priors(exp, lm, formula, viscous)
        # r to ~1e-10 relative (shooting tolerance): far below any noise, and fewer Newton passes
        self.residual = Residual(exp, kind, "unit", substeps=substeps, tol=1e-10)
        self.K = 2 * exp.N + 1
        self.c = np.ones(self.K)
        self.c[0] = 2.0
        p_lm = lm.to_array()
        self.residual.anchor(p_lm)
        r_lm = self.residual(p_lm).reshape(exp.M, self.K)
        rms_lm = np.sqrt(np.mean(r_lm ** 2 / self.c, axis=1))
        if kind == "output":
            _, var = exp.output()
            known = exp.n_periods >= 2
            s2 = np.mean(var / self.c, axis=1)
            known &= s2 > 0
        else:
            known = np.zeros(exp.M, dtype=bool)
            s2 = np.zeros(exp.M)
        self.known = known
        self.s2 = np.where(known, s2, 1.0)
        self.unknown = np.flatnonzero(~known)
        # log-uniform prior of the unknown scales: 1e-3 to 1e3 times the LM residual level
        floor = 1e-12 * max(float(np.max(np.abs(exp.output()[0]))), 1e-300)
        centre = np.log(np.maximum(rms_lm[self.unknown], floor))
        self.log_s_bounds = np.stack([centre - np.log(1e3), centre + np.log(1e3)], axis=1)
        self.scale_names = tuple(f"log_s[{j}]" for j in self.unknown)
        self.log_s_lm = centre

    @property
    def ndim(self) -> int:
        return len(self.names) + self.unknown.size

    @property
    def all_names(self) -> tuple[str, ...]:
        return self.names + self.scale_names

    def log_prior(self, theta) -> float:
        k = len(self.names)
        lp = 0.0
        for name, v in zip(self.names, theta[:k]):
            lp += self.priors[name].logpdf(float(v))
            if lp == -math.inf:
                return lp
        if self.unknown.size:
            ls = theta[k:]
            if np.any(ls < self.log_s_bounds[:, 0]) or np.any(ls > self.log_s_bounds[:, 1]):
                return -math.inf
        return lp

    def __call__(self, theta) -> float:
        return float(self.batch(np.asarray(theta, dtype=float)[None, :])[0])

    def batch(self, thetas) -> np.ndarray:
        """log-posterior of each row of ``thetas`` (W, ndim); all residuals in one kernel call."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = len(self.names)
        out = np.array([self.log_prior(t) for t in thetas])
        ps = np.array([to_params_array(t[:k], self.formula, self.viscous) for t in thetas])
        ok = np.isfinite(out) & np.all(np.isfinite(ps), axis=1) & (ps[:, 4] > 0)
        if not np.any(ok):
            return np.full(len(thetas), -math.inf)
        r = self.residual.batch(ps[ok]).reshape(-1, self.exp.M, self.K)
        r2 = (r ** 2 / self.c).sum(axis=2)  # (W_ok, M)
        s2 = np.broadcast_to(self.s2, r2.shape).copy()
        log_norm = np.zeros(r2.shape[0])
        if self.unknown.size:
            ls = thetas[ok][:, k:]
            s2[:, self.unknown] = np.exp(2 * ls)
            log_norm = -self.K * ls.sum(axis=1)
        ll = log_norm - 0.5 * (r2 / s2).sum(axis=1)
        res = np.full(len(thetas), -math.inf)
        res[ok] = np.where(np.isfinite(ll), out[ok] + ll, -math.inf)
        return res
