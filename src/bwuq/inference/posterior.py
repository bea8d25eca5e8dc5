"""Bayesian posterior of the Bouc-Wen parameters, sampled by emcee on the compiled residual.

Likelihood (Gaussian, on the harmonic residual of :mod:`bwuq.inference.residuals`): for test j and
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

from ..errors import ModelError
from .adequacy import noise_model
from ..data.loops import data_scales
from ..models import DEFAULT, get as get_model
from ..models.base import Params
from ..data.experiment import Experiment

PRIOR_KINDS = ("uniform", "normal", "lognormal")


class PriorError(ModelError):
    """A prior specification that cannot be used."""


@dataclasses.dataclass(frozen=True)
class Prior:
    """``uniform(lo, hi)``, ``normal(mu, sd)`` or ``lognormal(mu, sd)`` (of log x).

    A prior of one sampled parameter, as ``bwuq.sample`` takes them; ``str()`` writes it as
    :func:`parse_prior` reads it. Unusable arguments raise ``PriorError`` (a
    :class:`bwuq.ModelError`).

    Parameters
    ----------
    kind : {"uniform", "normal", "lognormal"}
        The distribution.
    a : float
        Its lower bound (uniform) or mean mu (normal; of log x, lognormal); finite.
    b : float
        Its upper bound, > a (uniform), or standard deviation sd, > 0 (normal; of log x, lognormal); finite.

    See Also
    --------
    parse_prior : The Prior of a text such as ``"uniform(0, 10)"``.
    bwuq.sample : The posterior, with these priors.

    Examples
    --------
    >>> import math
    >>> import bwuq
    >>> pr = bwuq.Prior("uniform", 0.0, 10.0)
    >>> str(pr), pr.logpdf(5.0) == -math.log(10.0), pr.logpdf(11.0)
    ('uniform(0, 10)', True, -inf)
    >>> bwuq.Prior("lognormal", 0.0, 1.0).logpdf(-1.0)  # no mass at x <= 0
    -inf
    """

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
        """Move values inside the prior's support.

        x moved inside the support (for starting walkers): a uniform prior's by 1e-6 of its
        width inside the bounds, a lognormal's to at least 1e-12; a normal's is unchanged.

        Parameters
        ----------
        x : float
            The value.

        Returns
        -------
        float
            The value inside the support.

        See Also
        --------
        Prior.logpdf : The log-density, -inf outside the support.

        Examples
        --------
        >>> from bwuq.inference.posterior import Prior
        >>> pr = Prior("uniform", 0.0, 1.0)
        >>> pr.clip(-0.2), pr.clip(2.0), pr.clip(0.5)
        (1e-06, 0.999999, 0.5)
        >>> Prior("lognormal", 0.0, 1.0).clip(-1.0), Prior("normal", 0.0, 1.0).clip(-1.0)
        (1e-12, -1.0)
        """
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


@dataclasses.dataclass(frozen=True)
class Coordinates:
    """The sampled model coordinates: the formula's (b, alpha, beta, gamma, n; formula 2,
    b, alpha, beta1, gamma1, n, eqs. 24-25; formula 3, the normalised b, alpha, z_m,
    sigma, n), c with a viscous term, F0 with an offset, the force offsets F0[j] of the
    tests ``offsets`` that have one of their own (bwuq.data.offsets), and z(0) of each test (the
    time-domain residual's nuisance) with ``z0`` > 0. Another model class than Bouc-Wen
    (``model``): its parameters as they are (c and F0 when switched on), then the same
    nuisance coordinates; ``formula`` is Bouc-Wen's."""

    formula: int = 1
    viscous: bool = False
    offset: bool = False
    z0: int = 0
    fixed: tuple = ()  # ((name, value), ...): held at the value, not sampled (--fix)
    offsets: tuple = ()  # the tests with a force offset F0_j of their own
    model: str = DEFAULT

    def __post_init__(self):
        bad = [k for k, _ in self.fixed if k not in self.model_names]
        if bad:
            raise ModelError(f"cannot fix {', '.join(bad)} in these coordinates ({', '.join(self.model_names)})")

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The model's identified parameters, in its order (c and F0 when switched on)."""
        return get_model(self.model).identified(self.viscous, self.offset)

    @property
    def model_names(self) -> tuple[str, ...]:
        """Every model coordinate, the fixed ones included."""
        tail = tuple(f"F0[{j}]" for j in self.offsets) + tuple(f"z0[{j}]" for j in range(self.z0))
        forms = get_model(self.model).forms
        if forms is None:
            return self.parameter_names + tail
        own = forms.slot_names(self.formula)
        return own + tuple(k for k in self.parameter_names if k not in forms.NAMES) + tail

    def admissible(self, ps) -> np.ndarray:
        """(W,) rows of p the model can simulate: the class's rule (Bouc-Wen's: n > 0), else
        its parameters within their bounds."""
        spec = get_model(self.model)
        if spec.admissible is not None:
            return spec.admissible(ps)
        ok = np.ones(ps.shape[0], dtype=bool)
        for i, par in enumerate(spec.parameters):
            lo, hi = par.bounds
            ok &= (ps[:, i] >= lo if lo is not None else True) & (ps[:, i] <= hi if hi is not None else True)
        return ok

    @property
    def free_index(self) -> list[int]:
        held = dict(self.fixed)
        return [i for i, k in enumerate(self.model_names) if k not in held]

    @property
    def names(self) -> tuple[str, ...]:
        """The sampled coordinates."""
        return tuple(self.model_names[i] for i in self.free_index)

    def from_params(self, params: Params, z0=None, offsets=None) -> np.ndarray:
        """The coordinates of ``params``, the per-test offsets ``offsets`` ({test: F0_j},
        default 0) and z(0) ``z0`` (default 0)."""
        forms = get_model(self.model).forms
        own = [] if forms is None else forms.slot_values(params, self.formula)
        q = own + [getattr(params, k) for k in self.parameter_names if forms is None or k not in forms.NAMES]
        q += [float((offsets or {}).get(j, 0.0)) for j in self.offsets]
        q += list(np.zeros(self.z0) if z0 is None else z0)
        return np.array(q, dtype=float)[self.free_index]

    def full(self, q) -> np.ndarray:
        """The sampled coordinates with the fixed ones put back, in model_names order."""
        if not self.fixed:
            return np.asarray(q, dtype=float)
        out = np.empty(len(self.model_names))
        out[self.free_index] = np.asarray(q, dtype=float)[: len(self.free_index)]
        for k, v in self.fixed:
            out[self.model_names.index(k)] = v
        return out

    def to_p(self, q) -> np.ndarray:
        """Coordinates -> p = (b, alpha, beta, gamma, n, c, F0[, F0_j...][, z0...]) (eqs. 24-25 for formula 2);
        another class's p in its order, then the same tail."""
        q = self.full(q)
        spec = get_model(self.model)
        p = np.zeros(len(spec.parameters))
        names = self.parameter_names
        if spec.forms is not None:  # the class's own slots first (Bouc-Wen's formulas), then the rest
            own = spec.forms.NAMES
            p[[spec.parameter_names.index(n) for n in own]] = spec.forms.slots_to_p(q, self.formula)
            names = tuple(k for k in names if k not in own)
            q = q[len(own):]
        k = len(names)
        p[[spec.parameter_names.index(n) for n in names]] = q[:k]
        return np.concatenate([p, np.asarray(q[k:], dtype=float)])


def coordinate_names(formula: int = 1, viscous: bool = False, offset: bool = False,
                     model: str = DEFAULT) -> tuple[str, ...]:
    """The sampled model coordinates (:class:`Coordinates`) of a run.

    Examples
    --------
    >>> coordinate_names(2, viscous=True)
    ('b', 'alpha', 'beta1', 'gamma1', 'n', 'c')
    """
    return Coordinates(formula, viscous, offset, model=model).names


def to_coordinates(params: Params, formula: int, viscous: bool, offset: bool = False) -> np.ndarray:
    return Coordinates(formula, viscous, offset).from_params(params)


def to_params_array(q, formula: int, viscous: bool, offset: bool = False) -> np.ndarray:
    """Sampled coordinates -> p = (b, alpha, beta, gamma, n, c, F0) (eqs. 24-25 for formula 2)."""
    return Coordinates(formula, viscous, offset).to_p(q)


def default_priors(exp: Experiment, lm: Params, formula: int = 1, viscous: bool = False,
                   offset: bool = False, z0: int = 0, offsets=()) -> dict[str, Prior]:
    """Defaults scaled to the data (K stiffness, see identify.data_scales), following the physics:

    b ~ U(-10 K, 10 K), alpha ~ U(0, 100 K), beta, gamma (or beta1, gamma1) ~ U(-B, B) with
    B = 100 (|beta_LM| + |gamma_LM|) or 100 K / F when that is zero (F the median force
    amplitude); normalised: z_m ~ U(0, 100 F_max), sigma ~ U(0, 100 max(1, sigma_LM));
    n ~ U(N_RANGE), c ~ U(0, 10 K / w) (a dashpot dissipates: c >= 0) with w the
    median test frequency, F0 ~ N(0, F) (an offset is centred on none), F0[j] ~ N(0, F_j)
    (test j's force amplitude), z0 ~ N(0, F). The first ones are the class's own
    (``priors`` of its model: bwuq.models.boucwen.priors); a class without: :func:`class_priors`.
    """
    spec = get_model(lm.model)
    if spec.priors is None:
        return class_priors(exp, lm, viscous, offset, offsets)
    K, _ = data_scales(exp)
    F = float(np.median(exp.force_amplitude))
    pri = spec.priors(exp, lm, formula)  # the class's own coordinates (Bouc-Wen's formula)
    if viscous:
        w = float(np.median(exp.omega))
        pri["c"] = Prior("uniform", 0.0, 10 * K / w)
    if offset:
        pri["F0"] = Prior("normal", 0.0, F)
    for j in offsets:
        pri[f"F0[{j}]"] = Prior("normal", 0.0, float(exp.force_amplitude[j]))
    for j in range(z0):
        pri[f"z0[{j}]"] = Prior("normal", 0.0, F)
    return pri


def class_priors(exp: Experiment, lm, viscous: bool = False, offset: bool = False, offsets=()) -> dict[str, Prior]:
    """Default priors of a model class other than Bouc-Wen, wide around its LM estimate ``lm``
    (its Params): c ~ U(0, 10 K / w) and F0 ~ N(0, F) as Bouc-Wen's; a parameter bounded
    below by 0 ~ U(0, 100 |lm|), with both bounds U(low, high), any other U(-100 |lm|, 100 |lm|)
    (|lm| floored at 1e-6 of the largest); F0[j] ~ N(0, F_j). A class's ``priors(exp, lm)``
    replaces these.

    Examples
    --------
    >>> class_priors.__name__
    'class_priors'
    """
    spec = get_model(lm.model)
    coords = Coordinates(viscous=viscous, offset=offset, model=lm.model)
    K, _ = data_scales(exp)
    F = float(np.median(exp.force_amplitude))
    big = max(float(np.max(np.abs(lm.to_array()))), 1e-300)
    bounds = {p.name: p.bounds for p in spec.parameters}
    pri = {}
    for k in coords.parameter_names:
        scale = 100.0 * max(abs(getattr(lm, k)), 1e-6 * big)
        lo, hi = bounds[k]
        if k == "c":
            pri[k] = Prior("uniform", 0.0, 10 * K / float(np.median(exp.omega)))
        elif k == "F0":
            pri[k] = Prior("normal", 0.0, F)
        elif lo is not None and hi is not None:
            pri[k] = Prior("uniform", lo, hi)
        elif lo == 0.0:
            pri[k] = Prior("uniform", 0.0, scale)
        else:
            pri[k] = Prior("uniform", -scale, scale)
    for j in offsets:
        pri[f"F0[{j}]"] = Prior("normal", 0.0, float(exp.force_amplitude[j]))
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


DISCREPANCY_BOUNDS = (1e-6, 1.0)  # log-uniform prior of the relative model discrepancy delta
SCALE_DECADES = 3.0  # log-uniform prior of an unknown noise scale: 1e-3..1e3 x the LM residual level


class _Linearised:
    """A residual's first-order model r0 + J (p - p0) (:meth:`LogPosterior.linearised`),
    with the weights and size of the residual it stands for."""

    def __init__(self, r0, J, p0, residual):
        self.r0, self.J, self.p0 = r0, J, p0
        self.size, self.sqrtw = residual.size, residual.sqrtw

    def batch(self, ps) -> np.ndarray:
        return self.r0 + (np.atleast_2d(np.asarray(ps, dtype=float)) - self.p0) @ self.J.T


class LogPosterior:
    """log p(theta | records) for emcee: picklable, and a function of theta alone.

    ``theta`` = the model coordinates (:class:`Coordinates`), then ``log_delta`` (with
    ``discrepancy``), then ``log s_j`` for each test whose noise scale is sampled. Test j's
    residual entries (harmonic components k, or samples of the time-domain residual) are
    ``r ~ N(0, c_k v_j)``, ``v_j = s_j^2 + delta^2 d_j``: s_j^2 the measured noise variance
    (or sampled), delta the relative model discrepancy (sampled, log-uniform over
    DISCREPANCY_BOUNDS) and d_j = Y_j^2 / (N + 1/2) for the harmonic residuals (a
    discrepancy of r.m.s. delta Y_j spread over the 2N + 1 components, Y_j the output
    amplitude), Y_j^2 per sample for the time-domain one. The residual is anchored at the
    LM optimum (see Residual.anchor).

    :meth:`evaluate` gives what ArviZ stores beside the draws: the pointwise log-likelihood
    (constants included) and the predicted output harmonics.
    """

    def __init__(self, exp: Experiment, lm: Params, kind: str = "output", formula: int = 1,
                 viscous: bool = False, priors: dict[str, Prior] | None = None, substeps: int = 2,
                 offset: bool = False, discrepancy: bool = False, z0=None, fixed: dict | None = None,
                 offsets: dict | None = None, schedule=None):
        from .evaluators import make_residual

        self.exp, self.kind, self.discrepancy = exp, kind, bool(discrepancy)
        nz = 0 if z0 is None else exp.M
        tests = tuple(sorted(offsets or {}))
        self.priors = priors or default_priors(exp, lm, formula, viscous, offset, nz, tests)
        # per-test offsets enter the output and time-domain residuals linearly: integrated out
        # exactly (normal priors) rather than sampled; the equation residual's z holds them
        self.offset_tests = tests
        self.lm_offsets = {j: float(offsets[j]) for j in tests}  # the LM estimate's F0_j
        self.marginal = bool(tests) and kind != "equation" and all(
            self.priors[f"F0[{j}]"].kind == "normal" for j in tests)
        self.coords = Coordinates(formula, viscous, offset, nz, tuple(sorted((fixed or {}).items())),
                                  () if self.marginal else tests, lm.model)
        self.formula, self.viscous, self.offset = formula, viscous, offset
        self.names = self.coords.names
        self.n_model = len(get_model(lm.model).parameters)  # p's model entries, before the offsets
        self.residual = make_residual(exp, kind, "unit", substeps, fit_z0=nz > 0, offsets=tests, model=lm.model,
                                      schedule=schedule if kind == "output" else None)
        if kind != "time":
            self.residual.tol = 1e-10  # r to ~1e-10 relative: far below any noise, and fewer Newton passes
        self.lm_theta = self.coords.from_params(lm, z0, offsets)
        p_lm = self.full_p(self.coords.to_p(self.lm_theta)[None, :], [offsets.get(j, 0.0) for j in tests]
                           if offsets else None)[0]
        self.residual.anchor(p_lm)
        noise = noise_model(exp, kind, self.residual)
        self.noise = noise
        self.rows, self.c, self.d = noise.rows, noise.c, noise.d
        self.known, self.s2 = noise.known, noise.s2
        self.unknown = np.flatnonzero(~noise.known)
        self._offset_columns = self._columns(p_lm) if self.marginal else []
        r2_lm = noise.r2(self.residual(p_lm))[0]
        rms_lm = np.sqrt(r2_lm / self.rows)
        floor = 1e-12 * max(float(np.max(np.abs(exp.output()[0]))), 1e-300)
        centre = np.log(np.maximum(rms_lm[self.unknown], floor))
        ln10 = np.log(10.0)
        self.log_s_bounds = np.stack([centre - SCALE_DECADES * ln10, centre + SCALE_DECADES * ln10], axis=1)
        self.scale_names = tuple(f"log_s[{j}]" for j in self.unknown)
        self.log_s_lm = centre
        self.delta_lm = self._delta_start(r2_lm)

    def linearised(self, theta) -> "LogPosterior":
        """This log-posterior with its residual replaced by its first-order model about
        ``theta``, r(p) ~ r0 + J (p - p0) (one residual and Jacobian evaluation): the
        Gauss-Newton model, equal to the log-posterior at ``theta`` with the same gradient,
        whose finite differences cost no simulation (bwuq.inference.laplace's Newton steps).
        The priors, the coordinates' map, the variances and the integrated-out offsets are
        kept as they are; only the residual's own curvature is left out. ModelError where
        the residual cannot be evaluated at ``theta``.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> lp = LogPosterior(sine_experiment(SET1, "displacement", [(3.0, 1.0)], N=3, L=64, eps=0.01), SET1)
        >>> lin = lp.linearised(lp.lm_theta)
        >>> bool(np.isclose(lin(lp.lm_theta), lp(lp.lm_theta), rtol=1e-12))
        True
        """
        import copy
        theta = np.asarray(theta, dtype=float)
        p0 = self.full_p(self.coords.to_p(theta[: len(self.names)])[None, :])[0]
        r0, J = self.residual.both(p0)
        if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(J))):
            raise ModelError("the residual cannot be evaluated here (no steady state): no Gauss-Newton model")
        out = copy.copy(self)
        out.residual = _Linearised(r0, J, p0, self.residual)
        return out

    def full_p(self, ps, offsets=None) -> np.ndarray:
        """Rows of p as the residual takes them (W, 7 + per-test offsets + z(0)): the
        integrated-out offsets put in at ``offsets`` (default 0, where the marginal is taken)."""
        ps = np.atleast_2d(ps)
        if not self.marginal:
            return ps
        k = len(self.offset_tests)
        vals = np.zeros(k) if offsets is None else np.asarray(offsets, dtype=float)
        m = self.n_model
        return np.concatenate([ps[:, :m], np.broadcast_to(vals, (ps.shape[0], k)), ps[:, m:]], axis=1)

    def _columns(self, p_lm) -> list[tuple[np.ndarray, np.ndarray]]:
        """(entries, dr/dF0_j there) of each integrated-out offset: constant (r is linear in it)."""
        J = self.residual.jacobian(p_lm)
        out = []
        for i in range(len(self.offset_tests)):
            g = J[:, self.n_model + i]
            idx = np.flatnonzero(g)
            out.append((idx, g[idx]))
        return out

    def offset_marginal(self, r, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The per-test offsets integrated out of the likelihood, for residual rows ``r`` (W,
        size) taken at F0_j = 0 and variances ``v`` (W, M): r_k(F0_j) = r_k + F0_j g_k on test
        j's entries, entry k ~ N(0, c_k v_j), prior F0_j ~ N(mu, A^2). With a = sum g^2 / (c v)
        + 1/A^2 and b = sum g r / (c v) - mu/A^2, the integral adds ``b^2/(2a) - mu^2/(2A^2) -
        log(a A^2)/2`` to the log-likelihood, and F0_j given the rest is N(-b/a, 1/a).
        Returns (added log-likelihood, conditional mean, conditional sd), each (W, offsets)."""
        W, k = r.shape[0], len(self.offset_tests)
        add, mean, sd = np.zeros((W, k)), np.zeros((W, k)), np.zeros((W, k))
        for i, (j, (idx, g)) in enumerate(zip(self.offset_tests, self._offset_columns)):
            pr = self.priors[f"F0[{j}]"]
            gc = g / self.c[idx]
            a = float(g @ gc) / v[:, j] + 1.0 / pr.b ** 2
            b = (r[:, idx] @ gc) / v[:, j] - pr.a / pr.b ** 2
            add[:, i] = 0.5 * b ** 2 / a - 0.5 * (pr.a / pr.b) ** 2 - 0.5 * np.log(a * pr.b ** 2)
            mean[:, i], sd[:, i] = -b / a, 1.0 / np.sqrt(a)
        return add, mean, sd

    def _delta_start(self, r2_lm) -> float:
        """The relative discrepancy that explains the LM misfit beyond the noise (a floor of 1e-3)."""
        known = self.known
        excess = (r2_lm[known] / self.rows[known] - self.s2[known]) / self.d[known]
        d = float(np.sqrt(max(np.mean(excess), 0.0))) if known.any() else 0.0
        return float(np.clip(d, 1e-3, 0.5 * DISCREPANCY_BOUNDS[1]))

    @property
    def extra_names(self) -> tuple[str, ...]:
        return (("log_delta",) if self.discrepancy else ()) + self.scale_names

    @property
    def ndim(self) -> int:
        return len(self.names) + len(self.extra_names)

    @property
    def all_names(self) -> tuple[str, ...]:
        return self.names + self.extra_names

    def initial_extra(self) -> np.ndarray:
        """Where the walkers start in the extra coordinates: log_delta at the LM misfit, log s_j
        at the LM residual level."""
        return np.r_[[np.log(self.delta_lm)] if self.discrepancy else [], self.log_s_lm]

    def log_prior(self, theta) -> float:
        k = len(self.names)
        lp = 0.0
        for name, v in zip(self.names, theta[:k]):
            lp += self.priors[name].logpdf(float(v))
            if lp == -math.inf:
                return lp
        i = k
        if self.discrepancy:
            lo, hi = (math.log(b) for b in DISCREPANCY_BOUNDS)
            if not lo <= theta[i] <= hi:
                return -math.inf
            i += 1
        if self.unknown.size:
            ls = theta[i:]
            if np.any(ls < self.log_s_bounds[:, 0]) or np.any(ls > self.log_s_bounds[:, 1]):
                return -math.inf
        return lp

    def log_priors(self, thetas) -> np.ndarray:
        """The log-prior of each row of ``thetas`` (W, ndim), -inf where the class cannot
        simulate its parameters.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> lp = LogPosterior(sine_experiment(SET1, "displacement", [(3.0, 1.0)], N=3, L=64), SET1)
        >>> outside = lp.lm_theta.copy()
        >>> outside[lp.names.index("n")] = -1.0  # n <= 0: not a Bouc-Wen law
        >>> bool(np.isfinite(lp.log_priors(lp.lm_theta)[0])), float(lp.log_priors(outside)[0])
        (True, -inf)
        """
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = len(self.names)
        prior = np.array([self.log_prior(t) for t in thetas])
        ps = np.array([self.coords.to_p(t[:k]) for t in thetas])
        return np.where(self.coords.admissible(ps), prior, -np.inf)

    def test_terms(self, thetas) -> np.ndarray:
        """(W, 1 + M): each row's log-prior, then each test's log-likelihood (:meth:`evaluate`'s,
        its entries summed; NaN where it cannot be simulated). A row's sum is :meth:`batch`
        plus a constant; leaving a column out gives a fold's log-posterior.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=64, eps=0.01)
        >>> lp = LogPosterior(exp, SET1)
        >>> t = np.vstack([lp.lm_theta, 1.01 * lp.lm_theta])
        >>> c = lp.test_terms(t).sum(axis=1) - lp.batch(t)  # the same constant for both rows
        >>> lp.test_terms(t).shape, bool(np.isclose(c[0], c[1]))
        ((2, 3), True)
        """
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        ll = self.log_likelihood_pointwise(thetas)
        return np.column_stack([self.log_priors(thetas), ll.reshape(ll.shape[0], ll.shape[1], -1).sum(axis=2)])

    def batch_evaluated(self, thetas):
        """(:meth:`batch`, :meth:`evaluate_offsets` with the prediction) of each row of
        ``thetas`` from one residual evaluation: the log-posterior as the sum of the
        log-prior and the pointwise log-likelihood, less its constants.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> lp = LogPosterior(sine_experiment(SET1, "displacement", [(3.0, 1.0)], N=3, L=64, eps=0.01), SET1)
        >>> values, (ll, predicted, _, _) = lp.batch_evaluated(np.vstack([lp.lm_theta, 0.99 * lp.lm_theta]))
        >>> bool(np.allclose(values, lp.batch(np.vstack([lp.lm_theta, 0.99 * lp.lm_theta])))), ll.shape
        (True, (2, 1, 7))
        """
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        ev = self.evaluate_offsets(thetas, predict=True)
        with np.errstate(invalid="ignore"):
            lp = self.log_priors(thetas) + ev[0].reshape(thetas.shape[0], -1).sum(axis=1) \
                + 0.5 * float(np.sum(np.log(2 * np.pi * self.c)))
        return np.where(np.isfinite(lp), lp, -math.inf), ev

    def variances(self, thetas) -> np.ndarray:
        """(W, M) variance per residual entry v_j = s_j^2 + delta^2 d_j of each row of thetas."""
        thetas = np.atleast_2d(thetas)
        k = len(self.names)
        v = np.broadcast_to(self.s2, (thetas.shape[0], self.exp.M)).copy()
        i = k
        if self.discrepancy:
            v += np.exp(2 * thetas[:, i])[:, None] * self.d[None, :]
            i += 1
        if self.unknown.size:
            v[:, self.unknown] = np.exp(2 * thetas[:, i:]) + (v[:, self.unknown] - 1.0)
        return v

    def __call__(self, theta) -> float:
        return float(self.batch(np.asarray(theta, dtype=float)[None, :])[0])

    def batch(self, thetas) -> np.ndarray:
        """log-posterior of each row of ``thetas`` (W, ndim); all residuals in one kernel call."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        k = len(self.names)
        out = np.array([self.log_prior(t) for t in thetas])
        ps = np.array([self.coords.to_p(t[:k]) for t in thetas])
        ok = np.isfinite(out) & np.all(np.isfinite(ps), axis=1) & self.coords.admissible(ps)
        res = np.full(len(thetas), -math.inf)
        if not np.any(ok):
            return res
        r = self.residual.batch(self.full_p(ps[ok]))
        r2 = self.noise.r2(r)  # (W_ok, M)
        v = self.variances(thetas[ok])
        ll = -0.5 * (r2 / v).sum(axis=1) - 0.5 * (self.rows * np.log(v)).sum(axis=1)
        if self.marginal:
            with np.errstate(invalid="ignore", over="ignore"):
                ll = ll + self.offset_marginal(r, v)[0].sum(axis=1)
        res[ok] = np.where(np.isfinite(ll), out[ok] + ll, -math.inf)
        return res

    # ------------------------------------------------------------------ pointwise (ArviZ)

    EVAL_ROWS = 256  # parameter rows per batched residual call in evaluate() (the kernel's tiles stay ~10 MB)
    EVAL_ENTRIES = 2 ** 21  # and at most this many residual entries at once (16 MB; time-domain records)

    @property
    def output_name(self) -> str:
        """The observed output the likelihood is of: F under displacement control, x under force control."""
        return "F" if self.exp.control == "displacement" else "x"

    def evaluate(self, thetas, predict: bool = True):
        """(log-likelihood, predicted output) of each row of ``thetas`` (W, ndim), from one
        residual evaluation per row (the batched evaluator, EVAL_ROWS rows at a time, fewer
        where that would hold more than EVAL_ENTRIES residual entries).

        log-likelihood: the full normal log-density of each residual entry under that row's
        variances, ``-1/2 [r^2 / (c_k v_j) + log(2 pi c_k v_j)]`` (constants included, unlike
        :meth:`batch`): (W, M, 2N+1) for the harmonic residuals; (W, M) for the time-domain
        one, summed over each test's samples. Its sum over the entries of a row is
        ``batch(row) - log_prior(row)`` plus the constant ``-1/2 sum log(2 pi c)``. A test's
        integrated-out offset (:meth:`offset_marginal`) adds its term to the test's first
        entry it moves (the DC component).

        predicted output (with ``predict``, output residual only, else None): the simulated
        output harmonics (W, M, 2N+1), measured - r / sqrt(w_j) (the residual is measured
        minus simulated, see bwuq.inference.residuals), integrated-out offsets at their conditional
        means. Rows outside the prior or whose simulation fails give NaN.
        """
        return self.evaluate_offsets(thetas, predict)[:2]

    def evaluate_offsets(self, thetas, predict: bool = True):
        """:meth:`evaluate`'s (log-likelihood, predicted output), and the integrated-out per-test
        offsets' conditional mean and sd given each row (W, offsets; empty without them)."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        W, M = thetas.shape[0], self.exp.M
        k = len(self.names)
        harmonic = self.kind != "time"
        K = 2 * self.exp.N + 1
        ll = np.full((W, M, K) if harmonic else (W, M), np.nan)
        pred = np.full((W, M, K), np.nan) if predict and self.kind == "output" else None
        n_off = len(self.offset_tests) if self.marginal else 0
        off_mean, off_sd = np.full((W, n_off), np.nan), np.full((W, n_off), np.nan)
        if not W:
            return ll, pred, off_mean, off_sd
        ps = np.array([self.coords.to_p(t[:k]) for t in thetas])
        # the likelihood wherever the class can simulate, inside the priors or not: a fold's draws held
        # out on a test whose log-posterior has the full fit's priors (compare's fold_elpd; on series A
        # Bouc-Wen's fold without test 3 has sigma to 3.5e7, past the full fit's 100 sigma_LM = 7.5e6)
        ok = np.all(np.isfinite(ps), axis=1) & self.coords.admissible(ps)
        v = self.variances(thetas)  # (W, M)
        logc = np.log(2 * np.pi * self.c)  # per entry
        if harmonic:
            c = self.c.reshape(M, K)
            logc = logc.reshape(M, K)
        else:
            logc_test = np.add.reduceat(logc, self.noise.starts)  # sum over each test's samples
        y, _ = self.exp.output()
        sqrtw = np.asarray(self.residual.sqrtw, dtype=float)
        rows = np.flatnonzero(ok)
        step = max(1, min(self.EVAL_ROWS, self.EVAL_ENTRIES // max(int(self.residual.size), 1)))
        for a in range(0, rows.size, step):
            idx = rows[a : a + step]
            r = np.asarray(self.residual.batch(self.full_p(ps[idx])), dtype=float)
            vi = v[idx]
            add = np.zeros((idx.size, 0))
            if n_off:
                add, off_mean[idx], off_sd[idx] = self.offset_marginal(r, vi)
                r_at = r.copy()  # the residual at the offsets' conditional means
                for i, (cols, g) in enumerate(self._offset_columns):
                    r_at[:, cols] += off_mean[idx, i][:, None] * g
            if harmonic:
                r = r.reshape(len(idx), M, K)
                ll[idx] = -0.5 * (r ** 2 / (c[None] * vi[:, :, None]) + logc[None] + np.log(vi)[:, :, None])
                for i, (j, (cols, _)) in enumerate(zip(self.offset_tests, self._offset_columns[:n_off])):
                    ll[idx, j, cols[0] - j * K] += add[:, i]
                if pred is not None:
                    pred[idx] = y[None] - (r_at.reshape(r.shape) if n_off else r) / sqrtw[None, :, None]
            else:
                ll[idx] = -0.5 * (self.noise.r2(r) / vi + self.rows[None] * np.log(vi) + logc_test[None])
                for i, j in enumerate(self.offset_tests[:n_off]):
                    ll[idx, j] += add[:, i]
        return ll, pred, off_mean, off_sd

    def log_likelihood_pointwise(self, thetas) -> np.ndarray:
        """The pointwise log-likelihood of :meth:`evaluate`."""
        return self.evaluate(thetas, predict=False)[0]

    def predicted_output(self, thetas) -> np.ndarray | None:
        """The simulated output harmonics of :meth:`evaluate` (output residual; None otherwise)."""
        return self.evaluate(thetas)[1]

    def noise_draw(self, thetas, rng) -> np.ndarray:
        """Noise N(0, c_k v_j) of each row of ``thetas``: (W, M, 2N+1) (harmonic residuals only)."""
        if self.kind == "time":
            raise ModelError("a noise draw in the harmonic layout needs a harmonic residual, not the time-domain one")
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        M, K = self.exp.M, 2 * self.exp.N + 1
        v = self.variances(thetas)
        sd = np.sqrt(self.c.reshape(M, K)[None] * v[:, :, None])
        return sd * rng.standard_normal(sd.shape)
