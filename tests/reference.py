"""Plain-NumPy/Python oracle of the harmonic residuals of :mod:`bwuq.inference.residuals`.

Written from the defining formulas (paper eqs. 8-9, 11, 18 and the RK4 discretisation
described in :mod:`bwuq.numerics.kernels`), independently of the compiled kernels: no numba and
no import of ``bwuq.numerics.kernels``. Only the input signals are synthesised with
:func:`bwuq.data.signals.synthesize` (tested on its own in ``test_signals.py``).

Parameter vector ``p = (b, alpha, beta, gamma, n, c, F0)``: ``r = F0 + b x + c xdot + z``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from bwuq.data.signals import synthesize


# ---------------------------------------------------------------------------
# Harmonic layout and weights
# ---------------------------------------------------------------------------

def project(f, N):
    """Harmonic vector [d0, d1..dN, d1*..dN*] of one-period samples f (L,) by the sums of eq. (9)."""
    f = np.asarray(f, dtype=float)
    L = f.shape[0]
    i = np.arange(L)
    out = np.empty(2 * N + 1)
    out[0] = 2.0 / L * np.sum(f)
    for k in range(1, N + 1):
        ang = 2.0 * np.pi * k * i / L
        out[k] = 2.0 / L * np.sum(f * np.cos(ang))
        out[N + k] = 2.0 / L * np.sum(f * np.sin(ang))
    return out


def weights(amplitude, scheme):
    """Normalised per-test weights: unit, A^-1/2, A^-1, divided by their mean."""
    A = np.asarray(amplitude, dtype=float)
    if scheme == "unit":
        w = np.ones_like(A)
    elif scheme == "sqrt-amplitude":
        w = 1.0 / np.sqrt(A)
    elif scheme == "amplitude":
        w = 1.0 / A
    else:
        raise ValueError(scheme)
    return w / w.mean()


def _stack(exp, per_test, scheme):
    w = weights(exp.amplitude, scheme)
    return np.concatenate([math.sqrt(w[j]) * per_test[j] for j in range(exp.M)])


# ---------------------------------------------------------------------------
# Equation residual, eq. (11)
# ---------------------------------------------------------------------------

def reg_sign(z, v):
    """S(z) = (2 - |z|/v) z / v for |z| <= v, sign(z) otherwise (vectorised)."""
    z = np.asarray(z, dtype=float)
    return np.where(np.abs(z) <= v, (2.0 - np.abs(z) / v) * z / v, np.sign(z))


def determining_function(p, m, x, xd, xdd, xddd, F, Fd, v):
    b, alpha, beta, gamma, n, c, F0 = p
    z = F - F0 - b * x - c * xd - m * xdd
    sx = np.sign(xd)
    S = reg_sign(z, v)
    return Fd - m * xddd - c * xdd - xd * (b + alpha - (beta * sx * S + gamma) * np.abs(z) ** n)


def equation_residual(p, exp, scheme="unit", v_rel=1e-4, L=None):
    L = exp.L if L is None else L
    N = exp.N
    per = []
    for j in range(exp.M):
        om = exp.omega[j]
        x, xd, xdd, xddd = (synthesize(exp.x[j], L, omega=om, deriv=d) for d in range(4))
        F, Fd = (synthesize(exp.F[j], L, omega=om, deriv=d) for d in range(2))
        D = determining_function(p, exp.mass, x, xd, xdd, xddd, F, Fd, v_rel * exp.force_amplitude[j])
        per.append(project(D, N))
    return _stack(exp, per, scheme)


# ---------------------------------------------------------------------------
# RK4 over one period with inputs on the half-step grid
# ---------------------------------------------------------------------------

def _sgn(a):
    return 1.0 if a > 0 else (-1.0 if a < 0 else 0.0)


def _h(z, sx, alpha, beta, gamma, n):
    """alpha - (beta sx sgn z + gamma) |z|^n."""
    return alpha - (beta * sx * _sgn(z) + gamma) * abs(z) ** n


def _half_grid(h, omega, deriv, s, L):
    """Input at t = q dt/2, q = 0..2sL (end point = start point), as a list of floats."""
    a = synthesize(h, 2 * s * L, omega=omega, deriv=deriv)
    return [float(u) for u in a] + [float(a[0])]


def scalar_period(rhs, u_half, dt, s, z0):
    """One period of z' = rhs(z, u(t)) by RK4; returns z at the L+1 sample instants."""
    nsteps = (len(u_half) - 1) // 2
    out = [z0]
    z = z0
    for q in range(nsteps):
        ua, um, ub = u_half[2 * q], u_half[2 * q + 1], u_half[2 * q + 2]
        k1 = rhs(z, ua)
        k2 = rhs(z + 0.5 * dt * k1, um)
        k3 = rhs(z + 0.5 * dt * k2, um)
        k4 = rhs(z + dt * k3, ub)
        z = z + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if (q + 1) % s == 0:
            out.append(z)
    return np.array(out)


