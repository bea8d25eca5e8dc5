"""Which hysteresis class do the records support? Held-out prediction over tests.

Each class is identified and sampled (or, ``fast``, drawn from the Laplace approximation
at its posterior's mode: bwuq.inference.laplace) on all the tests. Then:

- **PSIS-LOO over tests.** A test's log-likelihood is the sum over its harmonics (the
  posterior's ``log_likelihood`` group), so that a fold leaves out a whole test. A fold
  whose Pareto k is above :data:`K_MAX` is refitted exactly: the class identified and
  sampled on the other tests, and the left-out test's log predictive density averaged over
  those draws (:func:`fold_elpd`), as ArviZ's reloo does; its chain runs a fixed
  :func:`fold_steps`, FOLD_TAUS of the full chain's autocorrelation times. Laplace draws are corrected by
  their importance ratios (``arviz_stats.loo_approximate_posterior``). Under ``fast`` a
  fold's posterior is the Laplace approximation of the log-posterior without that test,
  found by Newton steps from the full one's mode (bwuq.inference.laplace.leave_out) rather
  than by an LM refit on the other tests (``Run.refit``; a fold whose approximation cannot
  be found so is refitted).
- **Leave-one-test-out prediction.** The posterior given the other tests (the refitted
  fold's draws, else the full posterior's draws resampled by the fold's smoothed
  importance weights) predicts the left-out test's force from rest along its whole
  record; its NRMSE, rms(predicted - measured) / std(measured), and the share of measured
  samples inside the 90 % band.

The ranking is by elpd. Where the top two differ by less than :data:`SEPARATION` standard
errors of their difference, the data cannot separate them, and the class named best is the
simplest (fewest identified parameters) of those within that distance of the top.

Examples
--------
>>> import numpy as np
>>> round(float(logmeanexp(np.log([1.0, 3.0]))), 6) == round(float(np.log(2.0)), 6)
True
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import threading
import time
import warnings
from pathlib import Path

import numpy as np

__all__ = ["K_MAX", "SEPARATION", "PREDICT_DRAWS", "ClassResult", "Comparison", "compare", "finite", "fold_elpd",
           "fold_log_weights", "held_out_density", "importance_log_weights", "logmeanexp", "pooled_log_density",
           "psis_loo", "loglik_per_test", "stored_laplace", "unzeroed"]

K_MAX = 0.7  # a fold's Pareto k above this: refitted exactly
SEPARATION = 2.0  # the top two closer than this many se of their difference: not separated
PREDICT_DRAWS = 40  # draws per held-out prediction from rest
ALL_DRAWS = 10 ** 9  # posterior_source's draws for every stored draw, in their stored order
FOLD_TAUS = 15  # chains: a refitted fold's chain runs this many of the full chain's autocorrelation times
FOLD_STEPS_MIN = 300  # ... and at least this many steps
FOLD_POOL = 1  # --fast: the folds' Laplace draws, pooled with the posterior's own, number this many times Run.draws
SHARE_PROBE = 2000  # draws of a fold's approximation that measure its share inside the priors (no simulation)


def logmeanexp(a, axis=None):
    """log(mean(exp(a))) without overflow.

    Examples
    --------
    >>> float(logmeanexp(np.array([1000.0, 1000.0])))
    1000.0
    """
    a = np.asarray(a, dtype=float)
    m = np.max(a, axis=axis, keepdims=True)
    out = m + np.log(np.mean(np.exp(a - m), axis=axis, keepdims=True))
    return np.squeeze(out, axis=axis) if axis is not None else float(out.reshape(()))


def loglik_per_test(dt) -> np.ndarray:
    """The posterior's log-likelihood per test (chain, draw, test): its ``log_likelihood``
    group summed over the harmonics.

    Examples
    --------
    >>> import arviz as az
    >>> dt = az.from_dict({"posterior": {"a": np.zeros((1, 4))},
    ...                    "log_likelihood": {"F": np.ones((1, 4, 3, 5))}}, dims={"F": ["test", "harmonic"]})
    >>> loglik_per_test(dt).shape, float(loglik_per_test(dt)[0, 0, 0])
    ((1, 4, 3), 5.0)
    """
    ll = dt["log_likelihood"].to_dataset()
    (name,) = list(ll.data_vars)
    v = ll[name]
    return np.asarray(v.sum("harmonic") if "harmonic" in v.dims else v, dtype=float)


def _loo_tree(dt):
    import arviz as az
    ll = loglik_per_test(dt)
    return az.from_dict({"posterior": {"draw_index": np.zeros(ll.shape[:2])}, "log_likelihood": {"y": ll}},
                        dims={"y": ["test"]})


def _laplace_densities(dt):
    """(log p, log q) of each stored draw (flattened as the log-likelihood is) where they are
    draws of a Laplace approximation (attribute ``bwuq_laplace``): the log-posterior the
    sampler stored and the approximation's log-density; None for a chain's draws."""
    stored = stored_laplace(dt)
    if stored is None:
        return None
    approx, names = stored
    return np.asarray(dt["sample_stats"].to_dataset()["lp"]).reshape(-1), approx.logpdf(_stored_thetas(dt, names))


def _stored_thetas(dt, names) -> np.ndarray:
    """The posterior's draws (flattened as the log-likelihood is) in the coordinates ``names``."""
    post = dt["posterior"].to_dataset()
    return np.stack([np.asarray(post[n]).reshape(-1) for n in names], axis=1)


def stored_laplace(dt):
    """(the Laplace approximation, its coordinates' names) a posterior's draws are of (its
    attribute ``bwuq_laplace``), or None for a chain's draws."""
    import json

    from .laplace import Laplace
    if "bwuq_laplace" not in dt.attrs:
        return None
    info = json.loads(dt.attrs["bwuq_laplace"])
    scale = np.array(info["scale"]) if "scale" in info else None
    return (Laplace(np.array(info["mode"]), np.array(info["cov"]), float(info.get("lp", math.nan)), 0,
                    int(info.get("free", 0)), scale), tuple(info["names"]))


