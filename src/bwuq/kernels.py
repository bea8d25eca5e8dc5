"""Compiled kernels: pure functions over arrays, nothing else in the package reaches inside.

Parameter vector ``p = (b, alpha, beta, gamma, n, c)`` (eq. 3 plus viscous c); the
Jacobian columns follow the same order. Time signals of one test are sampled on one
period at ``L`` points; harmonic vectors use the layout of eqs. (8)-(9) and are obtained
by the projection matrix ``P`` (shape ``(2N+1, L)``) built in :mod:`bwuq.signals`.

Integration is classical RK4 with ``s`` steps per sample interval; inputs are given on
the half-step grid (``2 s L + 1`` points for one period, end point included), so the
kernels never interpolate.
"""

import numpy as np
from numba import njit

NP = 6  # b, alpha, beta, gamma, n, c
TINY = 1e-300


@njit(cache=True, inline="always")
def _powlog(z, n):
    """|z|^n and ln|z| with |z| floored away from zero."""
    a = abs(z)
    if a < TINY:
        a = TINY
    la = np.log(a)
    return np.exp(n * la), la, a


@njit(cache=True, inline="always")
def reg_sign(z, v):
    """Regularised signum S(z) and S'(z), eqs. (16)-(17)."""
    a = abs(z)
    if a >= v:
        return (1.0 if z > 0 else -1.0), 0.0
    return (2.0 - a / v) * z / v, (2.0 / v) * (1.0 - a / v)


# ---------------------------------------------------------------------------
# Equation residual: the determining function D(t), eq. (11), and dD/dp, eq. (15)
# ---------------------------------------------------------------------------

@njit(cache=True)
def determining_function(p, m, x, xd, xdd, xddd, F, Fd, v, D, G):
    """D(t) of eq. (11) on one period and, if ``G.shape[0]``, its derivatives dD/dp.

    ``z = F - b x - c xdot - m xddot`` and
    ``D = Fdot - m xdddot - c xddot - xdot [b + alpha - (beta sgn(xdot) S(z) + gamma) |z|^n]``.
    ``G`` has shape ``(L, 6)`` (columns b, alpha, beta, gamma, n, c) or ``(0, 6)``.
    """
    b, alpha, beta, gamma, n, c = p[0], p[1], p[2], p[3], p[4], p[5]
    L = x.shape[0]
    jac = G.shape[0] > 0
    for i in range(L):
        z = F[i] - b * x[i] - c * xd[i] - m * xdd[i]
        sx = 1.0 if xd[i] > 0 else (-1.0 if xd[i] < 0 else 0.0)
        S, dS = reg_sign(z, v)
        zn, lz, az = _powlog(z, n)
        q = beta * sx * S + gamma
        h = alpha - q * zn
        D[i] = Fd[i] - m * xddd[i] - c * xdd[i] - xd[i] * (b + h)
        if jac:
            sz = 1.0 if z > 0 else -1.0
            # dh/dz with the regularised signum differentiated as computed
            hz = -(beta * sx * dS * zn + q * n * zn / az * sz)
            G[i, 0] = -xd[i] + xd[i] * hz * x[i]            # dz/db = -x
            G[i, 1] = -xd[i]
            G[i, 2] = xd[i] * sx * S * zn
            G[i, 3] = xd[i] * zn
            G[i, 4] = xd[i] * q * zn * lz
            G[i, 5] = -xdd[i] + xd[i] * hz * xd[i]          # dz/dc = -xdot


