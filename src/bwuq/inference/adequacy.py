"""Model adequacy: the measured noise, lack of fit and force-harmonic errors of a fit.

When the model cannot fit the records down to their noise, the numbers say so: per test,
the residual's misfit against the measured noise (an F test that holds its level exactly
under white Gaussian noise, however few periods the noise is estimated from), overall
their combination, and in words how far above the noise the misfit is; the posterior then
needs its model-discrepancy term (:mod:`bwuq.inference.posterior`). Plain NumPy functions of
residual vectors; :func:`fit_adequacy` evaluates them at a fit.

The lack-of-fit test (:func:`lack_of_fit`), per test j, on the unweighted residual r_j:

* the directions the fitted parameters can move r_j along (the columns of test j's
  Jacobian rows J_j) are removed first: r_j = e_j - J_j dtheta to first order, so the
  projection P_j r_j = P_j e_j is test j's own noise, whatever the other tests' noise did
  to the shared estimate (a unit-weighted fit over tests of unequal noise moves a quiet
  test by the loud ones' noise: sharing the fitted parameters' degrees of freedom over
  the tests does not hold the level). d_j = K - rank(J_j) degrees of freedom;
* chi2_j = |P_j r_j|^2 / s_j^2 with s_j^2 the measured noise (nu_j degrees of freedom,
  independent of the period means): F_j = chi2_j / d_j ~ F(d_j, nu_j) exactly;
* overall: Stouffer's combination of the per-test p-values weighted by sqrt(d_j), exact for
  independent tests (the projected residuals and the noise estimates of different tests
  are). The pooled ratio sum chi2_j / sum d_j is not F(sum d_j, sum nu_j): each chi2_j is
  divided by its own s_j^2, and E[1/s_j^2] = nu_j / (nu_j - 2) / sigma_j^2, so it is biased
  up by that factor (1.10 for 3 periods and N = 5).

``misfit_above_noise``: sqrt(R) - 1 with R = F_j (nu_j - 2) / nu_j, the unbiased estimate of
the mean square of the projected residual over the noise variance (dof-weighted over the
tests overall): "the misfit is 12 % above the noise" means the residual's r.m.s. is 1.12
times the noise's (its square estimated without bias).

The noise: the period-to-period scatter of the output harmonics (:func:`noise_model`,
records of two periods or more) or, for a one-period record, the residual harmonics above
the fitted order N (:func:`tail_noise`), which hold only noise under the model.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

REJECT_P = 0.01  # a model whose lack-of-fit p-value is below this is rejected (warned about)
NOISE_FLOOR = 1e-6  # a measured noise below this part of the output amplitude is numerics (simulated data)
TAIL_FRACTION = 0.5  # one-period noise: harmonics N+1 .. TAIL_FRACTION min(L, raw samples per period) / 2
RANK_TOL = 1e-10  # singular values of a test's unit-norm Jacobian columns below this (relative) are not directions
METHOD = ("per-test F tests of the residual with its fitted-parameter directions removed, F(d_j, nu_j), "
          "Stouffer-combined (weights sqrt(d_j)); between tests: what one set of parameters cannot fit across them "
          "(a Chow test, F(d_B, sum d_j)); overall: twice the smaller of the two p-values (Bonferroni)")


@dataclasses.dataclass(frozen=True, eq=False)
class NoiseModel:
    """How a residual's entries are distributed under the measured noise, per test j:
    ``rows[j]`` entries, each ~ N(0, c_i s2[j]) where ``known[j]`` (s2 = 1 placeholder
    otherwise); ``d[j]`` the scale of a relative model discrepancy (see posterior)."""

    rows: np.ndarray
    c: np.ndarray
    s2: np.ndarray
    known: np.ndarray
    d: np.ndarray
    nu: np.ndarray  # degrees of freedom of each measured s2 (periods less one, times the components pooled)
    source: tuple = ()  # per test: where s2 comes from ("periods", "harmonics A-B"), "" unknown; () not said

    @property
    def starts(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.rows)]).astype(int)[:-1]

    def r2(self, r) -> np.ndarray:
        """(W, M): the sum over each test's entries of r^2 / c, for rows of r (W, size)."""
        r = np.atleast_2d(r)
        with np.errstate(over="ignore", invalid="ignore"):  # a walker far out: inf, rejected by its log-probability
            return np.add.reduceat(r ** 2 / self.c, self.starts, axis=1)


