"""The generic kernels' source, compiled once per model class (:mod:`bwuq.numerics.generic`).

Everything between the two ``MODEL`` marker lines is replaced per class by the import of its
``rate`` and ``force`` and its sizes; the file, written out so, is a real module that numba
caches. As it stands (the Bouc-Wen law) it is the generic Bouc-Wen, which the tests check
against the hand-tuned kernels of :mod:`bwuq.numerics.kernels`.

The integrated vector is ``w = (y, Phi, Sp)``: the S states, Phi = dy/dy(0) (S x S, row
major) and Sp = dy/dp (S x P, row major). RK4 on it is the forward derivative of RK4 on y.
"""

import numpy as np
from numba import njit

# MODEL BEGIN
from bwuq.models.boucwen.law import force, rate

S, NPm = 1, 7  # states, parameters
# MODEL END
NW = S + S * S + S * NPm

__all__ = ["forces", "output_disp", "periodic", "rk4", "solve", "transient", "transient_jac"]

# no ZeroDivisionError checks, fused multiply-adds (as bwuq.numerics.kernels)
JIT = dict(error_model="numpy", fastmath={"contract"}, cache=True)


@njit(**JIT)
def solve(A, B):
    """X with A X = B by Gaussian elimination with partial pivoting (A (S, S), B (S, k); a
    few states: cheaper to compile than LAPACK's). A and B are left unchanged.

    Examples
    --------
    >>> solve(np.array([[2.0, 0.0], [0.0, 4.0]]), np.array([[2.0], [2.0]])).ravel().tolist()
    [1.0, 0.5]
    """
    n = A.shape[0]
    M = A.copy()
    X = B.copy()
    for c in range(n):
        piv = c
        for i in range(c + 1, n):
            if abs(M[i, c]) > abs(M[piv, c]):
                piv = i
        if piv != c:
            for k in range(n):
                M[c, k], M[piv, k] = M[piv, k], M[c, k]
            for k in range(X.shape[1]):
                X[c, k], X[piv, k] = X[piv, k], X[c, k]
        for i in range(c + 1, n):
            g = M[i, c] / M[c, c]
            for k in range(c, n):
                M[i, k] -= g * M[c, k]
            for k in range(X.shape[1]):
                X[i, k] -= g * X[c, k]
    for c in range(n - 1, -1, -1):
        for k in range(X.shape[1]):
            acc = X[c, k]
            for i in range(c + 1, n):
                acc -= M[c, i] * X[i, k]
            X[c, k] = acc / M[c, c]
    return X


@njit(**JIT)
def deriv(p, x, xd, w, level, f, fy, fp, out):
    """dw/dt into ``out``: the states' rates, then (level >= 1) Phi's, (level 2) Sp's."""
    rate(p, x, xd, w[:S], f, fy, fp)
    for a in range(S):
        out[a] = f[a]
    if level >= 1:
        for a in range(S):
            for b in range(S):
                acc = 0.0
                for c in range(S):
                    acc += fy[a, c] * w[S + c * S + b]
                out[S + a * S + b] = acc
    if level >= 2:
        for a in range(S):
            for k in range(NPm):
                acc = fp[a, k]
                for c in range(S):
                    acc += fy[a, c] * w[S + S * S + c * NPm + k]
                out[S + S * S + a * NPm + k] = acc