@njit(cache=True)
def equation_residual(p, m, x, xd, xdd, xddd, F, Fd, v, P, sqrtw, r, J):
    """Weighted harmonic vectors of D(t) for M tests, eqs. (12), (18).

    Signals are ``(M, L)``; ``v`` is ``(M,)``; ``r`` is ``(M K,)`` with K = 2N+1; ``J`` is
    ``(M K, 6)`` or ``(0, 6)`` to skip the Jacobian.
    """
    M, L = x.shape
    K = P.shape[0]
    jac = J.shape[0] > 0
    D = np.empty(L)
    G = np.empty((L if jac else 0, NP))
    for j in range(M):
        determining_function(p, m, x[j], xd[j], xdd[j], xddd[j], F[j], Fd[j], v[j], D, G)
        w = sqrtw[j]
        for k in range(K):
            acc = 0.0
            for i in range(L):
                acc += P[k, i] * D[i]
            r[j * K + k] = w * acc
        if jac:
            PG = P @ G
            for k in range(K):
                for a in range(NP):
                    J[j * K + k, a] = w * PG[k, a]


# ---------------------------------------------------------------------------
# Hysteresis law and its derivatives (used by the simulators)
# ---------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _law(z, sx, alpha, beta, gamma, n, dh):
    """h = alpha - (beta sx sgn z + gamma)|z|^n with dz/dt = xdot h; dh = (dh/dz, dh/dalpha..n)."""
    zn, lz, az = _powlog(z, n)
    sz = 1.0 if z > 0 else -1.0
    q = beta * sx * sz + gamma
    dh[0] = -n * zn / az * (beta * sx + gamma * sz)
    dh[1] = 1.0
    dh[2] = -sx * sz * zn
    dh[3] = -zn
    dh[4] = -q * zn * lz
    return alpha - q * zn


# --- displacement control: state z, dz/dt = xdot h(z) ------------------------

@njit(cache=True, inline="always")
def _disp_rhs(z, sz0, sp, xd, p, f, dh):
    """Right-hand side of z and its sensitivities: to z0 (sz0) and to alpha..n (sp[4])."""
    sx = 1.0 if xd > 0 else (-1.0 if xd < 0 else 0.0)
    h = _law(z, sx, p[1], p[2], p[3], p[4], dh)
    fz = xd * dh[0]
    f[0] = xd * h
    f[1] = fz * sz0
    for a in range(4):
        f[2 + a] = fz * sp[a] + xd * dh[1 + a]


@njit(cache=True)
def disp_pass(p, xd_half, s, z0, sens, Z, S):
    """Integrate z over ``(len(xd_half)-1)//2`` RK4 steps from z0 (displacement control).

    Records at every ``s``-th step (including the start): ``Z[k]`` and, when ``sens``,
    ``S[k] = (dz/dz0, dz/dalpha, dz/dbeta, dz/dgamma, dz/dn)``.
    """
    nsteps = (xd_half.shape[0] - 1) // 2
    h = 1.0  # time enters only through xdot dt: xd_half is pre-multiplied by the step
    y = np.zeros(6)
    y[0] = z0
    y[1] = 1.0
    k1 = np.empty(6); k2 = np.empty(6); k3 = np.empty(6); k4 = np.empty(6)
    yt = np.empty(6)
    dh = np.empty(5)
    nv = 6 if sens else 1
    Z[0] = z0
    if sens:
        for a in range(5):
            S[0, a] = y[1 + a]
    for q in range(nsteps):
        xa = xd_half[2 * q]
        xm = xd_half[2 * q + 1]
        xb = xd_half[2 * q + 2]
        _disp_rhs(y[0], y[1], y[2:], xa, p, k1, dh)
        for a in range(nv):
            yt[a] = y[a] + 0.5 * h * k1[a]
        _disp_rhs(yt[0], yt[1], yt[2:], xm, p, k2, dh)
        for a in range(nv):
            yt[a] = y[a] + 0.5 * h * k2[a]
        _disp_rhs(yt[0], yt[1], yt[2:], xm, p, k3, dh)
        for a in range(nv):
            yt[a] = y[a] + h * k3[a]
        _disp_rhs(yt[0], yt[1], yt[2:], xb, p, k4, dh)
        for a in range(nv):
            y[a] += h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])
        if (q + 1) % s == 0:
            i = (q + 1) // s
            Z[i] = y[0]
            if sens:
                for a in range(5):
                    S[i, a] = y[1 + a]


