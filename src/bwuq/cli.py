"""Command line: ``bwuq simulate``, ``bwuq identify``, ``bwuq demo``.

Bad input exits with status 2 and one line naming the file and the problem; output
files are written to a temporary name and renamed, so nothing is half-written.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from .choices import CONSTRAINTS, CONTROLS, NOISE_MODELS, OFFSETS as OFFSET_MODES, RESIDUALS, SAMPLED_RESIDUALS, STARTS, \
    WEIGHTS, Z0
from .errors import BwuqError, ModelError, RecordError, RecordWarning
from .outputs import resolved, write_json
from .pipeline import DEFAULT_HARMONICS, DEFAULT_SAMPLES

PRESETS = ("set1", "set2", "wire-cable")


def _floats(text):
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _params(text):
    """--params: comma-separated numbers (Bouc-Wen's b,alpha,beta,gamma,n[,c]) or NAME=VALUE pairs."""
    return _fix(text) if "=" in text else _floats(text)


def simulation_params(args):
    """The parameters of ``bwuq simulate``: --model's class (default boucwen) with --params
    (NAME=VALUE pairs of its parameters, the others 0; for Bouc-Wen also 5 or 6 numbers), else
    Bouc-Wen's --preset or another class's example device. ModelError for a name it lacks."""
    from .models.boucwen import BoucWen
    from .models import DEFAULT, get
    spec = get(getattr(args, "model", None) or DEFAULT)
    if isinstance(args.params, dict):
        return spec.params(**args.params)
    if args.params is not None:
        if spec.name != DEFAULT:
            raise BwuqError(f"--params for model {spec.name} takes NAME=VALUE pairs of {', '.join(spec.parameter_names)}")
        if len(args.params) not in (5, 6):
            raise BwuqError("--params takes 5 or 6 numbers: b,alpha,beta,gamma,n[,c] (or NAME=VALUE pairs)")
        return BoucWen.from_array(args.params)
    return _preset(args.preset) if spec.name == DEFAULT else spec.params(**dict(spec.example))


def _fix(text):
    """--fix NAME=VALUE[,NAME=VALUE...] -> {name: value}."""
    out = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected NAME=VALUE (e.g. n=1), got {item!r}") from None
        if not sep or not name.strip():
            raise argparse.ArgumentTypeError(f"expected NAME=VALUE (e.g. n=1), got {item!r}")
    return out


def free_args(args) -> tuple:
    """The --free options: the names of a class's held parameters to fit too."""
    return tuple(k.strip() for text in (getattr(args, "free", None) or []) for k in text.split(",") if k.strip())


def fixed_args(args) -> dict:
    """The --fix options merged into one {name: value}."""
    out = {}
    for d in getattr(args, "fix", None) or []:
        out.update(d)
    return out


def _formula(text):
    from .models.boucwen import FORMULA_NAMES
    if text not in FORMULA_NAMES:
        raise argparse.ArgumentTypeError(f"expected one of {', '.join(FORMULA_NAMES)}, got {text!r}")
    return FORMULA_NAMES[text]


def _sample_formula(text):
    from .pipeline import AUTO
    return AUTO if text == AUTO else _formula(text)


def _preset(name):
    from .models import boucwen as model
    return {"set1": model.SET1, "set2": model.SET2, "wire-cable": model.WIRE_CABLE}[name]


def check_writable(path, inputs=(), force: bool = False) -> None:
    """Fail early, before any work, if ``path`` may not be written (outputs.check_target):
    nothing is made or written here."""
    from .outputs import check_target
    check_target(path, inputs, force)


def input_files(manifest) -> list[Path]:
    """The files a run reads: the manifest and its records."""
    return [Path(manifest.path), *(Path(t.file) for t in manifest.tests)]


def manifest_inputs(path) -> list[Path]:
    """input_files of the manifest at ``path``, read for the checks before any write (its
    warnings are left to the reading that loads the records, so each is shown once)."""
    import warnings

    from .data.records import load_manifest
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordWarning)
        return input_files(load_manifest(path))


# --------------------------------------------------------------------------- simulate

def cmd_simulate(args) -> int:
    from .response.simulation import synthetic_isolator
    if args.input:
        return simulate_input(args)
    out = Path(args.out)
    if (out / "isolator.toml").exists() and not args.force:
        raise RecordError(out / "isolator.toml", "already exists (use --force to overwrite)")
    params = simulation_params(args)
    freqs = args.frequencies if args.frequencies else [1.0 / (2 * np.pi)]
    rig = rig_options(args)
    manifest = synthetic_isolator(out, params, args.control, args.amplitudes, freqs, mass=args.mass,
                                  n_periods=args.periods, samples_per_period=args.samples_per_period,
                                  fs=args.fs, eps=args.eps, noise=args.noise, seed=args.seed, name=args.name,
                                  write_frequency=not args.no_frequency, rig=rig)
    print(f"wrote {len(args.amplitudes) * len(freqs)} tests to {manifest}")
    return 0


def rig_options(args):
    """--rest, --ramp-periods, --drift, --force-offset, --ringing as a simulate.Rig (checked)."""
    from .response.simulation import Rig
    for name in ("rest", "ramp_periods", "ringing"):
        if getattr(args, name) < 0:
            raise BwuqError(f"--{name.replace('_', '-')} must be >= 0 (got {getattr(args, name)})")
    if args.periods < 1:
        raise BwuqError(f"--periods must be at least 1 (got {args.periods})")
    return Rig(rest=args.rest, ramp_periods=args.ramp_periods, drift=args.drift, offset=args.force_offset,
               ringing=args.ringing)