def scalar_fixed_point(rhs, u_half, dt, s):
    """Periodic z: root of g(z0) = z(T; z0) - z0 by Brent's method, to ~1e-15 relative."""
    g = lambda z0: scalar_period(rhs, u_half, dt, s, z0)[-1] - z0
    # a few periods from rest land close to the periodic orbit
    z = 0.0
    for _ in range(3):
        z = scalar_period(rhs, u_half, dt, s, z)[-1]
    scale = max(abs(z), 1e-3)
    ga = g(z)
    if ga == 0.0:
        return z
    step = 1e-3 * scale
    lo = hi = z
    glo = ghi = ga
    for _ in range(60):
        lo, hi = z - step, z + step
        glo, ghi = g(lo), g(hi)
        if glo * ghi <= 0:
            break
        step *= 2.0
    else:
        raise RuntimeError("no bracket for the periodic fixed point")
    z0 = brentq(g, lo, hi, xtol=1e-15 * scale, rtol=4 * np.finfo(float).eps, maxiter=200)
    return z0


# ---------------------------------------------------------------------------
# Output residuals
# ---------------------------------------------------------------------------

def simulate_displacement(p, m, hx, omega, s, L):
    """F_sim at the L instants: m xdd + F0 + b x + c xd + z, z periodic RK4 solution."""
    b, alpha, beta, gamma, n, c, F0 = (float(a) for a in p)
    T = 2 * np.pi / omega
    dt = T / (s * L)
    xd_half = _half_grid(hx, omega, 1, s, L)

    def rhs(z, xd):
        return xd * _h(z, _sgn(xd), alpha, beta, gamma, n)

    z0 = scalar_fixed_point(rhs, xd_half, dt, s)
    z = scalar_period(rhs, xd_half, dt, s, z0)[:L]
    x, xd, xdd = (synthesize(hx, L, omega=omega, deriv=d) for d in range(3))
    return m * xdd + F0 + b * x + c * xd + z


def _rate_at(h, omega, t):
    """d/dt of the harmonic series h (2N+1,) at the times t, summed term by term (no FFT)."""
    N = (len(h) - 1) // 2
    k = np.arange(1, N + 1)
    w = np.outer(t, k * omega)
    return (-(h[1 : N + 1] * np.sin(w)) + h[N + 1 :] * np.cos(w)) @ (k * omega)


def simulate_displacement_scheduled(p, m, hx, omega, counts, L):
    """F_sim as :func:`simulate_displacement` on a stiffness schedule: counts[k] equal RK4
    steps in sample interval k, the rate xdot at each stage's exact time."""
    b, alpha, beta, gamma, n, c, F0 = (float(a) for a in p)
    T = 2 * np.pi / omega
    counts = [int(v) for v in counts]
    starts = np.concatenate([k * T / L + np.arange(s) * T / (L * s) for k, s in enumerate(counts)])
    dts = np.concatenate([np.full(s, T / (L * s)) for s in counts])
    ua, um, ub = (_rate_at(hx, omega, starts + f * dts).tolist() for f in (0.0, 0.5, 1.0))
    ends = set(np.cumsum(counts) - 1)

    def period(z0):
        out, z = [z0], z0
        for q, dt in enumerate(dts):
            f = lambda z, u: u * _h(z, _sgn(u), alpha, beta, gamma, n)
            k1 = f(z, ua[q])
            k2 = f(z + 0.5 * dt * k1, um[q])
            k3 = f(z + 0.5 * dt * k2, um[q])
            k4 = f(z + dt * k3, ub[q])
            z = z + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if q in ends:
                out.append(z)
        return np.array(out)

    z = 0.0
    for _ in range(3):
        z = period(z)[-1]
    scale = max(abs(z), 1e-3)
    z0 = brentq(lambda z0: period(z0)[-1] - z0, z - 0.1 * scale, z + 0.1 * scale, xtol=1e-15 * scale,
                rtol=4 * np.finfo(float).eps, maxiter=200)
    x, xd, xdd = (synthesize(hx, L, omega=omega, deriv=d) for d in range(3))
    return m * xdd + F0 + b * x + c * xd + period(z0)[:L]


