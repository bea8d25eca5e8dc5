"""The report's sections of Bouc-Wen alone: the beta-gamma ridge (its figure and its reading
in words) and the n figure (the posterior of n beside the objective along n under formulas
1 and 2). bwuq.reports.reporting calls them through the model object (``MODEL.report``),
with its facts ``f`` (the draws ``f.flat``, the LM estimate ``f.lm``, the truth, the summary).

Examples
--------
>>> import numpy as np
>>> from types import SimpleNamespace
>>> rng = np.random.default_rng(0)
>>> b = rng.normal(1.0, 0.1, 500)
>>> flat = {"beta": b, "gamma": 2.0 - b + rng.normal(0, 0.01, 500)}
>>> round(ridge(flat)["slope"], 1)
-1.0
>>> [name for name, _ in FIGURES]
['beta_gamma.png', 'n_sensitivity.png']
"""

from __future__ import annotations

import math

import numpy as np

from ...errors import ModelError
from .params import ALL_NAMES, formula2_scale, symbol

__all__ = ["FIGURES", "images", "paragraphs", "ridge", "sensitivity_curves"]

FIGURES = (("beta_gamma.png", "beta_gamma"), ("n_sensitivity.png", "n_sensitivity"))  # file, Model.figures name


def ridge(flat) -> dict:
    """The beta-gamma posterior's long axis (bwuq.reports.reportstats.ridge) of the draws ``flat``."""
    from ...reports.reportstats import ridge as long_axis
    return long_axis(flat["beta"], flat["gamma"])


def sensitivity_curves(exp, lm: dict, n_grid):
    """g(n) = r.r of the output residual along n, the rest at the LM estimate.

    Returns (g1, g2): formula 1 (b, alpha, beta, gamma fixed) and formula 2 (b, alpha,
    beta1, gamma1 fixed, so beta = beta1 alpha^(1-n) and gamma change with n). NaN where
    no steady state was found.
    """
    from ...inference.residuals import Residual
    b, a, be, ga, n0, c, F0 = (lm.get(k, 0.0) for k in ALL_NAMES)
    f0 = 1.0 / formula2_scale(a, n0)
    out = []
    for formula in (1, 2):
        res = Residual(exp, "output")
        g = []
        for n in n_grid:
            if formula == 1:
                p = np.array([b, a, be, ga, n, c, F0])
            else:
                f = f0 * formula2_scale(a, n)
                p = np.array([b, a, be * f, ga * f, n, c, F0])
            try:
                r = res(p)
                g.append(float(r @ r))
            except ModelError:
                g.append(math.nan)
        out.append(np.array(g))
    return out[0], out[1]


def images(f) -> dict[str, bytes]:
    """{file: PNG} of the figures the class declares (``f.spec.figures``)."""
    from ...reports import figures as fg
    img = {}
    if "beta_gamma" in f.spec.figures:
        img["beta_gamma.png"] = fg.png_bytes(fg.fig_beta_gamma(
            f.flat["beta"], f.flat["gamma"], (f.lm["beta"], f.lm["gamma"]),
            (f.truth["beta"], f.truth["gamma"]) if f.truth else None, ridge=f.ridge))
    if "n_sensitivity" in f.spec.figures:
        n_grid = np.linspace(0.6, 1.4, 41) * f.lm["n"]
        g1, g2 = sensitivity_curves(f.exp, f.lm, n_grid)
        hdi_n = f.summary["parameters"].get("n", {}).get("hdi_90")
        img["n_sensitivity.png"] = fg.png_bytes(fg.fig_n_sensitivity(f.flat["n"], n_grid, g1, g2, f.lm["n"], hdi_n,
                                                                     f.truth["n"] if f.truth else None))
    return img


def _companions(flat) -> str:
    """alpha and n, each with its strongest correlation with beta or gamma, in words."""
    words = []
    for a in ("alpha", "n"):
        rs = [(float(np.corrcoef(flat[a], flat[b])[0, 1]), b) for b in ("beta", "gamma") if a in flat and b in flat]
        if rs:
            r, b = max(rs, key=lambda t: abs(t[0]))
            words.append(f"{symbol(a)} (correlation with {symbol(b)} {r:+.2f})")
    return " and ".join(words) or "the other parameters"


def paragraphs(f) -> list:
    """The report's blocks that read the ridge ``f.ridge`` in words (none without one)."""
    r = f.ridge
    if not (r and math.isfinite(r["slope"])):
        return []
    a, b = r["minor"] if r["minor"][0] >= 0 else (-r["minor"][0], -r["minor"][1])
    comb = f"{a:.2f} β {'+' if b >= 0 else '-'} {abs(b):.2f} γ"
    ang = abs(math.degrees(math.atan(r["slope"])) + 45.0) % 180.0  # the constant-z_m line runs at -45 deg
    ang = min(ang, 180.0 - ang)
    zq = f.summary.get("derived", {}).get("z_m") or {}
    zrel = 100 * zq["sd"] / abs(zq["median"]) if zq.get("median") else math.nan
    along = _companions(f.flat)
    follows = ("follows it: z_m is what the records fix, and the split into β and γ is what they leave free"
               if ang < 20 else
               f"crosses it at {ang:.0f}° because {along} move along the ridge too, so z_m stays pinned "
               f"(posterior sd {zrel:.2g} % of its median) while β and γ trade off")
    return [("p", f"β–γ: the posterior lies along a ridge of slope dγ/dβ = {r['slope']:.3g} (correlation "
                  f"{r['correlation']:.2f}). Across it the records fix the combination {comb} "
                  f"to ± {r['sd'][1]:.2g} (sd); along it, β and γ trade off by ± {r['sd'][0]:.2g}. The dashed "
                  f"line keeps z_m constant at fixed α and n; it {follows}.")]