def psis_loo(dt):
    """PSIS-LOO over tests (arviz_stats), pointwise; draws of a Laplace approximation
    (attribute ``bwuq_laplace``) weighted by their importance ratios p / q.

    Examples
    --------
    >>> import arviz as az
    >>> rng = np.random.default_rng(0)
    >>> ll = -0.5 * (0.1 * rng.normal(size=(4, 250, 3, 5))) ** 2  # (chain, draw, test, harmonic)
    >>> dt = az.from_dict({"posterior": {"a": np.zeros((4, 250))}, "log_likelihood": {"F": ll}},
    ...                   dims={"F": ["test", "harmonic"]})
    >>> loo = psis_loo(dt)
    >>> loo.elpd_i.shape, bool(np.all(np.asarray(loo.pareto_k) < 0.7))
    ((3,), True)
    """
    import arviz_stats as azs
    tree = _loo_tree(dt)
    densities = _laplace_densities(dt)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the high Pareto k's are handled here: refitted
        if densities is None:
            return azs.loo(tree, pointwise=True)
        return azs.loo_approximate_posterior(tree, *densities, pointwise=True)


def fold_log_weights(dt) -> np.ndarray:
    """The Pareto-smoothed log importance weights (tests, draws) of each test's fold: the
    ratio of the posterior given the other tests to the one the draws are from, 1 / p(y_i |
    theta) (times p / q for Laplace draws), normalised per test (arviz_stats' psislw).

    Examples
    --------
    >>> import arviz as az
    >>> ll = np.zeros((2, 100, 3))  # every draw alike: equal weights 1 / 200
    >>> dt = az.from_dict({"posterior": {"a": np.zeros((2, 100))}, "log_likelihood": {"F": ll}},
    ...                   dims={"F": ["test"]})
    >>> lw = fold_log_weights(dt)
    >>> lw.shape, bool(np.allclose(np.exp(lw), 1 / 200))
    ((3, 200), True)
    >>> ll[..., 0] = -0.5 * np.random.default_rng(0).normal(size=(2, 100)) ** 2
    >>> lw = fold_log_weights(az.from_dict({"posterior": {"a": np.zeros((2, 100))}, "log_likelihood": {"F": ll}},
    ...                                    dims={"F": ["test"]}))
    >>> bool(np.corrcoef(lw[0], -ll[..., 0].ravel())[0, 1] > 0.99)  # 1 / p(y_0 | theta): the worse fits weigh more
    True
    """
    ll = loglik_per_test(dt)
    M = ll.shape[-1]
    log_r = -ll.reshape(-1, M).T
    densities = _laplace_densities(dt)
    if densities is not None:
        log_p, log_q = densities
        log_r = log_r + (log_p - log_q)[None, :]
    return np.array([importance_log_weights(r, np.zeros_like(r))[0] for r in log_r])


def fold_elpd(exp, i: int, fit_full, src, log_weights=None) -> float:
    """The exact log predictive density of test ``i`` given the other tests: the mean over
    the draws of ``src`` (a prediction source of the posterior of the fold without test i:
    bwuq.response.prediction.posterior_source) of test i's likelihood, the same density as
    the full posterior's ``log_likelihood`` (its noise, the draw's discrepancy, its offset
    integrated out where it has one of its own; a sampled noise scale of test i at its LM
    residual level). ``log_weights`` (draws,), normalised: a weighted mean instead (draws of
    an approximation, weighted by their importance ratios: :func:`importance_log_weights`)."""
    from ..models import get
    from ..pipeline import log_posterior
    offsets = {0: fit_full.test_offsets[i]} if i in fit_full.test_offsets else {}
    single = log_posterior(exp.subset([i]), fit_full, "output", True, offsets=offsets, tests=[i])
    spec = get(src.model)
    rows = [single.coords.from_params(spec.params(p), None, offsets) for p in src.params]
    extra = np.column_stack([np.log(src.delta)] + [np.full(len(rows), v) for v in single.log_s_lm])
    ll = single.log_likelihood_pointwise(np.column_stack([np.array(rows), extra]))
    return held_out_density(ll.reshape(ll.shape[0], -1).sum(axis=1), log_weights)


def held_out_density(ll, log_weights=None) -> float:
    """log of the mean over draws of a held-out test's likelihood, from its log ``ll``
    (draws,; non-finite: a draw that cannot simulate it, likelihood 0), weighted by the
    normalised ``log_weights`` (draws,) where given.

    Examples
    --------
    >>> round(held_out_density(np.log([1.0, 3.0, np.nan])), 6)  # the third draw counts as 0: log(4 / 3)
    0.287682
    >>> bool(np.isclose(held_out_density(np.log([1.0, 3.0]), np.log([0.25, 0.75])), np.log(2.5)))
    True
    """
    ll = np.where(np.isfinite(ll), ll, -np.inf)
    if log_weights is None:
        return float(logmeanexp(ll))
    return float(logmeanexp(ll + log_weights) + math.log(ll.size))


def importance_log_weights(log_p, log_q) -> tuple[np.ndarray, float]:
    """(normalised log weights, Pareto k) of draws of an approximation q of the density p:
    the ratios p / q, Pareto-smoothed (arviz_stats' psislw). A k above K_MAX says that q is
    too far from p for the weighted means to be trusted.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> t = rng.normal(size=2000)  # draws of q = N(0, 1) for p = N(0, 1.2^2): weights near 1
    >>> lw, k = importance_log_weights(-0.5 * (t / 1.2) ** 2, -0.5 * t ** 2)
    >>> bool(np.isclose(np.exp(lw).sum(), 1.0)), bool(k < 0.7)
    (True, True)
    >>> _, k = importance_log_weights(-0.5 * (t / 3.0) ** 2, -0.5 * t ** 2)  # q far too narrow
    >>> bool(k > 0.7)
    True
    """
    from arviz_stats.base import array_stats
    log_r = np.where(np.isfinite(log_p), np.asarray(log_p, dtype=float) - np.asarray(log_q, dtype=float), -np.inf)
    finite = np.isfinite(log_r)
    if not finite.any():  # no draw inside p: nothing to weight, and no estimate to trust
        return np.full(log_r.size, -math.log(log_r.size)), math.inf
    lw, k = np.where(finite, log_r - log_r[finite].max(), -np.inf), 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:  # psislw takes minus the log ratios (as a log-likelihood: its weights are exp(-input))
            lw, k = array_stats.psislw(-lw, 1.0, axis=-1)
        except ValueError:  # a tail of equal ratios (psislw refuses it): bounded weights, kept as they are
            pass
    return lw - logmeanexp(lw) - math.log(lw.size), float(k)