def output_amplitude(exp) -> np.ndarray:
    """(M,) amplitude of each test's output signal: the force, or the displacement."""
    return exp.force_amplitude if exp.control == "displacement" else exp.amplitude


def noise_model(exp, kind: str, residual=None) -> NoiseModel:
    """The measured noise of each test for a residual kind.

    Harmonic residuals (K = 2N + 1 components, the DC one with c = 2 since it is twice the
    mean): the output residual knows the period-to-period variance of the output
    harmonics (>= 2 periods), pooled over the K components (nu = (P - 1) K degrees of
    freedom; 2N for the time-domain residual, whose s2 leaves the DC out); one-period
    records: :func:`with_tail_noise` (the lack of fit's only); the equation residual never (its
    noise is not the records'). Time-domain residual (one entry per sample, ``residual``
    gives the record lengths): the per-sample noise of the output from period to period.
    Discrepancy scale: Y_j^2 / (N + 1/2) per component, Y_j^2 per sample (Y the output
    amplitude), so that delta is an r.m.s. relative to Y in both. A noise below NOISE_FLOOR
    of Y is not known (noise-free simulated records: their scatter is rounding). The DC
    entry of a test whose sensor zero was measured at rest and subtracted also carries that
    zero's error (:func:`zero_variance`): its c is 2 + 4 se^2 / s^2 (harmonic residuals).
    """
    Y2 = output_amplitude(exp) ** 2
    periods = np.maximum(exp.n_periods - 1, 0)
    nu = periods * (2.0 * exp.N if kind == "time" else 2.0 * exp.N + 1)  # the components s2 pools
    if kind == "time":
        rows = np.diff(residual.start).astype(float)
        c = np.ones(int(rows.sum()))
        s2 = exp.output_noise_sd() ** 2
        known = np.isfinite(s2) & (s2 > 0)
        d = Y2
    else:
        K = 2 * exp.N + 1
        rows = np.full(exp.M, float(K))
        c = np.tile(np.r_[2.0, np.ones(K - 1)], exp.M)
        if kind == "output":
            _, var = exp.output()
            s2 = np.mean(var / c[:K], axis=1)
            known = (exp.n_periods >= 2) & (s2 > 0)
        else:
            s2, known = np.zeros(exp.M), np.zeros(exp.M, dtype=bool)
        d = Y2 / (exp.N + 0.5)
    known = known & (np.sqrt(np.where(known, s2, 0.0)) > NOISE_FLOOR * np.sqrt(Y2))
    if kind != "time":  # the DC entry's c_j = 2 + (what the subtracted sensor zero adds) / s_j^2
        K = 2 * exp.N + 1
        c = c.reshape(exp.M, K).copy()
        c[:, 0] += np.where(known, zero_variance(exp) / np.where(known, s2, 1.0), 0.0)
        c = c.ravel()
    return NoiseModel(rows, c, np.where(known, s2, 1.0), known, d, np.where(known, nu, 0.0),
                      tuple("periods" if k else "" for k in known))


def zero_variance(exp) -> np.ndarray:
    """(M,) the variance the sensor zero measured at rest and subtracted (its standard error
    se_j, bwuq.data.conditioning.mean_standard_error) adds to test j's DC output harmonic,
    twice the mean: 4 se_j^2 under displacement control (the zero is the force's; 0 where none
    was measured, and under force control, where the output is the displacement). The
    period-to-period scatter cannot see it: it is one error shared by every period of the
    record (with 0.5 s at rest before 4 periods it is 6-8 times the scatter's DC variance).

    Examples
    --------
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> exp = sine_experiment(SET1, "displacement", [(3.0, 1.0)], N=3, L=64)
    >>> zero_variance(exp)  # no zero measured at rest
    array([0.])
    >>> import dataclasses
    >>> float(zero_variance(dataclasses.replace(exp, zeros=np.array([[0.2, 0.01]])))[0])
    0.0004
    """
    if exp.zeros is None or exp.control != "displacement":
        return np.zeros(exp.M)
    se = np.asarray(exp.zeros, dtype=float)[:, 1]
    return np.where(np.isfinite(exp.zeros[:, 0]) & np.isfinite(se), 4.0 * se ** 2, 0.0)


