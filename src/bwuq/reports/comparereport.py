"""compare.json, compare.md and compare.html of ``bwuq compare`` (a
:class:`bwuq.inference.comparison.Comparison`): the ranking first, the elpd of each class
with its se, every test's measured loop with each class's held-out prediction over it,
and the verdict in words. The HTML is self-contained (figures as data URIs).

Examples
--------
>>> from bwuq.inference.comparison import ClassResult, Comparison
>>> r = ClassResult("a", "A", -10.0, 1.0, (-5.0, -5.0), (0.1, 0.2), (), (), None, {}, 2, 1.0, None)
>>> print(verdict(Comparison((r,), (0.0,), (0.0,), (1.0,), "a", True, False, ("t1", "t2"), 0, 1.0)))
a (A) is the only class compared: elpd -10.0 ± 1.0 over 2 tests.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .figures import png_bytes
from .render import render_html, render_md

__all__ = ["HEAD", "fig_elpd", "fig_held_out_loops", "markdown", "table_html", "text", "verdict", "write"]


def _f(v, fmt=".3f") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def verdict(c) -> str:
    """The comparison in words: the best class, by how much, and whether the data separate it
    from the next."""
    top = c.classes[0]
    if len(c.classes) == 1:
        return f"{top.name} ({top.title}) is the only class compared: elpd {top.elpd:.1f} ± {top.se:.1f} over " \
               f"{len(c.tests)} tests." + "".join(f" {m} could not be compared: {e}." for m, e in c.failed.items())
    second, d, s = c.classes[1], c.d_elpd[1], c.dse[1]
    head = (f"{top.name} predicts the held-out tests best: elpd {top.elpd:.1f} ± {top.se:.1f}, "
            f"{d:.1f} ± {s:.1f} above {second.name}")
    if c.separated:
        text = f"{head} ({d / s:.1f} se of the difference)." if s > 0 else f"{head}."
        best = f" Best: {c.best}."
    else:
        simpler = c.best if c.best != top.name else None
        text = (f"{head}: less than 2 se of their difference, so the data cannot separate them.")
        best = (f" Best: {c.best}, the simplest of the classes within 2 se of the top." if simpler
                else f" Best: {c.best}.")
    held = [f"{r.name} {_f(r.loto_nrmse)}" for r in c.classes if math.isfinite(r.loto_nrmse)]
    tail = f" Held-out NRMSE from rest: {', '.join(held)}." if held else ""
    approx = " Approximate (--fast: the Laplace approximation at each posterior's mode, not the chains)." \
        if c.fast else ""
    from ..inference.comparison import K_MAX
    poor = [f"{r.name} (k up to {r.laplace_k_max:.1f})" for r in c.classes if r.laplace_k_max > K_MAX]
    if poor:
        approx += (f" The Laplace approximation is poor for the folds of {', '.join(poor)}: their importance "
                   f"weights' Pareto k exceeds {K_MAX}, so their elpd is unreliable; run without --fast.")
    stiff = [f"{r.name} ({100 * r.unresolved['change']:.2g} % at {r.unresolved['substeps']} substeps"
             + (" on a stiffness schedule)" if r.unresolved.get("schedule") else ")")
             for r in c.classes if r.unresolved]
    if stiff:
        approx += (f" RK4 does not resolve the loops of {', '.join(stiff)}: doubling the substeps still moves "
                   "the residual by that part of it, an error their likelihood carries.")
    failed = "".join(f" {m} could not be compared: {e}." for m, e in c.failed.items())
    return text + best + tail + approx + failed


def _rows(c):
    return [[i + 1, r.name, _f(r.elpd, ".1f"), _f(r.se, ".1f"), _f(d, ".1f"), _f(s, ".1f"), _f(w, ".2f"),
             _f(max(r.pareto_k), ".2f"), len(r.refitted), _f(r.loto_nrmse), _f(100 * r.loto_coverage, ".1f"),
             _f(r.chi2_per_dof, ".2f"), r.n_parameters, _f(r.seconds, ".0f")]
            for i, (r, d, s, w) in enumerate(zip(c.classes, c.d_elpd, c.dse, c.weights))]


HEAD = ["rank", "class", "elpd_loo", "se", "d_elpd", "dse", "weight", "Pareto k max", "folds refitted",
        "held-out NRMSE", "90 % band holds (%)", "chi2/dof (LM)", "parameters", "seconds"]


def _blocks(c, figures: bool):
    method = ("the Laplace approximation at each posterior's mode (--fast): approximate" if c.fast
              else "the emcee chains")
    blocks = [("h1", "Model comparison by held-out prediction"), ("p", verdict(c))]
    if c.fast:
        blocks.append(("warn", "approximate: --fast draws from the Laplace approximation at each posterior's mode, "
                               "not from the chains; run without --fast for the posterior itself"))
    blocks += [("h2", "Ranking"), ("table", HEAD, _rows(c), "ranking"),
               ("p", f"PSIS-LOO over the {len(c.tests)} tests (a test's log-likelihood: the sum over its "
                     f"harmonics), from {method}; a fold with Pareto k above 0.7 is recomputed without its test. d_elpd and dse: "
                     "the difference from the top class and its standard error; weight: stacking. Held-out NRMSE: "
                     "rms(predicted - measured) / std(measured) of each test's force predicted from rest by the "
                     f"posterior given the other tests, averaged over the tests. Seed {c.seed}; {c.seconds:.0f} s.")]
    if figures:
        blocks += [("figure", "elpd.png", "each class's elpd with its se (bars) and the difference from the top"),
                   ("figure", "held_out.png", "each test's measured loop and every class's held-out prediction "
                                              "(median, and its 90 % band as thin lines), from rest")]
    blocks.append(("h2", "Per test"))
    head = ["test"] + [f"{r.name}: {q}" for r in c.classes for q in ("elpd", "k", "NRMSE", "band %")]
    rows = []
    for j, t in enumerate(c.tests):
        row = [t]
        for r in c.classes:
            lo = r.loto[j] if r.loto else {}
            mark = ("°" if lo.get("fold") == "laplace" else "*") if j in r.refitted else ""
            zero = "" if lo.get("offset") is None else "†"
            row += [_f(r.elpd_i[j], ".1f") + mark, _f(r.pareto_k[j], ".2f"), _f(lo.get("nrmse")) + zero,
                    _f(None if lo.get("coverage") is None else 100 * lo["coverage"], ".1f") + zero]
        rows.append(row)
    blocks += [("table", head, rows, "tests"), ("p", "* refitted exactly (its Pareto k above 0.7); ° its Pareto k "
                                                     "above 0.7, the posterior without it found from the full "
                                                     "Laplace approximation (Newton steps to that posterior's own "
                                                     "mode, --fast; --refit-folds refits it). † a record "
                                                     "without a zero measured at rest: scored up to its zero (the "
                                                     "prediction moved by the mean of measured - predicted), which "
                                                     "no other test can tell.")]
    blocks.append(("h2", "Parameters (LM, each class on every test)"))
    for r in c.classes:
        blocks.append(("table", [f"{r.name}", "value", "se"],
                       [[k, _f(v["value"], ".6g"), _f(v["se"], ".3g")] for k, v in r.parameters.items()]))
    return blocks


def text(c) -> str:
    """The ranking as a fixed-width table, then the verdict."""
    cols = [0, 1, 2, 3, 4, 5, 6, 7, 9, 10]
    head = [HEAD[i] for i in cols]
    rows = [[str(r[i]) for i in cols] for r in _rows(c)]
    width = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(head)]
    line = lambda cells: "  ".join(v.rjust(w) if k else v.ljust(w) for k, (v, w) in enumerate(zip(cells, width)))  # noqa: E731
    return "\n".join([line(head)] + [line(r) for r in rows] + ["", verdict(c)])


def markdown(c) -> str:
    """compare.md's text (figures by relative path)."""
    return render_md("comparison", _blocks(c, figures=True))


