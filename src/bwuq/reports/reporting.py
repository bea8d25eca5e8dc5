"""The report of a ``bwuq sample`` run: one self-contained HTML file and Markdown.

:func:`make_report` reads ``posterior.nc``, ``summary.json`` and ``identify.json`` from the
sample folder, reloads the experiment from its manifest and writes ``figures/*.png``,
``report.html``, ``report.md`` and ``report.json`` (what the report was made with, so that
a resumed chain refreshes it: :func:`refresh_report`). The answer comes first (the
parameters with 90 % HDI, the engineering quantities), then the model's adequacy, then the
figures, the data and the settings. The numerics are in :mod:`bwuq.reports.reportstats`, the
figures in :mod:`bwuq.reports.figures`, the documents in :mod:`bwuq.reports.render`.
"""

from __future__ import annotations

import json
import math
import shlex
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..errors import RecordError, RecordWarning
from ..models.boucwen import FORMULA_NAMES, symbol
from ..models import DEFAULT, get as get_model
from ..inference.stats import SUPERCHAINS

__all__ = ["FIGURES", "make_report", "report_folder", "refresh_report", "read_sample_folder", "check_fingerprint"]

FIGURES = (
    ("loops.png", "Every test's measured loop (its raw samples over the periods kept) over the posterior median and "
                  "the 90 % band of the draws' steady states at that test's measured input."),
    ("loop_deviation.png", "Each raw sample's deviation from the posterior median over the period: the model's 90 % "
                           "band (shaded) and that band widened by the measured noise (dashed). The title gives the "
                           "share of samples inside the dashed band (about 90 % for a model that fits)."),
    ("residual_harmonics.png", "The LM residual's output harmonics per test: amplitude, and chi-square per degree "
                               "of freedom under the measured noise (1 at the noise level); circled, the harmonics "
                               "beyond the noise (F test at 1 %, Bonferroni over every test and harmonic)."),
    ("engineering.png", "Effective stiffness and equivalent damping against amplitude: posterior median and 90 % "
                        "band of the model's steady loops at pure sine inputs; the tests' values measured from their "
                        "raw samples marked."),
    ("first_harmonic.png", "First-harmonic components of the output relative to the displacement phase (in-phase a1, "
                           "quadrature b1) against amplitude: measured, and the posterior median with its 90 % band."),
    ("corner.png", "Posterior of the sampled coordinates (titles: median and 90 % interval); LM estimate and (when "
                   "known) the truth marked."),
    ("beta_gamma.png", "Joint posterior of β and γ with 50 % and 90 % highest-density regions and its ridge."),
    ("n_sensitivity.png", "Left: posterior marginal of n. Right: output objective g(n) relative to its minimum with "
                          "the other parameters at the LM estimate, formula 1 (β, γ fixed) and formula 2 (β₁, γ₁ "
                          "fixed)."),
    ("diagnostics.png", "Traces of the log-posterior and of one parameter (n for Bouc-Wen, else the model's first) "
                        "for every walker (after the discarded start)."),
)
MISSING = "missing: run `bwuq sample MANIFEST --out DIR` first"
REPORT_FILES = ("report.html", "report.md", "report.json")


# --------------------------------------------------------------------------- formatting

def _g(v, fmt=".4g") -> str:
    if v is None:
        return "-"
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(v):
        return "inf" if v == math.inf else ("-inf" if v == -math.inf else "-")
    return format(v, fmt)


def _interval(v, lo, hi) -> tuple[str, str]:
    """(value, "[lo, hi]") to the decimals that show two significant digits of the interval's
    width (at least 3 significant digits of the value); 3 significant digits for an interval
    as wide as the value itself or outside 1e-4..1e6."""
    try:
        v, lo, hi = float(v), float(lo), float(hi)
    except (TypeError, ValueError):
        return _g(v), "-"
    w, a = abs(hi - lo), max(abs(v), abs(lo), abs(hi))
    if not (math.isfinite(w) and math.isfinite(a)) or a == 0 or not 1e-4 <= a < 1e6 or w > 0.5 * a:
        return _g(v, ".3g"), f"[{_g(lo, '.3g')}, {_g(hi, '.3g')}]"
    dec = max(0, 2 - math.floor(math.log10(a))) if w == 0 else max(0, 1 - math.floor(math.log10(w)))
    dec = min(max(dec, 2 - math.floor(math.log10(a))), 10)
    f = f".{max(dec, 0)}f"
    return format(v, f), f"[{format(lo, f)}, {format(hi, f)}]"


def _digits_of(text: str) -> str:
    """The format spec that writes a number with the decimals of ``text``."""
    return f".{len(text.split('.')[1]) if '.' in text else 0}f"


def _label(units, quantity, name=None) -> str:
    return units.label(quantity, name)


def _unit(units, quantity) -> str:
    name = "force" if quantity.startswith("z0[") else quantity  # z(0) of a test: a force, as z
    try:
        u = units.unit(name)
    except KeyError:  # a coordinate units.DIMENSIONS does not list
        return "-"
    return "units not given" if u is None else (u or "dimensionless")


# --------------------------------------------------------------------------- the report's facts