@njit(cache=True)
def disp_periodic(p, xd_half, s, z0, tol, maxit, Z, S):
    """Periodic steady state of z by Newton shooting on z(0) (displacement control).

    ``xd_half`` holds xdot * dt on the half-step grid of one period. Returns
    ``(z0, iterations)``; iterations = -1 when not converged. On return ``Z`` is the
    periodic z at the L+1 sample instants and ``S[:, 1:]`` its sensitivities to
    alpha, beta, gamma, n (steady-state, i.e. including the shift of z0).
    """
    L = Z.shape[0] - 1
    if z0 == 0.0:
        # cold start: one period from rest first (the period map contracts), which also
        # keeps the sensitivities away from the singular |z|^(n-1) at z = 0 when n < 1
        disp_pass(p, xd_half, s, z0, False, Z, S)
        z0 = Z[L]
    for it in range(maxit):
        disp_pass(p, xd_half, s, z0, True, Z, S)
        G = Z[L] - z0
        dG = S[L, 0] - 1.0
        if not (np.isfinite(G) and np.isfinite(dG)) or dG == 0.0:
            return z0, -1
        dz = -G / dG
        scale = max(abs(Z[L]), abs(z0), 1e-30)
        if abs(dz) <= tol * scale:
            # first-order correction to the fixed point: error O(dz^2)
            dz0dp = np.empty(4)
            for a in range(4):
                dz0dp[a] = -S[L, 1 + a] / dG
            for i in range(L + 1):
                Z[i] += S[i, 0] * dz
                for a in range(4):
                    S[i, 1 + a] += S[i, 0] * dz0dp[a]
            return z0 + dz, it + 1
        z0 = z0 + dz
    return z0, -1


@njit(cache=True)
def output_residual_disp(p, m, x, xd, xdd, xd_half, s, Fh, P, sqrtw, z0, tol, r, J, status):
    """Measured force harmonics minus simulated ones, displacement control, M tests.

    ``x, xd, xdd``: (M, L) input at the sample instants; ``xd_half``: (M, 2 s L + 1)
    xdot * dt on the half-step grid; ``Fh``: (M, K) measured force harmonics; ``z0``:
    (M,) start guesses, updated in place; ``status``: (M,) Newton iterations or -1.
    """
    M, L = x.shape
    K = P.shape[0]
    jac = J.shape[0] > 0
    b, c = p[0], p[5]
    Z = np.empty(L + 1)
    S = np.empty((L + 1, 5))
    Ft = np.empty(L)
    G = np.empty((L, NP))
    for j in range(M):
        z0[j], status[j] = disp_periodic(p, xd_half[j], s, z0[j], tol, 50, Z, S)
        for i in range(L):
            Ft[i] = m * xdd[j, i] + b * x[j, i] + c * xd[j, i] + Z[i]
        w = sqrtw[j]
        for k in range(K):
            acc = 0.0
            for i in range(L):
                acc += P[k, i] * Ft[i]
            r[j * K + k] = w * (Fh[j, k] - acc)
        if jac:
            for i in range(L):
                G[i, 0] = x[j, i]
                G[i, 1] = S[i, 1]
                G[i, 2] = S[i, 2]
                G[i, 3] = S[i, 3]
                G[i, 4] = S[i, 4]
                G[i, 5] = xd[j, i]
            PG = P @ G
            for k in range(K):
                for a in range(NP):
                    J[j * K + k, a] = -w * PG[k, a]


# --- force control without mass or viscosity: state z, dz/dt = Fdot h / (b + h) ------

@njit(cache=True, inline="always")
def _fqs_rhs(y, Fd, p, f, dh):
    """y = (z, dz/dz0, dz/db, dz/dalpha, dz/dbeta, dz/dgamma, dz/dn)."""
    b = p[0]
    sx = 1.0 if Fd > 0 else (-1.0 if Fd < 0 else 0.0)
    h = _law(y[0], sx, p[1], p[2], p[3], p[4], dh)
    den = b + h
    g = 1.0 / (den * den)
    f[0] = Fd * h / den
    fz = Fd * b * g * dh[0]
    f[1] = fz * y[1]
    f[2] = fz * y[2] - Fd * h * g
    for a in range(4):
        f[3 + a] = fz * y[3 + a] + Fd * b * g * dh[1 + a]
    return den


