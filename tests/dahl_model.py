"""A toy model class registered only in the tests (issue 19): the Dahl model,
zdot = rho (xdot - |xdot| z), r = F0 + k x + c xdot + sigma z. One module and one registry
line: ``models.register("dahl", "dahl_model:MODEL")`` (tests/ is on the path)."""

import numpy as np
from numba import njit

from bwuq.data.loops import loop_geometry
from bwuq.models.base import Model, Parameter, State

JIT = dict(error_model="numpy", fastmath={"contract"}, cache=True)


@njit(**JIT)
def rate(p, x, xd, y, f, fy, fp, fu):
    """zdot = rho (xdot - |xdot| z) over p = (k, c, sigma, rho, F0); d zdot/d(x, xdot) =
    (0, rho (1 - sgn(xdot) z))."""
    a = abs(xd)
    sx = 1.0 if xd > 0 else (-1.0 if xd < 0 else 0.0)
    f[0] = p[3] * (xd - a * y[0])
    fy[0, 0] = -p[3] * a
    fu[0, 0] = 0.0
    fu[0, 1] = p[3] * (1.0 - sx * y[0])
    fp[0, 0] = 0.0
    fp[0, 1] = 0.0
    fp[0, 2] = 0.0
    fp[0, 3] = xd - a * y[0]
    fp[0, 4] = 0.0


@njit(**JIT)
def force(p, x, xd, y, fy, fp, fu):
    """r = F0 + k x + c xdot + sigma z; dr/d(x, xdot) = (k, c)."""
    fy[0] = p[2]
    fu[0] = p[0]
    fu[1] = p[1]
    fp[0] = x
    fp[1] = xd
    fp[2] = y[0]
    fp[3] = 0.0
    fp[4] = 1.0
    return p[4] + p[0] * x + p[1] * xd + p[2] * y[0]


def starts(exp):
    """From the loops' geometry: k = Kd, sigma = Qd, rho from the elastic slope
    (dr/dx = k + sigma rho at z = 0), and two more with rho a third and three times that."""
    g = loop_geometry(exp)
    X = float(np.median(exp.amplitude))
    sigma = g["Qd"] if g["Qd"] > 0 else float(np.median(exp.force_amplitude))
    rho = max((g["Ke"] - g["Kd"]) / sigma, 1.0 / X)
    return [("loop geometry", MODEL.params(k=g["Kd"], c=max(g["c"], 0.0), sigma=sigma, rho=r * rho, F0=g["F0"]))
            for r in (1.0, 1 / 3, 3.0)]


def runaway(params, exp):
    """A start that ran away: a non-positive strength."""
    return not params.sigma > 0


MODEL = Model(
    name="dahl",
    title="Dahl",
    equations=("r = F0 + k x + c xdot + sigma z", "zdot = rho (xdot - |xdot| z)"),
    parameters=(Parameter("k", "k", "stiffness", "elastic stiffness"),
                Parameter("c", "c", "damping", "viscous coefficient"),
                Parameter("sigma", "σ", "force", "friction strength", (0.0, None)),
                Parameter("rho", "ρ", "inverse_displacement", "rate of approach to sliding", (0.0, None)),
                Parameter("F0", "F₀", "force", "force offset")),
    states=(State("z", "z", "dimensionless", "friction state, |z| <= 1"),),
    residuals=("output", "time"),
    controls=("displacement", "force"),  # force control with a mass (the generated kernels)
    rate=rate, force=force, starts=starts, runaway=runaway,
    example=(("k", 3.0), ("c", 0.1), ("sigma", 20.0), ("rho", 1.5), ("F0", 0.5)),
)
