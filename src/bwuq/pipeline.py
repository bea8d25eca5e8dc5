"""The pipeline as library calls: load -> identify -> sample -> predict -> report.

The command line (``bwuq.cli``) is argparse around these functions; notebooks call them
through the package facade (``bwuq.load``, ``bwuq.identify`` ...).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import ModelError

__all__ = ["AUTO", "DEFAULT_HARMONICS", "DEFAULT_SAMPLES", "load", "load_manifest_experiment", "resolve_offset",
           "offset_mode", "likelihood_settings",
           "check_sampleable", "compare", "fit_warnings", "identify", "log_posterior", "sample", "sampled_coordinates",
           "predict", "prior_formula", "report", "simulate"]

DEFAULT_HARMONICS = 15  # N
DEFAULT_SAMPLES = 256  # L, samples per period
LAPLACE_CHAINS = 4  # method="laplace": its independent draws stored as this many chains
AUTO = "auto"  # formula: the normalised coordinates where they hold the optimum (sample's default), else formula 1


def load_manifest_experiment(manifest, harmonics: int = DEFAULT_HARMONICS, samples: int = DEFAULT_SAMPLES,
                             keep_aperiodic: bool = False, zero_at_rest: bool = True):
    """(Manifest, Experiment) of an isolator.toml (or its folder), in the harmonic layout;
    aperiodic records kept for the time-domain residual with ``keep_aperiodic``
    (bwuq.data.records.load_experiment)."""
    from .data.records import load_experiment
    return load_experiment(manifest, harmonics, samples, keep_aperiodic, zero_at_rest)


def load(manifest, harmonics: int = DEFAULT_HARMONICS, samples: int = DEFAULT_SAMPLES,
         keep_aperiodic: bool = False, zero_at_rest: bool = True):
    """Load an isolator's records, conditioned, in the harmonic layout.

    The Experiment of an isolator.toml (or its folder): every record conditioned
    (bwuq.data.conditioning) and reduced to its harmonic vectors (eqs. 8-9), the tests
    stacked with the manifest's units (bwuq.data.records.load_experiment). Where a record
    starts at rest, its force sensor's zero is measured there and subtracted.

    Parameters
    ----------
    manifest : str or path-like
        The isolator.toml, or the folder that holds it.
    harmonics : int, default 15
        N, the harmonics each record is reduced to (eqs. 8-9).
    samples : int, default 256
        L, the samples per period each record's periods are resampled to.
    keep_aperiodic : bool, default False
        Keep a record not periodic enough for the harmonic residuals, flagged, for the
        time-domain residual (which needs no periodicity); False leaves it out with a warning.
    zero_at_rest : bool, default True
        Subtract the force sensor's zero measured over a record's leading rest; False keeps
        the forces as recorded.

    Returns
    -------
    bwuq.Experiment
        The conditioned records in the harmonic layout, a test per record kept.

    See Also
    --------
    bwuq.simulate : Write a synthetic isolator folder to load.
    bwuq.identify : Identify a model's parameters on the records.
    bwuq.Experiment : The records in the harmonic layout.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import bwuq
    >>> manifest = bwuq.simulate(Path(tempfile.mkdtemp()) / "iso", amplitudes=(2.0, 4.0), n_periods=3,
    ...                          eps=0.02, seed=3)
    >>> exp = bwuq.load(manifest, harmonics=5)
    >>> exp.M, exp.N, exp.L, exp.control
    (2, 5, 256, 'displacement')
    >>> [Path(f).name for f in exp.files]
    ['t01.csv', 't02.csv']
    """
    return load_manifest_experiment(manifest, harmonics, samples, keep_aperiodic, zero_at_rest)[1]


def resolve_offset(offset, exp):
    """The :class:`bwuq.data.offsets.OffsetPlan` of an ``offset`` argument: None (auto), "none",
    "global", "per-test" (True and False: global and none)."""
    from .data.offsets import plan_offsets
    return plan_offsets(exp, offset)


def _starts(exp, starts, viscous):
    from .models.boucwen.starts import linear_start  # Bouc-Wen's: --starts linear
    if starts in (None, "paper"):
        return None
    if starts == "linear":
        return [linear_start(exp, viscous=viscous)]
    return list(starts)


def identify(exp, residual: str = "pipeline", weights: str = "unit", formula=1, constraint: str = "none",
             viscous: bool = False, offset=None, fixed: dict | None = None, starts="paper",
             z0: str = "rest", model: str | None = None, free=(), substeps: int = 2):
    """Identify a model's parameters by Levenberg-Marquardt, with the command line's defaults.

    The LM estimate (bwuq.inference.fitting.identify) with the CLI's defaults. The offset
    plan's warnings (a device whose loops are not centred on its zero at rest) are issued as
    RecordWarning, and so are those on the RK4 discretisation of the residual; what was done
    with the offsets and why is ``settings["offsets"]``.

    Parameters
    ----------
    exp : bwuq.Experiment
        The records, in the harmonic layout (:func:`bwuq.load`).
    residual : {"pipeline", "equation", "output", "time"}, default "pipeline"
        The residual LM minimises (bwuq.inference.fitting.identify): "pipeline" the equation
        residual from every start, then the output residual from the best of them; "time" the
        time-domain residual over the whole records. For another class than Bouc-Wen,
        "pipeline" is its output residual.
    weights : {"unit", "sqrt-amplitude", "amplitude", "noise"}, default "unit"
        The per-test weights w_j of eq. (18): 1, A_j^-1/2, A_j^-1 (A_j the displacement
        amplitude), or the inverse of the mean measured variance of the output harmonics.
    formula : {1, 2, 3, "1", "2", "normalised", "auto"}, default 1
        The coordinates: formula 1 (eq. 3), formula 2 (eqs. 24-25) or the normalised form
        (3, z_m and sigma). :data:`AUTO` ("auto"): the coordinates ``sample`` draws in by
        default, normalised where the class has them and they hold the optimum, else
        formula 1 (bwuq.inference.fitting.sampled_form).
    constraint : {"none", "beta>gamma", "beta=gamma", "beta<gamma", "no-gamma"}, default "none"
        A constraint on Bouc-Wen's beta and gamma (Bouc-Wen's alone, in formula 1).
    viscous : bool, default False
        Identify a viscous term c too.
    offset : {None, "auto", "none", "global", "per-test"} or bool, default None
        The force offsets (bwuq.data.offsets): None is auto (the sensor zero measured at rest,
        an offset of its own for a test without a rest segment), "none", "global" (one F0) or
        "per-test"; True and False are "global" and "none".
    fixed : dict or None, default None
        {name: value} held at those values (LM and, through the fit, the posterior).
    starts : {"paper", "linear"} or list, default "paper"
        Where LM starts: "paper" (the paper's four and the loops' geometry), "linear" (Bouc-Wen's
        alone) or a list of BoucWen (for another class, a list of its Params).
    z0 : {"rest", "fit"}, default "rest"
        The time-domain residual's z(0): "rest" the response from rest (z(0) = 0), "fit" a
        nuisance parameter of each test (``residual`` "time" alone; Bouc-Wen's).
    model : str or None, default None
        A registered class (bwuq.models; None: Bouc-Wen). Another than Bouc-Wen is identified
        on its output residual from its own starts or ``starts`` given as a list of its Params
        (bwuq.inference.fitting.identify_class). ``constraint``, formula 2, "linear" starts and
        ``z0`` are Bouc-Wen's; the normalised form is the generalised Bouc-Wen classes' too:
        their LM steps in their parameters, the posterior in ``formula``.
    free : sequence of str, default ()
        The names of the class's held parameters (its ``held``: the generalised Bouc-Wen's
        beta2, beta3, beta4, beta6) to fit too.
    substeps : int, default 2
        The RK4 steps per sample interval to start from (refined as the fit needs; a held-out
        fold takes its full fit's).

    Returns
    -------
    bwuq.Fit
        The LM estimate: the parameters, their standard errors and correlations, every
        start's outcome, the lack of fit and the settings it was made with.

    See Also
    --------
    bwuq.load : The records to identify on.
    bwuq.sample : The posterior around the LM estimate.
    bwuq.Fit : The LM estimate returned.

    Examples
    --------
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> exp = sine_experiment(SET1, "displacement", [(2.0, 0.159), (4.0, 0.159)], N=7)
    >>> fit = identify(exp, formula="auto")  # set 1 is a softening loop: z_m, sigma
    >>> fit.settings["formula"], round(float(fit.params.n), 3)
    (3, 1.5)
    >>> fit.converged, fit.model
    (True, 'boucwen')
    """
    import warnings

    from .errors import RecordWarning
    from .inference.fitting import identify as fit
    from .models.boucwen import FORMULA_NAMES
    if formula == AUTO:
        return _auto_identified(exp, dict(residual=residual, weights=weights, constraint=constraint, viscous=viscous,
                                          offset=offset, fixed=fixed, starts=starts, z0=z0, model=model, free=free,
                                          substeps=substeps))
    formula = FORMULA_NAMES.get(formula, formula) if isinstance(formula, str) else formula
    plan = resolve_offset(offset, exp)
    for w in plan.warnings(exp):
        warnings.warn(RecordWarning(w), stacklevel=2)
    from .models import DEFAULT, get
    from .inference.fitting import held_fixed
    if model not in (None, DEFAULT):
        from .inference.fitting import identify_class, in_form
        given = None if starts in (None, "paper") else list(starts)  # a list of the class's Params
        lm = getattr(get(model).forms, "FIT", formula)  # LM in the class's own (a better basin), read in formula
        result = identify_class(exp, model, residual, weights, viscous, starts=given, offset=plan.global_F0,
                                fixed=fixed, offsets=plan.tests, free=tuple(free), substeps=substeps, formula=lm)
        result = in_form(result, formula)
    else:  # the class's held parameters as identify_class takes them (Bouc-Wen holds none: a --free is an error)
        result = fit(exp, residual=residual, weights=weights, formula=formula, constraint=constraint,
                     viscous=viscous, starts=_starts(exp, starts, viscous), offset=plan.global_F0,
                     fit_z0=z0 == "fit", fixed=held_fixed(get(DEFAULT), free, fixed), offsets=plan.tests,
                     substeps=substeps)
    result.settings["offset_reason"] = plan.reason
    result.settings["offsets"] = {**plan.summary(exp), "fitted": result.settings["offsets"]["fitted"]}
    from .reports.fitreport import discretisation_lines
    for w in discretisation_lines(result.settings):
        warnings.warn(RecordWarning(w), stacklevel=2)
    return result


def _auto_identified(exp, kw: dict):
    """identify's formula AUTO: LM in the class's FIT coordinates (Bouc-Wen's normalised form:
    its basin on friction-like records), in formula 1 where that fails (no start a softening
    loop) or a constraint is asked for (formula 1's), then the posterior's coordinates by
    bwuq.inference.fitting.sampled_form."""
    from .inference.fitting import IdentificationError, sampled_form
    from .models import DEFAULT, get
    lm = getattr(get(kw.get("model") or DEFAULT).forms, "FIT", 1)
    if kw.get("constraint", "none") != "none" or kw.get("starts") == "linear":
        lm = 1
    try:
        return sampled_form(identify(exp, formula=lm, **kw))
    except IdentificationError:
        if lm == 1:
            raise
        return sampled_form(identify(exp, formula=1, **kw))


def likelihood_settings(exp, fit, residual: str, discrepancy: bool, walkers: int, priors: dict) -> dict:
    """The settings that define a posterior's likelihood (stored in its fingerprint: a chain
    made with others is another run's)."""
    return {"model": fit.model, "residual": residual, "formula": int(fit.settings.get("formula", 1)),
            "viscous": bool(fit.settings["viscous"]),
            "offset": offset_mode(fit), "offset_tests": sorted(fit.test_offsets),
            "discrepancy": "on" if discrepancy else "off",
            "z0": "fit" if fit.settings.get("z0") is not None else "rest", "harmonics": exp.N,
            "samples_per_period": exp.L, "substeps": fit.settings["substeps"], "control": exp.control,
            # a stiffness schedule where there is one: a uniform grid's fingerprint stays as it was
            **({"schedule": fit.settings["schedule"]} if fit.settings.get("schedule") is not None else {}),
            "mass": exp.mass, "walkers": walkers, "priors": {k: str(v) for k, v in priors.items()},
            "fixed": fit.settings.get("fixed") or {}}


def offset_mode(fit) -> str:
    """The offset mode a fit was made with (bwuq.data.offsets): its plan's, or for a fit made
    without one (bwuq.inference.fitting.identify), "global" with an F0, "per-test" with F0_j, else "none"."""
    mode = (fit.settings.get("offsets") or {}).get("mode")
    if mode:
        return mode
    return "global" if "F0" in fit.names else ("per-test" if fit.test_offsets else "none")


def check_sampleable(exp, residual: str) -> None:
    """ModelError when the records are noise-free (their scatter from period to period is
    rounding): the posterior would be a point the sampler cannot explore."""
    from .inference.adequacy import noise_free_tests
    quiet = noise_free_tests(exp)
    if quiet.size and residual != "equation":
        names = ", ".join(Path(exp.files[j]).name if exp.files else f"test {j + 1}" for j in quiet[:3])
        raise ModelError(f"the records are noise-free: the scatter of {names}{' ...' if quiet.size > 3 else ''} "
                         "from period to period is rounding (below 1e-6 of the output amplitude), so the posterior "
                         "would be a point the sampler cannot explore; bwuq identify gives that point. For a "
                         "posterior, use records with their measurement noise (synthetic: bwuq simulate --eps)")


def fit_warnings(fit, discrepancy: bool) -> list[str]:
    """A warning when the lack of fit rejects the model: how far the misfit is above the
    noise (bwuq.inference.adequacy.misfit_words), and what the intervals then mean."""
    from .inference.adequacy import misfit_words
    a = fit.adequacy
    if not a.get("rejected"):
        return []
    what = ("the discrepancy term (delta) widens the intervals to cover it" if discrepancy else
            "without the discrepancy term (--discrepancy off) the intervals are too narrow")
    return [f"the model does not fit the records down to their noise: {misfit_words(a)} at the LM estimate; {what}"]


def log_posterior(exp, fit, residual: str = "output", discrepancy: bool = True, priors: dict | None = None,
                  offsets=None, tests=None):
    """The log-posterior (bwuq.inference.posterior.LogPosterior) ``sample`` draws from, for
    ``fit`` on ``exp``: its formula, viscous term, offsets, z(0) and substeps, the default
    priors with ``priors`` over them; ``offsets`` {test: F0_j} in place of the fit's own
    (a held-out test's); ``tests``: the indices of the fit's tests that ``exp`` holds (a
    subset of its records: the columns of the fit's stiffness schedule it takes)."""
    from .inference.posterior import LogPosterior, default_priors, priors_from_manifest
    formula, viscous = int(fit.settings.get("formula", 1)), bool(fit.settings["viscous"])
    offset, nz = "F0" in fit.names, exp.M if fit.settings.get("z0") is not None else 0
    offsets = fit.test_offsets if offsets is None else offsets
    pri = priors_from_manifest({k: str(v) for k, v in (priors or {}).items()},
                               default_priors(exp, fit.params, formula, viscous, offset, nz, tuple(offsets)))
    return LogPosterior(exp, fit.params, kind=residual, formula=formula, viscous=viscous, priors=pri,
                        offset=offset, discrepancy=discrepancy, z0=fit.settings.get("z0"),
                        substeps=fit.settings["substeps"], fixed=fit.settings.get("fixed") or {}, offsets=offsets,
                        schedule=_schedule_of(fit, tests))


def _schedule_of(fit, tests=None):
    """The fit's stiffness schedule (bwuq.numerics.schedule; None: a uniform grid), its columns
    ``tests`` where given."""
    import numpy as np
    schedule = fit.settings.get("schedule")
    if schedule is None or tests is None:
        return schedule
    return np.asarray(schedule)[:, list(tests)]


def sampled_coordinates(fit, formula=AUTO, priors: dict | None = None):
    """``fit`` read in the coordinates ``sample`` draws in. ``formula`` :data:`AUTO`: a fit in
    formula 1 in its class's normalised form where that holds its optimum
    (bwuq.inference.fitting.sampled_form), unless ``priors`` name coordinates of formula 1
    that form lacks (Bouc-Wen's beta, gamma); a fit in another formula (chosen at identify) as
    it is. Else ``formula`` (1, 2, 3 or their names: bwuq.inference.fitting.in_form).

    Examples
    --------
    >>> from bwuq.inference.fitting import Fit
    >>> from bwuq.models.boucwen import SET1
    >>> fit = Fit(SET1, {}, np.eye(0), (), 0.0, True, (), {"formula": 1, "viscous": False})
    >>> sampled_coordinates(fit).settings["formula"], sampled_coordinates(fit, 1).settings["formula"]
    (3, 1)
    >>> sampled_coordinates(fit, priors={"beta": "uniform(0, 1)"}).settings["formula"]
    1
    """
    from .inference.fitting import in_form, sampled_form
    from .models.boucwen import FORMULA_NAMES
    if formula != AUTO:
        return in_form(fit, FORMULA_NAMES.get(formula, formula) if isinstance(formula, str) else int(formula))
    if int(fit.settings.get("formula", 1)) != 1:
        return fit
    moved = sampled_form(fit)
    return fit if moved.settings["formula"] != 1 and prior_formula(priors, fit.model) == 1 else moved


def prior_formula(priors, model: str):
    """The coordinates ``priors`` ({name: prior}) ask for: 1 where they name a coordinate of
    formula 1 that the class's normalised form lacks (Bouc-Wen's beta, gamma), 3 where they
    name one of the normalised form alone (z_m, sigma), else :data:`AUTO`.

    Examples
    --------
    >>> prior_formula({"beta": "uniform(0, 1)"}, "boucwen"), prior_formula({"n": "uniform(1, 2)"}, "boucwen")
    (1, 'auto')
    >>> prior_formula({"z_m": "uniform(0, 9)"}, "boucwen")
    3
    """
    from .inference.posterior import coordinate_names
    one, normalised = set(coordinate_names(1, model=model)), set(coordinate_names(3, model=model))
    named = set(priors or {})
    return 1 if named & (one - normalised) else (3 if named & (normalised - one) else AUTO)


def sample(exp, fit=None, walkers: int | None = None, steps: int | None = None, seed: int = 0, workers: int = 1,
           priors: dict | None = None, out=None, resume: bool = False, residual: str = "output",
           discrepancy: bool = True, max_steps: int = 20000, progress: bool = True, context: dict | None = None,
           on_replace=None, method: str = "emcee", draws: int = 400, engineering: bool = True,
           pointwise: bool = True, formula=AUTO):
    """Sample the posterior of a model's parameters (emcee, or a Laplace approximation).

    The posterior (a :class:`bwuq.results.Posterior`) by emcee on the residual the LM
    used, started around ``fit``. In memory by default; on disk with ``out``. Start warnings
    are issued as RecordWarning, and a lack of fit that rejects the model is one of the
    summary's warnings.

    Parameters
    ----------
    exp : bwuq.Experiment
        The records (:func:`bwuq.load`), with their files: the run's fingerprint hashes them.
    fit : bwuq.Fit or None, default None
        The LM fit the walkers start around; None: identified here (:func:`bwuq.identify`, in
        the coordinates ``formula`` asks for).
    walkers : int or None, default None
        The emcee walkers; None: sampling.default_walkers (32, or 2 x the sampled coordinates
        + 2 where that is more). ``method`` "laplace" stores its draws as 4 chains instead.
    steps : int or None, default None
        The steps of every walker; None: until 50 autocorrelation times, at most ``max_steps``.
    seed : int, default 0
        The seed of the walkers' start and moves (of the Laplace draws, and of the draws the
        engineering quantities are measured on).
    workers : int, default 1
        The processes evaluating the walkers (this one and ``workers - 1`` helpers).
    priors : dict or None, default None
        {name: Prior or "uniform(a, b)"} over the defaults (posterior.default_priors).
    out : str or path-like or None, default None
        A folder where the chain is kept, in ``out/chain.h5``, with the fingerprint of its
        records and likelihood (the folder is locked meanwhile); None: in memory.
    resume : bool, default False
        Continue the chain in ``out``, only if its fingerprint matches.
    residual : {"output", "equation", "time"}, default "output"
        The residual of the likelihood (the LM identified here on "pipeline" for "output").
    discrepancy : bool, default True
        Sample the discrepancy term (delta), which widens the intervals to cover a lack of fit.
    max_steps : int, default 20000
        The most steps of every walker when ``steps`` is None.
    progress : bool, default True
        Show a progress bar.
    context : dict or None, default None
        Settings recorded beside the run's own (the manifest, the isolator's name).
    on_replace : callable or None, default None
        ``on_replace()`` is called when a fresh chain replaces an older one in ``out``.
    method : {"emcee", "laplace"}, default "emcee"
        "laplace": ``draws`` draws of the Laplace approximation at the posterior's mode
        (bwuq.inference.laplace) instead of the chains, a first look (``bwuq compare
        --fast``): nothing is written to ``out`` then, and the settings and warnings say it.
    draws : int, default 400
        The draws of the Laplace approximation (``method`` "laplace").
    engineering : bool, default True
        False leaves out the engineering quantities (K_eff, EDC, xi_eq, Qd, Kd of every test).
    pointwise : bool, default True
        False leaves out the log-likelihood and posterior predictive groups (a held-out fold's
        posterior, read for its draws alone).
    formula : {1, 2, 3, "1", "2", "normalised", "auto"}, default "auto"
        The sampled coordinates (:func:`sampled_coordinates`; :data:`AUTO`, the default, the
        normalised form where it holds the fit's optimum).

    Returns
    -------
    bwuq.Posterior
        The draws (an ArviZ DataTree), their summary and diagnostics, and the LM fit they
        started from, in the sampled coordinates.

    See Also
    --------
    bwuq.identify : The LM fit the posterior starts from.
    bwuq.report : Write the report of a posterior.
    bwuq.Posterior : The posterior returned.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import bwuq
    >>> manifest = bwuq.simulate(Path(tempfile.mkdtemp()) / "iso", amplitudes=(2.0, 4.0), n_periods=3,
    ...                          eps=0.02, seed=3)
    >>> exp = bwuq.load(manifest, harmonics=5)
    >>> fit = bwuq.identify(exp)
    >>> post = bwuq.sample(exp, fit, method="laplace", draws=50, progress=False)  # a first look, not emcee
    >>> post.names[:5], post.summary_dict["settings"]["approximation"]
    (['b', 'alpha', 'z_m', 'sigma', 'n'], 'laplace')
    >>> post.draws(7, seed=1)["n"].shape
    (7,)
    """
    import json
    import warnings

    from .inference import sampling
    from .errors import RecordWarning
    from .outputs import fingerprint, resolved
    from .results import Posterior
    if fit is None:  # the LM in the coordinates asked for (AUTO: as bwuq sample's)
        fit = identify(exp, residual={"output": "pipeline"}.get(residual, residual), formula=formula)
    fit = sampled_coordinates(fit, formula, priors)
    viscous, offset = bool(fit.settings["viscous"]), "F0" in fit.names
    logpost = log_posterior(exp, fit, residual, discrepancy, priors)
    pri = logpost.priors
    q, se = sampling.lm_start(fit, logpost.coords)
    walkers = sampling.default_walkers(logpost.ndim) if walkers is None else walkers
    if method == "laplace":
        walkers = LAPLACE_CHAINS
    st = sampling.Settings(nwalkers=walkers, steps=steps, max_steps=max_steps, seed=seed, workers=workers,
                           progress=progress)
    lik = likelihood_settings(exp, fit, residual, discrepancy, walkers, pri)
    fp = fingerprint(exp.files, lik)
    settings = {**lik, **(context or {}), "offset_reason": fit.settings.get("offset_reason"),
                "offsets": fit.settings.get("offsets"), "steps": steps,
                "max_steps": max_steps, "seed": seed, "workers": workers, "start": st.start,
                "noise": {"known_tests": int(logpost.known.sum()), "sampled_scales": list(logpost.scale_names)},
                "lm": fit.params.as_dict(viscous=viscous, offset=offset), "files": resolved(exp.files),
                "selection": list(exp.selection), "units": exp.units.as_dict() if exp.units is not None else None}
    for w in sampling.start_warnings(logpost, q):
        warnings.warn(RecordWarning(w), stacklevel=2)
    approx = evaluations = None
    if method == "laplace":
        from .inference.laplace import backend as laplace_backend, laplace
        q, se = sampling.laplace_start(logpost, q, se)
        scale = np.r_[se, np.full(len(logpost.extra_names), 0.1)]
        approx = laplace(logpost, np.r_[q, logpost.initial_extra()], scale)
        evaluations = sampling.Evaluations(logpost)  # each draw simulated once, for the backend and ArviZ
        backend = laplace_backend(evaluations, approx, draws, walkers, seed)
        settings.update(approximation="laplace", steps=backend.iteration)
    elif out is None:
        backend = sampling.run(logpost, q, se, None, st)
    else:
        from .outputs import FolderLock
        with FolderLock(out):  # one run per folder (re-entrant: bwuq sample holds it already)
            backend = sampling.run(logpost, q, se, out, st, resume=resume, fingerprint=fp, on_replace=on_replace)
    dt = sampling.build_datatree(logpost, backend, st, settings, pointwise=pointwise,
                                 evaluations=evaluations)
    dt.attrs["bwuq_fingerprint"] = json.dumps(fp)
    dt.attrs["bwuq_model"] = fit.model
    if approx is not None:
        dt.attrs["bwuq_laplace"] = json.dumps({"mode": approx.mode.tolist(), "cov": approx.cov.tolist(),
                                               "names": list(logpost.all_names), "free": approx.free,
                                               "scale": approx.scale.tolist(), "lp": approx.lp})
    summary = sampling.summarize(dt, logpost, backend, st, settings)
    summary["fingerprint"] = fp
    summary["model"] = fit.model
    summary["lack_of_fit"] = fit.to_json()["lack_of_fit"]
    summary["diagnostics"]["warnings"] += fit_warnings(fit, discrepancy)
    if approx is not None:
        from .inference.laplace import FREE_SD
        summary["diagnostics"]["warnings"].insert(0, (
            f"approximate: {backend.iteration * walkers} draws of the Laplace approximation at the posterior's mode "
            f"(a normal distribution; {approx.free} direction(s) the records do not fix left at an sd of {FREE_SD:g} coordinate scales), not "
            "of the chains: run bwuq sample for the posterior itself"))
    summary["engineering"] = fit_engineering(exp, dt, fit, seed) if engineering else None
    summary["units"] = exp.units.derived(fit.model) if exp.units is not None else None
    return Posterior(dt, summary, fit)


def fit_engineering(exp, dt, fit, seed: int = 0) -> dict | None:
    """:func:`engineering_summary` of the posterior ``dt`` sampled from the LM ``fit``: its
    loops on the likelihood's grid (the fit's RK4 substeps and stiffness schedule), of the
    fit's class; None without the raw records.

    Examples
    --------
    >>> import dataclasses
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> harmonics_only = dataclasses.replace(sine_experiment(SET1, "displacement", [(3.0, 1.0)], N=3, L=64), records=())
    >>> fit_engineering(harmonics_only, None, None) is None  # no records to measure the loops against
    True
    """
    if not exp.records:
        return None
    return engineering_summary(exp, dt, seed, substeps=int(fit.settings["substeps"]), model=fit.model,
                               schedule=_schedule_of(fit))


def engineering_summary(exp, dt, seed: int = 0, draws: int = 200, substeps: int | None = None,
                        model: str | None = None, schedule=None) -> dict | None:
    """K_eff, EDC, xi_eq, Qd and Kd of every test (bwuq.response.engineering.summarize) over ``draws``
    posterior draws chosen with ``seed``, their loops with the likelihood's RK4 ``substeps``
    at least, on its stiffness ``schedule`` (L, M) where it has one; None without the raw
    records (measured values). ``model``: the posterior's class (bwuq.models; None: Bouc-Wen)."""
    from .response.engineering import summarize
    from .models import get
    if not exp.records:
        return None
    spec = get(model)
    post = dt["posterior"].to_dataset()
    flat = {k: np.asarray(post[k]).reshape(-1) for k in post.data_vars}
    size = flat[spec.traced].size
    P = np.column_stack([flat[k] if k in flat else np.zeros(size) for k in spec.parameter_names])
    return summarize(exp, P, seed=seed, noise_scale=flat.get("delta"), draws=draws, substeps=substeps,
                     model=spec.name, schedule=schedule)


def predict(source, t, signal, measured=None, draws: int = 200, seed: int = 0, zero="rest"):
    """Predict the response from rest along a record.

    The response from rest along a record (bwuq.response.prediction.predict) from a Fit, a
    Posterior, an identify JSON or a sample folder; the 90 % band from a posterior. The
    record's zeros are subtracted first; the fit's own per-test offsets are not carried (they
    were the fitted records' zeros).

    Parameters
    ----------
    source : bwuq.Fit, bwuq.Posterior, str or path-like
        What predicts: a Fit (the LM estimate), a Posterior, an identify JSON or a ``bwuq
        sample`` folder.
    t : array_like
        The record's times, uniformly spaced (up to the rounding of their printed digits).
    signal : array_like
        The prescribed signal at ``t``: the displacement under displacement control, the force
        under force control.
    measured : array_like or None, default None
        The measured output at ``t`` (the force under displacement control, the displacement
        under force control), kept beside the prediction (its NRMSE, the band's coverage) and
        read for the record's zeros.
    draws : int, default 200
        The posterior draws the median and the band are made of (a Posterior or a sample
        folder).
    seed : int, default 0
        The seed those draws are chosen with.
    zero : "rest", float or None, default "rest"
        The record's force sensor zero: "rest" (measured over its leading rest, if any), a
        number, or None (bwuq.response.prediction.record_zero).

    Returns
    -------
    bwuq.Prediction
        The times, the prescribed signal, the prediction (the LM's, or the median over the
        draws), the 90 % band (from a posterior; else None) and the measured output.

    See Also
    --------
    bwuq.identify : A Fit to predict from.
    bwuq.sample : A Posterior to predict from, with a band.
    bwuq.Prediction : The prediction returned.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import bwuq
    >>> from bwuq.data.records import read_record
    >>> manifest = bwuq.simulate(Path(tempfile.mkdtemp()) / "iso", amplitudes=(2.0, 4.0), n_periods=3,
    ...                          eps=0.02, seed=3)
    >>> exp = bwuq.load(manifest, harmonics=5)
    >>> fit = bwuq.identify(exp)
    >>> t, x, F = read_record(exp.files[1])  # time, displacement, force of a record
    >>> pred = bwuq.predict(fit, t, x, measured=F)
    >>> pred.output_name, pred.predicted.shape == t.shape, pred.lower is None  # an LM fit: no band
    ('force', True, True)
    >>> bool(pred.nrmse() < 0.5)
    True
    """
    from .inference.fitting import Fit
    from .response.prediction import fit_source, load_source, posterior_source, predict as run
    from .results import Posterior
    if isinstance(source, Fit):
        src = fit_source(source)
    elif isinstance(source, Posterior):
        st = source.summary_dict["settings"]
        src = posterior_source(source.datatree, st.get("control", "displacement"), float(st.get("mass", 0.0)),
                               draws, seed, "posterior")
    else:
        src = load_source(source, draws=draws, seed=seed)
    return run(src, np.asarray(t, dtype=float), np.asarray(signal, dtype=float), measured=measured, seed=seed,
               zero=zero)


def report(exp, fit, posterior, out, draws: int = 200, seed: int = 0):
    """Write the report of a posterior.

    Write the report of a posterior (report.html, report.md, figures) into ``out``,
    saving the posterior there first (bwuq.results.Posterior.save: posterior.nc,
    summary.json and identify.json of the fit it holds), then reading it back from there
    (bwuq.reports.reporting.report_folder).

    Parameters
    ----------
    exp : bwuq.Experiment
        The records the posterior was sampled on.
    fit : bwuq.Fit
        The LM fit. Not read: the report's fit is the one ``posterior`` holds (its ``fit``,
        saved as identify.json).
    posterior : bwuq.Posterior
        The posterior to report on (:func:`bwuq.sample`).
    out : str or path-like
        The folder the posterior and the report are written into.
    draws : int, default 200
        The posterior draws (a random subset) that drive the predictive figures.
    seed : int, default 0
        The seed that subset is chosen with.

    Returns
    -------
    html : pathlib.Path
        The report.html written.
    md : pathlib.Path
        The report.md written.

    See Also
    --------
    bwuq.sample : The posterior to report on.
    bwuq.Posterior : The posterior and its summary.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import bwuq
    >>> folder = Path(tempfile.mkdtemp())
    >>> exp = bwuq.load(bwuq.simulate(folder / "iso", amplitudes=(2.0, 4.0), n_periods=3, eps=0.02, seed=3),
    ...                 harmonics=5)
    >>> fit = bwuq.identify(exp)
    >>> post = bwuq.sample(exp, fit, method="laplace", draws=50, progress=False)
    >>> # not run here: the report's figures take about 5 s, beyond the doctests' time budget
    >>> html, md = bwuq.report(exp, fit, post, folder / "out", draws=20)  # doctest: +SKIP
    >>> html.name, md.name  # doctest: +SKIP
    ('report.html', 'report.md')
    """
    from .reports.reporting import report_folder
    posterior.save(out)
    return report_folder(exp, out, max_draws=draws, seed=seed)


def simulate(out, params=None, control: str = "displacement", amplitudes=(2.0, 4.0, 6.0), frequencies=None,
             **kw):
    """Write a synthetic isolator folder.

    Write a synthetic isolator folder (bwuq.response.simulation.synthetic_isolator): the
    manifest, one CSV per test and ``generator.json`` (the truth, the noise and the seed). One
    single-sine test per (frequency, amplitude) pair, frequencies outer: a periodic steady
    state (a raw record with an active ``rig``), its noise (eqs. 19-22) from its own stream
    spawned from the seed.

    Parameters
    ----------
    out : str or path-like
        The folder to write.
    params : bwuq.BoucWen or None, default None
        The parameters the records are simulated with; None: set 1 of the paper.
    control : {"displacement", "force"}, default "displacement"
        The prescribed signal of every test.
    amplitudes : sequence of float, default (2.0, 4.0, 6.0)
        The amplitudes of the prescribed signal, a test each (at every frequency).
    frequencies : sequence of float or None, default None
        The frequencies of the tests; None: one, 1 / (2 pi) (an angular frequency of 1).
    **kw
        Passed to synthetic_isolator: ``mass`` (0), ``n_periods`` (8), ``samples_per_period``
        (256), ``fs``, ``eps`` (the noise level, 0), ``noise`` ("none", "additive" or
        "multiplicative"), ``seed`` (0), ``name``, ``write_frequency``, ``rig``, ``units``.

    Returns
    -------
    pathlib.Path
        The manifest path (isolator.toml in ``out``).

    Raises
    ------
    bwuq.ModelError
        An unknown control mode.

    See Also
    --------
    bwuq.load : Load the folder written.
    bwuq.BoucWen : The parameters to simulate with.

    Examples
    --------
    >>> import json
    >>> import tempfile
    >>> from pathlib import Path
    >>> import bwuq
    >>> manifest = bwuq.simulate(Path(tempfile.mkdtemp()) / "iso", amplitudes=(2.0, 4.0), n_periods=3,
    ...                          eps=0.02, seed=3)
    >>> manifest.name, sorted(p.name for p in manifest.parent.glob("*.csv"))
    ('isolator.toml', ['t01.csv', 't02.csv'])
    >>> truth = json.loads((manifest.parent / "generator.json").read_text())["truth"]
    >>> truth["n"], truth["alpha"]  # set 1 of the paper
    (1.5, 1.0)
    """
    from .models.boucwen import SET1
    from .response.simulation import synthetic_isolator
    if control not in ("displacement", "force"):
        raise ModelError(f"unknown control mode {control!r}")
    freqs = list(frequencies) if frequencies else [1.0 / (2 * np.pi)]
    return synthetic_isolator(Path(out), params or SET1, control, list(amplitudes), freqs, **kw)


def compare(exp, models=None, out=None, steps: int | None = None, workers: int = 1, fast: bool = False,
            seed: int = 0, viscous: bool = False, draws: int = 400, progress: bool = True, context: dict | None = None,
            refit: bool = False):
    """Rank model classes by how well they predict the tests left out.

    The model classes ranked by held-out prediction on ``exp`` (bwuq.inference.comparison):
    each identified and sampled, PSIS-LOO over the tests (leave one test out), every test
    predicted from rest by the posterior given the others.

    Parameters
    ----------
    exp : bwuq.Experiment
        The records, two tests at least (:func:`bwuq.load`).
    models : list of str or None, default None
        The classes' names (bwuq.models); None: every registered one.
    out : str or path-like or None, default None
        A folder for each class's sample folder, ``out/<name>/``; None: in memory.
    steps : int or None, default None
        The steps of each class's chains; None: to convergence.
    workers : int, default 1
        The processes evaluating the walkers, or under ``fast`` with ``refit`` refitting the
        held-out folds.
    fast : bool, default False
        ``draws`` draws of the Laplace approximation at each posterior's mode instead of the
        chains.
    seed : int, default 0
        The seed every class's posterior and folds are drawn with.
    viscous : bool, default False
        The viscous term c in each class that has one.
    draws : int, default 400
        The Laplace draws of each posterior under ``fast``.
    progress : bool, default True
        Show progress bars.
    context : dict or None, default None
        Settings recorded beside each run's own (as :func:`bwuq.sample`'s).
    refit : bool, default False
        Under ``fast``, each fold's posterior from an LM fit to the other tests instead of
        from the full posterior's Laplace approximation (bwuq.inference.laplace.leave_out).

    Returns
    -------
    bwuq.inference.comparison.Comparison
        The classes ranked by elpd, each one's difference from the top and its se, the
        stacking weights, the best class and whether the data separate the top two.

    See Also
    --------
    bwuq.sample : The posterior of one class.
    bwuq.inference.comparison.Comparison : The comparison returned.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import bwuq
    >>> manifest = bwuq.simulate(Path(tempfile.mkdtemp()) / "iso", amplitudes=(2.0, 4.0), n_periods=3,
    ...                          eps=0.02, seed=3)
    >>> exp = bwuq.load(manifest, harmonics=5)
    >>> c = bwuq.compare(exp, models=["boucwen"], fast=True, draws=50, progress=False)
    >>> c.best, c.fast, c.tests
    ('boucwen', True, ('t01.csv', 't02.csv'))
    """
    from .inference.comparison import Run, compare as run
    return run(exp, models, out, Run(steps, workers, fast, seed, viscous, draws, progress, refit), context)