@njit(cache=True)
def force_qs_pass(p, Fd_half, s, z0, sens, Z, S):
    """Integrate z over one pass, quasi-static force control (m = 0, c = 0).

    ``Fd_half``: Fdot * dt on the half-step grid. ``S[k]`` = dz/d(z0, b, alpha, beta,
    gamma, n). Returns False when b + h <= 0 somewhere (no unique displacement).
    """
    nsteps = (Fd_half.shape[0] - 1) // 2
    y = np.zeros(7)
    y[0] = z0
    y[1] = 1.0
    k1 = np.empty(7); k2 = np.empty(7); k3 = np.empty(7); k4 = np.empty(7)
    yt = np.empty(7)
    dh = np.empty(5)
    nv = 7 if sens else 1
    ok = True
    Z[0] = z0
    if sens:
        for a in range(6):
            S[0, a] = y[1 + a]
    for q in range(nsteps):
        fa = Fd_half[2 * q]
        fm = Fd_half[2 * q + 1]
        fb = Fd_half[2 * q + 2]
        d1 = _fqs_rhs(y, fa, p, k1, dh)
        for a in range(nv):
            yt[a] = y[a] + 0.5 * k1[a]
        d2 = _fqs_rhs(yt, fm, p, k2, dh)
        for a in range(nv):
            yt[a] = y[a] + 0.5 * k2[a]
        d3 = _fqs_rhs(yt, fm, p, k3, dh)
        for a in range(nv):
            yt[a] = y[a] + k3[a]
        d4 = _fqs_rhs(yt, fb, p, k4, dh)
        if d1 <= 0 or d2 <= 0 or d3 <= 0 or d4 <= 0:
            ok = False
        for a in range(nv):
            y[a] += (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a]) / 6.0
        if (q + 1) % s == 0:
            i = (q + 1) // s
            Z[i] = y[0]
            if sens:
                for a in range(6):
                    S[i, a] = y[1 + a]
    return ok


@njit(cache=True)
def force_qs_periodic(p, Fd_half, s, z0, tol, maxit, Z, S):
    """Periodic steady state, quasi-static force control; as :func:`disp_periodic`.

    ``S[:, 1:]`` = steady-state dz/d(b, alpha, beta, gamma, n).
    """
    L = Z.shape[0] - 1
    if z0 == 0.0:  # cold start, as in disp_periodic
        force_qs_pass(p, Fd_half, s, z0, False, Z, S)
        z0 = Z[L]
    for it in range(maxit):
        ok = force_qs_pass(p, Fd_half, s, z0, True, Z, S)
        if not ok:
            return z0, -1
        G = Z[L] - z0
        dG = S[L, 0] - 1.0
        if not (np.isfinite(G) and np.isfinite(dG)) or dG == 0.0:
            return z0, -1
        dz = -G / dG
        scale = max(abs(Z[L]), abs(z0), 1e-30)
        if abs(dz) <= tol * scale:
            dz0dp = np.empty(5)
            for a in range(5):
                dz0dp[a] = -S[L, 1 + a] / dG
            for i in range(L + 1):
                Z[i] += S[i, 0] * dz
                for a in range(5):
                    S[i, 1 + a] += S[i, 0] * dz0dp[a]
            return z0 + dz, it + 1
        z0 = z0 + dz
    return z0, -1


