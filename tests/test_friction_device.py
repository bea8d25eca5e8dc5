"""Issue 20's friction-like device (tests/friction_device.py: slack, and a strength that depends
on the sliding direction, simulated outside bwuq): which class the sine tests support, and
the prediction of a broadband record from rest by the symmetric, asymmetric and slack classes."""

import dataclasses
import warnings

import numpy as np
import pytest

import bwuq
from bwuq import models
from bwuq.data.records import write_isolator
from bwuq.inference.fitting import in_form
from bwuq.models import asymmetric, slack

from friction_device import Device, broadband_record, sine_record

DEVICE = Device()


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    """Six rig-like sine tests (1 s at rest, ramps; 4, 8, 16 mm at 0.5 and 1 Hz; 2 % noise),
    loaded with their zeros measured at rest, fitted by the symmetric and the asymmetric class."""
    rng = np.random.default_rng(1)
    tests = []
    for f in (0.5, 1.0):
        for A in (4.0, 8.0, 16.0):
            t, x = sine_record(A, f)
            F = DEVICE.force(t, x)
            tests.append((f"t{len(tests) + 1:02d}.csv", f, t, x, F + 0.01 * np.ptp(F) * rng.standard_normal(F.size)))
    man = write_isolator(tmp_path_factory.mktemp("friction") / "iso", "friction-like", 0.0, "displacement", tests)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exp = bwuq.load(man)
        fit = {"boucwen": bwuq.identify(exp, viscous=True)}
        # the asymmetric class's own two starts, the first from the symmetric fit just made
        asym = models.get("asymmetric")
        b = fit["boucwen"].params
        starts = [asym.params(b=b.b, alpha=b.alpha, beta1=b.beta, gamma=b.gamma, n=b.n, c=b.c, F0=b.F0),
                  asymmetric.strength_start(exp)]
        fit["asymmetric"] = bwuq.identify(exp, model="asymmetric", viscous=True, starts=starts)
        # the slack class from the asymmetric fit with a gap of 5 % of the smallest amplitude (the second
        # of its own starts; the first, the same from the symmetric fit, reaches the same optimum)
        a = fit["asymmetric"].params
        start = models.get("slack").params(**{k: getattr(a, k) for k in slack.ELEMENT}, gap=slack.GAPS[0] * 4.0)
        fit["slack"] = bwuq.identify(exp, model="slack", viscous=True, starts=[start])
        return exp, fit


def test_the_asymmetric_class_finds_the_strength_in_each_direction(fits):
    """The symmetric fit splits the two strengths (20 and 14 kN) and misses the loops by far
    more than their noise; the generalised Bouc-Wen finds each strength within 4 % and fits
    the loops far closer (chi2/dof 15 against 201, its held terms' directions not removed
    from the test: the slack is what is left)."""
    _, fit = fits
    sym, asym = fit["boucwen"], fit["asymmetric"]
    z = {k: float(v[0]) for k, v in models.get("asymmetric").derive(asym.params.to_array()[None, :]).items()}
    assert z["z_m_plus"] == pytest.approx(DEVICE.f_pos, rel=0.04) and z["z_m_minus"] == pytest.approx(DEVICE.f_neg,
                                                                                                      rel=0.04), z
    assert (DEVICE.f_neg < sym.params.z_m < DEVICE.f_pos)
    # measured: 15.2 against 200.8 (over 900 before the DC force harmonic's variance held the
    # error of the zero measured at rest: the symmetric fit's misfit is mostly that harmonic)
    assert asym.adequacy["chi2_per_dof"] < 30 and sym.adequacy["chi2_per_dof"] > max(100, 8 * asym.adequacy["chi2_per_dof"])


@pytest.fixture(scope="module")
def broadband(fits):
    """A filtered random displacement with a one-sided stretch (20 s), predicted from rest by
    the three fits: their NRMSEs (measured: 0.21 symmetric, 0.12 asymmetric, 0.06 slack)."""
    _, fit = fits
    t, x = broadband_record(0, seconds=20.0)
    F = DEVICE.force(t, x)
    return {m: bwuq.predict(f, t, x, measured=F).nrmse() for m, f in fit.items()}