def _units(exp, st: dict):
    """The manifest's units, else those the run recorded (a folder reported without its manifest)."""
    from ..data.units import Units
    return exp.units if exp.units is not None and exp.units.given else Units.from_table(st.get("units") or {})


def _draws(dt, max_draws: int, seed: int, spec):
    """(flat {name: all draws}, the parameter rows P (D, the model's parameters) of a seeded
    subset, its indices)."""
    from .reportstats import select_draws
    post = dt["posterior"].to_dataset()
    flat = {k: np.asarray(post[k]).reshape(-1) for k in post.data_vars}
    n_total = flat[spec.traced].size
    idx = select_draws(n_total, max_draws, seed)
    P = np.column_stack([flat[k][idx] if k in flat else np.zeros(idx.size) for k in spec.parameter_names])
    return flat, P, idx


def _test_rows(P, flat, idx, j, spec):
    """The parameter rows of test j: its own force offset F0_j added where it has one."""
    if f"F0[{j}]" not in flat:
        return P
    Pj = P.copy()
    Pj[:, spec.offset_index] += flat[f"F0[{j}]"][idx]
    return Pj


def _facts(manifest, exp, out_dir, summary, ident, dt, max_draws, seed) -> SimpleNamespace:
    """Everything the report's blocks and figures read, computed once."""
    from ..response.engineering import steady_loops
    from .reportstats import loop_panel, misfit_verdict, residual_harmonics
    st = summary["settings"]
    spec = get_model(summary.get("model") or st.get("model"))
    flat, P, idx = _draws(dt, max_draws, seed, spec)
    lm = {k: float(ident["parameters"].get(k, 0.0)) for k in spec.parameter_names}
    files = [Path(f).name for f in exp.files] if exp.files else [f"test {j + 1}" for j in range(exp.M)]
    loops = [steady_loops(_test_rows(P, flat, idx, j, spec), exp, j, exp.L, int(st.get("substeps") or 2), spec.name,
                          st.get("schedule")) for j in range(exp.M)]
    panels = ([loop_panel(exp, j, *(loops[j] if exp.control == "displacement" else loops[j][::-1]))
               for j in range(exp.M)] if exp.records else [])
    rh = residual_harmonics(exp, _lm_residual(exp, spec, lm, ident))
    verdict, flagged = misfit_verdict(rh, files)
    return SimpleNamespace(
        manifest=manifest, exp=exp, out_dir=Path(out_dir), summary=summary, ident=ident, dt=dt, st=st, spec=spec,
        max_draws=max_draws, seed=seed, flat=flat, P=P, lm=lm, truth=_truth(manifest, spec), files=files,
        units=_units(exp, st), loops=loops, panels=panels, rh=rh, verdict=verdict, flagged=dict(flagged),
        names=list(summary["correlation"]["names"]), freq=exp.omega / (2 * np.pi),
        ridge=spec.report.ridge(flat) if spec.report is not None else None,
        rate_free=exp.mass == 0 and not st.get("viscous"))


def _lm_residual(exp, spec, lm, ident):
    """The output residual at the LM estimate, its per-test offsets included (unweighted;
    the adequacy section's)."""
    from ..inference.evaluators import make_residual
    from ..inference.fitting import fitted_offsets
    s = int(ident.get("settings", {}).get("substeps", 2))
    offs = fitted_offsets(ident.get("settings", {}))
    res = make_residual(exp, "output", "unit", s, offsets=tuple(offs), model=spec.name)
    return res(np.r_[spec.params(**lm).to_array(), list(offs.values())])


# --------------------------------------------------------------------------- figures

def _images(f) -> dict[str, bytes]:
    from . import figures as fg
    from .reportstats import first_harmonic
    from ..data.signals import harmonics
    exp, U = f.exp, f.units
    xl, Fl = _label(U, "displacement"), _label(U, "force", "restoring force r" if exp.mass == 0 else "force F")
    out_l = Fl if exp.control == "displacement" else xl
    titles = [f"{f.files[j]}: A = {exp.amplitude[j]:.3g}, f = {f.freq[j]:.3g} Hz" for j in range(exp.M)]
    img = {}
    if f.panels:
        img["loops.png"] = fg.png_bytes(fg.fig_loop_grid(f.panels, titles, exp.control, xl, Fl))
        img["loop_deviation.png"] = fg.png_bytes(fg.fig_loop_deviation(f.panels, titles, f"deviation, {out_l}"))
    out_unit = _unit(U, "force" if exp.control == "displacement" else "displacement")
    img["residual_harmonics.png"] = fg.png_bytes(fg.fig_residual_harmonics(f.rh, f.files, out_unit))
    img["engineering.png"] = fg.png_bytes(_fig_engineering(f, xl))
    X = np.stack([lp[0] for lp in f.loops], axis=1)  # (D, M, L)
    F = np.stack([lp[1] for lp in f.loops], axis=1)
    a_sim, b_sim = first_harmonic(harmonics(X, 1), harmonics(F, 1))
    a_meas, b_meas = first_harmonic(exp.x, exp.F)
    img["first_harmonic.png"] = fg.png_bytes(fg.fig_first_harmonic(exp.amplitude, f.freq, a_meas, b_meas, a_sim, b_sim,
                                                                   out_l, _label(U, "displacement", "displacement amplitude"),
                                                                   rate_independent=f.rate_free))
    samples = np.column_stack([f.flat[k] for k in f.names])
    labels = [_sym(f, k) for k in f.names]
    img["corner.png"] = fg.png_bytes(fg.fig_corner(samples, f.names, _coordinates(f, f.lm), _coordinates(f, f.truth)
                                                   if f.truth else None, labels))
    if f.spec.report is not None:  # the class's own figures (Bouc-Wen's beta-gamma ridge and n)
        img.update(f.spec.report.images(f))
    post = f.dt["posterior"].to_dataset()
    lp = np.asarray(f.dt["sample_stats"].to_dataset()["lp"])
    cd = f.dt["constant_data"]
    discard = int(np.asarray(cd["discard"]))
    stride = int(np.asarray(cd["thin"])) if "thin" in cd else 1  # posteriors from before the thinning: every step
    k = f.spec.traced
    img["diagnostics.png"] = fg.png_bytes(fg.fig_diagnostics(lp, np.asarray(post[k]), discard, stride=stride,
                                                             ylabel=_label(U, f.spec.dimension(k), _sym(f, k))))
    return img