def misfit_discrepancy(r2, noise: NoiseModel) -> float:
    """delta_hat: the relative model discrepancy that explains a misfit beyond the measured
    noise, over the tests whose noise is known (0 when none is, or when the model fits them
    to their noise). ``r2`` (M,) is ``noise.r2(r)[0]`` of an unweighted residual r: the mean
    over the known tests of (r2_j / rows_j - s_j^2) / d_j, its positive part, square-rooted.
    Where the posterior starts its walkers' delta (posterior.LogPosterior, floored there) and
    the discrepancy of the LM's standard errors under the measured noise (fitting)."""
    known = noise.known
    if not known.any():
        return 0.0
    r2 = np.asarray(r2, dtype=float)
    excess = (r2[known] / noise.rows[known] - noise.s2[known]) / noise.d[known]
    return float(np.sqrt(max(float(np.mean(excess)), 0.0)))


def noise_free_tests(exp) -> np.ndarray:
    """Indices of the tests of two periods or more whose output scatters from period to
    period by less than NOISE_FLOOR of its amplitude: noise-free records (their scatter is
    rounding), on which a posterior is a point."""
    _, var = exp.output()
    K = 2 * exp.N + 1
    s2 = np.mean(var[:, 1:K], axis=1)
    Y = output_amplitude(exp)
    return np.flatnonzero((exp.n_periods >= 2) & (np.sqrt(np.maximum(s2, 0.0)) <= NOISE_FLOOR * Y))


def projected_chi2(r, noise: NoiseModel, directions) -> tuple[np.ndarray, np.ndarray]:
    """Per test j: (chi2_j, d_j) of the residual r with the span of ``directions`` (the
    Jacobian columns of the fitted parameters, (size, k)) removed from test j's entries,
    in the metric of the noise (entries divided by sqrt(c)): chi2_j = |P_j r_j|^2 / s2_j,
    d_j = rows_j - rank. To first order P_j r_j is test j's own noise (module doc)."""
    r = np.asarray(r, dtype=float)
    D = np.asarray(directions, dtype=float).reshape(r.size, -1)
    w = 1.0 / np.sqrt(noise.c)
    chi, dof = np.full(noise.rows.size, np.nan), np.zeros(noise.rows.size)
    for j, (a, n) in enumerate(zip(noise.starts, noise.rows.astype(int))):
        rj, A = r[a : a + n] * w[a : a + n], D[a : a + n] * w[a : a + n, None]
        norms = np.linalg.norm(A, axis=0)
        keep = np.isfinite(norms) & (norms > np.finfo(float).tiny)  # a column that overflows (dr/dk0 ~ 1 / k0
        A = A[:, keep] / norms[keep]  # at Spencer's k0 ~ 1e-314 on its bound) or is subnormal: no direction
        U, sv, _ = np.linalg.svd(A, full_matrices=False)
        U = U[:, sv > RANK_TOL * sv.max()] if sv.size else U
        e = rj - U @ (U.T @ rj)
        chi[j], dof[j] = float(e @ e) / noise.s2[j], n - U.shape[1]
    return chi, dof