def test_the_asymmetric_fit_predicts_a_broadband_record_from_rest_better(broadband):
    """The class's default (beta2, beta3, beta4, beta6 held at 0: a law stable wherever the
    record goes) predicts the record from rest; with all six terms free its |z| grew
    without bound there (psi = 0.19 on the two sign combinations the sine loops never visit)."""
    assert broadband["asymmetric"] < 0.7 * broadband["boucwen"], broadband


def test_the_slack_class_fits_the_loops_best_and_halves_the_symmetric_error(fits, broadband):
    """The acceptance: the best class's NRMSE at most half the symmetric one's. The slack class
    (the asymmetric law behind a play operator) fits the sine loops closer than the
    asymmetric one (the slack is what that one left) and predicts the broadband record from
    rest at under half the symmetric error (measured: 0.06 against 0.21; on 40 s records,
    seeds 0-2, 0.11-0.13 against 0.28-0.30)."""
    _, fit = fits
    assert fit["slack"].adequacy["chi2_per_dof"] < fit["asymmetric"].adequacy["chi2_per_dof"]
    assert broadband["slack"] <= 0.5 * broadband["boucwen"], broadband
    assert broadband["slack"] < broadband["asymmetric"], broadband


def test_the_laplace_approximation_holds_in_the_normalised_strengths(fits):
    """The asymmetric fit sits on the friction-like ridge (beta1 ~ 1e-27, gamma ~ 1e-16): in
    its parameters every draw of the Laplace approximation leaves the priors' support
    (measured, 2026-12-24; compare --fast then had no posterior of this class, on shared MR
    series A "not finite around its mode"). In the normalised strengths (z_m+, z_m-, sigma;
    bwuq.models.strengths) it holds, and its z_m+- are the device's strengths within 4 %."""
    from bwuq.inference.fitting import sampled_form
    exp, fit = fits
    post = bwuq.sample(exp, sampled_form(fit["asymmetric"]), method="laplace", draws=200, seed=0,
                       progress=False).datatree
    z = {k: np.median(post["posterior"][k].values) for k in ("z_m_plus", "z_m_minus")}
    assert "sigma" in post["posterior"] and "beta1" in post["posterior"]
    assert z["z_m_plus"] == pytest.approx(DEVICE.f_pos, rel=0.04) and z["z_m_minus"] == pytest.approx(DEVICE.f_neg,
                                                                                                      rel=0.04), z


def test_identify_in_the_normalised_strengths_steps_in_the_parameters(fits):
    """``--formula normalised`` for the asymmetric class: LM steps in its parameters (in the
    strengths, from the same starts, it ended at cost 155 against 1.85, measured 2026-12-24)
    and the fit is read, and sampled, in z_m+-, sigma; the optimum is the parameters' one."""
    exp, fit = fits
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        norm = bwuq.identify(exp, model="asymmetric", viscous=True, starts=[fit["asymmetric"].params],
                             formula="normalised")
    assert (norm.settings["formula"], norm.settings["lm_formula"]) == (3, 1)
    # LM crawls on along the ridge from there; read back in z_m+-, sigma the optimum moves by up to 1e-4
    # of its cost (1.000108 on another machine, 2026-12-24): the strengths' own optimum was 155. The two
    # fits chose their grids (4 and 16 substeps: 1.8474 and 1.8504), so the start is costed on norm's
    from bwuq.inference.residuals import Residual
    on_norms_grid = Residual(exp, "output", substeps=norm.settings["substeps"], model="asymmetric")
    r = on_norms_grid(fit["asymmetric"].params.to_array())
    assert norm.cost <= 0.5 * (r @ r) * (1 + 1e-3)
    hardening = dataclasses.replace(fit["asymmetric"], params=norm.params.replace(gamma=-1e3))
    with pytest.raises(bwuq.ModelError, match="softening loops only"):
        in_form(hardening, 3)
