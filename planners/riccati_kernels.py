"""The Riccati recursion's sweeps, compiled with numba (:mod:`planners.riccati` documents them).

A module of its own so that importing the planners (a command's ``--help``) does not import
numba: :mod:`planners.riccati` imports this on first use.
"""

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy")


@_jit
def _propagate(G, Uk, dy, u, out):  # pragma: no cover - compiled
    """``out = G dy + Uk u``: one impact's linearized step (eq. 11)."""
    n1, m = Uk.shape
    for a in range(n1):
        acc = 0.0
        for b in range(n1):
            acc += G[a, b] * dy[b]
        for i in range(m):
            acc += Uk[a, i] * u[i]
        out[a] = acc


@_jit
def factor(Gamma, U, Qs, M, mu, free, K, L, Quy):  # pragma: no cover - compiled
    """The backward recursion's factors into ``K (N, m, n1)``, ``L (N, m, m)`` (lower Cholesky
    factors of ``Q_uu``) and ``Quy (N, m, n1)``; returns 0, or the 1-based impact whose ``Q_uu``
    is not positive definite."""
    N, n1, m = U.shape
    curved = M.shape[0] == N
    P = Qs[N - 1].copy()
    PG = np.empty((n1, n1))
    PU = np.empty((n1, m))
    Quu = np.empty((m, m))
    for k in range(N - 1, -1, -1):
        G, Uk = Gamma[k], U[k]
        for a in range(n1):
            for b in range(n1):
                s = 0.0
                for c in range(n1):
                    s += P[a, c] * G[c, b]
                PG[a, b] = s
            for j in range(m):
                s = 0.0
                for c in range(n1):
                    s += P[a, c] * Uk[c, j]
                PU[a, j] = s
        for i in range(m):
            for j in range(m):
                s = 0.0
                for c in range(n1):
                    s += Uk[c, i] * PU[c, j]
                if curved:
                    s += M[k, n1 + i, n1 + j]
                Quu[i, j] = s
            for b in range(n1):
                s = 0.0
                for c in range(n1):
                    s += Uk[c, i] * PG[c, b]
                if curved:
                    s += M[k, n1 + i, b]
                Quy[k, i, b] = s
        for i in range(m):
            if free[k, i]:
                Quu[i, i] += mu
            else:
                for j in range(m):
                    Quu[i, j] = 0.0
                    Quu[j, i] = 0.0
                Quu[i, i] = 1.0
                for b in range(n1):
                    Quy[k, i, b] = 0.0
        # Cholesky factor of Q_uu (symmetric by construction up to rounding: its lower half).
        Lk = L[k]
        for i in range(m):
            for j in range(i + 1):
                s = Quu[i, j]
                for c in range(j):
                    s -= Lk[i, c] * Lk[j, c]
                if i == j:
                    if not s > 0.0:
                        return k + 1
                    Lk[i, i] = np.sqrt(s)
                else:
                    Lk[i, j] = s / Lk[j, j]
            for j in range(i + 1, m):
                Lk[i, j] = 0.0
        # K_k = -Q_uu^{-1} Q_uy, column by column through the two triangular solves.
        for b in range(n1):
            for i in range(m):
                s = -Quy[k, i, b]
                for c in range(i):
                    s -= Lk[i, c] * K[k, c, b]
                K[k, i, b] = s / Lk[i, i]
            for i in range(m - 1, -1, -1):
                s = K[k, i, b]
                for c in range(i + 1, m):
                    s -= Lk[c, i] * K[k, c, b]
                K[k, i, b] = s / Lk[i, i]
        if k == 0:
            break
        # P_{k-1} = D^2 L_{k-1} + Gamma^T P Gamma + M_yy + Q_uy^T K_k
        for a in range(n1):
            for b in range(a, n1):
                s = Qs[k - 1, a, b]
                for c in range(n1):
                    s += G[c, a] * PG[c, b]
                if curved:
                    s += 0.5 * (M[k, a, b] + M[k, b, a])
                for i in range(m):
                    s += 0.5 * (Quy[k, i, a] * K[k, i, b] + Quy[k, i, b] * K[k, i, a])
                P[a, b] = s
                P[b, a] = s
    return 0