def between_tests(r, noise: NoiseModel, directions, within, within_dof) -> tuple[float, float]:
    """(chi2_B, d_B): what one set of parameters cannot fit across the tests, which the
    per-test statistics cannot see (they remove each test's own fitted directions).

    On the tests whose noise is known, every entry divided by sqrt(c_k s2_j) (whitened): the
    residual with the span of all tests' fitted directions together removed is white noise
    of n - rank(A) degrees of freedom whatever the fit's weighting, and its part beyond the
    per-test projections ``within`` (their chi2_j, of ``within_dof`` d_j) lies in the span the tests' own
    directions add to the shared ones: chi2_B = |(I - P_A) e|^2 - sum chi2_j with d_B =
    sum rank(A_j) - rank(A) degrees of freedom, independent of the per-test parts (a Chow
    test of the same parameters for every test). d_B = 0 for one test."""
    r = np.asarray(r, dtype=float)
    D = np.asarray(directions, dtype=float).reshape(r.size, -1)
    known = noise.known & np.isfinite(within)
    rows = np.repeat(known, noise.rows.astype(int))
    w = 1.0 / np.sqrt(noise.c * np.repeat(noise.s2, noise.rows.astype(int)))
    e, A = (r * w)[rows], (D * w[:, None])[rows]
    norms = np.linalg.norm(A, axis=0)
    A = A[:, norms > 0] / norms[norms > 0]
    U, sv, _ = np.linalg.svd(A, full_matrices=False)
    U = U[:, sv > RANK_TOL * sv.max()] if sv.size else U
    e_joint = e - U @ (U.T @ e)
    ranks = noise.rows[known] - np.asarray(within_dof, dtype=float)[known]
    return max(float(e_joint @ e_joint) - float(np.sum(within[known])), 0.0), float(np.sum(ranks) - U.shape[1])


def f_survival(x, dfn, dfd):
    """P(F(dfn, dfd) > x), scipy.stats.f.sf by scipy.special's fdtrc: scipy.stats alone took
    0.4-0.7 s to import, a third of a whole ``bwuq identify`` on 20 tests (2026-12-25).

    Examples
    --------
    >>> float(f_survival(1.0, 2.0, 2.0))  # F(2, 2)'s median is 1
    0.5
    """
    from scipy.special import fdtrc
    return fdtrc(dfn, dfd, x)


def f_p_values(chi, dof, nu) -> np.ndarray:
    """P(F(d_j, nu_j) > chi2_j / d_j) per test; NaN where d_j or nu_j is not positive."""
    ok = (dof > 0) & (nu > 0) & np.isfinite(chi)
    out = np.full(np.shape(chi), np.nan)
    out[ok] = f_survival(chi[ok] / dof[ok], dof[ok], nu[ok])
    return out


def stouffer(p, weights) -> float:
    """Stouffer's combined p-value of independent p-values p_j, weighted: Z = sum w_j z_j /
    sqrt(sum w_j^2) with z_j the standard normal upper quantile of p_j; exact (Z is standard
    normal) when every p_j is uniform. NaN p-values are left out."""
    from scipy.special import ndtr, ndtri

    p, w = np.asarray(p, dtype=float), np.asarray(weights, dtype=float)
    ok = np.isfinite(p)
    if not ok.any():
        return math.nan
    z = -ndtri(np.clip(p[ok], 1e-300, 1.0 - 1e-16))  # the standard normal's upper quantile (norm.isf)
    return float(ndtr(-np.sum(w[ok] * z) / np.sqrt(np.sum(w[ok] ** 2))))  # norm.sf


def mean_square_ratio(chi, dof, nu):
    """Unbiased estimate of the mean square of the (projected) residual over the noise
    variance: chi2/d x (nu - 2)/nu, since E[1/s2] = nu / (nu - 2) / sigma^2; NaN for nu <= 2."""
    chi, dof, nu = (np.asarray(a, dtype=float) for a in (chi, dof, nu))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((nu > 2) & (dof > 0), chi / dof * (nu - 2) / nu, np.nan)


def above_noise(ratio) -> float | None:
    """sqrt(ratio) - 1: how far the residual's r.m.s. is above the noise's (None if NaN)."""
    ratio = float(ratio)
    return math.sqrt(max(ratio, 0.0)) - 1.0 if np.isfinite(ratio) else None


def _num(v) -> float | None:
    return float(v) if np.isfinite(v) else None