@dataclasses.dataclass(frozen=True)
class ClassResult:
    """One class's figures: elpd and its se (PSIS-LOO over tests, exact where refitted),
    each test's elpd, Pareto k and held-out prediction, the LM fit's chi2/dof and
    parameters, the identified parameters' count, the wall time and its sample folder."""

    name: str
    title: str
    elpd: float
    se: float
    elpd_i: tuple
    pareto_k: tuple
    refitted: tuple
    loto: tuple  # per test: {"file", "nrmse", "coverage", "draws", "failed"}
    chi2_per_dof: float | None
    parameters: dict
    n_parameters: int
    seconds: float
    folder: str | None
    loo: object = dataclasses.field(default=None, repr=False, compare=False)  # arviz_stats' ELPDData
    unresolved: dict | None = None  # {"substeps", "change"}: RK4 not resolved at the cap (fitting.unresolved)

    @property
    def loto_nrmse(self) -> float:
        """The held-out NRMSE averaged over the tests."""
        v = [r["nrmse"] for r in self.loto if r.get("nrmse") is not None]
        return float(np.mean(v)) if v else math.nan

    @property
    def laplace_k_max(self) -> float:
        """The largest Pareto k of the importance weights of the folds found from the Laplace
        approximation (--fast), NaN where there are none: above K_MAX their elpd is unreliable."""
        v = [r["laplace_k"] for r in self.loto if r.get("laplace_k") is not None]
        return float(max(v)) if v else math.nan

    @property
    def loto_coverage(self) -> float:
        """The share of all held-out measured samples inside their 90 % bands."""
        n = sum(r["samples"] for r in self.loto if r.get("coverage") is not None)
        return float(sum(r["coverage"] * r["samples"] for r in self.loto if r.get("coverage") is not None) / n) \
            if n else math.nan


@dataclasses.dataclass(frozen=True)
class Comparison:
    """The model classes ranked by elpd.

    The classes ranked by elpd, with each one's difference from the top (and its se), the
    stacking weights, the best class and whether the data separate the top two.

    Parameters
    ----------
    classes : tuple of ClassResult
        Each compared class's result, the best elpd first.
    d_elpd, dse : tuple of float
        Each class's elpd less the top one's (0 for the top), and the se of that difference.
    weights : tuple of float
        The stacking weights (``az.compare``'s).
    best : str
        The class the comparison names: the top elpd, or the simpler of the top two where
        they are within SEPARATION dse.
    separated : bool
        Whether the top two are more than SEPARATION dse apart.
    fast : bool
        Whether the posteriors are Laplace approximations (``--fast``), not chains.
    tests : tuple of str
        The tests' names, in the order of each class's ``elpd_i``.
    seed : int
        The seed every class's posterior and folds were drawn with.
    seconds : float
        The comparison's wall time.
    failed : dict, default {}
        {class: why it could not be compared}, for the classes left out of the ranking.

    See Also
    --------
    bwuq.compare : Makes it.
    ClassResult : One class's figures.

    Examples
    --------
    >>> r = ClassResult("a", "A", -10.0, 1.0, (-5.0, -5.0), (0.1, 0.2), (), (), None, {}, 2, 1.0, None)
    >>> c = Comparison((r,), (0.0,), (0.0,), (1.0,), "a", True, False, ("t1", "t2"), 0, 1.0)
    >>> c
    <Comparison: best a (elpd -10.0 ± 1.0) of 1 class, PSIS-LOO over 2 tests>
    """

    classes: tuple  # ClassResult, best elpd first
    d_elpd: tuple
    dse: tuple
    weights: tuple
    best: str
    separated: bool
    fast: bool
    tests: tuple
    seed: int
    seconds: float
    failed: dict = dataclasses.field(default_factory=dict)  # {class: why it could not be compared}

    def __repr__(self) -> str:
        top = self.classes[0]
        n = len(self.classes)
        return (f"<Comparison: best {self.best} (elpd {top.elpd:.1f} ± {top.se:.1f}) of {n} class"
                f"{'es' if n > 1 else ''}, PSIS-LOO over {len(self.tests)} tests{', approximate' if self.fast else ''}>")

    def text(self) -> str:
        """The ranking as a plain-text table, then the verdict (what ``bwuq compare`` prints)."""
        from ..reports.comparereport import text
        return text(self)

    def __str__(self) -> str:
        return self.text()

    def verdict(self) -> str:
        """The result in words."""
        from ..reports.comparereport import verdict
        return verdict(self)

    def to_json(self) -> dict:
        """compare.json's content."""
        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)
        models = []
        for c, d, s, w in zip(self.classes, self.d_elpd, self.dse, self.weights):
            models.append({"name": c.name, "elpd_loo": num(c.elpd), "se": num(c.se), "d_elpd": num(d), "dse": num(s),
                           "weight": num(w), "pareto_k_max": num(max(c.pareto_k)), "laplace_k_max": num(c.laplace_k_max),
                           "loto_nrmse": num(c.loto_nrmse), "loto_coverage": num(c.loto_coverage),
                           "chi2_per_dof": num(c.chi2_per_dof), "parameters": c.parameters,
                           "seconds": num(c.seconds), "title": c.title, "n_parameters": c.n_parameters,
                           "folder": c.folder, "rk4_unresolved": c.unresolved,
                           "tests": [{"test": t, "elpd": num(e), "pareto_k": num(k), "refitted": j in c.refitted,
                                      **{key: (num(v) if isinstance(v, float) else v) for key, v in r.items()
                                         if key != "curve"}}
                                     for j, (t, e, k, r) in enumerate(zip(self.tests, c.elpd_i, c.pareto_k,
                                                                          c.loto or [{}] * len(self.tests)))]})
        return {"best": self.best, "separated": self.separated, "approximate": self.fast,
                "method": "Laplace approximation at the mode (--fast)" if self.fast else "emcee chains",
                "tests": list(self.tests), "seed": self.seed, "seconds": self.seconds, "verdict": self.verdict(),
                "models": models, "failed": [{"name": k, "error": v} for k, v in self.failed.items()]}

    def markdown(self) -> str:
        """compare.md's content."""
        from ..reports.comparereport import markdown
        return markdown(self)

    def _repr_html_(self) -> str:
        from ..reports.comparereport import table_html
        return table_html(self)