@_jit
def solve(Gamma, U, K, L, Quy, free, g, step, feedforward):  # pragma: no cover - compiled
    """``step = -(H_ff + mu I)^{-1} g`` (zero on the held controls) and the feedforward terms
    ``k_k``, both ``(N, m)``, from the factors of :func:`factor`."""
    N, n1, m = U.shape
    s = np.zeros(n1)
    s_new = np.empty(n1)
    q = np.empty(m)
    for k in range(N - 1, -1, -1):
        Uk, Lk = U[k], L[k]
        for i in range(m):
            acc = g[k, i]
            for c in range(n1):
                acc += Uk[c, i] * s[c]
            q[i] = acc if free[k, i] else 0.0
        # k_k = -Q_uu^{-1} q
        for i in range(m):
            acc = -q[i]
            for c in range(i):
                acc -= Lk[i, c] * feedforward[k, c]
            feedforward[k, i] = acc / Lk[i, i]
        for i in range(m - 1, -1, -1):
            acc = feedforward[k, i]
            for c in range(i + 1, m):
                acc -= Lk[c, i] * feedforward[k, c]
            feedforward[k, i] = acc / Lk[i, i]
        # s_{k-1} = Gamma^T s + Q_uy^T k_k
        G = Gamma[k]
        for b in range(n1):
            acc = 0.0
            for c in range(n1):
                acc += G[c, b] * s[c]
            for i in range(m):
                acc += Quy[k, i, b] * feedforward[k, i]
            s_new[b] = acc
        s[:] = s_new
    dy = np.zeros(n1)
    dy_new = np.empty(n1)
    for k in range(N):
        for i in range(m):
            acc = feedforward[k, i]
            for b in range(n1):
                acc += K[k, i, b] * dy[b]
            step[k, i] = acc
        _propagate(Gamma[k], U[k], dy, step[k], dy_new)
        dy[:] = dy_new


@_jit
def quadratic(Gamma, U, Qs, M, p):  # pragma: no cover - compiled
    """``p.H.p`` by one forward sweep of ``dy_k``."""
    N, n1, m = U.shape
    curved = M.shape[0] == N
    dy = np.zeros(n1)
    dy_new = np.empty(n1)
    w = np.empty(n1 + m)
    total = 0.0
    for k in range(N):
        if curved:
            for a in range(n1):
                w[a] = dy[a]
            for i in range(m):
                w[n1 + i] = p[k, i]
            for a in range(n1 + m):
                for b in range(n1 + m):
                    total += w[a] * M[k, a, b] * w[b]
        _propagate(Gamma[k], U[k], dy, p[k], dy_new)
        dy[:] = dy_new
        for a in range(n1):
            for b in range(n1):
                total += dy[a] * Qs[k, a, b] * dy[b]
    return total


@_jit
def gauss_newton_diagonal(Gamma, U, Qs):  # pragma: no cover - compiled
    """The diagonal of the Gauss-Newton matrix, ``(N, m)``: ``diag(U_k^T G_k U_k)`` with
    ``G_N = D^2 L_N``, ``G_{k-1} = D^2 L_{k-1} + Gamma_k^T G_k Gamma_k``."""
    N, n1, m = U.shape
    out = np.empty((N, m))
    G = Qs[N - 1].copy()
    GG = np.empty((n1, n1))
    for k in range(N - 1, -1, -1):
        for i in range(m):
            acc = 0.0
            for a in range(n1):
                for b in range(n1):
                    acc += U[k, a, i] * G[a, b] * U[k, b, i]
            out[k, i] = acc
        if k == 0:
            break
        for a in range(n1):
            for b in range(n1):
                acc = 0.0
                for c in range(n1):
                    acc += G[a, c] * Gamma[k, c, b]
                GG[a, b] = acc
        for a in range(n1):
            for b in range(n1):
                acc = Qs[k - 1, a, b]
                for c in range(n1):
                    acc += Gamma[k, c, a] * GG[c, b]
                G[a, b] = acc
    return out


@_jit
def costates(C, Gamma, lam):  # pragma: no cover - compiled
    """The adjoint sweep into ``lam (N, n1)``: ``lam_N = C_N``, ``lam_{k-1} = C_{k-1} + lam_k
    Gamma_k`` (:func:`planners.derivatives.adjoints`)."""
    N, n1 = C.shape
    for a in range(n1):
        lam[N - 1, a] = C[N - 1, a]
    for k in range(N - 2, -1, -1):
        for b in range(n1):
            acc = C[k, b]
            for a in range(n1):
                acc += lam[k + 1, a] * Gamma[k + 1, a, b]
            lam[k, b] = acc