@njit(cache=True)
def output_residual_force_qs(p, F, Fd_half, s, xh, P, sqrtw, z0, tol, r, J, status):
    """Measured displacement harmonics minus simulated, quasi-static force control.

    x = (F - z) / b. ``F``: (M, L) input force at the sample instants.
    """
    M, L = F.shape
    K = P.shape[0]
    jac = J.shape[0] > 0
    b = p[0]
    Z = np.empty(L + 1)
    S = np.empty((L + 1, 6))
    xt = np.empty(L)
    G = np.zeros((L, NP))
    for j in range(M):
        z0[j], status[j] = force_qs_periodic(p, Fd_half[j], s, z0[j], tol, 50, Z, S)
        for i in range(L):
            xt[i] = (F[j, i] - Z[i]) / b
        w = sqrtw[j]
        for k in range(K):
            acc = 0.0
            for i in range(L):
                acc += P[k, i] * xt[i]
            r[j * K + k] = w * (xh[j, k] - acc)
        if jac:
            for i in range(L):
                G[i, 0] = -xt[i] / b - S[i, 1] / b
                for a in range(4):
                    G[i, 1 + a] = -S[i, 2 + a] / b
            PG = P @ G
            for k in range(K):
                for a in range(NP):
                    J[j * K + k, a] = -w * PG[k, a]


# --- force control with mass: state (x, v, z), eq. (7) ------------------------------

@njit(cache=True, inline="always")
def _mass_rhs(y, F, p, m, sens, f, dh):
    """y = (x, v, z, Phi (3x3, row-major), S (3x6, row-major)); f = dy/dt."""
    b, c = p[0], p[5]
    x, v, z = y[0], y[1], y[2]
    sx = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
    h = _law(z, sx, p[1], p[2], p[3], p[4], dh)
    f[0] = v
    f[1] = (F - b * x - c * v - z) / m
    f[2] = v * h
    if not sens:
        return
    # A = d(rhs)/d(state)
    a10 = -b / m
    a11 = -c / m
    a12 = -1.0 / m
    a21 = h
    a22 = v * dh[0]
    # Phi' = A Phi
    for col in range(3):
        p0 = y[3 + col]
        p1 = y[6 + col]
        p2 = y[9 + col]
        f[3 + col] = p1
        f[6 + col] = a10 * p0 + a11 * p1 + a12 * p2
        f[9 + col] = a21 * p1 + a22 * p2
    # S' = A S + B, columns b, alpha, beta, gamma, n, c
    for col in range(6):
        s0 = y[12 + col]
        s1 = y[18 + col]
        s2 = y[24 + col]
        f[12 + col] = s1
        f[18 + col] = a10 * s0 + a11 * s1 + a12 * s2
        f[24 + col] = a21 * s1 + a22 * s2
    f[18 + 0] += -x / m
    f[18 + 5] += -v / m
    for a in range(4):
        f[24 + 1 + a] += v * dh[1 + a]


@njit(cache=True)
def mass_pass(p, m, F_half, dt, s, y0, sens, Y, S):
    """Integrate (x, v, z) from ``y0`` with RK4 step ``dt`` (force control with mass).

    Records every ``s``-th step: ``Y[k]`` = (x, v, z) and, when ``sens``, ``S[k]`` =
    27 numbers: Phi = d state/d y0 (3x3 row-major) then d state/dp (3x6 row-major).
    """
    nsteps = (F_half.shape[0] - 1) // 2
    nv = 30 if sens else 3
    y = np.zeros(30)
    y[0] = y0[0]
    y[1] = y0[1]
    y[2] = y0[2]
    y[3] = 1.0
    y[7] = 1.0
    y[11] = 1.0
    k1 = np.empty(30); k2 = np.empty(30); k3 = np.empty(30); k4 = np.empty(30)
    yt = np.empty(30)
    dh = np.empty(5)
    for a in range(3):
        Y[0, a] = y[a]
    if sens:
        for a in range(27):
            S[0, a] = y[3 + a]
    for q in range(nsteps):
        _mass_rhs(y, F_half[2 * q], p, m, sens, k1, dh)
        for a in range(nv):
            yt[a] = y[a] + 0.5 * dt * k1[a]
        _mass_rhs(yt, F_half[2 * q + 1], p, m, sens, k2, dh)
        for a in range(nv):
            yt[a] = y[a] + 0.5 * dt * k2[a]
        _mass_rhs(yt, F_half[2 * q + 1], p, m, sens, k3, dh)
        for a in range(nv):
            yt[a] = y[a] + dt * k3[a]
        _mass_rhs(yt, F_half[2 * q + 2], p, m, sens, k4, dh)
        for a in range(nv):
            y[a] += dt / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])
        if (q + 1) % s == 0:
            i = (q + 1) // s
            for a in range(3):
                Y[i, a] = y[a]
            if sens:
                for a in range(27):
                    S[i, a] = y[3 + a]


