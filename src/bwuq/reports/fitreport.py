"""The LM fit as text and HTML, after lmfit's fit_report: every start's outcome, each
parameter as value +/- standard error (relative %) of the weighted least-squares fit and
under the measured noise, the correlations above 0.1, the cost and the lack of fit."""

from __future__ import annotations

import html

import numpy as np

__all__ = ["fit_report", "fit_html", "fit_repr", "adequacy_lines", "discretisation_lines", "error_lines",
           "offset_lines", "CORRELATION_MIN"]

CORRELATION_MIN = 0.1  # correlations of smaller size are not listed


def adequacy_lines(a: dict) -> list[str]:
    """The lack of fit (how far the misfit is above the noise, the p-value and verdict of
    bwuq.inference.adequacy.lack_of_fit) and the force-harmonic NRMSE, one line each."""
    from ..inference.adequacy import MISFIT_DEFINITION, misfit_words

    out = []
    if a.get("p_value") is not None:
        verdict = ("REJECTED: the model does not fit the records down to their noise" if a["rejected"]
                   else "consistent with the measured noise")
        out.append(f"lack of fit ({a['residual']} residual, measured noise): {misfit_words(a)}, over {a['dof']:.0f} "
                   f"dof (F test per test, combined): {verdict}")
        out.append(f"  misfit against the noise: {MISFIT_DEFINITION}")
    elif a:
        out.append("lack of fit: the noise is not measured (one period and no harmonics above N, or noise-free "
                   "records): no test")
    h = a.get("harmonic_nrmse")
    if h:
        out.append(f"force-harmonic NRMSE, harmonics {h['band'][0]}-{h['band'][1]}: {h['pooled']:.4f} pooled over "
                   f"the tests ({min(h['tests']):.3f} to {max(h['tests']):.3f} per test)")
    return out


def discretisation_lines(settings: dict) -> list[str]:
    """One line where the RK4 substeps did not resolve the loop (bwuq.inference.fitting.unresolved):
    the change that doubling them would still make, the error the likelihood carries. Empty otherwise.

    Examples
    --------
    >>> print(*discretisation_lines({"discretisation_check": [{"substeps": 64, "change": 0.03}]}))
    RK4 NOT RESOLVED at 64 substeps per sample: doubling them moves the residual by 3 % of it (the check's
    tolerance: 1 %), a stiff loop; the likelihood and its intervals carry an error of that size
    >>> print(discretisation_lines({"schedule": [[2]], "discretisation_check": [
    ...     {"substeps": 2, "change": 0.024, "steps": 6080}]})[0][:80])
    RK4 NOT RESOLVED on its stiffness schedule (6,080 steps a period, 2 a sample at
    """
    from ..inference.fitting import DISCRETISATION_TOL, unresolved
    u = unresolved(settings)
    if u is None:
        return []
    grid = (f"on its stiffness schedule ({u['schedule']:,} steps a period, {u['substeps']} a sample at least)"
            if u["schedule"] else f"at {u['substeps']} substeps per sample")
    return [f"RK4 NOT RESOLVED {grid}: doubling them moves the residual by "
            f"{100 * u['change']:.2g} % of it (the check's tolerance: {100 * DISCRETISATION_TOL:.2g} %), a stiff loop; "
            "the likelihood and its intervals carry an error of that size"]


WEIGHT_NAMES = {"unit": "unit (w_j = 1)", "sqrt-amplitude": "A_j^-1/2", "amplitude": "A_j^-1",
                "noise": "1 / measured noise variance"}


def error_lines(fit) -> list[str]:
    """What the two standard-error columns are: the weights the LM used, the noise model of
    the second, and one line on why they differ."""
    st = fit.settings
    weights = st.get("weights", "unit")
    residual = st.get("residual", "?")
    kind = {"pipeline": "output residual (pipeline)", "time": "time-domain residual"}.get(residual, f"{residual} residual")
    out = [f"std. error: weighted least squares, weights {WEIGHT_NAMES.get(weights, weights)} on the {kind}, "
           f"s^2 (J^T J)^-1 with s^2 = r.r/(m - k) pooled over every entry"]
    if not fit.noise_errors:
        return out
    out.append(f"noise s.e.: under the measured noise, {fit.error_model}")
    out.append("they differ because the first prices every (weighted) entry at the one pooled misfit level, the "
               "second each test's entries at that test's own noise (measured, plus the discrepancy), as the "
               "posterior's likelihood does: compare the posterior sd with the noise s.e.")
    return out


def offset_lines(fit) -> list[str]:
    """The force offsets: what was done and why (bwuq.data.offsets), then each per-test F0_j as
    value +/- standard error with its file. Empty for a fit that records none."""
    off = fit.settings.get("offsets") or {}
    out = [f"force offsets: {off['reason']}"] if off.get("reason") else []
    names = [t.get("file") for t in off.get("tests", [])]
    for name, v in (off.get("fitted") or {}).items():
        j = int(v["test"])
        where = f" ({names[j]})" if j < len(names) else ""
        se = "-" if v.get("se") is None else f"{v['se']:.3g}"
        out.append(f"  {name}{where} = {v['value']:.6g} +/- {se} (a nuisance: predictions do not carry it)")
    return out