def _sym(f, k) -> str:
    """The symbol of a parameter as the run's model class names it (Bouc-Wen's table otherwise)."""
    return symbol(k) if f.spec.name == DEFAULT else f.spec.symbol(k)


def _coordinates(f, values: dict) -> np.ndarray:
    """The sampled coordinates ``f.names`` of parameter values (a class's own coordinates
    derived, as Bouc-Wen's formula 2 and normalised ones; the others are its parameters)."""
    if f.spec.forms is not None:
        return f.spec.forms.to_slots(values, f.names)
    return np.array([float(values.get(k, 0.0)) for k in f.names])


def _fig_engineering(f, x_label):
    """K_eff and xi_eq curves over the tested amplitudes at each tested frequency (one curve
    when the model is rate-independent), the measured points from summary.json."""
    from ..response.engineering import amplitude_curves
    from .figures import fig_engineering
    exp = f.exp
    eng = f.summary.get("engineering") or {}
    rate_free = f.rate_free
    groups = np.unique(np.round(f.freq, 9))
    A = np.linspace(0.5 * exp.amplitude.min(), 1.1 * exp.amplitude.max(), 12)
    P = f.P[: min(len(f.P), 60)]
    curves = []
    for fr in (groups[:1] if rate_free else groups[:4]):
        c = amplitude_curves(P, exp.control, exp.mass, A if exp.control == "displacement" else
                             np.linspace(0.5, 1.1, 12) * exp.force_amplitude.max(), float(fr), L=128,
                             substeps=2 * int(f.st.get("substeps") or 2), model=f.spec.name)  # L = 128: twice the steps per sample
        label = "every frequency (rate-independent)" if rate_free else f"{fr:.3g} Hz"
        amp = A if exp.control == "displacement" else np.nanmedian(c["amplitude"], axis=0)
        curves.append((label, amp, c["K_eff"], c["xi_eq"]))
    meas = []
    for fr in groups:
        rows = [r for r, fq in zip(eng.get("tests", []), f.freq) if np.isclose(round(fq, 9), fr)]
        if rows:
            meas.append((f"{fr:.3g} Hz", [r["amplitude"] for r in rows], [r["K_eff"]["measured"] for r in rows],
                         [r["xi_eq"]["measured"] for r in rows]))
    return fig_engineering(curves, meas, _label(f.units, "displacement", "displacement amplitude"),
                           _label(f.units, "K_eff", "effective stiffness K_eff"))


# --------------------------------------------------------------------------- blocks

def _answer(f) -> list:
    """The parameters with their 90 % HDI beside the LM estimate, and how the two relate."""
    S, ident, U = f.summary, f.ident, f.units
    se_noise = ident.get("standard_errors_noise") or {}
    head = ["parameter", "unit", "posterior median", "90 % HDI", "posterior sd", "LM estimate",
            "LM s.e. (measured noise)"] + (["truth"] if f.truth else [])
    rows = []
    params = dict(S["parameters"])
    derived = S.get("derived", {})
    params.update(derived)
    lm_derived = {k: float(v[0]) for k, v in f.spec.derived_values([[f.lm[n] for n in f.spec.parameter_names]]).items()}
    for k, v in params.items():
        med, hdi = _interval(v["median"], *v["hdi_90"])
        lm_v = lm_derived[k] if k in derived else ident["parameters"].get(k)
        row = [_sym(f, k) + (" (fixed)" if k in (f.st.get("fixed") or {}) else ""), _unit(U, f.spec.dimension(k)),
               med, hdi, _g(v["sd"], ".3g"), (_g(lm_v, _digits_of(med)) if "e" not in med else _g(lm_v, ".3g")), _g(se_noise.get(k), ".3g")]
        if f.truth:
            tv = _truth_value(f, k)
            row.append(_g(tv, ".6g"))
        rows.append(row)
    weights = ident.get("settings", {}).get("weights", "unit")
    text = (f"LM: {_WEIGHTS.get(weights, weights)}. Its standard errors under the measured noise use the posterior's "
            f"noise model (each test's measured noise, and the model discrepancy beyond it), so they are comparable "
            f"with the posterior sd; they agree where the posterior is near Gaussian, and differ where the likelihood "
            f"is curved{' (n, the β–γ ridge)' if 'beta_gamma' in f.spec.figures else ''} or a prior bounds it. The "
            f"least-squares standard errors of the weighted fit "
            f"(noise from its own residual) are in the LM section below.")
    return [("table", head, rows, "parameters"), ("p", text)]