def finite(results: list[ClassResult], failed: dict) -> list[ClassResult]:
    """The results whose held-out elpd of every test is finite; the others go to ``failed``
    (in place) with the reason: no ranking holds them (a test's density at 0, a draw's
    simulation lost).

    Examples
    --------
    >>> a = ClassResult("a", "A", -10.0, 1.0, (-5.0, -5.0), (0.1, 0.2), (), (), None, {}, 2, 1.0, None)
    >>> b = ClassResult("b", "B", float("nan"), float("nan"), (-5.0, float("nan")), (0.1, 0.2), (), (), None, {}, 2,
    ...                 1.0, None)
    >>> failed = {}
    >>> [r.name for r in finite([a, b], failed)], failed
    (['a'], {'b': 'the held-out log-likelihood of test 2 is not finite'})
    """
    kept = []
    for r in results:
        bad = [j + 1 for j, v in enumerate(r.elpd_i) if not np.isfinite(v)]
        if bad or not (np.isfinite(r.elpd) and np.isfinite(r.se)):
            failed[r.name] = (f"the held-out log-likelihood of test {', '.join(map(str, bad))} is not finite" if bad
                              else "its elpd or se is not finite")
        else:
            kept.append(r)
    return kept


def _rank(results: list[ClassResult]):
    """(classes best first, d_elpd, dse, stacking weights, best, separated): the difference
    from the top and its se sqrt(M var(elpd_top,i - elpd_i)); the stacking weights by
    arviz_stats.compare on each class's pointwise elpd (the refitted folds' exact values in
    place of their PSIS estimates)."""
    import arviz_stats as azs
    order = sorted(results, key=lambda r: -r.elpd)
    if len(order) == 1:
        return order, [0.0], [0.0], [1.0], order[0].name, True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = azs.compare({r.name: r.loo for r in order})
    top = np.array(order[0].elpd_i)
    d = [order[0].elpd - r.elpd for r in order]
    dse = [float(np.sqrt(top.size * np.var(top - np.array(r.elpd_i)))) for r in order]
    weights = [float(table.loc[r.name, "weight"]) for r in order]
    separated = d[1] >= SEPARATION * dse[1]
    best = order[0] if separated else _simplest(order, d, dse)  # the top two separated: the top
    return order, d, dse, weights, best.name, separated


def _simplest(order, d, dse):
    """The class named best: the fewest identified parameters among those the data cannot
    separate from the top (less than SEPARATION se of their difference below it; the higher
    elpd among equals).

    Examples
    --------
    >>> from types import SimpleNamespace as C
    >>> order = [C(name="pinched", n_parameters=9), C(name="asymmetric", n_parameters=7), C(name="boucwen", n_parameters=6)]
    >>> _simplest(order, [0.0, 2.3, 3.5], [0.0, 4.0, 2.5]).name  # both within 2 se of the top
    'boucwen'
    >>> _simplest(order, [0.0, 2.3, 5.5], [0.0, 4.0, 2.5]).name  # boucwen 2.2 se below: separated
    'asymmetric'
    """
    close = [r for r, di, si in zip(order, d, dse) if di == 0.0 or di < SEPARATION * si]
    return min(close, key=lambda r: r.n_parameters)


def _corrected(loo, elpd_i):
    """The PSIS-LOO result with the refitted folds' exact elpds, its total and se recomputed."""
    loo.elpd_i.values[...] = elpd_i
    loo.elpd = float(elpd_i.sum())
    loo.se = float(np.sqrt(elpd_i.size * np.var(elpd_i)))
    return loo


def _resampled(src, weights, n, rng):
    """``n`` rows of a posterior Source drawn by ``weights`` (the fold's importance weights)."""
    idx = rng.choice(src.params.shape[0], size=n, replace=True, p=weights)
    delta = None if src.delta is None else src.delta[idx]
    return dataclasses.replace(src, params=src.params[idx], delta=delta)


def unzeroed(exp, j: int) -> bool:
    """Whether test ``j``'s force has no sensor zero measured at rest (a record that does not
    start at rest, under displacement control): its zero is unknown to any fit of the others.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> e = SimpleNamespace(control="displacement", zeros=np.array([[0.1, 0.01], [np.nan, np.nan]]))
    >>> unzeroed(e, 0), unzeroed(e, 1)
    (False, True)
    """
    return exp.control == "displacement" and exp.zeros is not None and not np.isfinite(exp.zeros[j, 0])


def _shifted(pred, offset: float):
    """The prediction, its band and median moved by ``offset`` (the held-out record's zero)."""
    return dataclasses.replace(pred, predicted=pred.predicted + offset, lower=pred.lower + offset,
                               upper=pred.upper + offset)