def lack_of_fit(r, noise: NoiseModel, directions) -> dict:
    """The lack-of-fit test of the unweighted residual r under the measured noise (module
    doc), per test and overall over the tests whose noise is known; ``directions``: the
    Jacobian columns of the fitted parameters at the estimate, (r.size, k).

    Returns the JSON-able dict: ``chi2``, ``dof`` (sum of d_j), ``noise_dof`` (sum of nu_j),
    ``chi2_per_dof``, ``p_value`` (Stouffer, weights sqrt(d_j)), ``rejected`` (p below
    REJECT_P), ``misfit_above_noise``, ``method``, ``reject_p`` and ``tests``: per test
    chi2, dof, noise_dof, noise (its source), chi2_per_dof (= F_j), p_value, rejected,
    misfit_above_noise (None where the noise is unknown)."""
    known = noise.known
    chi, dof = projected_chi2(r, noise, directions)
    chi, nu = np.where(known, chi, np.nan), np.where(known, noise.nu, 0.0)
    p = f_p_values(chi, dof, nu)
    ratio = mean_square_ratio(chi, dof, nu)
    source = noise.source or tuple("periods" if k else "" for k in known)
    tests = [{"chi2": _num(chi[j]), "dof": float(dof[j]), "noise_dof": float(nu[j]), "noise": source[j] or None,
              "chi2_per_dof": _num(chi[j] / dof[j]) if dof[j] > 0 else None, "p_value": _num(p[j]),
              "rejected": bool(p[j] < REJECT_P) if np.isfinite(p[j]) else None,
              "misfit_above_noise": above_noise(ratio[j])} for j in range(noise.rows.size)]
    head = {"method": METHOD, "reject_p": REJECT_P}
    tested = np.isfinite(p)
    if not tested.any():
        return {**head, "chi2": None, "dof": None, "noise_dof": None, "chi2_per_dof": None, "p_value": None,
                "rejected": None, "misfit_above_noise": None, "tests": tests}
    total, d = float(chi[tested].sum()), float(dof[tested].sum())
    p_within = stouffer(p[tested], np.sqrt(dof[tested]))
    fine = tested & np.isfinite(ratio)
    pooled = float(np.sum(dof[fine] * ratio[fine]) / np.sum(dof[fine])) if fine.any() else math.nan
    between = between_verdict(r, noise, directions, np.where(tested, chi, np.nan), dof, total, d,
                              float(np.mean(nu[tested])))
    p_all = p_within if between is None else bonferroni([p_within, between["p_value"]])
    return {**head, "chi2": total, "dof": d, "noise_dof": float(nu[tested].sum()), "chi2_per_dof": total / d,
            "p_value": p_all, "rejected": bool(p_all < REJECT_P), "misfit_above_noise": above_noise(pooled),
            "p_value_within": p_within, "between_tests": between, "tests": tests}


def between_verdict(r, noise, directions, chi, dof, within: float, within_dof: float, nu: float) -> dict | None:
    """The between-tests part (:func:`between_tests`) as a test: (chi2_B / d_B) over the
    per-test parts' mean square (within / within_dof: the same whitening, so the noise
    estimates' scale cancels) against F(d_B, within_dof); its misfit above the noise (chi2_B
    is in units of the noise: :func:`mean_square_ratio` with the tests' mean ``nu``). None
    with fewer than two tested tests or nothing to test (d_B = 0)."""
    if np.sum(np.isfinite(chi)) < 2 or not within_dof > 0:
        return None
    chi_b, d_b = between_tests(r, noise, directions, chi, dof)
    if not d_b > 0 or not within > 0:
        return None
    ratio = (chi_b / d_b) / (within / within_dof)
    p = float(f_survival(ratio, d_b, within_dof))
    return {"chi2": chi_b, "dof": d_b, "chi2_per_dof": chi_b / d_b, "p_value": p, "rejected": bool(p < REJECT_P),
            "misfit_above_noise": above_noise(float(mean_square_ratio(chi_b, d_b, nu)))}


def bonferroni(p) -> float:
    """The combined p-value of k tests, k min p_j (at most 1): at level alpha it rejects with
    probability at most alpha whatever their dependence, and nearly alpha when they depend
    negatively (the per-test and between-tests verdicts share the within mean square:
    when one is large by chance the other is small).

    Examples
    --------
    >>> bonferroni([0.004, 0.3]), bonferroni([0.8, 0.9])
    (0.008, 1.0)
    """
    p = [float(v) for v in p if v is not None and np.isfinite(v)]
    return min(1.0, len(p) * min(p)) if p else math.nan