_WEIGHTS = {"unit": "unit weights (every test counts by its force in absolute terms)",
            "sqrt-amplitude": "weights A^-1/2 (each test by the inverse square root of its amplitude)",
            "amplitude": "weights A^-1 (each test by the inverse of its amplitude)"}


def _truth_value(f, k):
    """The true value of coordinate ``k`` ({name: value} of the manifest's [truth]), derived
    where it is one of the class's own coordinates (Bouc-Wen's formula 2 and normalised)."""
    if f.spec.forms is not None and k in f.spec.forms.OWN:
        return float(f.spec.forms.to_slots(f.truth, [k])[0])
    return f.truth.get(k)


def _engineering(f) -> list:
    from ..response.engineering import QUANTITIES
    eng = f.summary.get("engineering")
    if not eng:
        return [("p", "Engineering quantities: not in summary.json (sampled by an older bwuq): sample again.")]
    U = f.units
    head = ["test", _label(U, "displacement", "amplitude"), "frequency (Hz)"]
    for q in QUANTITIES:
        head += [f"{symbol(q)}: median [90 % HDI] ({_unit(U, q)})", "measured"]
    rows = []
    for r in eng["tests"]:
        row = [Path(r["file"]).name, _g(r["amplitude"], ".3g"), _g(r["frequency"], ".3g")]
        for q in QUANTITIES:
            v = r[q]
            med, hdi = _interval(v["median"], *v["hdi_90"])
            lo, hi = v.get("predictive_90") or (math.nan, math.nan)
            inside = "" if v["measured"] is None else (" ✓" if lo <= v["measured"] <= hi else " ✗")
            spec = _digits_of(med) if "e" not in med else ".3g"  # the measured value as the median is written
            row += [f"{med} {hdi}", _g(v["measured"], spec) + inside]
        rows.append(row)
    text = ("Per test, from the posterior's steady-state loops at that test's measured input; beside each, the value "
            "measured from the record's own raw samples over the periods kept (the mean over periods). K_eff = "
            "(F+ - F-)/(d+ - d-) at the extreme displacements, EDC the loop area, ξ_eq = EDC/(2π K_eff d²), Qd half "
            "the force gap at mid displacement, Kd the branches' slope over their outer travel (EN 15129, AASHTO). "
            "✓: the measured value lies in the posterior predictive 90 % band of a measurement (noise included; "
            "in summary.json), ✗: outside it.")
    return [("h2", "Engineering quantities"), ("p", text), ("table", head, rows, "engineering")]


def _adequacy(f) -> list:
    a = f.summary.get("lack_of_fit") or f.ident.get("lack_of_fit") or {}
    out = [("h2", "Model adequacy")]
    if a.get("p_value") is not None:
        from ..inference.adequacy import MISFIT_DEFINITION, REJECT_P, misfit_words
        words = misfit_words(a)
        out.append(("p", f"At the LM estimate, under the measured noise: {words[0].upper() + words[1:]}, over "
                         f"{_g(a.get('dof'), '.0f')} degrees of freedom (the misfit against the noise: "
                         f"{MISFIT_DEFINITION}). "
                         "Each test's F test compares its residual, the directions the fitted parameters move it "
                         "along removed, with its own measured noise (itself estimated, from the periods or from the "
                         "harmonics above N); the p-value combines them (Stouffer, weighted by the root of each "
                         f"test's degrees of freedom); the model is rejected below p = {REJECT_P:g}."))
    out.append(("warn" if f.flagged else "p", "Verdict: " + f.verdict))
    if a.get("rejected"):
        disc = "delta" in f.flat
        out.append(("p", "The model does not fit the records down to their noise: " +
                    ("the posterior's discrepancy term δ (an r.m.s. misfit relative to the output amplitude) widens "
                     "the intervals to cover it." if disc else
                     "sampled without the discrepancy term, the intervals are too narrow.")))
    tests = a.get("tests") or [{}] * f.exp.M
    nrmse = (a.get("harmonic_nrmse") or {}).get("tests")
    head = ["test", "misfit above noise", "chi2/dof", "p", "NRMSE harmonics 1-7", "raw samples inside the band",
            "misfit at harmonics"]
    rows = []
    for j in range(f.exp.M):
        t = tests[j] if j < len(tests) else {}
        above = t.get("misfit_above_noise")
        rows.append([f.files[j], "-" if above is None else f"{100 * above:+.0f} %", _g(t.get("chi2_per_dof"), ".3g"),
                     _g(t.get("p_value"), ".2g"),
                     _g(nrmse[j], ".3f") if nrmse and j < len(nrmse) else "-",
                     f"{100 * f.panels[j]['inside']:.0f} %" if f.panels else "-",
                     ", ".join(map(str, f.flagged.get(f.files[j], []))) or "-"])
    out.append(("table", head, rows, "adequacy"))
    for name in ("residual_harmonics.png", "loops.png", "loop_deviation.png"):
        if f.panels or name == "residual_harmonics.png":
            out.append(("figure", name, dict(FIGURES)[name]))
    return out


