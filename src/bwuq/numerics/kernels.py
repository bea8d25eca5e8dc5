"""Compiled kernels: pure functions over arrays, nothing else in the package reaches inside.

Parameter vector ``p = (b, alpha, beta, gamma, n, c, F0)`` (eq. 3 plus viscous c and
force offset F0, ``r = F0 + b x + c xdot + z``); the Jacobian columns follow the same
order. Time signals of one test are sampled on one
period at ``L`` points; harmonic vectors use the layout of eqs. (8)-(9) and are obtained
by the projection matrix ``P`` (shape ``(2N+1, L)``) built in :mod:`bwuq.data.signals`.

Integration is classical RK4 with ``s`` steps per sample interval; inputs are given on
the half-step grid (``2 s L + 1`` points for one period, end point included), so the
kernels never interpolate.
"""

import numpy as np
import llvmlite.binding as _llvm
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

NP = 7  # b, alpha, beta, gamma, n, c, F0
# Shooting iterations of the residual kernels (callers pass it: a constant written inside a
# kernel would be typed as a literal, and every kernel it calls compiled a second time)
MAXIT = 50
TINY = 1e-300

# Compilation: no ZeroDivisionError checks (a branch that keeps loops from vectorising)
# and fused multiply-adds; no other fast-math licence.
_JIT = dict(cache=True, error_model="numpy", fastmath={"contract"})

# The RK4 kernels are one long dependency chain per test (a log, an exp and a division per
# stage). LLVM vectorises their loops over tests, but its cost model does not interleave
# them, and consecutive vector iterations are too long to overlap in the CPU. Four
# interleaved iterations give it independent chains to overlap: 1.5x on a shooting pass
# (benchmarks/). The option is process-wide and only changes how loops are unrolled.
_llvm.set_option("", "--force-vector-interleave=4")


# --- log and exp that LLVM can vectorise -----------------------------------------
#
# Calls to libm's log and exp stay scalar inside a vectorised loop (there is no vector
# math library here); these branch-free versions of fdlibm's e_log.c and e_exp.c, with
# the same polynomials, vectorise and agree with libm to 1 ulp (tests/test_kernels.py).
# They serve the loops over tests of the RK4 kernels; scalar loops (the determining
# function, the mass kernels) keep libm's, which is faster there (benchmarks/README.md).

@intrinsic
def _as_int(typingctx, x):
    """The bits of a float64 as an int64."""
    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.int64(types.float64), codegen


@intrinsic
def _as_float(typingctx, k):
    """The float64 whose bits are the int64 k."""
    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen


LN2_HI, LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10  # ln 2 = LN2_HI + LN2_LO
INV_LN2 = 1.44269504088896338700e+00
LG1, LG2, LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
LG4, LG5 = 2.222219843214978396e-01, 1.818357216161805012e-01
LG6, LG7 = 1.531383769920937332e-01, 1.479819860511658591e-01
EP1, EP2, EP3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
EP4, EP5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08
SQRT_HALF_BITS = 0x3FE6A09E667F3BCD  # the bits of sqrt(1/2)


@njit(inline="always", **_JIT)
def flog(a):
    """ln a for a positive normal float; inf and NaN pass through."""
    ia = _as_int(a)
    k = (ia - SQRT_HALF_BITS) >> 52  # a = 2^k m with m in [sqrt(1/2), sqrt(2))
    f = _as_float(ia - (k << 52)) - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    R = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7))) + w * (LG2 + w * (LG4 + w * LG6))
    hfsq = 0.5 * f * f
    dk = float(k)
    la = dk * LN2_HI - ((hfsq - (s * (hfsq + R) + dk * LN2_LO)) - f)
    return la if ia < 0x7FF0000000000000 else a