def output_residual_scheduled(p, exp, schedule, scheme="unit"):
    """:func:`output_residual` under displacement control on a stiffness ``schedule`` (L, M)."""
    per = [exp.F[j] - project(simulate_displacement_scheduled(p, exp.mass, exp.x[j], exp.omega[j], schedule[:, j],
                                                               exp.L), exp.N) for j in range(exp.M)]
    return _stack(exp, per, scheme)


def simulate_force_qs(p, hF, omega, s, L):
    """x_sim = (F - F0 - z)/b with z' = Fd h/(b + h), periodic RK4 solution."""
    b, alpha, beta, gamma, n, c, F0 = (float(a) for a in p)
    T = 2 * np.pi / omega
    dt = T / (s * L)
    Fd_half = _half_grid(hF, omega, 1, s, L)

    def rhs(z, Fd):
        hh = _h(z, _sgn(Fd), alpha, beta, gamma, n)
        return Fd * hh / (b + hh)

    z0 = scalar_fixed_point(rhs, Fd_half, dt, s)
    z = scalar_period(rhs, Fd_half, dt, s, z0)[:L]
    F = synthesize(hF, L, omega=omega)
    return (F - F0 - z) / b


def mass_period(p, m, F_half, dt, s, y0):
    """One period of x' = v, v' = (F - F0 - b x - c v - z)/m, z' = v h by RK4; states at L+1 instants."""
    b, alpha, beta, gamma, n, c, F0 = (float(a) for a in p)

    def rhs(x, v, z, F):
        return v, (F - F0 - b * x - c * v - z) / m, v * _h(z, _sgn(v), alpha, beta, gamma, n)

    nsteps = (len(F_half) - 1) // 2
    x, v, z = (float(a) for a in y0)
    out = [(x, v, z)]
    for q in range(nsteps):
        Fa, Fm, Fb = F_half[2 * q], F_half[2 * q + 1], F_half[2 * q + 2]
        a1 = rhs(x, v, z, Fa)
        a2 = rhs(x + 0.5 * dt * a1[0], v + 0.5 * dt * a1[1], z + 0.5 * dt * a1[2], Fm)
        a3 = rhs(x + 0.5 * dt * a2[0], v + 0.5 * dt * a2[1], z + 0.5 * dt * a2[2], Fm)
        a4 = rhs(x + dt * a3[0], v + dt * a3[1], z + dt * a3[2], Fb)
        x = x + dt / 6.0 * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0])
        v = v + dt / 6.0 * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1])
        z = z + dt / 6.0 * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2])
        if (q + 1) % s == 0:
            out.append((x, v, z))
    return np.array(out)


def mass_fixed_point(p, m, F_half, dt, s, tol=1e-13, maxit=40):
    """Periodic (x, v, z) at t = 0: Newton on y(T; y0) - y0 with a finite-difference Jacobian."""
    y = np.zeros(3)
    for _ in range(5):  # periods from rest: into the basin of the periodic orbit
        y = mass_period(p, m, F_half, dt, s, y)[-1]
    for _ in range(maxit):
        Y = mass_period(p, m, F_half, dt, s, y)
        g = Y[-1] - y
        scale = np.max(np.abs(Y), axis=0)
        A = np.empty((3, 3))
        for a in range(3):
            e = np.zeros(3)
            e[a] = 1e-7 * max(scale[a], 1e-8)
            A[:, a] = (mass_period(p, m, F_half, dt, s, y + e)[-1] - (y + e) - g) / e[a]
        d = np.linalg.solve(A, -g)
        y = y + d
        if np.all(np.abs(d) <= tol * scale):
            return y
    raise RuntimeError("periodic state with mass: Newton did not converge")