@njit(**JIT)
def rk4(p, X, XD, h, s, w, level, Y, Ph, Sp):
    """RK4 steps of size ``h`` over the half-step inputs X, XD from ``w`` (updated in
    place); every ``s``-th step (and the start) records y into Y, and Phi, Sp into Ph, Sp
    where ``level`` computes them. Returns False where the state became non-finite."""
    n = S if level == 0 else (S + S * S if level == 1 else NW)
    nsteps = (X.shape[0] - 1) // 2
    k1, k2, k3, k4, tmp = np.empty(NW), np.empty(NW), np.empty(NW), np.empty(NW), np.empty(NW)
    f, fy, fp = np.empty(S), np.empty((S, S)), np.empty((S, NPm))
    _record(w, level, 0, Y, Ph, Sp)
    for q in range(nsteps):
        deriv(p, X[2 * q], XD[2 * q], w, level, f, fy, fp, k1)
        for i in range(n):
            tmp[i] = w[i] + 0.5 * h * k1[i]
        deriv(p, X[2 * q + 1], XD[2 * q + 1], tmp, level, f, fy, fp, k2)
        for i in range(n):
            tmp[i] = w[i] + 0.5 * h * k2[i]
        deriv(p, X[2 * q + 1], XD[2 * q + 1], tmp, level, f, fy, fp, k3)
        for i in range(n):
            tmp[i] = w[i] + h * k3[i]
        deriv(p, X[2 * q + 2], XD[2 * q + 2], tmp, level, f, fy, fp, k4)
        for i in range(n):
            w[i] += h * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) / 6.0
        if (q + 1) % s == 0:
            _record(w, level, (q + 1) // s, Y, Ph, Sp)
    for a in range(S):
        if not np.isfinite(w[a]):
            return False
    return True

@njit(**JIT)
def _record(w, level, i, Y, Ph, Sp):
    if i >= Y.shape[0]:
        return
    for a in range(S):
        Y[i, a] = w[a]
    if level >= 1 and Ph.shape[0] > 0:
        for a in range(S):
            for b in range(S):
                Ph[i, a, b] = w[S + a * S + b]
    if level >= 2 and Sp.shape[0] > 0:
        for a in range(S):
            for k in range(NPm):
                Sp[i, a, k] = w[S + S * S + a * NPm + k]

@njit(**JIT)
def periodic(p, X, XD, h, s, y0, tol, maxit, jac, Y, Ph, Sp):
    """Periodic steady state by Newton shooting on y(0) (``y0`` (S,), updated in place;
    all zeros: a cold start, one period from rest first). On return Y (L+1, S) is the
    periodic state, Ph its dy/dy(0) and, with ``jac``, Sp (L+1, S, P) the steady state's
    parameter sensitivities (the shift of y(0) included). A Newton step |dy| <= sqrt(tol)
    |y| is finished by the linear correction. Returns the passes taken, -1 if none converged.

    Examples
    --------
    >>> L, s = 32, 8
    >>> tau = np.linspace(0.0, 2 * np.pi, 2 * s * L + 1)  # x = cos t on the half-step grid
    >>> Y, Ph, Sp = np.empty((L + 1, S)), np.empty((L + 1, S, S)), np.empty((L + 1, S, NPm))
    >>> p = np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 0.0])  # b, alpha, beta, gamma, n, c, F0
    >>> periodic(p, np.cos(tau), -np.sin(tau), 2 * np.pi / (s * L), s, np.zeros(S), 1e-12, 50, True, Y, Ph, Sp) > 0
    True
    >>> bool(abs(Y[L, 0] - Y[0, 0]) < 1e-9)  # periodic: back to its start
    True
    """
    L = Y.shape[0] - 1
    level = 2 if jac else 1
    w = np.zeros(NW)
    cold = True
    for a in range(S):
        cold = cold and y0[a] == 0.0
    if cold:
        w[:S] = y0
        if not rk4(p, X, XD, h, s, w, 0, Y, Ph, Sp):
            return -1
        y0[:] = w[:S]
    stol = np.sqrt(tol)
    A = np.empty((S, S))
    G = np.empty(S)
    for it in range(maxit):
        w[:] = 0.0
        w[:S] = y0
        for a in range(S):
            w[S + a * S + a] = 1.0
        if not rk4(p, X, XD, h, s, w, level, Y, Ph, Sp):
            return -1
        big = 1e-30
        for a in range(S):
            G[a] = w[a] - y0[a]
            big = max(big, abs(w[a]), abs(y0[a]))
            for b in range(S):
                A[a, b] = w[S + a * S + b] - (1.0 if a == b else 0.0)
        dy = solve(A, -G.reshape((S, 1)))[:, 0]
        step = 0.0
        for a in range(S):
            step = max(step, abs(dy[a]))
        if not np.isfinite(step):
            return -1
        if step <= stol * big:
            for i in range(L + 1):  # first-order step onto the fixed point
                for a in range(S):
                    for b in range(S):
                        Y[i, a] += Ph[i, a, b] * dy[b]
            if jac:
                B = np.empty((S, NPm))
                for a in range(S):
                    for k in range(NPm):
                        B[a, k] = -w[S + S * S + a * NPm + k]
                d0 = solve(A, B)  # dy(0)/dp of the fixed point
                for i in range(L + 1):
                    for a in range(S):
                        for k in range(NPm):
                            acc = 0.0
                            for b in range(S):
                                acc += Ph[i, a, b] * d0[b, k]
                            Sp[i, a, k] += acc
            for a in range(S):
                y0[a] += dy[a]
            return it + 1
        for a in range(S):
            y0[a] += dy[a]
    return -1

@njit(**JIT)
def output_disp(p, m, x, xd, xdd, Xh, XDh, h, s, Fh, P, sqrtw, y0, tol, maxit, r, J, status):
    """Measured force harmonics minus those of the periodic steady state, displacement
    control, M tests: ``p`` (M, P) the parameters of each test's row; ``x, xd, xdd`` (M, L)
    the input at the samples, ``Xh, XDh`` (M, 2 s L + 1) x and xdot on the half-step grid,
    ``h`` (M,) the RK4 step; ``Fh`` (M, K); ``y0`` (M, S) shooting starts, updated. F = m
    xddot + r. The Jacobian ``J`` (M K, P) is skipped when it has no rows. Returns True
    when every test converged (``status[j]``: the passes, -1 where not)."""
    M, L = x.shape
    K = P.shape[0]
    jac = J.shape[0] > 0
    Y, Ph = np.empty((L + 1, S)), np.empty((L + 1, S, S))
    Sp = np.zeros((L + 1 if jac else 0, S, NPm))
    Ft, G = np.empty(L), np.empty((L, NPm))
    fy, fp = np.empty(S), np.empty(NPm)
    ok = True
    for j in range(M):
        status[j] = periodic(p[j], Xh[j], XDh[j], h[j], s, y0[j], tol, maxit, jac, Y, Ph, Sp)
        if status[j] < 0:
            ok = False
            for kk in range(K):
                r[j * K + kk] = np.nan
            continue
        for i in range(L):
            Ft[i] = m * xdd[j, i] + force(p[j], x[j, i], xd[j, i], Y[i], fy, fp)
            if jac:
                for k in range(NPm):
                    acc = fp[k]
                    for a in range(S):
                        acc += fy[a] * Sp[i, a, k]
                    G[i, k] = acc
        for kk in range(K):
            acc = 0.0
            for i in range(L):
                acc += P[kk, i] * Ft[i]
            r[j * K + kk] = sqrtw[j] * (Fh[j, kk] - acc)
        if jac:
            PG = P @ G
            for kk in range(K):
                for k in range(NPm):
                    J[j * K + kk, k] = -sqrtw[j] * PG[kk, k]
    return ok

@njit(**JIT)
def transient(p, X, XD, h, s, x, xd, y0, Y, F):
    """From state ``y0`` along a record: RK4 steps of ``h`` over the half-step inputs X,
    XD, recording the state Y (n, S) every ``s`` steps and the restoring force F (n,) at
    the samples' x, xd. Returns False where the state became non-finite."""
    w = np.zeros(NW)
    w[:S] = y0
    ok = rk4(p, X, XD, h, s, w, 0, Y, Y[:0].reshape((0, S, S)), Y[:0].reshape((0, S, NPm)))
    forces(p, x, xd, Y, F)
    return ok


@njit(**JIT)
def transient_jac(p, X, XD, h, s, x, xd, Y, F, G):
    """:func:`transient` from rest with the sensitivities: the force F (n,) and dF/dp G (n, P)
    at the samples (the variational equations along with the states). Returns False where
    the state became non-finite."""
    n = F.shape[0]
    w = np.zeros(NW)
    Ph = np.empty((n, S, S))
    Sp = np.empty((n, S, NPm))
    ok = rk4(p, X, XD, h, s, w, 2, Y, Ph, Sp)
    fy, fp = np.empty(S), np.empty(NPm)
    for i in range(n):
        F[i] = force(p, x[i], xd[i], Y[i], fy, fp)
        for k in range(NPm):
            acc = fp[k]
            for a in range(S):
                acc += fy[a] * Sp[i, a, k]
            G[i, k] = acc
    return ok


@njit(**JIT)
def forces(p, x, xd, Y, F):
    """The restoring force F (n,) at the states Y (n, S) along x, xd."""
    fy, fp = np.empty(S), np.empty(NPm)
    for i in range(F.shape[0]):
        F[i] = force(p, x[i], xd[i], Y[i], fy, fp)