def _figures(f) -> list:
    out = [("h2", "Figures")]
    if f.spec.report is not None:
        out += f.spec.report.paragraphs(f)
    own = [name for name, hook in (f.spec.report.FIGURES if f.spec.report is not None else ())
           if hook in f.spec.figures]  # the class's own figures (Bouc-Wen's beta-gamma ridge and n)
    for name in ("engineering.png", "first_harmonic.png", "corner.png", *own, "diagnostics.png"):
        out.append(("figure", name, dict(FIGURES)[name]))
    return out


def _data(f) -> tuple[list, dict]:
    """The conditioning table and, collapsed, bwuq inspect's figure of every record."""
    from .figures import fig_record, png_bytes
    exp, U = f.exp, f.units
    cdat = f.dt["constant_data"].to_dataset()
    var, n_per = exp.output()[1], exp.n_periods
    known = np.asarray(cdat["known_noise"]) if "known_noise" in cdat else (n_per >= 2).astype(int)
    sel = list(exp.selection) or [{} for _ in range(exp.M)]
    rows = []
    for j in range(exp.M):
        noise = _g(math.sqrt(float(np.mean(var[j]))), ".3g") if n_per[j] >= 2 else "sampled"
        c = sel[j]
        dropped = ", ".join(f"{k} {r}" for r, k in c.get("dropped_by_reason", {}).items() if k) or "-"
        trend = _g(c.get("trend_range"), ".3g") if c.get("detrended") else "-"
        rows.append([f.files[j], _g(f.freq[j], ".4g"), _g(exp.amplitude[j], ".4g"),
                     f"{int(n_per[j])}/{c.get('periods_total', '?')}", dropped, trend, _zero_text(c), noise,
                     "records" if known[j] else "sampled"])
    out_name = "force" if exp.control == "displacement" else "displacement"
    head = ["test", "frequency (Hz)", _label(U, "displacement", "amplitude"), "periods kept", "dropped",
            _label(U, "displacement", "trend removed"), _label(U, "force", "sensor zero at rest"),
            _label(U, out_name, "noise (harmonics)"), "likelihood scale"]
    blocks = [("h2", "Data"),
              ("p", f"Conditioning (bwuq inspect): whole periods kept of those in the record, the others dropped by "
                    f"reason, the range of the displacement trend removed, and the sensor zero: the mean force over "
                    f"the record's leading rest ± its standard error, subtracted ('-': no rest). Noise: the square "
                    f"root of the mean "
                    f"variance of the period-averaged {out_name} harmonics ('sampled' when a test has fewer than 2 "
                    f"periods and its scale is a sampled coordinate)."),
              ("table", head, rows, "data")]
    images, figs = {}, []
    if exp.records and all(c.get("deviation") for c in sel):
        for j in range(exp.M):
            name = f"record_{j + 1:02d}.png"
            td = SimpleNamespace(**{**sel[j], "dropped": tuple(tuple(d) for d in sel[j]["dropped"])})
            t, x, F = exp.records[j]
            images[name] = png_bytes(fig_record(t, x, F, td, f.files[j], _label(U, "displacement"),
                                                _label(U, "force"), _label(U, "time")), dpi=60)
            figs.append(("figure", name, f"{f.files[j]}: the record, its periods kept (green) or dropped by reason."))
        blocks.append(("details", f"The {exp.M} records, period by period", figs))
    return blocks, images


def _zero_text(selection: dict) -> str:
    """A test's sensor zero measured at rest, 'value ± se', or '-' without a rest segment."""
    rest = (selection.get("sensor_zero") or {}).get("at_rest")
    return f"{_g(rest['force'])} ± {_g(rest['se'], '.2g')}" if rest else "-"


def _offsets(f) -> list:
    """What was done about the force offsets and why (bwuq.data.offsets), each test's, and the
    posterior of each per-test offset F0_j (a nuisance: predictions do not carry it)."""
    off = f.st.get("offsets") or {}
    if not off:
        return []
    out = [("h2", "Force offsets"), ("p", f"{off.get('reason', '').capitalize()}.")]
    for w in off.get("warnings") or []:
        out.append(("p", w))
    post = f.summary.get("offsets") or {}
    rows = []
    for j, t in enumerate(off.get("tests") or []):
        q = post.get(f"F0[{j}]")
        lo, hi = (q["hdi_90"] if q else (None, None))
        rows.append([t.get("file"), t.get("how"), _g(t.get("zero")), _g(q["median"]) if q else "-",
                     f"{_g(lo)} to {_g(hi)}" if q else "-"])
    out.append(("table", ["test", "force zero", _label(f.units, "force", "zero at rest"),
                          _label(f.units, "force", "F0_j, median"), "F0_j, 90 % HDI"], rows))
    return out