def _loto(full, j: int, src) -> dict:
    """Test ``j``'s record predicted from rest by ``src`` (its zeros as conditioning left them).
    A record without a zero measured at rest (:func:`unzeroed`) is scored up to that zero:
    the prediction is moved by the mean of measured - predicted (one number, ``offset``),
    which no other test can tell."""
    from ..errors import ModelError
    from ..response.prediction import predict
    t, x, F = full.records[j]
    file = Path(full.files[j]).name if full.files else f"test {j + 1}"
    try:
        pred = predict(src, t, x if full.control == "displacement" else F,
                       measured=F if full.control == "displacement" else x, zero=None)
    except ModelError as e:
        return {"file": file, "nrmse": None, "coverage": None, "samples": int(t.size), "draws": 0,
                "failed": int(src.params.shape[0]), "error": str(e)}
    offset = None
    if unzeroed(full, j) and pred.lower is not None:
        offset = float(np.mean(pred.measured - pred.predicted))
        pred = _shifted(pred, offset)
    step = max(1, t.size // 1500)
    curve = {"input": pred.prescribed[::step], "measured": pred.measured[::step], "median": pred.predicted[::step],
             "lower": pred.lower[::step], "upper": pred.upper[::step]}
    return {"file": file, "nrmse": pred.nrmse(), "coverage": pred.coverage(), "samples": int(t.size),
            "draws": pred.draws, "failed": pred.failed, "offset": offset, "curve": curve}


@dataclasses.dataclass(frozen=True)
class Run:
    """How each class is fitted and sampled (the ``compare`` arguments)."""

    steps: int | None = None
    workers: int = 1
    fast: bool = False
    seed: int = 0
    viscous: bool = False
    draws: int = 400  # fast: the Laplace draws of each posterior
    progress: bool = True
    refit: bool = False  # fast: a fold refitted from the LM on, not found from the full Laplace approximation

    def fit(self, exp, name: str, start=None):
        """The class's LM fit (from its own starts, or from ``start``: a fold's from the full
        fit, a Fit, at its substeps, on the output residual from there: Bouc-Wen's first
        stage on the equation residual can leave the full fit's basin for a worse one), in
        the coordinates ``bwuq sample`` draws in by default (bwuq.pipeline.AUTO; a fold: LM
        in the full fit's)."""
        from ..models import get
        from ..pipeline import AUTO, identify
        from .fitting import sampled_form, uniform_substeps
        viscous = self.viscous and "c" in get(name).parameter_names
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if start is None:
                return identify(exp, residual="pipeline", viscous=viscous, model=name, formula=AUTO, substeps=2)
            return sampled_form(identify(exp, residual="output", viscous=viscous, model=name,
                                         formula=int(start.settings.get("lm_formula", 1)), starts=[start.params],
                                         substeps=uniform_substeps(start.settings)))

    def posterior(self, exp, fit, out=None, progress: bool = False, context=None, fold: bool = False,
                  engineering: bool | None = None):
        """The class's posterior (a fold's: without the engineering quantities; ``engineering``
        False: without them either, for a job of their own)."""
        from ..pipeline import sample
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return sample(exp, fit, steps=self.steps, seed=self.seed, workers=self.workers, out=out,
                          progress=progress, context=context, method="laplace" if self.fast else "emcee",
                          draws=self.draws, engineering=not fold if engineering is None else engineering,
                          pointwise=not fold)


def _identified(fit) -> int:
    """The parameters the fit identified: its names but those held fixed (the asymmetric
    class's beta2, beta3, beta4, beta6 by default, and any --fix)."""
    return sum(k not in (fit.settings.get("fixed") or {}) for k in fit.names)


def _parameters(fit) -> dict:
    return {k: {"value": float(getattr(fit.params, k)), "se": (float(fit.standard_errors[k])
                                                               if math.isfinite(fit.standard_errors[k]) else None)}
            for k in fit.names}


def _refit(exp, j: int, name: str, run: Run, fit):
    """The class's posterior on every test but ``j``, its LM started from the full ``fit``, or
    from the class's own starts where that one runs away (a parameter held at its bound by
    the full fit, as spencer's c0 ~ 0 on records without a dashpot, crosses it)."""
    from ..errors import BwuqError
    sub = exp.subset([i for i in range(exp.M) if i != j])
    try:
        fold = run.fit(sub, name, start=fit)
    except BwuqError:
        fold = run.fit(sub, name)
    return run.posterior(sub, fold, fold=True)


def _fold(exp, j: int, name: str, run: Run, fit):
    """Test ``j`` refitted out: (its exact held-out elpd, the fold's posterior source for the
    prediction from rest, None), or (None, None, the reason it could not be). Draws of a
    Laplace approximation (--fast --refit-folds) are weighted by their importance ratios, as
    :func:`_laplace_folds` weights its own."""
    from ..errors import BwuqError
    from ..response.prediction import posterior_source
    try:
        fold = _refit(exp, j, name, run, fit)
    except BwuqError as e:
        return None, None, str(e)
    every = posterior_source(fold.datatree, exp.control, exp.mass, ALL_DRAWS, 0, "fold")  # every draw, in order
    densities = _laplace_densities(fold.datatree)  # --fast --refit-folds: the fold's own Laplace draws, weighted
    lw = None if densities is None else importance_log_weights(*densities)[0]
    return (fold_elpd(exp, j, fit, every, lw),
            posterior_source(fold.datatree, exp.control, exp.mass, PREDICT_DRAWS, run.seed, name), None)


def _laplace_folds(exp, fit, post, todo, run: Run, src, pool=None) -> dict:
    """--fast: {j: (held-out elpd, prediction source, None, k)} of the folds ``todo`` whose
    posterior without test j has a Laplace approximation found from the full one
    (bwuq.inference.laplace.leave_out: no LM refit); the others are left out of it (refitted).

    The folds share their draws (multiple importance sampling): each approximation gives
    ``run.draws * min(FOLD_POOL, folds) / folds`` draws (PREDICT_DRAWS at least; a lone fold
    ``run.draws``), each draw is simulated once on every test, and every fold weights all of
    them and the full posterior's own draws (simulated already: their stored log-likelihood)
    by their importance ratios to its posterior, p_-j / q_mix, with q_mix the mixture of the
    approximations that the draws are of (:func:`pooled_log_density`; the balance
    heuristic: never worse than a fold's own draws alone, and as good as the whole pool
    where the folds' approximations overlap, as they do when one test moves the mode by a
    fraction of the posterior's spread). The elpd is the weighted mean of test j's likelihood:
    its column of the terms the draws were simulated for (the density :func:`fold_elpd`
    takes), or where test j's noise scale is sampled, :func:`fold_elpd` itself (that scale
    held at its LM level) on the draws whose weight is above e^-30 of the largest; k is the
    weights' Pareto k (above K_MAX: the estimate is poor). Unweighted, a Laplace
    approximation far wider than its posterior (a class whose extra terms the records do not
    identify) scores the held-out test by the draws that happen to fit it best: on records
    of the symmetric class, pinched's folds gained 0.3-0.9 each over Bouc-Wen's that way.
    The prediction from rest takes the fold's own first PREDICT_DRAWS draws."""
    from ..pipeline import log_posterior
    from .laplace import leave_out
    stored = stored_laplace(post.datatree)
    if stored is None or stored[0].scale is None or not todo:
        return {}
    logpost = log_posterior(exp, fit, "output", True, None)
    approx = leave_out(logpost, stored[0], [1 + j for j in todo])  # one derivative evaluation for every fold
    folds = {j: approx[1 + j] for j in todo if not isinstance(approx[1 + j], Exception)}
    each = max(PREDICT_DRAWS, math.ceil(run.draws * min(FOLD_POOL, len(folds)) / max(len(folds), 1)))
    # each fold's draws simulated on every test, the folds side by side; in a pool each process makes the
    # log-posterior itself
    mine = (logpost,) if pool is None else ()
    drawn = _over(pool, _fold_draws, {j: (exp, fit, q, j, each, run.seed, *mine) for j, q in folds.items()})
    drawn = {j: d for j, d in drawn.items() if d[0].shape[0] >= each // 4}  # too few inside the priors: refitted
    if not drawn:
        return {}
    full = _posterior_draws(post.datatree, logpost, stored, run.seed)  # after the folds' own: their slices stay
    thetas = np.vstack([d[0] for d in drawn.values()] + [full[0]])
    terms = np.vstack([d[1] for d in drawn.values()] + [full[1]])
    log_q = pooled_log_density(thetas, [(folds[j], d[0].shape[0], d[2]) for j, d in drawn.items()]
                               + [(stored[0], full[0].shape[0], full[2])])
    params, delta = _draw_parameters(logpost, thetas)
    sampled = set(logpost.unknown.tolist())  # tests whose noise scale is sampled: fold_elpd holds it at the LM's
    jobs, elpd, ks, heads, start = {}, {}, {}, {}, 0
    for j, d in drawn.items():
        lw, ks[j] = importance_log_weights(np.delete(terms, 1 + j, axis=1).sum(axis=1), log_q)
        own = slice(start, start + PREDICT_DRAWS)
        start += d[0].shape[0]
        heads[j] = dataclasses.replace(src, params=params[own], delta=None if delta is None else delta[own],
                                       path="fold")
        if j not in sampled:  # test j's likelihood at each draw is its column of the terms: fold_elpd's density
            elpd[j] = held_out_density(terms[:, 1 + j], lw)
            continue
        used = lw > lw.max() - 30.0  # the others add less than e^-30 of the largest weight each
        every = dataclasses.replace(src, params=params[used], delta=None if delta is None else delta[used],
                                    path="fold")
        jobs[j] = (exp, j, fit, every, lw[used])
    elpd.update(_over(pool, fold_elpd, jobs))
    return {j: (elpd[j], heads[j], None, ks[j]) for j in drawn}


def pooled_log_density(thetas, parts) -> np.ndarray:
    """log q_mix of each row of ``thetas``: the mixture of normal approximations ``parts``
    [(Laplace, draws taken of it, the share of its draws inside the priors)], each weighted by
    its draws, of its density truncated to the priors' support.

    Examples
    --------
    >>> from bwuq.inference.laplace import Laplace
    >>> a, b = Laplace(np.zeros(1), np.eye(1), 0.0, 0, 0), Laplace(np.ones(1), np.eye(1), 0.0, 0, 0)
    >>> t = np.array([[0.0], [1.0]])
    >>> mix = pooled_log_density(t, [(a, 10, 1.0), (b, 10, 1.0)])
    >>> bool(np.allclose(np.exp(mix), 0.5 * (np.exp(a.logpdf(t)) + np.exp(b.logpdf(t)))))
    True
    """
    from scipy.special import logsumexp
    n = sum(m for _, m, _ in parts)
    return logsumexp([q.logpdf(thetas) + math.log(m / n) - math.log(inside) for q, m, inside in parts], axis=0)


def _draw_parameters(logpost, thetas):
    """(the class's parameters (W, P), the discrepancy's delta (W,) or None) of the rows of
    ``thetas`` in ``logpost``'s coordinates."""
    k = len(logpost.names)
    params = np.array([logpost.coords.to_p(t[:k]) for t in thetas])[:, : logpost.n_model]
    return params, (np.exp(thetas[:, k]) if logpost.discrepancy else None)


def _fold_draws(exp, fit, fold, j: int, n: int, seed: int, logpost=None):
    """Up to ``n`` draws of fold ``j``'s Laplace approximation ``fold`` inside the priors,
    each row's :meth:`~bwuq.inference.posterior.LogPosterior.test_terms`, and the share of
    the approximation inside the priors: (thetas, terms, share). ``logpost``: the full
    log-posterior (None: made here)."""
    from ..pipeline import log_posterior
    from .laplace import draw_inside
    logpost = log_posterior(exp, fit, "output", True, None) if logpost is None else logpost
    rng = np.random.default_rng([seed, 11, j])
    thetas, _ = draw_inside(fold, n, rng, logpost.log_priors)
    return thetas, logpost.test_terms(thetas), _share(fold, logpost, rng)


def _posterior_draws(dt, logpost, stored, seed: int):
    """The posterior's own draws (of its Laplace approximation ``stored``: the approximation
    and its coordinates' names) as :func:`_fold_draws` gives a fold's: (thetas, their
    :meth:`~bwuq.inference.posterior.LogPosterior.test_terms` from the stored log-likelihood,
    with no simulation, the approximation's share inside the priors)."""
    approx, names = stored
    thetas = _stored_thetas(dt, names)
    ll = loglik_per_test(dt).reshape(thetas.shape[0], -1)
    return thetas, np.column_stack([logpost.log_priors(thetas), ll]), _share(approx, logpost,
                                                                               np.random.default_rng([seed, 13]))


def _share(approx, logpost, rng) -> float:
    """The share of the approximation ``approx``'s draws inside the priors' support (SHARE_PROBE
    draws, no simulation; 1 / SHARE_PROBE at least)."""
    probe = approx.draw(SHARE_PROBE, rng)
    return max(float(np.mean(np.isfinite(logpost.log_priors(probe)))), 1.0 / SHARE_PROBE)


def fold_steps(post) -> int:
    """A refitted fold's chain length: FOLD_TAUS of the full chain's largest autocorrelation
    time (its first 5 discarded, bwuq.inference.sampling.draws), FOLD_STEPS_MIN at least. A
    fold's posterior differs from the full one by a test's worth of data and its chain starts
    from its own Laplace approximation (sampling.laplace_ball), so that 10 autocorrelation
    times of 32 walkers (about 300 independent draws) give its held-out density and
    prediction; 50 of them, the full chain's criterion, took 3-5 times as long.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> fold_steps(SimpleNamespace(summary_dict={"diagnostics": {"autocorr_time": {"a": 12.0, "b": 31.2}}}))
    468
    """
    tau = [t for t in post.summary_dict["diagnostics"]["autocorr_time"].values() if t is not None and math.isfinite(t)]
    return max(FOLD_STEPS_MIN, math.ceil(FOLD_TAUS * max(tau))) if tau else FOLD_STEPS_MIN


def _folds(exp, todo, name: str, run: Run, fit, pool=None) -> dict:
    """{j: :func:`_fold`} of the tests ``todo``, over ``pool`` (a process pool) when given."""
    return _over(pool, _fold, {j: (exp, j, name, run, fit) for j in todo})


def _sampled(exp, name: str, run: Run, folder=None, context=None, later: bool = False):
    """(the class's LM fit, its posterior on every test), the posterior saved into ``folder``
    (a sample folder) where given; ``later``: without its engineering quantities and not
    saved (:func:`_engineered` adds them, and the folder is written then)."""
    fit = run.fit(exp, name)
    post = run.posterior(exp, fit, out=folder if not run.fast else None, progress=run.progress, context=context,
                         engineering=False if later else None)
    if folder is not None and not later:
        post.save(folder)
    return fit, post


def _engineered(pending, post, folder) -> None:
    """The engineering quantities of ``pending`` (a pool's future of :func:`_timed`
    bwuq.pipeline.fit_engineering) put into the posterior's summary (:func:`_awaited`), and
    the posterior saved into ``folder`` where given."""
    post.summary_dict["engineering"] = _awaited({0: pending})[0]
    if folder is not None:
        post.save(folder)


_CLOCK = threading.local()  # this thread's class: the seconds its pool jobs ran ("ran") and it waited for them


def _timed(fn, *args):
    """(fn(*args), the seconds it took): a pool job, timed where it runs."""
    t = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t


def _over(pool, fn, jobs: dict, always: bool = False) -> dict:
    """{j: fn(*args)} of ``jobs`` {j: args}, over ``pool`` (a process pool) where there is one
    and two jobs or more (``always``: one too), else in this process. Over a pool, the
    seconds the jobs ran and those spent waiting for them are added to this thread's
    :data:`_CLOCK` (where :func:`compare_class` set it), so that a class's time is its own
    work, not its jobs' turns in a pool the classes share."""
    if pool is None or len(jobs) < (1 if always else 2):
        return {j: fn(*args) for j, args in jobs.items()}
    return _awaited({j: pool.submit(_timed, fn, *args) for j, args in jobs.items()})


def _awaited(futures: dict) -> dict:
    """{j: the result} of pool ``futures`` {j: future of :func:`_timed`}, once all are done;
    the seconds they ran and this thread waited for them added to its :data:`_CLOCK`."""
    t = time.perf_counter()
    done = {j: f.result() for j, f in futures.items()}
    if hasattr(_CLOCK, "ran"):
        _CLOCK.ran += sum(seconds for _, seconds in done.values())
        _CLOCK.waited += time.perf_counter() - t
    return {j: out for j, (out, _) in done.items()}


def compare_class(exp, name: str, run: Run, folder=None, context=None, pool=None) -> ClassResult:
    """One class: identified and sampled on every test (into ``folder``, a sample folder),
    PSIS-LOO over tests with the folds above K_MAX refitted, every test predicted from rest
    by the posterior given the others; its fit and posterior, the folds and the predictions
    over ``pool`` (a process pool) when given. Its ``seconds``: the time its own work took
    (its pool jobs' running times, not their waits in a pool the classes share)."""
    from ..models import get
    from ..response.prediction import posterior_source
    from .fitting import unresolved
    t0 = time.perf_counter()
    _CLOCK.ran = _CLOCK.waited = 0.0
    spec = get(name)
    later = pool is not None and run.fast  # the engineering quantities a job of their own, beside the folds
    fit, post = _over(pool, _sampled, {0: (exp, name, run, folder, context, later)}, always=True)[0]
    if later:
        from ..pipeline import fit_engineering
        pending = pool.submit(_timed, fit_engineering, exp, post.datatree, fit, run.seed)
    loo = psis_loo(post.datatree)
    elpd_i = np.asarray(loo.elpd_i, dtype=float).copy()
    k = np.asarray(loo.pareto_k, dtype=float)
    lw = fold_log_weights(post.datatree)
    src = posterior_source(post.datatree, exp.control, exp.mass, ALL_DRAWS, run.seed, name)
    rng = np.random.default_rng([run.seed, 7])
    refitted, loto, failed = [], [], {}
    todo = [j for j in range(exp.M) if k[j] > K_MAX and exp.M > 1]
    updated = _laplace_folds(exp, fit, post, todo, run, src, pool) if run.fast and not run.refit else {}
    fold_run = run if run.fast or run.steps is not None else dataclasses.replace(run, steps=fold_steps(post))
    folds = {**updated, **_folds(exp, [j for j in todo if j not in updated], name, fold_run, fit, pool)}
    sources = {}
    for j in range(exp.M):
        elpd_j, fold_src, error, *_ = folds.get(j, (None, None, None))
        if error is not None:  # its PSIS estimate kept, and said
            failed[j] = error
        elif fold_src is not None:
            elpd_i[j] = elpd_j
            refitted.append(j)
        if fold_src is None:
            w = np.exp(lw[j] - lw[j].max())
            fold_src = _resampled(src, w / w.sum(), PREDICT_DRAWS, rng)
        sources[j] = fold_src
    predicted = _over(pool, _loto, {j: (exp, j, sources[j]) for j in range(exp.M)}) if exp.records else {}
    for j, pred in predicted.items():  # each test predicted from rest, the tests side by side in a pool
        how = "laplace" if j in updated else ("refit" if j in refitted else "psis")
        fold_k = folds.get(j, ())[3:]
        loto.append({**pred, "fold": how, **({"refit_error": failed[j]} if j in failed else {}),
                     **({"fold_steps": fold_run.steps} if how == "refit" and not run.fast else {}),
                     **({"laplace_k": fold_k[0]} if fold_k else {})})
    loo = _corrected(loo, elpd_i)
    if later:
        _engineered(pending, post, folder)
    return ClassResult(name, spec.title, loo.elpd, loo.se, tuple(elpd_i.tolist()), tuple(k.tolist()),
                       tuple(refitted), tuple(loto), fit.adequacy.get("chi2_per_dof"), _parameters(fit),
                       _identified(fit), time.perf_counter() - t0 - _CLOCK.waited + _CLOCK.ran,
                       None if folder is None else str(folder), loo,
                       unresolved(fit.settings))


def _compared(exp, name: str, run: Run, folder, context, pool=None):
    """(:func:`compare_class`'s result, None), or (None, the reason) where the class could not
    be compared."""
    from ..errors import BwuqError
    try:
        return compare_class(exp, name, run, folder, context, pool), None
    except BwuqError as e:
        return None, str(e)


@contextlib.contextmanager
def _fold_pool(run: Run):
    """``run.workers`` processes under --fast (None otherwise: the chains have their own
    workers), each with one numba / BLAS thread, that every class shares: its fit and
    posterior (a job), then its held-out folds (found from the full Laplace approximation or
    refitted) and predictions (a job each), whichever class's are ready. Measured on series
    A (four classes, two workers, 2026-12-24): with a class to a process, the others were
    done after 64 s and one core idle for the 2 min that pinched took yet."""
    if not (run.fast and run.workers > 1):
        yield None
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from ..models import REGISTRY
    from ..runner import single_threaded_children
    with single_threaded_children(), ProcessPoolExecutor(run.workers, mp_context=multiprocessing.get_context("spawn"),
                                                         initializer=_registered,
                                                         initargs=(dict(REGISTRY), os.getpid())) as pool:
        yield pool


def _registered(registry: dict, parent: int) -> None:
    """A fold worker's classes: the parent's registry (classes registered at run time too);
    the worker ends with its parent (bwuq.runner.exit_with_parent: it writes class folders)."""
    from ..models import REGISTRY
    from ..runner import exit_with_parent
    REGISTRY.update(registry)
    exit_with_parent(parent)


def compare(exp, models=None, out=None, run: Run = Run(), context=None) -> Comparison:
    """Every class of ``models`` (names; None: every registered one) compared on ``exp``
    (module docstring); each one's sample folder ``out/<name>/`` when ``out`` is given."""
    from ..models import get, names
    from ..errors import ModelError
    t0 = time.perf_counter()
    models = list(names() if models is None else models)
    if exp.M < 2:
        raise ModelError(f"leave-one-test-out needs two tests at least; the records have {exp.M}")
    jobs = {m: (exp, m, run, None if out is None else Path(out) / m, context) for m in models}
    with _fold_pool(run) as pool:
        if pool is not None and len(jobs) > 1:  # each class in a thread here, its work in the shared pool
            from concurrent.futures import ThreadPoolExecutor
            first = sorted(jobs, key=lambda m: -len(get(m).parameter_names))  # the most parameters first
            # the warning filters as they were once the threads are done: catch_warnings in threads side by side
            # (the ArviZ calls' own) can restore each other's filters in any order
            with warnings.catch_warnings(), ThreadPoolExecutor(len(jobs)) as threads:
                futures = {m: threads.submit(_compared, *jobs[m], pool) for m in first}
                done = {m: futures[m].result() for m in models}
        else:  # one class (its folds and predictions side by side in the pool), or one process
            done = {m: _compared(*jobs[m], pool) for m in models}
    results = [r for r, _ in done.values() if r is not None]
    failed = {m: e for m, (_, e) in done.items() if e is not None}  # the others are still compared; the failure said
    results = finite(results, failed)
    if not results:
        raise ModelError("no class could be compared: " + "; ".join(f"{m}: {e}" for m, e in failed.items()))
    order, d, dse, w, best, sep = _rank(results)
    tests = tuple(Path(f).name for f in exp.files) if exp.files else tuple(f"test {j + 1}" for j in range(exp.M))
    return Comparison(tuple(order), tuple(d), tuple(dse), tuple(w), best, sep, run.fast, tests, run.seed,
                      time.perf_counter() - t0, failed)