def simulate_force_mass(p, m, hF, omega, s, L):
    """x_sim at the L instants, force control with mass."""
    T = 2 * np.pi / omega
    dt = T / (s * L)
    F_half = _half_grid(hF, omega, 0, s, L)
    y0 = mass_fixed_point(p, m, F_half, dt, s)
    return mass_period(p, m, F_half, dt, s, y0)[:L, 0]


def output_residual(p, exp, scheme="unit", substeps=2, L=None):
    """Measured output harmonics minus simulated ones, weighted and stacked over tests."""
    L = exp.L if L is None else L
    N = exp.N
    per = []
    for j in range(exp.M):
        om = exp.omega[j]
        if exp.control == "displacement":
            y = simulate_displacement(p, exp.mass, exp.x[j], om, substeps, L)
            per.append(exp.F[j] - project(y, N))
        elif exp.mass == 0.0:
            y = simulate_force_qs(p, exp.F[j], om, substeps, L)
            per.append(exp.x[j] - project(y, N))
        else:
            y = simulate_force_mass(p, exp.mass, exp.F[j], om, substeps, L)
            per.append(exp.x[j] - project(y, N))
    return _stack(exp, per, scheme)


# ---------------------------------------------------------------------------
# Time-domain residual: z along a displacement path (kernels.path_z), from rest
# ---------------------------------------------------------------------------

def _path_g(z, sx, alpha, beta, gamma, n):
    """(g, dg/dz, d2g/dz2) of dz/dx = g(z) = alpha - (beta sx sgn z + gamma) |z|^n."""
    a = max(abs(z), 1e-300)
    sz = 1.0 if z > 0 else -1.0
    q = beta * sx * sz + gamma
    return alpha - q * a ** n, -n * q * a ** (n - 1) * sz, -n * (n - 1) * q * a ** (n - 2)


def _phi1(w):
    return 1.0 + w / 2 + w * w / 6 if abs(w) < 1e-4 else (math.exp(w) - 1.0) / w


def _kind(g, lam, G, h, ztol):
    w = lam * h
    if w <= 0.5 and w ** 4 * h * abs(g) <= 120 * ztol:
        return 0
    if h ** 3 * abs(G) * g * g <= 6 * ztol:
        return 1
    return -1


def _sizes(g, lam, G, ztol):
    g, lam = max(abs(g), 1e-300), max(lam, 1e-300)
    h_rk = min(math.exp(0.2 * math.log(120 * ztol / (lam ** 4 * g))), 0.5 / lam)
    h_ere = math.exp(math.log(6 * ztol / (max(abs(G), 1e-300) * g * g)) / 3)
    return h_rk, h_ere


def _rk4(z, d, g0, sx, alpha, beta, gamma, n):
    """One RK4 step over d from z (g0 = g(z)): (the new z, g and dg/dz at the last stage)."""
    f = lambda zz: _path_g(zz, sx, alpha, beta, gamma, n)
    k2 = f(z + 0.5 * d * g0)[0]
    k3 = f(z + 0.5 * d * k2)[0]
    k4, J4, _ = f(z + d * k3)
    return z + d * (g0 + 2 * (k2 + k3) + k4) / 6, k4, J4