def _lm(f) -> list:
    ident = f.ident
    pn = [k for k in f.spec.parameter_names if k in ident["parameters"]]
    rows = []
    for s in ident.get("starts", []):
        par = s.get("parameters")
        rows.append([s.get("stage"), s.get("index")] + [(_g(par.get(k)) if par else "-") for k in pn]
                    + [_g(s.get("cost"), ".4g"), s.get("status")])
    se, sen = ident.get("standard_errors", {}), ident.get("standard_errors_noise") or {}
    est = [[_sym(f, k), _unit(f.units, f.spec.dimension(k)), _g(ident["parameters"][k], ".6g"), _g(se.get(k), ".3g"),
            _g(sen.get(k), ".3g")] for k in pn]
    weights = ident.get("settings", {}).get("weights", "unit")
    return [("details", "Levenberg-Marquardt estimate and every start", [
        ("p", f"{_WEIGHTS.get(weights, weights).capitalize()}; cost {_g(ident.get('cost'), '.6g')}, converged "
              f"{ident.get('converged')}. Least-squares standard errors: s² (JᵀJ)⁻¹ with s² from the weighted "
              f"residual itself; under the measured noise: the posterior's noise model."),
        ("table", ["parameter", "unit", "estimate", "s.e. (least squares)", "s.e. (measured noise)"], est),
        ("p", "Every start (equation residual from the data-scaled paper starts and the loops' geometry, then the "
              "output residual from the best):"),
        ("table", ["stage", "index"] + [_sym(f, k) for k in pn] + ["cost", "status"], rows)])]


def _sampler(f) -> list:
    d = f.summary["diagnostics"]
    acc = d.get("acceptance_fraction", {})
    rows = [["steps", d.get("steps")], ["walkers", d.get("walkers")], ["discarded steps", d.get("discard")],
            ["acceptance fraction (mean / min)", f"{_g(acc.get('mean'), '.3f')} / {_g(acc.get('min'), '.3f')}"],
            ["steps per autocorrelation time", _g(d.get("steps_per_tau"), ".1f")],
            [f"max R-hat (nested: {SUPERCHAINS} superchains of walkers)", _g(d.get("r_hat_max"), ".4f")],
            ["min ESS bulk / tail", f"{_g(d.get('ess_bulk_min'), '.0f')} / {_g(d.get('ess_tail_min'), '.0f')}"]]
    rows += [[f"R-hat / ESS bulk of {_sym(f, k)}", f"{_g(v['r_hat'], '.4f')} / {_g(v['ess_bulk'], '.0f')}"]
             for k, v in f.summary["parameters"].items()]
    return [("h2", "Sampler diagnostics"), ("table", ["quantity", "value"], rows, "sampler"),
            ("table", ["coordinate", "autocorrelation time (steps)"],
             [[k, _g(v, ".1f")] for k, v in d.get("autocorr_time", {}).items()])]


def _reproduce(f) -> list:
    st = f.st
    return [("h2", "Reproduce"),
            ("p", "Sampling (priors from the manifest's [priors] table, else the data-scaled defaults below):"),
            ("code", _sample_command(st, f.out_dir)),
            ("p", "This report:"),
            ("code", f"bwuq report {shlex.quote(str(f.manifest.path))} --out {shlex.quote(str(f.out_dir))} "
                     f"--draws {int(f.max_draws)} --seed {int(f.seed)}"),
            ("table", ["coordinate", "prior"], [[k, v] for k, v in st.get("priors", {}).items()]),
            ("p", f"Sampler seed {st.get('seed')}; report draw seed {f.seed}."),
            ("details", "All settings (summary.json)", [("code", json.dumps(st, indent=2, sort_keys=True))])]


def _head(f) -> list:
    exp, st = f.exp, f.st
    U = f.units
    units = (", ".join(f"{k} in {v}" for k, v in U.as_dict().items() if v) if U.given
             else "units not given (add a [units] table to the manifest)")
    d = f.summary["diagnostics"]
    form = f"formula {st.get('formula', 1)}" if f.spec.name == DEFAULT else f"the {f.spec.title} model class"
    how = ("Posterior: draws of its Laplace approximation at the mode (a first look, not the chains)"
           if st.get("approximation") == "laplace" else
           f"Posterior of {d.get('steps')} steps x {d.get('walkers')} walkers")
    B = [("h1", f"{f.spec.title} identification: {f.manifest.name}"),
         ("p", f"{exp.M} tests, {exp.control} control, mass {exp.mass:g}; {units}. {how} "
               f"on the {st.get('residual')} residual (N = {exp.N} harmonics, "
               f"{form}{', viscous' if st.get('viscous') else ''}), median and shortest "
               f"90 % interval (HDI)."
               + (" Synthetic data: the truth (generator.json) is shown." if f.truth else ""))]
    return B


def _blocks(f) -> list:
    warns = f.summary.get("diagnostics", {}).get("warnings", [])
    B = _head(f) + _answer(f)
    B += [("warn", w) for w in warns]
    B += _engineering(f) + _adequacy(f) + _figures(f)
    return B