@njit(cache=True)
def mass_periodic(p, m, F_half, dt, s, y0, tol, maxit, Y, S):
    """Periodic steady state of (x, v, z) by Newton shooting, force control with mass.

    On return ``Y`` is the periodic state at the L+1 instants and ``S[:, 9:]`` the
    steady-state d state/dp (3x6 row-major). Returns iterations, or -1.
    """
    L = Y.shape[0] - 1
    A = np.empty((3, 3))
    g = np.empty(3)
    if y0[0] == 0.0 and y0[1] == 0.0 and y0[2] == 0.0:
        # cold start: a few periods from rest bring the shooting into its basin
        for _ in range(3):
            mass_pass(p, m, F_half, dt, s, y0, False, Y, S)
            for a in range(3):
                y0[a] = Y[L, a]
    for it in range(maxit):
        mass_pass(p, m, F_half, dt, s, y0, True, Y, S)
        for a in range(3):
            g[a] = Y[L, a] - y0[a]
            for b_ in range(3):
                A[a, b_] = S[L, 3 * a + b_] - (1.0 if a == b_ else 0.0)
        if not np.all(np.isfinite(g)) or not np.all(np.isfinite(A)):
            return -1
        d = np.linalg.solve(A, -g)
        small = True
        for a in range(3):
            scale = max(np.max(np.abs(Y[:, a])), 1e-30)
            if abs(d[a]) > tol * scale:
                small = False
        if small:
            # fixed-point shift and steady-state parameter sensitivities
            B = np.empty((3, 6))
            for a in range(3):
                for k in range(6):
                    B[a, k] = -S[L, 9 + 6 * a + k]
            dy0dp = np.linalg.solve(A, B)
            for i in range(L + 1):
                Phi = S[i, :9].reshape((3, 3))
                sh = Phi @ d
                corr = Phi @ dy0dp
                for a in range(3):
                    Y[i, a] += sh[a]
                    for k in range(6):
                        S[i, 9 + 6 * a + k] += corr[a, k]
            for a in range(3):
                y0[a] += d[a]
            return it + 1
        for a in range(3):
            y0[a] += d[a]
    return -1


@njit(cache=True)
def output_residual_mass(p, m, F_half, dt, s, xh, P, sqrtw, y0, tol, r, J, status):
    """Measured displacement harmonics minus simulated, force control with mass.

    ``F_half``: (M, 2 s L + 1) force on the half-step grid; ``dt``: (M,) RK4 steps;
    ``y0``: (M, 3) start guesses of (x, v, z), updated in place.
    """
    M = F_half.shape[0]
    K, L = P.shape
    jac = J.shape[0] > 0
    Y = np.empty((L + 1, 3))
    S = np.empty((L + 1, 27))
    xt = np.empty(L)
    G = np.empty((L, NP))
    for j in range(M):
        status[j] = mass_periodic(p, m, F_half[j], dt[j], s, y0[j], tol, 50, Y, S)
        for i in range(L):
            xt[i] = Y[i, 0]
        w = sqrtw[j]
        for k in range(K):
            acc = 0.0
            for i in range(L):
                acc += P[k, i] * xt[i]
            r[j * K + k] = w * (xh[j, k] - acc)
        if jac:
            for i in range(L):
                for a in range(NP):
                    G[i, a] = S[i, 9 + a]
            PG = P @ G
            for k in range(K):
                for a in range(NP):
                    J[j * K + k, a] = -w * PG[k, a]