def simulate_input(args) -> int:
    """``bwuq simulate --input FILE``: the response from rest to a recorded input signal."""
    from .data.records import read_record, write_table
    from .response.simulation import transient
    out = Path(args.out)
    if out.is_dir():
        raise RecordError(out, "is a folder: with --input, --out names the CSV file to write")
    if out.exists() and not args.force:
        raise RecordError(out, "already exists (use --force to overwrite)")
    params = simulation_params(args)
    check_writable(out)
    t, u = read_record(args.input, ("time", args.control))
    try:  # transient checks the time column (uniform up to the rounding of its digits, 6 samples at least)
        x, F, z = transient(params, args.control, t, u, mass=args.mass, substeps=args.substeps)
    except ModelError as e:
        raise RecordError(args.input, str(e)) from None
    write_table(out, [{"time": a, "displacement": b, "force": c, "z": d} for a, b, c, d in zip(t, x, F, z)])
    print(f"wrote the {args.control}-controlled response to {args.input} ({t.size} samples, "
          f"{args.substeps} RK4 steps per sample, from rest) to {out}")
    return 0


# --------------------------------------------------------------------------- identify

def load_experiment(manifest_path, harmonics=DEFAULT_HARMONICS, samples=DEFAULT_SAMPLES, keep_aperiodic=False):
    """(Manifest, Experiment): bwuq.pipeline.load_manifest_experiment."""
    from .pipeline import load_manifest_experiment
    return load_manifest_experiment(manifest_path, harmonics, samples, keep_aperiodic)


def resolve_offset(args, exp):
    """The OffsetPlan of --offset MODE / --no-offset (bwuq.pipeline.resolve_offset); a plan
    the records cannot have (per-test with one record) is an error naming the manifest."""
    from .pipeline import resolve_offset as resolve
    try:
        return resolve(args.offset, exp)
    except ModelError as e:
        raise RecordError(args.manifest, f"--offset {args.offset}: {e}") from None


def format_fit(fit, name="", truth=None) -> str:
    """The fit report (bwuq.reports.fitreport.fit_report)."""
    return fit.fit_report(name, truth)


MAX_SAMPLES = 1 << 20  # samples per period: above this the resampled periods alone take gigabytes


def check_order_args(args):
    if args.harmonics < 1:
        raise BwuqError(f"--harmonics must be >= 1 (got {args.harmonics})")
    if args.samples_per_period > MAX_SAMPLES:
        raise BwuqError(f"--samples-per-period {args.samples_per_period} is too large (at most {MAX_SAMPLES}: "
                        f"each period of each record is resampled to that many points)")
    if args.samples_per_period <= 2 * args.harmonics:
        raise BwuqError(f"--samples-per-period ({args.samples_per_period}) must exceed 2 x --harmonics "
                        f"({args.harmonics})")


def identify_json(manifest, exp, fit, seconds: float, start: str = "paper") -> dict:
    """The identify JSON: the fit (Fit.to_json) with the run's manifest, files and tests."""
    from .models import get as get_model
    data = fit.to_json()
    data["settings"].update({"manifest": str(Path(manifest.path).resolve()), "isolator": manifest.name,
                             "files": resolved(exp.files), "seconds": round(seconds, 3), "start": start,
                             "units": manifest.units.as_dict()})
    spec = get_model(fit.model)
    data["units"] = {k: manifest.units.unit(spec.dimension(k)) for k in data["parameters"]}  # from [units]
    data["tests"] = [{"file": f, "frequency": float(om / (2 * np.pi)), "amplitude": float(a), "periods": int(p),
                      "selection": sel}
                     for f, om, a, p, sel in zip(exp.files, exp.omega, exp.amplitude, exp.n_periods, exp.selection)]
    return data


def run_identify(manifest_path, args):
    """bwuq identify's work: load, then bwuq.pipeline.identify with the options."""
    from .pipeline import identify
    t0 = time.perf_counter()
    manifest, exp = load_experiment(manifest_path, args.harmonics, args.samples_per_period,
                                    keep_aperiodic=args.residual == "time")
    start = getattr(args, "start", "paper")
    model = resolve_model(args, manifest, "identify")
    resolve_offset(args, exp)  # a plan the records cannot have is an error before any work
    fit = identify(exp, residual=args.residual, weights=args.weights, formula=args.formula,
                   constraint=args.constraint, viscous=args.viscous, offset=args.offset, fixed=fixed_args(args),
                   starts=start, z0=getattr(args, "z0", "rest"), model=model, free=free_args(args))
    return manifest, fit, identify_json(manifest, exp, fit, time.perf_counter() - t0, start)


def check_offset_args(args) -> None:
    """--offset per-test needs two records (read from the manifest, before any record)."""
    if args.offset == "per-test":
        from .data.records import load_manifest
        manifest = load_manifest(args.manifest)
        if len(manifest.tests) < 2:
            raise RecordError(manifest.path, "--offset per-test: per-test offsets need two records or more (with "
                                             "one, use --offset global)")


def cmd_identify(args) -> int:
    from .inference.fitting import IdentificationError
    check_order_args(args)
    check_offset_args(args)
    if args.json:
        check_writable(args.json, manifest_inputs(args.manifest), args.force)
    try:
        manifest, fit, data = run_identify(args.manifest, args)
    except IdentificationError as e:
        raise RecordError(args.manifest, str(e)) from None
    print(format_fit(fit, f"{manifest.name}: {len(data['tests'])} tests, {manifest.control} control, "
                          f"N = {args.harmonics}, weights {args.weights}, residual {args.residual}, "
                          f"offsets: {data['settings']['offset_reason']}"))
    if fit.adequacy.get("rejected"):
        from .inference.adequacy import misfit_words
        print(f"warning: the model is rejected by its lack of fit: {misfit_words(fit.adequacy)}; the standard "
              "errors assume a model that fits; the posterior's discrepancy term (bwuq sample) widens the intervals",
              file=sys.stderr)
    if args.json:
        write_json(args.json, data)
        print(f"wrote {args.json}")
    return 0


def _runs(dropped) -> list[str]:
    """[(0, r), (1, r), (2, r), (7, s)] -> ["periods 0-2: r", "period 7: s"]."""
    out, i = [], 0
    while i < len(dropped):
        j = i
        while j + 1 < len(dropped) and dropped[j + 1][0] == dropped[j][0] + 1 and dropped[j + 1][1] == dropped[i][1]:
            j += 1
        a, b = dropped[i][0], dropped[j][0]
        out.append(f"periods {a}-{b}: {dropped[i][1]}" if b > a else f"period {a}: {dropped[i][1]}")
        i = j + 1
    return out