def misfit_words(a: dict) -> str:
    """The lack of fit in an engineer's words: "the misfit is 12 % above the noise (p =
    0.003)", from twice the noise on "the misfit is 22 times the noise (p = 0)" (the r.m.s.
    ratio, misfit_above_noise + 1); when the tests disagree (the between-tests part
    rejects), "..., and 11 times the noise between the tests: one set of parameters does
    not fit them all"; "" when there is no test. ``a``: :func:`lack_of_fit`'s dict.

    Examples
    --------
    >>> misfit_words({"misfit_above_noise": 0.12, "p_value": 0.003})
    'the misfit is 12 % above the noise (p = 0.003)'
    """
    m, p = a.get("misfit_above_noise"), a.get("p_value")
    if p is None:
        return ""
    b = a.get("between_tests") or {}
    apart = (f", and {_size(b['misfit_above_noise'])} between the tests: one set of parameters does not fit them all"
             if b.get("rejected") and b.get("misfit_above_noise") is not None else "")
    if m is None:
        return f"p = {p:.2g}{apart}"
    return f"the misfit is {_size(m)} (p = {p:.2g}){apart}"


def _size(m: float) -> str:
    """misfit_above_noise in words: "12 % above the noise", "22 times the noise"."""
    if m >= 1.0:
        return f"{1 + m:.3g} times the noise"
    return f"{abs(100 * m):.0f} % {'above' if m >= 0 else 'below'} the noise"


MISFIT_DEFINITION = ("the r.m.s. of the residual, its fitted-parameter directions removed, over the measured "
                     "noise's (its square estimated without bias): 12 % above the noise is a ratio of 1.12")


def harmonic_nrmse(exp, r, band=(1, 7)) -> dict:
    """Force-harmonic NRMSE over the harmonics ``band`` (inclusive): the norm of the residual
    harmonics over the norm of the measured ones, pooled over the tests and per test. By
    Parseval this is rms(simulated - measured) / std(measured) of the periodic signals
    band-limited to those harmonics. ``r`` is the unweighted output residual (M (2N+1),)."""
    N = exp.N
    lo, hi = band
    hi = min(hi, N)
    idx = np.r_[lo : hi + 1, N + lo : N + hi + 1]
    y, _ = exp.output()
    R = np.asarray(r, dtype=float).reshape(exp.M, 2 * N + 1)[:, idx]
    Y = y[:, idx]
    per = np.sqrt((R ** 2).sum(axis=1) / (Y ** 2).sum(axis=1))
    return {"band": [lo, hi], "pooled": float(np.sqrt((R ** 2).sum() / (Y ** 2).sum())),
            "tests": [float(v) for v in per]}


def tail_order(exp, j: int) -> int:
    """The highest harmonic H of test j's noise tail: TAIL_FRACTION of min(L, raw samples
    per period) / 2, well inside both Nyquist limits (a resampling spline or the L-point
    grid would shape the noise above); 0 when that is not above the fitted order N."""
    spp = float((exp.selection[j] if exp.selection else {}).get("samples_per_period") or exp.L)
    H = int(TAIL_FRACTION * min(exp.L, spp) / 2)
    return H if H > exp.N and exp.L > 2 * H else 0


def _record_tail(exp, j: int, H: int) -> np.ndarray | None:
    """Test j's output harmonics to order H from its raw record, over its one kept period,
    or None when they cannot be recomputed as the conditioning took them (their harmonics
    1..N must be the experiment's: the same resampling, nothing detrended or cut; the DC
    term may differ by a sensor zero subtracted, which the tail does not see)."""
    from ..data.signals import harmonics, resample_periods

    if not exp.records or not exp.selection:
        return None
    t, x, F = exp.records[j]
    sel = exp.selection[j]
    periods = resample_periods(t, F if exp.control == "displacement" else x, sel["frequency"], exp.L)
    dropped = {int(d[0]) for d in sel.get("dropped", ())}
    kept = [i for i in range(periods.shape[0]) if i not in dropped]
    if len(kept) != 1 or sel.get("detrended"):
        return None
    h = harmonics(periods[kept[0]], H)
    N, y = exp.N, exp.output()[0][j][1:]
    low = h[np.r_[1 : N + 1, H + 1 : H + 1 + N]]
    return h if np.allclose(low, y, rtol=0.0, atol=1e-9 * max(float(np.abs(y).max()), 1e-300)) else None