def _relative(v, se) -> str:
    return f"{100 * abs(se / v):.3g} %" if v and np.isfinite(se) else "-"


def _correlations(fit) -> list[tuple[str, str, float]]:
    c, k = np.asarray(fit.correlation_matrix, dtype=float), fit.names
    pairs = [(k[i], k[j], float(c[i, j])) for i in range(len(k)) for j in range(i + 1, len(k))
             if np.isfinite(c[i, j]) and abs(c[i, j]) > CORRELATION_MIN]
    return sorted(pairs, key=lambda t: -abs(t[2]))


def fit_report(fit, name: str = "", truth: dict | None = None) -> str:
    """Every start's outcome (its residual evaluations too: a start that ran to LM's cap of
    them crawls along a ridge), then the answer: value, standard error, relative error (and
    the truth when given), z_m, the correlations above CORRELATION_MIN, the lack of fit."""
    keys, w = fit.names, 11
    head = (f"{'start':>6} {'stage':<9}" + "".join(f"{k:>{w}}" for k in keys) + f"{'cost':>{w + 2}}{'evals':>7}"
            "  status")
    lines = [head, "-" * len(head)]
    for s in fit.starts:
        vals = ("".join(f"{getattr(s.params, k):>{w}.5g}" for k in keys) if s.params is not None
                else "".join(f"{'-':>{w}}" for _ in keys))
        lines.append(f"{str(s.start.get('index')):>6} {str(s.start.get('stage')):<9}{vals}{s.cost:>{w + 2}.4g}"
                     f"{'-' if s.nfev is None else s.nfev:>7}  {s.status}")
    noise = bool(fit.noise_errors)
    lines += ["", f"{'parameter':<10}{'estimate':>13}{'std. error':>13}{'relative':>11}"
              + (f"{'noise s.e.':>13}{'relative':>11}" if noise else "") + (f"{'truth':>13}" if truth else "")]
    held = fit.settings.get("fixed") or {}
    nan = float("nan")
    for k in keys:
        v, se, ne = getattr(fit.params, k), fit.standard_errors[k], fit.noise_errors.get(k, nan)
        if k in held:
            row = f"{k:<10}{v:>13.6g}{'fixed':>13}{'-':>11}" + (f"{'fixed':>13}{'-':>11}" if noise else "")
        else:
            row = (f"{k:<10}{v:>13.6g}{se:>13.3g}{_relative(v, se):>11}"
                   + (f"{ne:>13.3g}{_relative(v, ne):>11}" if noise else ""))
        lines.append(row + (f"{truth.get(k, 0.0):>13.6g}" if truth else ""))
    lines.append("; ".join(filter(None, [_derived(fit), f"cost = {fit.cost:.6g}", f"converged = {fit.converged}"])))
    corr = _correlations(fit)
    if corr:
        lines.append("correlations above 0.1: " + ", ".join(f"{a}-{b} {c:+.3f}" for a, b, c in corr))
    lines += offset_lines(fit)
    lines += error_lines(fit)
    lines += adequacy_lines(fit.adequacy)
    lines += discretisation_lines(fit.settings)
    return (f"{name}\n" if name else "") + "\n".join(lines)


def _derived(fit) -> str:
    from ..models import get
    return get(fit.model).derived_text(fit.params)


def fit_repr(fit) -> str:
    body = ", ".join(f"{k}={getattr(fit.params, k):.5g}±{fit.standard_errors[k]:.2g}" for k in fit.names)
    return f"<Fit {body}; cost {fit.cost:.4g}, {'converged' if fit.converged else 'NOT converged'}>"


def fit_html(fit) -> str:
    e = html.escape
    nan = float("nan")
    noise = bool(fit.noise_errors)
    rows = "".join(f"<tr><td>{e(k)}</td><td>{getattr(fit.params, k):.6g}</td><td>{fit.standard_errors[k]:.3g}</td>"
                   f"<td>{_relative(getattr(fit.params, k), fit.standard_errors[k])}</td>"
                   + (f"<td>{fit.noise_errors.get(k, nan):.3g}</td>" if noise else "") + "</tr>" for k in fit.names)
    starts = "".join(f"<tr><td>{s.start.get('index')}</td><td>{e(str(s.start.get('stage')))}</td>"
                     f"<td>{s.cost:.4g}</td><td>{'-' if s.nfev is None else s.nfev}</td><td>{e(s.status)}</td></tr>"
                     for s in fit.starts)
    extra = "".join(f"<p>{e(line)}</p>" for line in offset_lines(fit) + error_lines(fit) + adequacy_lines(fit.adequacy)
                    + discretisation_lines(fit.settings))
    return ("<table><tr><th>parameter</th><th>estimate</th><th>std. error</th><th>relative</th>"
            + ("<th>noise s.e.</th>" if noise else "") + f"</tr>{rows}</table>"
            f"<p>cost {fit.cost:.6g}; converged {fit.converged}{'; ' + e(_derived(fit)) if _derived(fit) else ''}"
            f"</p>{extra}"
            f"<details><summary>{len(fit.starts)} starts</summary><table><tr><th>start</th><th>stage</th>"
            f"<th>cost</th><th>evaluations</th><th>status</th></tr>{starts}</table></details>")