def _write(f, images, blocks) -> tuple[Path, Path]:
    from ..outputs import write_bytes_atomic, write_json
    from .render import render_html, render_md
    for name, data in images.items():
        write_bytes_atomic(f.out_dir / "figures" / name, data)
    title = blocks[0][1]
    html_path, md_path = f.out_dir / "report.html", f.out_dir / "report.md"
    write_bytes_atomic(html_path, render_html(title, blocks, images).encode("utf-8"))
    write_bytes_atomic(md_path, render_md(title, blocks).encode("utf-8"))
    write_json(f.out_dir / "report.json", {"manifest": str(f.manifest.path), "draws": int(f.max_draws),
                                           "seed": int(f.seed), "steps": f.summary["diagnostics"].get("steps"),
                                           "fingerprint": f.summary.get("fingerprint")})
    return html_path, md_path


def _make_report(manifest, exp, out_dir, summary, ident, dt, max_draws, seed):
    import matplotlib
    matplotlib.use("Agg")
    f = _facts(manifest, exp, out_dir, summary, ident, dt, max_draws, seed)
    images = _images(f)
    data_blocks, record_images = _data(f)
    images.update(record_images)
    blocks = _blocks(f) + data_blocks + _offsets(f) + _lm(f) + _sampler(f) + _reproduce(f)
    return _write(f, images, blocks)


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise RecordError(path, MISSING)
    try:
        with open(path) as fh:
            return json.load(fh)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise RecordError(path, f"malformed JSON: {e}") from None


def _truth(manifest, spec) -> dict | None:
    """The true parameters of a simulated set (its generator.json), None for records."""
    path = Path(manifest.path).parent / "generator.json"
    if not path.is_file():
        return None
    try:
        with open(path) as fh:
            info = json.load(fh)
        t = info["truth"]
        return {k: float(t[k]) for k in spec.identified()} | {"c": float(t.get("c", 0.0))}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _sample_command(settings, out_dir) -> str:
    q = shlex.quote
    cmd = ["bwuq", "sample", q(str(settings.get("manifest", "MANIFEST"))), "--out", q(str(out_dir)),
           "--seed", str(settings.get("seed", 0)), "--residual", str(settings.get("residual", "output")),
           "--formula", {v: k for k, v in FORMULA_NAMES.items()}.get(int(settings.get("formula", 1)), "1")]
    if settings.get("viscous"):
        cmd.append("--viscous")
    if "offset" in settings:  # a mode (auto, none, global, per-test), or a bool in folders of before the modes
        mode = settings["offset"]
        cmd += ["--offset", {True: "global", False: "none"}.get(mode, str(mode))]
    if settings.get("discrepancy", "off") != "on":
        cmd += ["--discrepancy", str(settings.get("discrepancy", "off"))]
    if settings.get("z0", "rest") != "rest":
        cmd += ["--z0", str(settings["z0"])]
    cmd += ["--harmonics", str(settings.get("harmonics")), "--samples-per-period",
            str(settings.get("samples_per_period")), "--walkers", str(settings.get("walkers"))]
    if settings.get("steps") is not None:
        cmd += ["--steps", str(settings["steps"])]
    else:
        cmd += ["--max-steps", str(settings.get("max_steps"))]
    if settings.get("workers", 1) != 1:
        cmd += ["--workers", str(settings["workers"])]
    return " ".join(cmd)


def read_sample_folder(out_dir) -> tuple[dict, dict, object]:
    """summary.json, identify.json and posterior.nc of a ``bwuq sample`` folder, checked:
    RecordError naming the file that is missing, malformed or not bwuq's."""
    import arviz as az
    out_dir = Path(out_dir)
    nc, sj, ij = out_dir / "posterior.nc", out_dir / "summary.json", out_dir / "identify.json"
    for p in (nc, sj, ij):
        if not p.is_file():
            raise RecordError(p, MISSING)
    summary, ident = _read_json(sj), _read_json(ij)
    from ..models import named_in
    named_in(summary, sj)
    named_in(ident, ij)
    try:
        st = summary["settings"]
        int(st["harmonics"]), int(st["samples_per_period"]), list(summary["correlation"]["names"])
        if not dict(summary["parameters"]):
            raise TypeError
    except (KeyError, TypeError, ValueError):
        raise RecordError(sj, "is not a bwuq sample summary (no settings, parameters or correlation)") from None
    try:
        pars = ident["parameters"]
        if not isinstance(pars, dict) or not pars:
            raise TypeError
        for k, v in pars.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise RecordError(ij, f"parameter {k} is not a finite number ({v!r})")
    except (KeyError, TypeError):
        raise RecordError(ij, "is not a bwuq identify output (no parameters table)") from None
    if nc.read_bytes()[:4] != b"\x89HDF":
        raise RecordError(nc, "is not a netCDF-4 (HDF5) file, so not a bwuq posterior")
    try:
        dt = az.from_netcdf(str(nc))
        post = dt["posterior"].to_dataset()
        missing = [k for k in summary["correlation"]["names"] if k not in post.data_vars]
        for group in ("sample_stats", "observed_data", "constant_data"):
            dt[group]
    except Exception as e:  # noqa: BLE001 - whatever the HDF5/netCDF layers raise on a foreign file
        why = (str(e).strip().splitlines() or [""])[0][:200]
        raise RecordError(nc, f"is not a readable bwuq posterior ({type(e).__name__}: {why})") from None
    if missing:
        raise RecordError(nc, f"has no posterior of {', '.join(missing)} (another run's summary.json beside it?)")
    return summary, ident, dt


