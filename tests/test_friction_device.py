"""Issue 20's friction-like device (tests/friction_device.py: slack, and a strength that depends
on the sliding direction, simulated outside bwuq): which class the sine tests support, and
the prediction of a broadband record from rest."""

import warnings

import numpy as np
import pytest

import bwuq
from bwuq import models
from bwuq.data.records import write_isolator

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
        return exp, {m: bwuq.identify(exp, model=m, viscous=True) for m in ("boucwen", "asymmetric")}


def test_the_asymmetric_class_finds_the_strength_in_each_direction(fits):
    """The symmetric fit splits the two strengths (20 and 14 kN) and misses the loops by far
    more than their noise; the generalised Bouc-Wen finds each strength within 2 % and fits
    the loops nearly to their noise (chi2/dof 3 against 1,200: the slack is what is left)."""
    _, fit = fits
    sym, asym = fit["boucwen"], fit["asymmetric"]
    z = {k: float(v[0]) for k, v in models.get("asymmetric").derive(asym.params.to_array()[None, :]).items()}
    assert z["z_m_plus"] == pytest.approx(DEVICE.f_pos, rel=0.02) and z["z_m_minus"] == pytest.approx(DEVICE.f_neg,
                                                                                                      rel=0.02), z
    assert (DEVICE.f_neg < sym.params.z_m < DEVICE.f_pos)
    assert asym.adequacy["chi2_per_dof"] < 10 < 100 * 10 < sym.adequacy["chi2_per_dof"]


@pytest.mark.xfail(strict=True, raises=bwuq.ModelError, reason="not met (issue 20): the fitted generalised "
                   "Bouc-Wen is unstable where the sine tests' loops barely go (psi = 0.19 in the octants x > 0, "
                   "xdot > 0, z < 0 and its mirror, 3e7 times the loading branch's: |z| grows without bound once "
                   "above (alpha / psi)^(1/n) = 2 kN there), and the broadband record goes there; the class needs "
                   "psi bounded on its unloading octants")
def test_the_broadband_record_is_predicted_from_rest_at_half_the_symmetric_error(fits):
    """The acceptance: a filtered random displacement with a one-sided stretch, predicted from
    rest by the fits to the sine tests; the best class's NRMSE at most half the symmetric one's
    (measured: 0.30 for the symmetric class)."""
    _, fit = fits
    t, x = broadband_record(0, seconds=20.0)
    F = DEVICE.force(t, x)
    sym = bwuq.predict(fit["boucwen"], t, x, measured=F).nrmse()
    asym = bwuq.predict(fit["asymmetric"], t, x, measured=F).nrmse()
    assert asym <= 0.5 * sym, (asym, sym)