def _padded(h, H: int) -> np.ndarray:
    """A harmonic vector of order N as one of order H (zeros above N)."""
    N = (h.size - 1) // 2
    out = np.zeros(2 * H + 1)
    out[: N + 1], out[H + 1 : H + 1 + N] = h[: N + 1], h[N + 1 :]
    return out


def tail_noise(exp, params, substeps: int = 2, schedule=None) -> tuple[np.ndarray, np.ndarray]:
    """(s2, nu) per test from the residual harmonics N+1..H (:func:`tail_order`) of the
    one-period tests: measured minus simulated steady state at ``params``, driven by the
    same input as the fit (truncated at N). Under the model they hold only the noise: white
    noise gives every cosine and sine component the variance of the fitted ones and leaves
    them independent of those (orthogonal harmonics), so s2 (their mean square) is the
    noise of each component of the output residual with nu = 2 (H - N) degrees of freedom.
    The parameters' own error reaches them only through the model's harmonics above N (a
    conservative excess). NaN and 0 where not measured (several periods, no raw record).
    ``schedule``: the fit's stiffness schedule (L, M; bwuq.numerics.schedule), if any."""
    from .evaluators import make_residual

    s2, nu = np.full(exp.M, np.nan), np.zeros(exp.M)
    for j in np.flatnonzero(exp.n_periods == 1):
        H = tail_order(exp, j)
        h = _record_tail(exp, j, H) if H else None
        if h is None:
            continue
        one = exp.subset([j])
        inp = _padded((one.x if exp.control == "displacement" else one.F)[0], H)[None]
        x, F = (inp, h[None]) if exp.control == "displacement" else (h[None], inp)
        ex = dataclasses.replace(one, x=x, F=F, x_var=np.zeros_like(x), F_var=np.zeros_like(F))
        column = None if schedule is None else np.asarray(schedule)[:, [j]]
        r = make_residual(ex, "output", "unit", substeps, model=params.model, schedule=column)(params.to_array())
        tail = np.r_[r[exp.N + 1 : H + 1], r[H + 1 + exp.N :]]
        s2[j], nu[j] = float(np.mean(tail ** 2)), 2.0 * (H - exp.N)
    return s2, nu


def with_tail_noise(noise: NoiseModel, exp, params, substeps: int = 2, schedule=None) -> NoiseModel:
    """The output residual's noise model with the one-period tests' noise measured by
    :func:`tail_noise` (above NOISE_FLOOR of the output amplitude), for the lack of fit."""
    s2, nu = tail_noise(exp, params, substeps, schedule)
    Y = output_amplitude(exp)
    new = ~noise.known & np.isfinite(s2) & (np.sqrt(np.nan_to_num(s2)) > NOISE_FLOOR * Y)
    if not new.any():
        return noise
    source = tuple(f"harmonics {exp.N + 1}-{exp.N + int(nu[j]) // 2}" if new[j] else
                   (noise.source[j] if noise.source else ("periods" if noise.known[j] else ""))
                   for j in range(exp.M))
    return dataclasses.replace(noise, s2=np.where(new, s2, noise.s2), known=noise.known | new,
                               nu=np.where(new, nu, noise.nu), source=source)