def check_fingerprint(manifest, summary: dict, where) -> None:
    """RecordError if the manifest's records are not those the posterior was sampled on."""
    from ..outputs import fingerprint, mismatch
    stored = summary.get("fingerprint")
    if not isinstance(stored, dict):
        warnings.warn(RecordWarning(f"{where}: no fingerprint of its data (an older bwuq): cannot check that "
                                    f"{manifest.path} holds the records it was sampled on"), stacklevel=2)
        return
    current = fingerprint([t.file for t in manifest.tests], stored.get("settings", {}))
    diff = mismatch({"files": stored.get("files", [])}, {"files": current["files"]})
    if diff:
        raise RecordError(manifest.path, f"does not hold the records the posterior in {where} was sampled on "
                                         f"({diff}); report on the manifest the run used, or sample again")


def make_report(manifest_path, out_dir, max_draws: int = 200, seed: int = 0) -> tuple[Path, Path]:
    """Write ``out_dir/figures/*.png``, ``report.html``, ``report.md`` and ``report.json``.

    ``manifest_path`` None: the manifest the run used (its settings). ``max_draws``
    posterior draws (a random subset drawn with ``seed``) drive the predictive figures.
    Returns (html, md) paths. RecordError if posterior.nc, summary.json or identify.json is
    missing or not bwuq's, or if the manifest's records are not those sampled.
    """
    from ..outputs import FolderLock, check_target
    from ..data.records import load_experiment

    out_dir = Path(out_dir)
    summary, ident, dt = read_sample_folder(out_dir)
    st = summary["settings"]
    if manifest_path is None:
        if not st.get("manifest"):
            raise RecordError(out_dir / "summary.json", "names no manifest: give MANIFEST")
        manifest_path = st["manifest"]
    for name in REPORT_FILES:
        check_target(out_dir / name)
    manifest, exp = load_experiment(manifest_path, int(st["harmonics"]), int(st["samples_per_period"]))
    check_fingerprint(manifest, summary, out_dir)  # nothing is written before it
    with FolderLock(out_dir):
        return _make_report(manifest, exp, out_dir, summary, ident, dt, max_draws, seed)


def report_folder(exp, out_dir, max_draws: int = 200, seed: int = 0) -> tuple[Path, Path]:
    """The report of the posterior saved in ``out_dir`` (bwuq.results.Posterior.save) on the
    Experiment ``exp`` it was sampled on (the Python API's path; make_report reads the
    manifest instead)."""
    from ..outputs import FolderLock
    from ..data.records import MANIFEST
    out_dir = Path(out_dir)
    summary, ident, dt = read_sample_folder(out_dir)
    st = summary["settings"]
    where = st.get("manifest") or (str(Path(exp.files[0]).parent / MANIFEST) if exp.files else "(in memory)")
    manifest = SimpleNamespace(name=st.get("isolator", Path(where).parent.name), path=where)
    with FolderLock(out_dir):
        return _make_report(manifest, exp, out_dir, summary, ident, dt, max_draws, seed)


def refresh_report(out_dir) -> Path | None:
    """Rewrite the report in ``out_dir`` from the posterior now there (after ``sample
    --resume``), with the manifest, draws and seed it was made with (report.json); None when
    the folder holds no report. If it cannot be rewritten, it is marked stale (a banner at
    its top says so) and a RecordWarning says why."""
    out_dir = Path(out_dir)
    html_path = out_dir / "report.html"
    if not html_path.is_file():
        return None
    try:
        made = json.loads((out_dir / "report.json").read_text())
    except (OSError, ValueError):
        made = {}
    try:
        return make_report(made.get("manifest"), out_dir, int(made.get("draws", 200)), int(made.get("seed", 0)))[0]
    except RecordError as e:
        _mark_stale(out_dir, str(e))
        warnings.warn(RecordWarning(f"{html_path}: marked stale, not refreshed ({e})"), stacklevel=2)
        return None


STALE = "STALE: this report describes an earlier state of the chain; run bwuq report again"


def _mark_stale(out_dir: Path, why: str) -> None:
    import html

    from ..outputs import write_bytes_atomic
    for name, mark in (("report.html", f'<div class="warn">{STALE} ({html.escape(why)})</div>'),
                       ("report.md", f"> **{STALE}** ({why})")):
        p = out_dir / name
        if p.is_file():
            text = p.read_text(encoding="utf-8")
            if STALE not in text:
                text = text.replace("<body>", "<body>" + mark, 1) if name.endswith(".html") else mark + "\n\n" + text
                write_bytes_atomic(p, text.encode("utf-8"))