def path_z(p, nodes, at, z0, ztol, max_substeps=4096):
    """z at the nodes ``at`` along the path ``nodes``: the algorithm of kernels.path_z written
    from its description (a node interval in one RK4 step when its first and last stages
    allow it; else steps of RK4 or exponential Rosenbrock-Euler z + h phi1(h J) g, sized by
    the local error estimates at the start and the predicted end), in plain Python."""
    alpha, beta, gamma, n = (float(v) for v in p[1:5])
    z = float(z0)
    out = [z]
    want = set(int(i) for i in at[1:])
    for q in range(len(nodes) - 1):
        dx = float(nodes[q + 1] - nodes[q])
        if dx != 0.0:
            sx = 1.0 if dx > 0 else -1.0
            left, hmin = abs(dx), abs(dx) / max_substeps
            while left > 0.0:
                g0, J0, G0 = _path_g(z, sx, alpha, beta, gamma, n)
                h = left
                kind = _kind(g0, abs(J0), G0, h, ztol)
                if kind == 0:  # the whole interval in one RK4 step, if its last stage agrees
                    zt, g4, J4 = _rk4(z, sx * h, g0, sx, alpha, beta, gamma, n)
                    if _kind(max(abs(g0), abs(g4)), max(abs(J0), abs(J4)), 0.0, h, ztol) == 0 and math.isfinite(zt):
                        z, left = zt, 0.0
                        continue
                    kind = -1
                if kind < 0:
                    h_rk, h_ere = _sizes(g0, abs(J0), G0, ztol)
                    h = max(min(left, max(h_rk, h_ere)), hmin)
                    kind = 0 if h_rk >= h_ere and h <= h_rk else 1
                g1, J1, G1 = _path_g(z + sx * h * g0 * _phi1(sx * h * J0), sx, alpha, beta, gamma, n)
                gm, lm, Gm = max(abs(g0), abs(g1)), max(abs(J0), abs(J1)), max(abs(G0), abs(G1))
                kind = _kind(gm, lm, Gm, h, ztol)
                if kind < 0:
                    h_rk, h_ere = _sizes(gm, lm, Gm, ztol)
                    h = max(min(h, max(h_rk, h_ere)), hmin)
                    kind = 0 if h_rk >= h_ere and h <= h_rk else 1
                if left - h <= 1e-9 * abs(dx):
                    h = left
                d = sx * h
                if kind == 0:
                    z = _rk4(z, d, g0, sx, alpha, beta, gamma, n)[0]
                else:
                    z = z + d * g0 * _phi1(d * J0)
                left = left - h if h < left else 0.0
        if q + 1 in want:
            out.append(z)
    return np.array(out)


def time_force(p, m, t, x, z):
    """F = m xddot + F0 + b x + c xdot + z at the samples, derivatives from the quintic spline."""
    from scipy.interpolate import make_interp_spline
    spl = make_interp_spline(t, x, k=5)
    b, c, F0 = float(p[0]), float(p[5]), float(p[6])
    return m * spl(t, 2) + F0 + b * np.asarray(x) + c * spl(t, 1) + z


# ---------------------------------------------------------------------------
# An independent integrator of a displacement-controlled test (adaptive, from rest)
# ---------------------------------------------------------------------------

def solve_ivp_record(p, amplitude, frequency, periods, samples_per_period, warmup=5, rtol=1e-11):
    """Noise-free force of a Bouc-Wen element (eq. 3, p = (b, alpha, beta, gamma, n)) driven
    by x = A sin(w t) from rest (z = 0), by scipy's adaptive DOP853 at tight tolerances,
    one reversal to the next (|xdot| is smooth between them); the first ``warmup`` periods
    are simulated and dropped (the start-up). Sampled at fs = samples_per_period x f (need
    not be whole), covering ``periods`` whole periods. Returns (t, x, F), t from 0."""
    from scipy.integrate import solve_ivp

    b, alpha, beta, gamma, n = (float(a) for a in p)
    w, T = 2 * np.pi * frequency, 1.0 / frequency
    t0 = warmup * T
    ts = t0 + np.arange(int(np.ceil(periods * samples_per_period - 1e-9)) + 1) / (samples_per_period * frequency)

    def rhs(t, z):
        xd = amplitude * w * np.cos(w * t)
        return [xd * (alpha - (beta * np.sign(xd) * np.sign(z[0]) + gamma) * abs(z[0]) ** n)]

    turns = (np.pi / 2 + np.pi * np.arange(2 * (warmup + periods) + 4)) / w
    edges = np.r_[0.0, turns[turns < ts[-1]], ts[-1]]
    z, out = 0.0, np.empty(ts.size)
    for a, e in zip(edges[:-1], edges[1:]):
        inside = np.flatnonzero((ts >= a) & (ts < e))
        sol = solve_ivp(rhs, (a, e), [z], method="DOP853", rtol=rtol, atol=rtol * 1e-2, t_eval=np.r_[ts[inside], e])
        out[inside] = sol.y[0, :-1]
        z = float(sol.y[0, -1])
    out[-1] = z  # the last sample is the last edge
    x = amplitude * np.sin(w * ts)
    return ts - t0, x, b * x + out