def _inspect_test(spec, control, N, L):
    """(record, TestData, JSON row) of one manifest entry; RecordError names the file."""
    import warnings

    from .data.conditioning import prepare_test
    from .data.records import read_record
    t, x, F = read_record(spec.file)
    freq = spec.frequency
    if spec.period_samples is not None:
        freq = (t.size - 1) / (t[-1] - t[0]) / spec.period_samples
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            td = prepare_test(t, x, F, frequency=freq, N=N, L=L, file=str(spec.file))
    except ValueError as e:
        raise RecordError(spec.file, str(e)) from None
    yh, yv = (td.F, td.F_var) if control == "displacement" else (td.x, td.x_var)
    k = np.arange(1, N + 1)
    amp = np.hypot(yh[k], yh[N + k])
    noise = np.sqrt(yv[k] + yv[N + k]) if td.noise_known else np.full(N, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = 20 * np.log10(amp / noise)
    status = "ok" if td.periodic else "not periodic: left out (the time-domain residual can use it)"
    row = {**td.summary(), "amplitude": td.amplitude, "force_amplitude": td.force_amplitude,
           "offset": {"displacement": td.x[0] / 2, "force": td.F[0] / 2}, "envelope": list(td.envelope),
           "status": status, "output_harmonic_amplitude": amp.tolist(), "noise_per_harmonic": noise.tolist(),
           "snr_db_per_harmonic": snr.tolist()}
    return (t, x, F), td, row


def _inspect_plan(manifest, tds, L):
    """The offsets identify and sample would use on these records (bwuq.data.offsets, auto), its
    warnings issued."""
    import warnings

    from .data.experiment import Experiment
    from .data.offsets import plan_offsets
    exp = Experiment.from_tests(tds, manifest.control, manifest.mass, L=L, units=manifest.units)
    plan = plan_offsets(exp)
    for w in plan.warnings(exp):
        warnings.warn(RecordWarning(w), stacklevel=2)
    return plan


def cmd_inspect(args) -> int:
    """Per test, each conditioning step (conditioning.prepare_test): the frequency, the
    periods kept and why others were dropped (rest, ramps, start-up, non-stationary), the
    displacement trend removed, offsets, periodicity, noise and SNR; with --out,
    inspect.json and a figure per record. identify and sample use the same conditioning.
    Every record is read and checked before anything is written."""
    from .outputs import FolderLock
    from .data.records import load_manifest, progress
    from .reports.figures import fig_record, png_bytes
    from .outputs import write_bytes_atomic as write_bytes
    manifest = load_manifest(args.manifest)
    out = Path(args.out) if args.out else None
    N, L = args.harmonics, int(args.samples_per_period)
    check_order_args(args)
    figures = [out / f"{Path(spec.file).stem}.png" for spec in manifest.tests] if out else []
    if out is not None:
        if out.exists() and not out.is_dir():
            raise RecordError(out, "exists and is not a folder")
        for p in (out / "inspect.json", *figures):
            check_writable(p, input_files(manifest), args.force)
    tests = [_inspect_test(spec, manifest.control, N, L) for spec in progress(manifest.tests, "reading records")]
    print(f"{manifest.name}: {len(manifest.tests)} tests, {manifest.control} control")
    print(f"{'file':<22}{'f (Hz)':>10}{'periods':>9}{'amplitude':>11}{'trend':>9}{'x offset':>10}{'F zero':>21}"
          f"{'F offset':>10}{'periodic':>10}{'SNR h1':>8}{'noise sd':>10}  dropped")
    for (_, td, row) in tests:
        drop = "; ".join(_runs(td.dropped))
        trend = f"{td.trend_range:.3g}" if td.detrended else "-"
        zero = f"{td.force_zero:.4g} +/- {td.force_zero_se:.2g}" if td.zero_measured else "-"
        print(f"{Path(td.file).name:<22}{td.frequency:>10.6g}{f'{td.n_periods}/{td.periods_total}':>9}"
              f"{td.amplitude:>11.4g}{trend:>9}{td.x[0] / 2:>10.3g}{zero:>21}{td.F[0] / 2:>10.3g}{td.periodicity:>10.4f}"
              f"{row['snr_db_per_harmonic'][0]:>8.1f}{td.noise_sd[1 if manifest.control == 'displacement' else 0]:>10.3g}"
              f"  {drop or '-'}{'' if td.periodic else '  (not periodic: left out)'}")
    print("trend: range of the displacement trend removed (- none); F zero: the sensor zero, the mean force over the "
          "leading rest (+/- its standard error), subtracted (- no rest); F offset: the mean force after it; noise "
          "sd: per-sample noise of the output; SNR h1: first output harmonic over its noise, dB")
    plan = _inspect_plan(manifest, [td for _, td, _ in tests], L)
    print(f"offsets: {plan.reason}")
    if out is None:
        return 0
    import matplotlib
    matplotlib.use("Agg")
    with FolderLock(out):
        for ((t, x, F), td, _), fig_path in zip(tests, figures):
            u = manifest.units
            fig = fig_record(t, x, F, td, f"{Path(td.file).name}: {td.n_periods} of {td.periods_total} periods kept",
                             u.label("displacement"), u.label("force"), u.label("time"))
            write_bytes(fig_path, png_bytes(fig))
        write_json(out / "inspect.json", {"isolator": manifest.name, "manifest": str(Path(manifest.path).resolve()),
                                          "files": resolved(t.file for t in manifest.tests),
                                          "harmonics": N, "samples_per_period": L,
                                          "tests": [row for _, _, row in tests]})
    print(f"wrote {out / 'inspect.json'} and a figure per record")
    return 0


# --------------------------------------------------------------------------- sample

def _sample_fit(args, exp):
    """The LM optimum the walkers start from, on the sampled residual (the pipeline ends on
    the output one; the time-domain residual refines the equation stage itself)."""
    from .inference.fitting import IdentificationError
    from .pipeline import identify
    residual = {"output": "pipeline", "equation": "equation", "time": "time"}[args.residual]
    if args.start == "linear" and args.residual != "time":  # the linear start is meant for the sampled residual
        residual = args.residual
    try:
        return identify(exp, residual=residual, formula=args.formula, viscous=args.viscous, offset=args.offset,
                        fixed=fixed_args(args), starts=args.start, z0=args.z0, model=getattr(args, "model", None),
                        free=free_args(args))
    except IdentificationError as e:
        raise RecordError(args.manifest, str(e)) from None


def _prior_formula(formula, priors, model):
    """sample's --formula with the manifest's [priors] in view: auto gives way to the form
    they ask for (bwuq.pipeline.prior_formula)."""
    from .pipeline import AUTO, prior_formula
    return prior_formula(priors, model) if formula == AUTO else formula


SAMPLE_OUTPUTS = ("posterior.nc", "summary.json", "identify.json", "report.html", "report.md")


def check_sample_args(args) -> None:
    """The options of bwuq sample, before anything is read or written."""
    check_order_args(args)
    if args.steps is not None and args.steps < 1:
        raise BwuqError(f"--steps must be at least 1 (got {args.steps})")
    if args.max_steps < 1:
        raise BwuqError(f"--max-steps must be at least 1 (got {args.max_steps})")
    if args.workers is not None and args.workers < 1:
        raise BwuqError(f"--workers must be at least 1 (got {args.workers})")
    if args.walkers is not None and (args.walkers < 2 or args.walkers % 2):
        raise BwuqError(f"--walkers must be an even number (got {args.walkers})")
    if not 0 <= args.seed < 2 ** 32:
        raise BwuqError(f"--seed must be in 0 .. 2**32 - 1 (got {args.seed})")
    if args.z0 == "fit" and args.residual != "time":
        raise BwuqError("--z0 fit needs --residual time (z(0) is the time-domain residual's nuisance parameter)")


def _remove_outputs(out: Path):
    """The outputs of the run whose chain a new one replaces: they describe the old chain."""
    def remove():
        for name in SAMPLE_OUTPUTS:
            (out / name).unlink(missing_ok=True)
    return remove


def sample_into(out: Path, manifest, exp, fit, start: str, **kw):
    """bwuq.pipeline.sample with the chain in ``out`` (locked meanwhile), the run's manifest
    recorded, the outputs of an older chain removed when a fresh one replaces it, and the
    posterior saved there (posterior.nc, summary.json, identify.json)."""
    from .outputs import FolderLock
    from .pipeline import sample
    context = {"manifest": str(Path(manifest.path).resolve()), "isolator": manifest.name, "start": start}
    with FolderLock(out):
        post = sample(exp, fit, out=out, context=context, on_replace=_remove_outputs(out), **kw)
        post.save(out)
    return post


def cmd_sample(args) -> int:
    """LM estimate, then emcee on the same compiled residual (bwuq.pipeline.sample);
    posterior.nc + summary.json + identify.json.

    Every input and option is checked, and the folder locked, before anything is written;
    a fresh chain replaces an older one only once it has its first steps; --resume refuses
    a chain of other data or settings, and refreshes a report already in the folder."""
    from .reports.fitreport import adequacy_lines
    from .outputs import FolderLock
    from .pipeline import check_sampleable
    from .inference.posterior import coordinate_names, priors_from_manifest
    from .reports.reporting import refresh_report
    from .inference.sampling import default_walkers, default_workers, max_workers
    from .pipeline import AUTO

    out = Path(args.out)
    check_sample_args(args)
    check_offset_args(args)
    inputs = manifest_inputs(args.manifest)
    if out.exists() and not out.is_dir():
        raise RecordError(out, "exists and is not a folder")
    for name in (*SAMPLE_OUTPUTS, "chain.h5"):
        check_writable(out / name, inputs, args.force)
    manifest, exp = load_experiment(args.manifest, args.harmonics, args.samples_per_period,
                                    keep_aperiodic=args.residual == "time")
    args.model = resolve_model(args, manifest, "sample")
    args.formula = _prior_formula(args.formula, manifest.priors, args.model)
    plan = resolve_offset(args, exp)
    nz = exp.M if args.z0 == "fit" else 0
    names = (coordinate_names(1 if args.formula == AUTO else args.formula, args.viscous, plan.global_F0, args.model)
             + tuple(f"z0[{j}]" for j in range(nz)))
    sampled = names + (plan.names if args.residual == "equation" else ())  # elsewhere F0_j are integrated out
    walkers = default_walkers(len(sampled)) if args.walkers is None else args.walkers
    if walkers < 2 * len(sampled):
        raise BwuqError(f"--walkers must be at least twice the {len(sampled)} model coordinates "
                        f"({', '.join(sampled)}; got {walkers})")
    try:  # the priors and the noise are checked before anything is computed or written
        priors_from_manifest(manifest.priors, dict.fromkeys(names + plan.names))  # the entries only, no defaults yet
        check_sampleable(exp, args.residual)
    except ModelError as e:
        raise RecordError(manifest.path, str(e)) from None
    if args.workers is None:
        args.workers = default_workers(walkers)
    elif args.workers > max_workers(walkers):
        print(f"note: --workers {args.workers} capped at {max_workers(walkers)}: emcee proposes "
              f"{walkers // 2} walkers at a time, and a worker needs at least 2", file=sys.stderr)
    with FolderLock(out):
        fit = _sample_fit(args, exp)
        post = sample_into(out, manifest, exp, fit, args.start, walkers=walkers, steps=args.steps,
                           seed=args.seed, workers=args.workers, priors=manifest.priors, resume=args.resume,
                           formula=args.formula,
                           residual=args.residual, discrepancy=args.discrepancy == "on", max_steps=args.max_steps,
                           progress=not args.quiet)
        refreshed = refresh_report(out) if args.resume else None
    print(post)
    for line in adequacy_lines(fit.adequacy):
        print(line)
    for w in post.summary_dict["diagnostics"]["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {out / 'posterior.nc'} and {out / 'summary.json'}" + (f"; refreshed {refreshed}" if refreshed else ""))
    return 0


COMPARE_OUTPUTS = ("compare.json", "compare.md", "compare.html", "figures/elpd.png", "figures/held_out.png")


def compare_models(text) -> list[str]:
    """The classes of --models (comma-separated, each registered); every one when None."""
    from .models import UnknownModelError, get, names
    if text is None:
        return list(names())
    chosen = [m.strip() for m in text.split(",") if m.strip()]
    if not chosen:
        raise BwuqError("--models is empty: name at least one class (bwuq models lists them)")
    for m in chosen:
        try:
            get(m)
        except UnknownModelError as e:
            raise BwuqError(f"--models: {e}") from None
    return chosen


def cmd_compare(args) -> int:
    """Every class of --models identified and sampled (or, --fast, drawn from its Laplace
    approximation) into OUT/<class>/, ranked by PSIS-LOO over tests with held-out
    predictions from rest (bwuq.pipeline.compare); compare.json, compare.md, compare.html."""
    from .outputs import FolderLock
    from .pipeline import compare
    from .reports.comparereport import write
    models = compare_models(args.models)
    if args.steps is not None and args.steps < 1:
        raise BwuqError(f"--steps must be at least 1 (got {args.steps})")
    if args.workers < 1:
        raise BwuqError(f"--workers must be at least 1 (got {args.workers})")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RecordError(out, "exists and is not a folder")
    inputs = manifest_inputs(args.manifest)
    for name in COMPARE_OUTPUTS + tuple(f"{m}/{f}" for m in models for f in (*SAMPLE_OUTPUTS, "chain.h5")):
        check_writable(out / name, inputs, args.force)
    manifest, exp = load_experiment(args.manifest, args.harmonics, args.samples_per_period)
    if exp.M < 2:
        raise RecordError(manifest.path, f"leave-one-test-out needs two tests at least; the records give {exp.M}")
    context = {"manifest": str(Path(manifest.path).resolve()), "isolator": manifest.name}
    with FolderLock(out):
        c = compare(exp, models, out, steps=args.steps, workers=args.workers, fast=args.fast, seed=args.seed,
                    viscous=args.viscous, progress=not args.quiet, context=context, refit=args.refit_folds)
        paths = write(c, out, exp.units, exp.control)
    print(c.text())
    print(f"wrote {paths['compare.json']}, {paths['compare.md']} and {paths['compare.html']}")
    return 0


def _predict_paths(args):
    """Validate SOURCE, --input and --out before anything is computed or written."""
    src, rec, out = Path(args.source), Path(args.input), Path(args.out)
    if args.draws < 1:
        raise BwuqError(f"--draws must be at least 1 (got {args.draws})")
    if out.suffix.lower() != ".csv":
        raise RecordError(out, "--out names the CSV file to write (PRED.csv; the figure goes beside it)")
    if out.is_dir():
        raise RecordError(out, "is a folder: --out names the CSV file to write")
    figure = out.with_suffix(".png")
    inputs = [rec, *(src.glob("*") if src.is_dir() else [src])]
    for p in (out, figure):
        check_writable(p, inputs, args.force)
    return src, rec, out, figure


def cmd_predict(args) -> int:
    """The response along a record from rest, from an identify JSON or a sample folder."""
    from .response.prediction import load_source, predict
    from .data.records import read_record
    from .reports.figures import png_bytes
    from .outputs import write_bytes_atomic as write_bytes
    src_path, rec, out, figure = _predict_paths(args)
    src = load_source(src_path, draws=args.draws, seed=args.seed)
    prescribed = "displacement" if src.control == "displacement" else "force"
    output = "force" if src.control == "displacement" else "displacement"
    header = record_columns(rec)
    if prescribed not in header:
        raise RecordError(rec, f"no '{prescribed}' column: the model was identified under {src.control} control, "
                               f"which prescribes the {prescribed} (a record of the other control mode?)")
    cols = ("time", prescribed) + ((output,) if output in header else ())
    data = read_record(rec, cols)
    t, u = data[0], data[1]
    try:
        pred = predict(src, t, u, measured=data[2] if len(data) > 2 else None, seed=args.seed,
                       zero="rest" if args.offset is None else args.offset)
    except ModelError as e:
        raise RecordError(rec, str(e)) from None
    import matplotlib
    matplotlib.use("Agg")
    pred.to_csv(out)
    write_bytes(figure, png_bytes(pred.plot(title=f"{rec.name} from {src_path.name}")))
    what = "the LM estimate" if src.kind == "identify" else f"{pred.draws} posterior draws"
    print(f"predicted the {output} along {rec} ({t.size} samples, from rest) with {what}"
          + (f"; {pred.failed} draws failed" if pred.failed else ""))
    print(pred.zero_note)
    if pred.measured is not None:
        line = f"NRMSE rms(pred - {output}) / std({output}) = {pred.nrmse():.4f}"
        if pred.lower is not None:
            line += f"; 90 % band holds {100 * pred.coverage():.1f} % of the measured samples"
        print(line)
    print(f"wrote {out} and {figure}")
    return 0


def record_columns(path) -> list[str]:
    """The column names of a record's header line (lowercase); RecordError if unreadable."""
    from .data.records import read_header
    return read_header(path)


# --------------------------------------------------------------------------- report

def cmd_report(args) -> int:
    from .reports.reporting import make_report
    html, md = make_report(args.manifest, args.out, max_draws=args.draws, seed=args.seed)
    print(f"report: {html}\n        {md}")
    return 0


# --------------------------------------------------------------------------- demo

def studies_dir() -> Path | None:
    """The studies/ folder: in the working directory, else beside the package's source tree."""
    for d in (Path.cwd() / "studies", Path(__file__).resolve().parents[2] / "studies"):
        if d.is_dir():
            return d
    return None


def study_list() -> str:
    """'studies:' and one line per study of studies/ (the first line of its docstring)."""
    import ast
    d = studies_dir()
    if d is None:
        return "no studies/ folder here or beside the package"
    rows = []
    for p in sorted(d.glob("*.py")):
        if p.stem.startswith("_"):
            continue
        try:
            doc = ast.get_docstring(ast.parse(p.read_text())) or ""
        except (OSError, SyntaxError):
            doc = ""
        rows.append(f"  {p.stem.replace('_', '-'):<20}{(doc.strip().splitlines() or [''])[0]}")
    return "studies:\n" + "\n".join(rows)


def cmd_study(args) -> int:
    import importlib

    from .runner import StudyError

    d = studies_dir()
    if d is None:
        raise StudyError("no studies/ folder here or beside the package (run from the bwuq repository)")
    module_name = args.name.replace("-", "_")  # bwuq study boucwen-benchmark: boucwen_benchmark.py
    path = d / f"{module_name}.py"
    if not path.exists():
        names = sorted(p.stem.replace("_", "-") for p in d.glob("*.py") if not p.stem.startswith("_"))
        raise StudyError(f"{d}: no study named {args.name!r} (available: {', '.join(names)})")
    if str(d) not in sys.path:
        sys.path.insert(0, str(d))  # the study's replicates are imported by name in the workers
    module = importlib.import_module(module_name)
    return int(module.main(args.args) or 0)


def models_text(describe: dict) -> str:
    """One model class in words: name, equations, parameters (symbol, unit, bounds, prior),
    states, residuals, derived quantities (bwuq models)."""
    d = describe
    rows = [f"{d['name']}: {d['title']}", *(f"    {e}" for e in d["equations"]),
            f"  {'parameter':<10} {'symbol':<7} {'unit':<26} {'bounds':<14} default prior"]
    for p in d["parameters"]:
        lo = "-inf" if p["bounds"][0] is None else f"{p['bounds'][0]:g}"
        hi = "inf" if p["bounds"][1] is None else f"{p['bounds'][1]:g}"
        rows.append(f"  {p['name']:<10} {p['symbol']:<7} {p['unit']:<26} {f'[{lo}, {hi}]':<14} {p['prior']}"
                    f"  ({p['description']})")
    rows.append("  states: " + ", ".join(f"{s['name']} ({s['unit']}, {s['description']})" for s in d["states"]))
    rows.append("  residuals: " + ", ".join(d["residuals"]) + "; controls: " + ", ".join(d.get("controls", []))
                + (f"; kernels: {d['kernels']}" if d.get("kernels") else ""))
    if d["derived"]:
        rows.append("  derived: " + ", ".join(f"{q['name']} ({q['unit']}): {q['description']}" for q in d["derived"]))
    return "\n".join(rows)


def cmd_models(args) -> int:
    import json

    from . import models
    described = [models.get(name).describe() for name in models.names()]
    print(json.dumps(described, indent=2, ensure_ascii=False) if args.json else
          "\n\n".join(models_text(d) for d in described))
    return 0


def resolve_model(args, manifest, stage: str) -> str:
    """The model class of a run: --model, else the manifest's ``model``; a class other than
    Bouc-Wen on a residual it supports (ModelError otherwise, naming them)."""
    from .models import get
    name = getattr(args, "model", None) or manifest.model
    residual = {"pipeline": "output"}.get(getattr(args, "residual", "output"), getattr(args, "residual", "output"))
    try:
        get(name).require(residual)
    except ModelError as e:
        raise ModelError(f"{e} (bwuq {stage} --residual)") from None
    return name


def cmd_demo(args) -> int:
    """Synthetic wire-cable isolator (Table 5, w = A^-1/2 as truth): identify, sample, report."""
    from .models.boucwen import WIRE_CABLE
    from .pipeline import identify
    from .reports.reporting import make_report
    from .response.simulation import DEMO_AMPLITUDES, DEMO_FREQUENCIES, DEMO_UNITS, synthetic_isolator
    out = Path(args.out)
    folder = out / "isolator"
    manifest = synthetic_isolator(folder, WIRE_CABLE, "displacement", DEMO_AMPLITUDES, DEMO_FREQUENCIES,
                                  fs=2048.0, n_periods=8, eps=0.02, noise="additive", seed=args.seed,
                                  name="WR-112 (synthetic, Table 5 truth)", units=DEMO_UNITS)
    print(f"built-in example: {manifest} (20 tests, 5-50 Hz, 2 % force noise, seed {args.seed})")
    t0 = time.perf_counter()
    m, exp = load_experiment(manifest)
    fit = identify(exp, weights="sqrt-amplitude")
    data = identify_json(m, exp, fit, time.perf_counter() - t0)
    data["settings"]["seed"] = args.seed
    print(format_fit(fit, f"{m.name}: identification, weights A^-1/2", truth=WIRE_CABLE.as_dict()))
    write_json(out / "identify-weighted.json", data)
    post_dir = out / "posterior"
    for name in (*SAMPLE_OUTPUTS, "chain.h5"):
        check_writable(post_dir / name, input_files(m))
    # the sampler starts from the fit shown above, so the report's LM is this one
    post = sample_into(post_dir, m, exp, fit, "paper", seed=args.seed, workers=args.workers,
                       max_steps=args.max_steps, progress=not args.quiet)
    print(post)
    for w in post.summary_dict["diagnostics"]["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    html, md = make_report(None, post_dir, seed=args.seed)
    print(f"report: {html}\n        {md}\n\nthe report: {Path(html).resolve()}")
    return 0


# --------------------------------------------------------------------------- parser

def add_model_options(p) -> None:
    """--offset MODE / --no-offset (default auto) and --z0 rest|fit, shared by identify and sample."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--offset", dest="offset", nargs="?", choices=OFFSET_MODES, const="global", default=None,
                   metavar="{" + ",".join(OFFSET_MODES) + "}",
                   help="force offsets: auto (default: the sensor zero measured at rest where a record starts at "
                        "rest, an offset F0_j of its own for a test without; a device whose loops are not centred "
                        "on its zero at rest is named asymmetric), per-test (an F0_j for every test), global (one "
                        "F0 in the model, r = F0 + b x + c xdot + z; bare --offset), none")
    g.add_argument("--no-offset", dest="offset", action="store_const", const="none", help="no force offset (none)")
    p.add_argument("--fix", type=_fix, action="append", metavar="NAME=VALUE",
                   help="hold a parameter at a value in LM and the posterior, e.g. --fix n=1 (repeatable)")
    p.add_argument("--free", action="append", metavar="NAME[,NAME]",
                   help="fit a parameter the class holds by default too (the asymmetric class's beta2, beta3, "
                        "beta4, beta6: 0 unless freed)")
    from .models import names
    p.add_argument("--model", choices=names(), default=None,
                   help="the model class (bwuq models lists them; default: the manifest's, else boucwen)")
    p.add_argument("--z0", choices=Z0, default="rest",
                   help="time-domain residual: z(0) = 0 (rest, default) or a nuisance parameter per test (fit)")


def _finite(text: str) -> float:
    """A finite number, for argparse (its error names the option)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not np.isfinite(v):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return v


class Parser(argparse.ArgumentParser):
    """argparse with the CLI's error style: one line naming the option, exit 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def format_help(self):
        if callable(self.epilog):  # made only when help is asked for (bwuq study --help reads studies/)
            self.epilog = self.epilog()
        return super().format_help()


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="bwuq", description="Bouc-Wen identification of hysteretic isolators "
                                 "from periodic vibration tests.")
    sub = ap.add_subparsers(dest="command", required=True)

    s = sub.add_parser("inspect", help="per test: the periods kept and why, amplitude, offset, noise, SNR")
    s.add_argument("manifest")
    s.add_argument("--out", default=None, help="folder for inspect.json and a figure per record")
    s.add_argument("--harmonics", type=int, default=DEFAULT_HARMONICS)
    s.add_argument("--samples-per-period", type=int, default=DEFAULT_SAMPLES)
    s.add_argument("--force", action="store_true", help="write over files in OUT that are not bwuq outputs")
    s.set_defaults(func=cmd_inspect)
    s = sub.add_parser("simulate", help="write a synthetic isolator folder (manifest + CSV records)")
    s.add_argument("--out", required=True, help="folder to write (with --input: the CSV file)")
    s.add_argument("--input", default=None, help="CSV of an input signal (time and displacement, or time and "
                                                 "force with --control force): write the response from rest")
    s.add_argument("--substeps", type=int, default=8, help="with --input: RK4 steps per sample (default 8)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--preset", choices=PRESETS, default="set1", help="parameter set (default set1)")
    g.add_argument("--params", type=_params, help="NAME=VALUE,... of --model's parameters (the others 0), or "
                                                  "Bouc-Wen's b,alpha,beta,gamma,n[,c]")
    from .models import names
    s.add_argument("--model", choices=names(), default=None,
                   help="the model class to simulate (bwuq models lists them; default boucwen; another "
                        "class without --params: its example device)")
    s.add_argument("--control", choices=CONTROLS, default="displacement")
    s.add_argument("--amplitudes", type=_floats, default=[2.0, 4.0, 6.0], help="input amplitudes (default 2,4,6)")
    s.add_argument("--frequencies", type=_floats, default=None, help="Hz (default 1/(2 pi): omega = 1)")
    s.add_argument("--mass", type=float, default=0.0)
    s.add_argument("--periods", type=int, default=8)
    s.add_argument("--samples-per-period", type=float, default=256.0)
    s.add_argument("--fs", type=float, default=None, help="sampling rate in Hz (overrides --samples-per-period)")
    s.add_argument("--noise", choices=NOISE_MODELS, default="additive",
                   help="eqs. 19-20 (additive) or 21-22 (multiplicative)")
    s.add_argument("--eps", type=float, default=0.0, help="noise level (default 0)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--name", default="synthetic")
    s.add_argument("--no-frequency", action="store_true", help="omit frequencies from the manifest")
    g = s.add_argument_group("rig records", "raw records as a rig writes them (response from rest; all off by default)")
    g.add_argument("--rest", type=float, default=0.0, help="seconds at rest before the test")
    g.add_argument("--ramp-periods", type=float, default=0.0, help="periods of amplitude ramp in and out")
    g.add_argument("--drift", type=float, default=0.0, help="displacement mean drift over the record, x amplitude")
    g.add_argument("--force-offset", type=float, default=0.0, help="force offset (force units)")
    g.add_argument("--ringing", type=float, default=0.0, help="load-cell ringing at reversals, x force amplitude")
    s.add_argument("--force", action="store_true", help="overwrite an existing isolator folder")
    s.set_defaults(func=cmd_simulate)

    i = sub.add_parser("identify", help="identify the Bouc-Wen parameters from an isolator manifest")
    i.add_argument("manifest", help="isolator.toml (or its folder)")
    i.add_argument("--json", help="write the results to this JSON file")
    i.add_argument("--residual", choices=RESIDUALS, default="pipeline",
                   help="pipeline (default): equation residual from the starts, then output refinement; time: "
                        "the response from rest along the whole records (no periodicity needed)")
    i.add_argument("--weights", choices=WEIGHTS, default="unit")
    i.add_argument("--harmonics", type=int, default=DEFAULT_HARMONICS, help=f"N (default {DEFAULT_HARMONICS})")
    i.add_argument("--samples-per-period", type=int, default=DEFAULT_SAMPLES,
                   help=f"L, resampling of each period (default {DEFAULT_SAMPLES})")
    i.add_argument("--formula", type=_formula, default=1, metavar="{1,2,normalised}",
                   help="1: eq. 3; 2: eqs. 24-25; normalised: z_m, sigma (friction-like devices)")
    i.add_argument("--constraint", choices=CONSTRAINTS,
                   default="none")
    i.add_argument("--viscous", action="store_true", help="identify a viscous term c too")
    add_model_options(i)
    i.add_argument("--start", choices=STARTS, default="paper",
                   help="paper: the paper's four guesses scaled to the data; linear: one start from a linear "
                        "fit m x'' + c x' + k x = F (multisine tests with mass; use with --residual output)")
    i.add_argument("--force", action="store_true", help="write --json over a file that is not a bwuq output")
    i.set_defaults(func=cmd_identify)

    sp = sub.add_parser("sample", help="sample the posterior with emcee (after the LM estimate)")
    sp.add_argument("manifest", help="isolator.toml (or its folder)")
    sp.add_argument("--out", required=True, help="output folder (posterior.nc, summary.json, chain.h5)")
    sp.add_argument("--residual", choices=SAMPLED_RESIDUALS, default="output")
    sp.add_argument("--formula", type=_sample_formula, default="auto", metavar="{auto,1,2,normalised}",
                    help="sampled coordinates: auto (default: normalised where the LM optimum is a softening "
                         "loop and the class has that form, else 1), 1 (eq. 3), 2 (eqs. 24-25), normalised "
                         "(z_m, sigma)")
    sp.add_argument("--viscous", action="store_true")
    add_model_options(sp)
    sp.add_argument("--discrepancy", choices=("on", "off"), default="on",
                    help="sample a relative model discrepancy delta beside the noise (default on)")
    sp.add_argument("--start", choices=STARTS, default="paper", help="the LM starts, as for identify")
    sp.add_argument("--harmonics", type=int, default=DEFAULT_HARMONICS)
    sp.add_argument("--samples-per-period", type=int, default=DEFAULT_SAMPLES)
    sp.add_argument("--walkers", type=int, default=None,
                    help="emcee walkers (default 32, or twice the sampled coordinates plus 2 when more)")
    sp.add_argument("--steps", type=int, default=None, help="fixed length (default: until 50 autocorrelation times)")
    sp.add_argument("--max-steps", type=int, default=20000)
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--workers", type=int, default=None,
                    help="processes evaluating the walkers (default: the cores available, one per 4 walkers at most)")
    sp.add_argument("--resume", action="store_true", help="continue the chain stored in OUT/chain.h5")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.add_argument("--force", action="store_true", help="write over files in OUT that are not bwuq outputs")
    sp.set_defaults(func=cmd_sample)

    sp_ = sub.add_parser("study", help="run a study of studies/ (replicates in parallel, resumable)",
                         description="bwuq study NAME [--replicates R] [--seed S] [--out DIR] [--scheduler ADDRESS] "
                                     "...: the options are the study's own (bwuq study NAME --help).",
                         epilog=study_list, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp_.add_argument("name")
    sp_.add_argument("args", nargs=argparse.REMAINDER)
    sp_.set_defaults(func=cmd_study)

    rp = sub.add_parser("report", help="write report.html and report.md from a sample folder")
    rp.add_argument("manifest", nargs="?", default=None,
                    help="isolator.toml (or its folder); default: the one the run used (its summary.json)")
    rp.add_argument("--out", required=True, help="the folder `bwuq sample` wrote")
    rp.add_argument("--draws", type=int, default=200, help="posterior draws for the predictive figures")
    rp.add_argument("--seed", type=int, default=0, help="seed of the draw subset")
    rp.set_defaults(func=cmd_report)

    pr = sub.add_parser("predict", help="predict the response to another record (from rest), with a 90 %% band "
                                        "from a posterior")
    pr.add_argument("source", help="an identify JSON (bwuq identify --json) or a bwuq sample folder")
    pr.add_argument("--input", required=True, help="CSV record: time and the prescribed signal (and the measured "
                                                    "output, to score the prediction)")
    pr.add_argument("--out", required=True, help="PRED.csv to write (the figure goes to PRED.png)")
    pr.add_argument("--draws", type=int, default=200, help="posterior draws (default 200)")
    pr.add_argument("--seed", type=int, default=0, help="seed of the draw subset and the band's noise")
    pr.add_argument("--offset", type=_finite, default=None, metavar="VALUE",
                    help="the record's force sensor zero, subtracted from its force (default: measured over the "
                         "record's leading rest when it starts at rest, else none; 0 applies none)")
    pr.add_argument("--force", action="store_true", help="write over files that are not bwuq outputs")
    pr.set_defaults(func=cmd_predict)

    cp = sub.add_parser("compare", help="rank the model classes by held-out prediction (PSIS-LOO over tests)")
    cp.add_argument("manifest", help="isolator.toml (or its folder)")
    cp.add_argument("--out", required=True, help="output folder: compare.{json,md,html} and a sample folder per class")
    cp.add_argument("--models", default=None, help="comma-separated classes (default: every registered one)")
    cp.add_argument("--steps", type=int, default=None, help="chain length (default: until 50 autocorrelation times)")
    cp.add_argument("--workers", type=int, default=1,
                    help="processes evaluating the walkers "
                         "(--fast: shared by the classes' fits, folds and predictions)")
    cp.add_argument("--fast", action="store_true",
                    help="the Laplace approximation at each posterior's mode instead of the chains (approximate)")
    cp.add_argument("--refit-folds", action="store_true",
                    help="--fast: refit each held-out fold by LM on the other tests (default: Newton steps from the "
                         "full posterior's Laplace approximation)")
    cp.add_argument("--viscous", action="store_true", help="a viscous term c in every class that has one")
    cp.add_argument("--harmonics", type=int, default=DEFAULT_HARMONICS)
    cp.add_argument("--samples-per-period", type=int, default=DEFAULT_SAMPLES)
    cp.add_argument("--seed", type=int, default=0)
    cp.add_argument("--quiet", action="store_true", help="no progress bars")
    cp.add_argument("--force", action="store_true", help="write over files in OUT that are not bwuq outputs")
    cp.set_defaults(func=cmd_compare)

    m = sub.add_parser("models", help="the registered model classes: parameters (symbols, units), states, residuals")
    m.add_argument("--json", action="store_true", help="as JSON")
    m.set_defaults(func=cmd_models)
    d = sub.add_parser("demo", help="the main job on the built-in synthetic wire-cable isolator")
    d.add_argument("--out", default="demo-output")
    d.add_argument("--seed", type=int, default=2024)
    d.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    d.add_argument("--max-steps", type=int, default=10000)
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_demo)
    return ap


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {message}", file=sys.stderr)


def main(argv=None) -> int:
    import warnings

    from .errors import RecordWarning
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", RecordWarning)
            warnings.simplefilter("ignore", RuntimeWarning)  # numpy's overflow notes: the errors say what failed
            warnings.showwarning = _show_warning  # one line each, as the errors
            return args.func(args)
    except (BwuqError, OSError) as e:
        msg = str(e) if not isinstance(e, OSError) or not e.filename else f"{e.filename}: {e.strerror}"
        print(f"bwuq {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"bwuq {args.command}: error: out of memory (fewer --harmonics or --samples-per-period, or shorter "
              "records)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bwuq: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