@njit(inline="always", **_JIT)
def fexp(x):
    """e^x; 0 below -708 (the subnormal range is flushed), inf above 709.78."""
    xc = min(max(x, -708.0), 709.78)
    kf = np.floor(xc * INV_LN2 + 0.5)  # x = k ln2 + r, |r| <= ln2 / 2
    hi = xc - kf * LN2_HI
    lo = kf * LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (EP1 + t * (EP2 + t * (EP3 + t * (EP4 + t * EP5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    k = np.int64(kf)
    e = y * _as_float((k + 1023) << 52) if k < 1024 else y * 2.0 * _as_float((k + 1022) << 52)
    return 0.0 if x < -708.0 else (np.inf if x > 709.78 else e)


@njit(inline="always", **_JIT)
def _powlog(z, n):
    """|z|^n and ln|z| with |z| floored away from zero."""
    a = abs(z)
    if a < TINY:
        a = TINY
    la = np.log(a)
    return np.exp(n * la), la, a


@njit(inline="always", **_JIT)
def reg_sign(z, v):
    """Regularised signum S(z) and S'(z), eqs. (16)-(17)."""
    a = abs(z)
    if a >= v:
        return (1.0 if z > 0 else -1.0), 0.0
    return (2.0 - a / v) * z / v, (2.0 / v) * (1.0 - a / v)


# ---------------------------------------------------------------------------
# Equation residual: the determining function D(t), eq. (11), and dD/dp, eq. (15)
# ---------------------------------------------------------------------------

@njit(**_JIT)
def determining_function(p, m, x, xd, xdd, xddd, F, Fd, v, D, G):
    """D(t) of eq. (11) on one period and, if ``G.shape[0]``, its derivatives dD/dp.

    ``z = F - F0 - b x - c xdot - m xddot`` and
    ``D = Fdot - m xdddot - c xddot - xdot [b + alpha - (beta sgn(xdot) S(z) + gamma) |z|^n]``.
    ``G`` has shape ``(L, 7)`` (columns b, alpha, beta, gamma, n, c, F0) or ``(0, 7)``.
    """
    b, alpha, beta, gamma, n, c, F0 = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    L = x.shape[0]
    jac = G.shape[0] > 0
    for i in range(L):
        z = F[i] - F0 - b * x[i] - c * xd[i] - m * xdd[i]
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
            G[i, 6] = xd[i] * hz                            # dz/dF0 = -1


@njit(**_JIT)
def equation_residual(p, m, x, xd, xdd, xddd, F, Fd, v, P, sqrtw, r, J):
    """Weighted harmonic vectors of D(t) for M tests, eqs. (12), (18).

    Signals are ``(M, L)``; ``v`` is ``(M,)``; ``r`` is ``(M K,)`` with K = 2N+1; ``J`` is
    ``(M K, 7)`` or ``(0, 7)`` to skip the Jacobian.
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

@njit(inline="always", **_JIT)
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


# --- scalar periodic problems: displacement control and quasi-static force control ----
#
# Both have one state z. All M tests are integrated together, step by step, so that the
# CPU overlaps the independent log/exp chains of different tests (the kernels are bound
# by the latency of |z|^n otherwise). Inputs ``u`` are time-major: (2 s L + 1, M).

@njit(inline="always", **_JIT)
def _scalar_f(mode, z, u, b, alpha, beta, gamma, n):
    """dz/dt (times dt) and its derivatives: (f, df/dz, df/db, df/dalpha, df/dbeta, df/dgamma,
    df/dn, b + h).

    mode 0, displacement control: f = u h(z), u = xdot dt.
    mode 1, quasi-static force control: f = u h / (b + h), u = Fdot dt, sgn(xdot) = sgn(Fdot)
    (valid while b + h > 0).
    """
    sx = 1.0 if u > 0 else (-1.0 if u < 0 else 0.0)
    a = abs(z)
    if a < TINY:
        a = TINY
    la = flog(a)
    zn = fexp(n * la)
    sz = 1.0 if z > 0 else -1.0
    q = beta * sx * sz + gamma
    h = alpha - q * zn
    hz = -n * zn / a * (beta * sx + gamma * sz)
    if mode == 0:
        return u * h, u * hz, 0.0, u, -u * sx * sz * zn, -u * zn, -u * q * zn * la, 1.0
    den = b + h
    g = u * b / (den * den)  # df/dh
    return (u * h / den, g * hz, -u * h / (den * den), g, -g * sx * sz * zn, -g * zn, -g * q * zn * la, den)


@njit(inline="always", **_JIT)
def scalar_pass(mode, pp, u, g, mark, z0, Z, S0, S, Send, active, bad):
    """RK4 over ``(u.shape[0] - 1) // 2`` steps for every test (column of ``u``) from ``z0``.

    ``mode`` 0: displacement control, u = xdot dt; 1: quasi-static force control, u =
    Fdot dt; step q of column j takes u[2q..2q+2, j] times ``g[q, j]`` (1 on a uniform grid
    whose u holds dt; on a stiffness schedule u holds xdot T/L and g = 1/s for the s steps
    of the sample interval; 0: a padding step, the identity). ``pp`` (6, M): the parameters
    of each column (the same for every test of one evaluation; different columns are
    different walkers in a batch). Storage is time-major. The start, and every step q with
    ``mark[q, j] = k > 0``, records ``Z[k, j]``, ``S0[k, j]`` = dz/dz0 and, if
    ``S.shape[0]``, ``S[k, :, j]`` = dz/d(z0, b, alpha, beta, gamma, n), the forward
    derivative of the RK4 map itself; ``Send[j, :]`` gets the latter at the end. Tests
    advance together step by step in one loop over tests, which LLVM vectorises (the cost
    is that of all M tests whatever ``active`` says; only the tests with ``active[j]`` are
    updated). ``bad[j]`` is set where b + h <= 0 was met (mode 1:
    no unique displacement) or z became non-finite.
    """
    nh, M = u.shape
    nsteps = (nh - 1) // 2
    sens = S.shape[0] > 0
    # private copies: LLVM then knows no store in the loop touches them (it vectorises)
    pb, pal, pbe, pga, pn = pp[0].copy(), pp[1].copy(), pp[2].copy(), pp[3].copy(), pp[4].copy()
    act = active.copy()
    dmin = np.full(M, np.inf)  # smallest b + h met (mode 1)
    marked = np.zeros(nsteps, dtype=np.bool_)  # a step after which some column records
    for q in range(nsteps):
        for j in range(M):
            if mark[q, j] > 0:
                marked[q] = True
    y = np.zeros((7, M))
    for j in range(M):
        if not active[j]:
            continue
        y[0, j] = z0[j]
        y[1, j] = 1.0
        Z[0, j] = z0[j]
        S0[0, j] = 1.0
        if sens:
            S[0, 0, j] = 1.0
            for a in range(1, 6):
                S[0, a, j] = 0.0
    for q in range(nsteps):
        for j in range(M):  # written so that LLVM vectorises across tests (masked)
            if not act[j]:
                continue
            b = pb[j]; al = pal[j]; be = pbe[j]; ga = pga[j]; n = pn[j]
            z = y[0, j]; s0 = y[1, j]; sb = y[2, j]; sa = y[3, j]; sB = y[4, j]; sg = y[5, j]; sn = y[6, j]
            gq = g[q, j]
            ua = u[2 * q, j] * gq
            um = u[2 * q + 1, j] * gq
            ue = u[2 * q + 2, j] * gq
            f, fz, fb, fa, fB, fg, fn, d1 = _scalar_f(mode, z, ua, b, al, be, ga, n)
            k1 = f; k10 = fz * s0; k1b = fz * sb + fb; k1a = fz * sa + fa; k1B = fz * sB + fB
            k1g = fz * sg + fg; k1n = fz * sn + fn
            f, fz, fb, fa, fB, fg, fn, d2 = _scalar_f(mode, z + 0.5 * k1, um, b, al, be, ga, n)
            k2 = f; k20 = fz * (s0 + 0.5 * k10); k2b = fz * (sb + 0.5 * k1b) + fb
            k2a = fz * (sa + 0.5 * k1a) + fa; k2B = fz * (sB + 0.5 * k1B) + fB
            k2g = fz * (sg + 0.5 * k1g) + fg; k2n = fz * (sn + 0.5 * k1n) + fn
            f, fz, fb, fa, fB, fg, fn, d3 = _scalar_f(mode, z + 0.5 * k2, um, b, al, be, ga, n)
            k3 = f; k30 = fz * (s0 + 0.5 * k20); k3b = fz * (sb + 0.5 * k2b) + fb
            k3a = fz * (sa + 0.5 * k2a) + fa; k3B = fz * (sB + 0.5 * k2B) + fB
            k3g = fz * (sg + 0.5 * k2g) + fg; k3n = fz * (sn + 0.5 * k2n) + fn
            f, fz, fb, fa, fB, fg, fn, d4 = _scalar_f(mode, z + k3, ue, b, al, be, ga, n)
            k4 = f; k40 = fz * (s0 + k30); k4b = fz * (sb + k3b) + fb
            k4a = fz * (sa + k3a) + fa; k4B = fz * (sB + k3B) + fB
            k4g = fz * (sg + k3g) + fg; k4n = fz * (sn + k3n) + fn
            dd = min(min(d1, d2), min(d3, d4)) + (0.0 if gq > 0.0 else np.inf)  # a padding step: none
            dmin[j] = min(dmin[j], dd)  # branch-free: keeps the loop vectorised
            y[0, j] = z + (k1 + 2.0 * (k2 + k3) + k4) / 6.0
            y[1, j] = s0 + (k10 + 2.0 * (k20 + k30) + k40) / 6.0
            y[2, j] = sb + (k1b + 2.0 * (k2b + k3b) + k4b) / 6.0
            y[3, j] = sa + (k1a + 2.0 * (k2a + k3a) + k4a) / 6.0
            y[4, j] = sB + (k1B + 2.0 * (k2B + k3B) + k4B) / 6.0
            y[5, j] = sg + (k1g + 2.0 * (k2g + k3g) + k4g) / 6.0
            y[6, j] = sn + (k1n + 2.0 * (k2n + k3n) + k4n) / 6.0
        if marked[q]:
            for j in range(M):
                i = mark[q, j]
                if i > 0 and active[j]:
                    Z[i, j] = y[0, j]
                    S0[i, j] = y[1, j]
            if sens:
                for a in range(6):
                    for j in range(M):
                        i = mark[q, j]
                        if i > 0 and active[j]:
                            S[i, a, j] = y[1 + a, j]
    for j in range(M):
        if active[j]:
            for a in range(6):
                Send[j, a] = y[1 + a, j]
            if dmin[j] <= 0.0 or not np.isfinite(y[0, j]):
                bad[j] = True


@njit(inline="always", **_JIT)
def _run_pass(mode, pp, u, g, mark, z0, Z, S0, S, Send, active, bad):
    """:func:`scalar_pass` through its compiled specialisation for the (constant) mode: one
    copy of the long vectorised loop per mode, however many passes call it (inlined at
    every call, the compile time grew with each call site)."""
    if mode == 0:
        pass_displacement(pp, u, g, mark, z0, Z, S0, S, Send, active, bad)
    else:
        pass_force_qs(pp, u, g, mark, z0, Z, S0, S, Send, active, bad)


@njit(inline="always", **_JIT)
def scalar_periodic(mode, pp, u, g, mark, z0, tol, maxit, Z, S0, S, status, dz0dp):
    """Periodic steady state of every test by Newton shooting on z(0), see :func:`scalar_pass`.

    ``z0`` (M,) start guesses, updated in place (a zero is a cold start: one period from
    rest first, which also keeps the sensitivities off the singular |z|^(n-1) at z = 0
    for n < 1). On return ``Z`` (L+1, M) is the periodic z and, if ``S.shape[0]``,
    ``S[:, 1:, :]`` its steady-state parameter sensitivities (the shift of z(0)
    included); ``status[j]`` is the number of Newton passes, -1 if test j did not
    converge; ``dz0dp`` (M, 5) receives dz(0)/d(b, alpha, beta, gamma, n), which lets the
    caller predict the next start. A Newton step |dz| <= sqrt(tol) |z| is taken to the
    fixed point by the linear correction, whose error is O(dz^2) ~ tol. Returns True when
    every test converged.
    """
    M = u.shape[1]
    L = Z.shape[0] - 1
    sens = S.shape[0] > 0
    active = np.zeros(M, dtype=np.bool_)
    bad = np.zeros(M, dtype=np.bool_)
    Send = np.zeros((M, 6))
    for j in range(M):
        active[j] = z0[j] == 0.0
        status[j] = -1
    if np.any(active):
        _run_pass(mode, pp, u, g, mark, z0, Z, S0, S[:0], Send, active, bad)
        for j in range(M):
            if active[j]:
                z0[j] = Z[L, j]
    stol = np.sqrt(tol)
    for j in range(M):
        active[j] = not bad[j]
    for it in range(maxit):
        # only the tests still iterating are integrated again; when few are left they are
        # gathered into a small problem (the vectorised pass costs all M tests otherwise)
        nact = 0
        for j in range(M):
            nact += active[j]
        if nact == 0:
            break
        if 4 * nact <= M:
            idx = np.nonzero(active)[0]
            badb = np.zeros(nact, dtype=np.bool_)
            Zb = np.empty((L + 1, nact))
            S0b = np.empty((L + 1, nact))
            Sb = np.empty((L + 1 if sens else 0, 6, nact))
            Sendb = np.empty((nact, 6))
            _run_pass(mode, np.ascontiguousarray(pp[:, idx]), np.ascontiguousarray(u[:, idx]),
                      np.ascontiguousarray(g[:, idx]), np.ascontiguousarray(mark[:, idx]), z0[idx],
                      Zb, S0b, Sb, Sendb, np.ones(nact, dtype=np.bool_), badb)
            for jj in range(nact):
                j = idx[jj]
                Z[:, j] = Zb[:, jj]
                S0[:, j] = S0b[:, jj]
                if sens:
                    S[:, :, j] = Sb[:, :, jj]
                Send[j] = Sendb[jj]
                bad[j] = badb[jj]
        else:
            _run_pass(mode, pp, u, g, mark, z0, Z, S0, S, Send, active, bad)
        for j in range(M):
            if not active[j]:
                continue
            G = Z[L, j] - z0[j]
            dG = Send[j, 0] - 1.0
            if bad[j] or not (np.isfinite(G) and np.isfinite(dG)) or dG == 0.0:
                bad[j] = True
                active[j] = False
                continue
            dz = -G / dG
            if abs(dz) <= stol * max(abs(Z[L, j]), abs(z0[j]), 1e-30):
                # first-order step onto the fixed point (error O(dz^2)) and its parameter shift
                for i in range(L + 1):
                    Z[i, j] += S0[i, j] * dz
                for a in range(1, 6):
                    d0 = -Send[j, a] / dG
                    dz0dp[j, a - 1] = d0
                    if sens:
                        for i in range(L + 1):
                            S[i, a, j] += S0[i, j] * d0
                status[j] = it + 1
                active[j] = False
            z0[j] += dz
    ok = True
    for j in range(M):
        if status[j] < 0:
            ok = False
    return ok


@njit(**_JIT)
def stiffness(mode, pp, Z, ud, lam):
    """``lam`` (L, M): the largest |d zdot / dz| times the sample interval in each interval of
    each test, from the loop's z at the sample instants ``Z`` (L+1, M) and the input's rate
    times the interval ``ud`` (L+1, M; xdot T/L, mode 1 Fdot T/L): the law's at either end's
    z with either end's rate (a reversal inside the interval: the new direction at the old
    z, where the balance is stiffest). Sizes a stiffness schedule (bwuq.numerics.schedule)."""
    L, M = lam.shape
    for j in range(M):
        b, al, be, ga, n = pp[0, j], pp[1, j], pp[2, j], pp[3, j], pp[4, j]
        for k in range(L):
            best = 0.0
            for a in range(k, k + 2):
                for c in range(k, k + 2):
                    best = max(best, abs(_scalar_f(mode, Z[a, j], ud[c, j], b, al, be, ga, n)[1]))
            lam[k, j] = best


# ``mode`` must be a compile-time constant for speed (the branch in _scalar_f folds away and
# the tests' chains overlap): callers use these specialised entry points.

@njit(**_JIT)
def pass_displacement(pp, u, g, mark, z0, Z, S0, S, Send, active, bad):
    """:func:`scalar_pass` for displacement control."""
    scalar_pass(0, pp, u, g, mark, z0, Z, S0, S, Send, active, bad)


@njit(**_JIT)
def pass_force_qs(pp, u, g, mark, z0, Z, S0, S, Send, active, bad):
    """:func:`scalar_pass` for quasi-static force control."""
    scalar_pass(1, pp, u, g, mark, z0, Z, S0, S, Send, active, bad)


@njit(**_JIT)
def periodic_displacement(pp, u, g, mark, z0, tol, maxit, Z, S0, S, status, dz0dp):
    """:func:`scalar_periodic` for displacement control."""
    return scalar_periodic(0, pp, u, g, mark, z0, tol, maxit, Z, S0, S, status, dz0dp)


@njit(**_JIT)
def periodic_force_qs(pp, u, g, mark, z0, tol, maxit, Z, S0, S, status, dz0dp):
    """:func:`scalar_periodic` for quasi-static force control."""
    return scalar_periodic(1, pp, u, g, mark, z0, tol, maxit, Z, S0, S, status, dz0dp)


@njit(**_JIT)
def _project_rows(P, Y, yh, sqrtw, r):
    """r[j K + k] = sqrt(w_j) (yh[j, k] - (P Y[:, j])_k); Y time-major (L, M)."""
    M = Y.shape[1]
    K, L = P.shape
    A = P @ Y  # (K, M)
    for j in range(M):
        for kk in range(K):
            r[j * K + kk] = sqrtw[j] * (yh[j, kk] - A[kk, j])


@njit(**_JIT)
def _project_jac(P, G, w, J, row0):
    """J[row0 + k, :] = -w (P G)_k for one test's time-domain derivatives G (L, 7)."""
    PG = P @ G
    K = P.shape[0]
    for kk in range(K):
        for a in range(NP):
            J[row0 + kk, a] = -w * PG[kk, a]


@njit(**_JIT)
def output_residual_disp(pp, m, x, xd, xdd, u, g, mark, Fh, P, sqrtw, z0, tol, maxit, r, J, status, dz0dp):
    """Measured force harmonics minus simulated ones, displacement control, M tests.

    ``x, xd, xdd``: (M, L) input at the sample instants; ``u``: (2 Q + 1, M) xdot on the
    half-step grid of Q steps, each step's times ``g`` its dt (see :func:`scalar_pass`,
    ``mark`` too); ``Fh``: (M, K) measured force harmonics; ``z0``: (M,) start
    guesses, updated in place; ``dz0dp`` see :func:`scalar_periodic`.
    F = m xddot + F0 + b x + c xdot + z; dF/db = x, dF/dc = xdot, dF/dF0 = 1. ``pp`` (7, M)
    parameters per row (see :func:`scalar_pass`). The Jacobian ``J`` is skipped when it has
    no rows.
    """
    M, L = x.shape
    jac = J.shape[0] > 0
    Z = np.empty((L + 1, M))
    S0 = np.empty((L + 1, M))
    S = np.empty((L + 1 if jac else 0, 6, M))
    ok = periodic_displacement(pp, u, g, mark, z0, tol, maxit, Z, S0, S, status, dz0dp)
    Ft = np.empty((L, M))
    for i in range(L):
        for j in range(M):
            Ft[i, j] = m * xdd[j, i] + pp[6, j] + pp[0, j] * x[j, i] + pp[5, j] * xd[j, i] + Z[i, j]
    _project_rows(P, Ft, Fh, sqrtw, r)
    if jac:
        K = P.shape[0]
        G = np.empty((L, NP))
        for j in range(M):
            for i in range(L):
                G[i, 0] = x[j, i]
                G[i, 1] = S[i, 2, j]
                G[i, 2] = S[i, 3, j]
                G[i, 3] = S[i, 4, j]
                G[i, 4] = S[i, 5, j]
                G[i, 5] = xd[j, i]
                G[i, 6] = 1.0
            _project_jac(P, G, sqrtw[j], J, j * K)
    return ok


@njit(**_JIT)
def output_residual_force_qs(pp, F, u, g, mark, xh, P, sqrtw, z0, tol, maxit, r, J, status, dz0dp):
    """Measured displacement harmonics minus simulated, quasi-static force control.

    x = (F - F0 - z) / b; ``F``: (M, L) input force at the sample instants, ``u``: Fdot on
    the half-step grid (2 Q + 1, M), times ``g`` the step (see :func:`scalar_pass`).
    """
    M, L = F.shape
    jac = J.shape[0] > 0
    Z = np.empty((L + 1, M))
    S0 = np.empty((L + 1, M))
    S = np.empty((L + 1 if jac else 0, 6, M))
    ok = periodic_force_qs(pp, u, g, mark, z0, tol, maxit, Z, S0, S, status, dz0dp)
    xt = np.empty((L, M))
    for i in range(L):
        for j in range(M):
            xt[i, j] = (F[j, i] - pp[6, j] - Z[i, j]) / pp[0, j]
    _project_rows(P, xt, xh, sqrtw, r)
    if jac:
        K = P.shape[0]
        G = np.zeros((L, NP))
        for j in range(M):
            b = pp[0, j]
            for i in range(L):
                G[i, 0] = -xt[i, j] / b - S[i, 1, j] / b
                for a in range(4):
                    G[i, 1 + a] = -S[i, 2 + a, j] / b
                G[i, 6] = -1.0 / b
            _project_jac(P, G, sqrtw[j], J, j * K)
    return ok


# --- force control with mass: state (x, v, z), eq. (7) ------------------------------
#
# The integrated vector is y = (x, v, z, Phi (3x3 row-major), S (3xNP row-major)): Phi =
# d state / d y0, S = d state / dp. MASS_NY numbers in all, MASS_NS of them recorded.

MASS_NS = 9 + 3 * NP  # Phi and S
MASS_NY = 3 + MASS_NS


@njit(inline="always", **_JIT)
def _mass_rhs(y, F, p, m, sens, f, dh):
    """f = dy/dt for y = (x, v, z, Phi, S), m xddot + F0 + b x + c xdot + z = F (eq. 7)."""
    b, c = p[0], p[5]
    x, v, z = y[0], y[1], y[2]
    sx = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
    h = _law(z, sx, p[1], p[2], p[3], p[4], dh)
    f[0] = v
    f[1] = (F - p[6] - b * x - c * v - z) / m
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
    # S' = A S + B, columns b, alpha, beta, gamma, n, c, F0
    for col in range(NP):
        s0 = y[12 + col]
        s1 = y[12 + NP + col]
        s2 = y[12 + 2 * NP + col]
        f[12 + col] = s1
        f[12 + NP + col] = a10 * s0 + a11 * s1 + a12 * s2
        f[12 + 2 * NP + col] = a21 * s1 + a22 * s2
    f[12 + NP + 0] += -x / m
    f[12 + NP + 5] += -v / m
    f[12 + NP + 6] += -1.0 / m
    for a in range(4):
        f[12 + 2 * NP + 1 + a] += v * dh[1 + a]


@njit(**_JIT)
def mass_pass(p, m, F_half, dt, s, y0, sens, Y, S):
    """Integrate (x, v, z) from ``y0`` with RK4 step ``dt`` (force control with mass).

    Records every ``s``-th step: ``Y[k]`` = (x, v, z) and, when ``sens``, ``S[k]`` =
    MASS_NS numbers: Phi = d state/d y0 (3x3 row-major) then d state/dp (3 x NP row-major).
    """
    nsteps = (F_half.shape[0] - 1) // 2
    nv = MASS_NY if sens else 3
    y = np.zeros(MASS_NY)
    y[0] = y0[0]
    y[1] = y0[1]
    y[2] = y0[2]
    y[3] = 1.0
    y[7] = 1.0
    y[11] = 1.0
    k1 = np.empty(MASS_NY); k2 = np.empty(MASS_NY); k3 = np.empty(MASS_NY); k4 = np.empty(MASS_NY)
    yt = np.empty(MASS_NY)
    dh = np.empty(5)
    for a in range(3):
        Y[0, a] = y[a]
    if sens:
        for a in range(MASS_NS):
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
                for a in range(MASS_NS):
                    S[i, a] = y[3 + a]


@njit(**_JIT)
def mass_periodic(p, m, F_half, dt, s, y0, tol, maxit, Y, S):
    """Periodic steady state of (x, v, z) by Newton shooting, force control with mass.

    On return ``Y`` is the periodic state at the L+1 instants and ``S[:, 9:]`` the
    steady-state d state/dp (3 x NP row-major). Returns iterations, or -1.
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
            if abs(d[a]) > np.sqrt(tol) * scale:
                small = False
        if small:
            # fixed-point shift and steady-state parameter sensitivities
            B = np.empty((3, NP))
            for a in range(3):
                for k in range(NP):
                    B[a, k] = -S[L, 9 + NP * a + k]
            dy0dp = np.linalg.solve(A, B)
            for i in range(L + 1):
                Phi = S[i, :9].reshape((3, 3))
                sh = Phi @ d
                corr = Phi @ dy0dp
                for a in range(3):
                    Y[i, a] += sh[a]
                    for k in range(NP):
                        S[i, 9 + NP * a + k] += corr[a, k]
            for a in range(3):
                y0[a] += d[a]
            return it + 1
        for a in range(3):
            y0[a] += d[a]
    return -1


@njit(**_JIT)
def output_residual_mass(p, m, F_half, dt, s, xh, P, sqrtw, y0, tol, maxit, r, J, status):
    """Measured displacement harmonics minus simulated, force control with mass.

    ``F_half``: (M, 2 s L + 1) force on the half-step grid; ``dt``: (M,) RK4 steps;
    ``y0``: (M, 3) start guesses of (x, v, z), updated in place.
    """
    M = F_half.shape[0]
    K, L = P.shape
    jac = J.shape[0] > 0
    Y = np.empty((L + 1, 3))
    S = np.empty((L + 1, MASS_NS))
    xt = np.empty(L)
    G = np.empty((L, NP))
    for j in range(M):
        status[j] = mass_periodic(p, m, F_half[j], dt[j], s, y0[j], tol, maxit, Y, S)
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


# ---------------------------------------------------------------------------
# Time-domain residual: z along the measured displacement path, from rest
# ---------------------------------------------------------------------------
#
# Under displacement control z depends on the path of x alone (the law is rate
# independent), and along a monotone stretch only on its end points: the path is the
# samples plus every turning point between them. Between two nodes, dz/dx = g(z) =
# alpha - (beta sx sgn z + gamma) |z|^n, sx the sign of the stretch. Friction-like loops
# make this stiff: near z_m, dg/dz = -n alpha / z_m per unit of travel, far beyond what an
# explicit step over one node can take. Each node interval is covered by steps of two
# kinds, each kept only where its local error is below ``ztol``:
#
# * RK4 (order 4) where lam h <= 1/2 at the start (lam = |dg/dz|): the smooth parts, one
#   step per node; error estimate (lam h)^5 / 120 |g| / lam with lam, g the larger of
#   their values at the first and last stage;
# * elsewhere the exponential Rosenbrock-Euler step z + h phi1(h J) g (J = dg/dz; order 2,
#   exact for a linear law, stable for any h): the saturated plateau, where g ~ 0 however
#   stiff; error estimate h^3 |g''| g^2 / 6 at the start and the end.
#
# A step whose estimate is too large is halved. The sensitivities (z0, alpha, beta, gamma,
# n) are the derivatives of the steps taken.

MAX_SUBSTEPS = 4096  # per node interval: floors the step where |z|^n is singular (n < 1 at z = 0)


@njit(inline="always", **_JIT)
def _path_g(z, sx, alpha, beta, gamma, n, d):
    """g = dz/dx and its derivatives for a step of sign sx, into ``d``:
    d[0] g, d[1] g_z, d[2] g_zz, d[3:7] g_(alpha, beta, gamma, n), d[7:11] g_z(alpha..n)."""
    a = abs(z)
    if a < TINY:
        a = TINY
    la = np.log(a)
    zn = np.exp(n * la)
    sz = 1.0 if z > 0 else -1.0
    q = beta * sx * sz + gamma
    z1 = zn / a  # |z|^(n-1)
    d[0] = alpha - q * zn
    d[1] = -n * q * z1 * sz
    d[2] = -n * (n - 1.0) * q * z1 / a
    d[3] = 1.0
    d[4] = -sx * sz * zn
    d[5] = -zn
    d[6] = -q * zn * la
    d[7] = 0.0
    d[8] = -n * sx * z1
    d[9] = -n * z1 * sz
    d[10] = -q * z1 * sz * (1.0 + n * la)


@njit(inline="always", **_JIT)
def _phi1(w):
    """(e^w - 1) / w and its derivative, accurate near w = 0."""
    if abs(w) < 1e-4:
        return 1.0 + w / 2.0 + w * w / 6.0, 0.5 + w / 3.0
    e = np.exp(w)
    f = (e - 1.0) / w
    return f, (e - f) / w


@njit(inline="always", **_JIT)
def _rk4_step(z, y, dd, sx, p, sens, k, d, zy):
    """One RK4 step of dz/dx = g over dd (signed) into zy = (z, y); ``d`` holds _path_g at z."""
    for st in range(4):
        c = 0.0 if st == 0 else (0.5 if st < 3 else 1.0)
        zs = z if st == 0 else z + c * dd * k[st - 1, 0]
        if st > 0:
            _path_g(zs, sx, p[1], p[2], p[3], p[4], d)
        k[st, 0] = d[0]
        if sens:
            for a in range(5):
                ya = y[a] if st == 0 else y[a] + c * dd * k[st - 1, 1 + a]
                k[st, 1 + a] = d[1] * ya + (d[2 + a] if a > 0 else 0.0)
    zy[0] = z + dd * (k[0, 0] + 2.0 * (k[1, 0] + k[2, 0]) + k[3, 0]) / 6.0
    if sens:
        for a in range(5):
            zy[1 + a] = y[a] + dd * (k[0, 1 + a] + 2.0 * (k[1, 1 + a] + k[2, 1 + a]) + k[3, 1 + a]) / 6.0
    return d[0], abs(d[1])  # g and lam at the last stage (near the end)


@njit(inline="always", **_JIT)
def _ere_step(z, y, dd, sens, d, zy):
    """One exponential Rosenbrock-Euler step z + dd g phi1(dd J) into zy, ``d`` holding
    _path_g at z."""
    g, J, G = d[0], d[1], d[2]
    f, df = _phi1(dd * J)
    if sens:
        for a in range(5):
            dg = J * y[a] + (d[2 + a] if a > 0 else 0.0)
            dJ = G * y[a] + (d[6 + a] if a > 0 else 0.0)
            zy[1 + a] = y[a] + dd * (dg * f + g * df * dd * dJ)
    zy[0] = z + dd * g * f


@njit(inline="always", **_JIT)
def _step_kind(g, lam, G, h, ztol):
    """0 if an RK4 step of length h is within ztol (lam^4 h^5 |g| / 120, and lam h <= 1/2),
    1 if a Rosenbrock-Euler step is (h^3 |g''| g^2 / 6), -1 if neither."""
    w = lam * h
    if w <= 0.5 and w * w * w * w * h * abs(g) <= 120.0 * ztol:
        return 0
    if h * h * h * abs(G) * g * g <= 6.0 * ztol:
        return 1
    return -1


@njit(inline="always", **_JIT)
def _step_sizes(g, lam, G, ztol):
    """Longest RK4 and Rosenbrock-Euler steps whose estimated local errors stay within ztol."""
    g = max(abs(g), 1e-300)
    lam = max(lam, 1e-300)
    h_rk = min(np.exp(0.2 * np.log(120.0 * ztol / (lam ** 4 * g))), 0.5 / lam)
    h_ere = np.exp(np.log(6.0 * ztol / (max(abs(G), 1e-300) * g * g)) / 3.0)
    return h_rk, h_ere


@njit(**_JIT)
def path_z(p, X, at, z0, ztol, Z, S):
    """z along the path nodes X from z(0) = z0 (at X[0]), local error <= ztol per step.

    A whole node interval is first tried as one RK4 step, kept if the error estimate holds
    at its first and last stages (the smooth parts: four evaluations of g). Otherwise each
    step's length and kind (RK4 if it allows the longer step, else Rosenbrock-Euler)
    follow from the error estimates at its start and at its Euler-predicted end, a
    continuous function of z and p. Records at the nodes ``at[i]`` (increasing, at[0] = 0: the
    samples) ``Z[i]`` and, if ``S.shape[0]``, ``S[i, :]`` = dz/d(z0, alpha, beta, gamma, n).
    Returns the number of steps taken, -1 if z became non-finite.
    """
    sens = S.shape[0] > 0
    z = z0
    y = np.zeros(5)  # dz/dz0, dz/dalpha, dz/dbeta, dz/dgamma, dz/dn
    y[0] = 1.0
    k = np.empty((4, 6))
    d = np.empty(11)
    d0 = np.empty(11)
    zy = np.zeros(6)
    Z[0] = z
    if sens:
        for a in range(5):
            S[0, a] = y[a]
    steps = 0
    i = 1
    for q in range(X.shape[0] - 1):
        dx = X[q + 1] - X[q]
        if dx != 0.0:
            sx = 1.0 if dx > 0 else -1.0
            left = abs(dx)
            hmin = left / MAX_SUBSTEPS
            while left > 0.0:
                _path_g(z, sx, p[1], p[2], p[3], p[4], d)
                g0, J0, G0 = d[0], d[1], d[2]
                h = left
                kind = _step_kind(g0, abs(J0), G0, h, ztol)
                if kind == 0:  # a whole-interval RK4 step, checked again with its last stage
                    g4, lam4 = _rk4_step(z, y, sx * h, sx, p, sens, k, d, zy)
                    if _step_kind(max(abs(g0), abs(g4)), max(abs(J0), lam4), 0.0, h, ztol) == 0 and np.isfinite(zy[0]):
                        z = zy[0]
                        if sens:
                            for a in range(5):
                                y[a] = zy[1 + a]
                        left = 0.0
                        steps += 1
                        continue
                    _path_g(z, sx, p[1], p[2], p[3], p[4], d)
                    kind = -1
                if kind < 0:
                    h_rk, h_ere = _step_sizes(g0, abs(J0), G0, ztol)
                    h = max(min(left, max(h_rk, h_ere)), hmin)
                    kind = 0 if h_rk >= h_ere and h <= h_rk else 1  # floored past RK4's reach: the stable step
                # the step's predicted end may be stiffer (the approach to z_m): check it too
                for a in range(11):
                    d0[a] = d[a]
                f, _ = _phi1(sx * h * J0)
                _path_g(z + sx * h * g0 * f, sx, p[1], p[2], p[3], p[4], d)
                g1, lam1, G1 = max(abs(g0), abs(d[0])), max(abs(J0), abs(d[1])), max(abs(G0), abs(d[2]))
                kind = _step_kind(g1, lam1, G1, h, ztol)
                if kind < 0:
                    h_rk, h_ere = _step_sizes(g1, lam1, G1, ztol)
                    h = max(min(h, max(h_rk, h_ere)), hmin)
                    kind = 0 if h_rk >= h_ere and h <= h_rk else 1  # floored past RK4's reach: the stable step
                if left - h <= 1e-9 * abs(dx):
                    h = left
                for a in range(11):
                    d[a] = d0[a]
                if kind == 0:
                    _rk4_step(z, y, sx * h, sx, p, sens, k, d, zy)
                else:
                    _ere_step(z, y, sx * h, sens, d, zy)
                z = zy[0]
                if sens:
                    for a in range(5):
                        y[a] = zy[1 + a]
                left = left - h if h < left else 0.0
                steps += 1
                if not np.isfinite(z):
                    return -1
        while i < at.shape[0] and at[i] == q + 1:
            Z[i] = z
            if sens:
                for a in range(5):
                    S[i, a] = y[a]
            i += 1
    return steps


@njit(**_JIT)
def time_residual_disp(p, m, X, node0, at, x, xd, xdd, Fm, start, sqrtw, z0, ztol, r, J, zcol, ok):
    """Measured force minus the force simulated from rest along each record, displacement control.

    Records are concatenated: test j owns samples ``start[j]:start[j+1]`` of ``x, xd, xdd``
    (the displacement and its derivatives at the samples), ``Fm`` (the measured force) and
    ``at`` (each sample's node, counted from the test's first), and path nodes
    ``node0[j]:node0[j+1]`` of ``X``. F = m xddot + F0 + b x + c xdot + z with z(0) =
    ``z0[j]``, z by :func:`path_z` to a local error ``ztol[j]``. ``r`` (n,) is sqrt(w_j)
    (Fm - F); ``J`` (n, NP + extra) or (0, ...) gets -sqrt(w_j) dF/dp and, when ``zcol[j]
    >= 0``, the z(0) sensitivity in column ``zcol[j]``. ``ok[j]`` is set False where z became
    non-finite (that test's rows are NaN).
    """
    M = start.shape[0] - 1
    jac = J.shape[0] > 0
    for j in range(M):
        a, e = start[j], start[j + 1]
        nj = e - a
        Z = np.empty(nj)
        S = np.empty((nj if jac else 0, 5))
        ok[j] = path_z(p, X[node0[j] : node0[j + 1]], at[a:e], z0[j], ztol[j], Z, S) >= 0
        w = sqrtw[j]
        for i in range(nj):
            k = a + i
            F = m * xdd[k] + p[6] + p[0] * x[k] + p[5] * xd[k] + Z[i]
            r[k] = w * (Fm[k] - F) if ok[j] else np.nan
            if jac:
                for col in range(NP, J.shape[1]):
                    J[k, col] = 0.0
                J[k, 0] = -w * x[k]
                J[k, 1] = -w * S[i, 1]
                J[k, 2] = -w * S[i, 2]
                J[k, 3] = -w * S[i, 3]
                J[k, 4] = -w * S[i, 4]
                J[k, 5] = -w * xd[k]
                J[k, 6] = -w
                if zcol[j] >= 0:
                    J[k, zcol[j]] = -w * S[i, 0]