def table_html(c) -> str:
    """The ranking as an HTML table (a notebook's display)."""
    return render_html("comparison", [("p", verdict(c)), ("table", HEAD, _rows(c), "ranking")], {})


def fig_elpd(c):
    """Each class's elpd with its se, best at the top."""
    import matplotlib.pyplot as plt
    n = len(c.classes)
    fig, ax = plt.subplots(figsize=(6.4, 0.6 * n + 1.4))
    y = np.arange(n)[::-1]
    ax.errorbar([r.elpd for r in c.classes], y, xerr=[r.se for r in c.classes], fmt="o", color="k", capsize=3,
                label="elpd ± se")
    top = c.classes[0].elpd
    if n > 1:
        ax.errorbar([top - d for d in c.d_elpd[1:]], y[1:] + 0.2, xerr=c.dse[1:], fmt="^", color="C1", capsize=3,
                    ms=4, label="top - d_elpd ± dse")
    ax.set_yticks(y, [r.name for r in c.classes])
    ax.set_xlabel("elpd_loo (log predictive density over the tests' harmonics, nats)")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def fig_held_out_loops(c, x_label: str, F_label: str):
    """Every test's measured loop (points) and each class's held-out prediction from rest over
    it (median line, band as thin lines), the record's second half (past its start)."""
    import matplotlib.pyplot as plt
    T = len(c.tests)
    nc = min(T, 4)
    nr = int(math.ceil(T / nc))
    fig, axes = plt.subplots(nr, nc, figsize=(3.4 * nc, 2.9 * nr), squeeze=False)
    for j, t in enumerate(c.tests):
        ax = axes[j // nc, j % nc]
        shown = False
        for k, r in enumerate(c.classes):
            cur = (r.loto[j] if r.loto else {}).get("curve")
            if cur is None:
                continue
            half = slice(cur["input"].size // 2, None)
            u = cur["input"][half]
            if not shown:
                ax.plot(u, cur["measured"][half], ".", ms=1.2, color="k", alpha=0.4, label="measured")
                shown = True
            ax.plot(u, cur["median"][half], color=f"C{k}", lw=0.9, label=r.name)
            for b in ("lower", "upper"):
                ax.plot(u, cur[b][half], color=f"C{k}", lw=0.4, alpha=0.6)
        ax.set_title(t, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlabel(x_label, fontsize=7)
        ax.set_ylabel(F_label, fontsize=7)
        if j == 0:
            ax.legend(fontsize=6, markerscale=4)
    for j in range(T, nr * nc):
        axes[j // nc, j % nc].axis("off")
    fig.tight_layout()
    return fig


def write(c, out, units=None, control: str = "displacement") -> dict:
    """compare.json, compare.md (figures in figures/) and compare.html into ``out``; returns
    their paths."""
    from ..data.units import Units
    from ..outputs import write_bytes_atomic, write_json
    out = Path(out)
    u = units or Units()
    x_label, F_label = (u.label("displacement"), u.label("force"))
    if control != "displacement":
        x_label, F_label = F_label, x_label
    images = {"elpd.png": png_bytes(fig_elpd(c)), "held_out.png": png_bytes(fig_held_out_loops(c, x_label, F_label))}
    for name, data in images.items():
        write_bytes_atomic(out / "figures" / name, data)
    write_json(out / "compare.json", c.to_json())
    blocks = _blocks(c, figures=True)
    write_bytes_atomic(out / "compare.md", render_md("comparison", blocks).encode())
    write_bytes_atomic(out / "compare.html", render_html("bwuq compare", blocks, images).encode())
    return {k: out / k for k in ("compare.json", "compare.md", "compare.html")}