def fitted_columns(params, n_columns: int, held=()) -> np.ndarray:
    """The Jacobian columns (over the model's p, then the residual's own extra parameters) a
    fit can move: the model's parameters but those ``held`` (a class's held terms, the
    generalised Bouc-Wen's beta2.., as a fit of it holds them: without them, the classes'
    chi2/dof compare at their own degrees of freedom), its optional ones (c, F0) where
    non-zero, every extra one. Removing a direction a fit held fixed (a --fix) keeps the test
    exact (one degree of freedom less).

    Examples
    --------
    >>> from bwuq import models
    >>> q = models.get("slack").params(b=1.0, alpha=1.0, beta1=0.5, gamma=0.5, n=1.0, gap=0.1)
    >>> fitted_columns(q, 10, held=("beta5",)).tolist()
    [0, 1, 2, 3, 4, 6, 9]
    """
    from ..models import get
    spec = get(params.model)
    base = [i for i, k in enumerate(spec.parameter_names)
            if k not in held and (k not in spec.optional or getattr(params, k) != 0.0)]
    return np.array(base + list(range(len(spec.parameters), n_columns)), dtype=int)


def fit_adequacy(exp, kind: str, params, n_params: int, substeps: int = 2, z0=None, F0j=None, held=(),
                 schedule=None) -> dict:
    """Lack of fit (:func:`lack_of_fit`) of the LM estimate under the measured noise, on its
    own residual kind (the pipeline's output residual), unweighted; the output residual's
    one-period tests take their noise from the harmonics above N (:func:`with_tail_noise`).
    Plus the force-harmonic NRMSE over harmonics 1-7 on the output residual when the tests
    are periodic. ``z0``: the time-domain residual's fitted z(0) per test; ``F0j``: {test:
    its own force offset} (bwuq.data.offsets). ``n_params`` (the fitted parameters' count) is
    recorded; the directions removed are :func:`fitted_columns` (but the class's ``held`` ones);
    ``schedule``: the fit's stiffness schedule (L, M) in place of ``substeps``, if any."""
    from .evaluators import make_residual

    kind = "output" if kind == "pipeline" else kind
    F0j = dict(F0j or {})
    res = make_residual(exp, kind, "unit", substeps, fit_z0=z0 is not None, offsets=tuple(F0j), model=params.model,
                        schedule=schedule)
    p = np.r_[params.to_array(), list(F0j.values()), [] if z0 is None else z0]
    noise = noise_model(exp, kind, res)
    if kind == "output":
        noise = with_tail_noise(noise, exp, params, substeps, schedule)
    r, J = res.both(p)
    out = {"residual": kind, "n_params": int(n_params),
           **lack_of_fit(r, noise, J[:, fitted_columns(params, J.shape[1], held)])}
    periodic = exp.periodic_tests()
    if periodic.size:
        ep = exp if periodic.size == exp.M else exp.subset(periodic)
        columns = None if schedule is None else np.asarray(schedule)[:, periodic]
        for s in (substeps, 4 * substeps, 16 * substeps):  # a stiff loop may need more than the fit's
            grid = None if columns is None else columns * (s // substeps)
            rr = make_residual(ep, "output", "unit", s, model=params.model, schedule=grid)(params.to_array())
            if np.all(np.isfinite(rr)):
                out["harmonic_nrmse"] = harmonic_nrmse(ep, rr)
                break
    return out


SHAPE_PROBS = np.linspace(0.005, 0.995, 199)  # where the misfit's shape is tabulated


def misfit_shape(exp, params, offsets=None) -> np.ndarray | None:
    """The shape of the errors a fit leaves along its own records: the quantiles at
    SHAPE_PROBS of the time-domain residual at ``params`` (simulated from rest along every
    whole record; ``offsets`` {test: F0_j} of the tests with an offset of their own),
    divided by its r.m.s. Gaussian errors give the normal quantiles; a
    misfit concentrated at the reversals (friction-like loops) gives heavier tails and a
    narrower middle, which a predictive band of the same variance must follow to hold its
    nominal coverage. None without raw records or where the simulation fails."""
    from ..errors import ModelError
    from .timedomain import TimeResidual
    if not exp.records or (exp.control == "force" and exp.mass == 0.0):
        return None
    offsets = offsets or {}
    try:
        r = TimeResidual(exp, offsets=tuple(offsets))(np.r_[params.to_array(), list(offsets.values())])
    except ModelError:
        return None
    if not np.all(np.isfinite(r)) or not np.any(r):
        return None
    return np.quantile(r / np.sqrt(np.mean(r ** 2)), SHAPE_PROBS)
