"""The second-order model of ``J`` as a chain of impacts, solved by a Riccati recursion in O(N).

Write ``y_k = [x_k^+; tau_k]`` (shape ``(n1,)``, ``n1 = n + 1``). Along a trajectory the step of
impact ``k`` is linearized as ``dy_k = Gamma_k dy_{k-1} + Upsilon_k^k dxi_k`` with ``dy_0 = 0``
(eq. 11; :class:`planners.derivatives.Linearization`). The quadratic models of the second-order
methods are sums over the stages::

    p.H.p = sum_k dy_k^T D^2 L_k dy_k + sum_k w_k^T M_k w_k,    w_k = (dy_{k-1}, dxi_k)

with ``M_k = 0`` for the Gauss-Newton matrix and ``M_k = lambda_k . D^2 F_k`` (the costate
weighted curvature of the step, :func:`planners.hessian.step_curvature`) for the exact Hessian;
the dense matrices of :mod:`planners.hessian` are the same sums. So ``(H + mu I) p = -g`` is a
linear-quadratic control problem over the impacts and is solved by the backward Riccati
recursion of DDP and of Crocoddyl, aligator or HPIPM, from the last impact back::

    Q_uu = U^T P_k U + M_uu + mu I,  Q_uy = U^T P_k Gamma + M_uy,  K_k = -Q_uu^{-1} Q_uy
    P_{k-1} = D^2 L_{k-1} + Gamma^T P_k Gamma + M_yy + Q_uy^T K_k,   P_N = D^2 L_N

(``U = Upsilon_k^k``, ``Gamma = Gamma_k``), then forward, ``dxi_k = k_k + K_k dy_{k-1}``.
``O(N (n1 + m)^3)`` time and ``O(N n1 m)`` memory, against the dense solve's ``O(N^3 m^3)``
and ``O(N^2 m^2)``. The recursion is a block LDL^T factorization of the reduced Hessian, so
``H + mu I`` is positive definite exactly when every ``Q_uu`` is: a failed Cholesky factor of
some ``Q_uu`` says the model is not convex at that ``mu``.

Controls held at a bound are removed from the stage (their row and column of ``Q_uu`` replaced
by the identity, their rows of ``Q_uy`` and of the right-hand side set to zero), so the step
equals the dense solve restricted to the free controls, as :mod:`planners.second_order` takes it.
The feedback gains ``K_k`` (shape ``(N, m, n1)``) of the exact-Hessian factorization at an
optimum are the derivative of the re-solved tail plan with respect to the state it starts from.

The sweeps are compiled with numba (a core dependency; ``cache=True``).
"""

from __future__ import annotations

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
def _factor(Gamma, U, Qs, M, mu, free, K, L, Quy):  # pragma: no cover - compiled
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
def _solve(Gamma, U, K, L, Quy, free, g, step, feedforward):  # pragma: no cover - compiled
    """``step = -(H_ff + mu I)^{-1} g`` (zero on the held controls) and the feedforward terms
    ``k_k``, both ``(N, m)``, from the factors of :func:`_factor`."""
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
def _quadratic(Gamma, U, Qs, M, p):  # pragma: no cover - compiled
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
def _gauss_newton_diagonal(Gamma, U, Qs):  # pragma: no cover - compiled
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


class Factorization:
    """The Riccati factors of ``H + mu I`` over the free controls; see :meth:`StageModel.factor`.

    Attributes:
        gains: ``K_k``, shape ``(N, m, n1)``: ``dxi_k = k_k + K_k dy_{k-1}`` (zero rows on held
            controls).
    """

    def __init__(self, model: StageModel, free: np.ndarray, K, L, Quy):
        self._model, self._free = model, free
        self.gains, self._L, self._Quy = K, L, Quy

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``(H_ff + mu I)^{-1} rhs`` on the free controls, zero on the held ones; ``rhs`` and
        the result flat, shape ``(N m,)``."""
        return self.step(-np.asarray(rhs, dtype=float))[0].ravel()

    def step(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(p, k)``: the step ``p = -(H_ff + mu I)^{-1} g`` and the feedforward terms ``k_k``,
        each shape ``(N, m)``; ``g`` flat ``(N m,)`` or ``(N, m)``."""
        mdl = self._model
        N, m = mdl.shape
        step, ff = np.empty((N, m)), np.empty((N, m))
        _solve(mdl.Gamma, mdl.Upsilon, self.gains, self._L, self._Quy, self._free,
               np.ascontiguousarray(np.reshape(g, (N, m)), dtype=float), step, ff)
        return step, ff


class StageModel:
    """The Gauss-Newton matrix or the exact Hessian of ``J`` as the chain of its impacts.

    Args:
        Gamma: ``Gamma_k``, shape ``(N, n1, n1)``.
        Upsilon: ``Upsilon_k^k``, shape ``(N, n1, m)``.
        stage_hessians: ``D^2 L_k`` over ``y_k``, shape ``(N, n1, n1)``.
        curvature: ``M_k`` over ``w_k = (y_{k-1}, xi_k)``, shape ``(N, n1 + m, n1 + m)``, for the
            exact Hessian; ``None`` for the Gauss-Newton matrix.
    """

    def __init__(self, Gamma, Upsilon, stage_hessians, curvature=None):
        self.Gamma = np.ascontiguousarray(Gamma, dtype=float)
        self.Upsilon = np.ascontiguousarray(Upsilon, dtype=float)
        self.stage_hessians = np.ascontiguousarray(stage_hessians, dtype=float)
        N, n1, m = self.Upsilon.shape
        self.shape = (N, m)
        self.curvature = (np.zeros((0, n1 + m, n1 + m)) if curvature is None
                          else np.ascontiguousarray(curvature, dtype=float))

    @property
    def size(self) -> int:
        return self.shape[0] * self.shape[1]

    def finite(self) -> bool:
        """Whether every piece is finite (a degenerate impact gives infinite slot derivatives)."""
        return all(np.isfinite(a).all() for a in (self.Gamma, self.Upsilon, self.stage_hessians,
                                                   self.curvature))

    def factor(self, mu: float, free: np.ndarray | None = None) -> Factorization | None:
        """The factors of ``H + mu I`` restricted to ``free`` (flat ``(N m,)`` mask; default all),
        or ``None`` where that matrix is not positive definite."""
        N, m = self.shape
        n1 = self.Gamma.shape[1]
        free = (np.ones((N, m), bool) if free is None
                else np.ascontiguousarray(np.reshape(free, (N, m)), dtype=np.bool_))
        K, L, Quy = np.zeros((N, m, n1)), np.zeros((N, m, m)), np.zeros((N, m, n1))
        failed = _factor(self.Gamma, self.Upsilon, self.stage_hessians, self.curvature,
                         float(mu), free, K, L, Quy)
        return None if failed else Factorization(self, free, K, L, Quy)

    def quadratic(self, p: np.ndarray) -> float:
        """``p.H.p`` for a flat step ``p`` (shape ``(N m,)``)."""
        return float(_quadratic(self.Gamma, self.Upsilon, self.stage_hessians, self.curvature,
                                np.ascontiguousarray(np.reshape(p, self.shape), dtype=float)))

    def max_diagonal(self) -> float:
        """The largest diagonal entry of the Gauss-Newton matrix (Levenberg-Marquardt's scale)."""
        return float(_gauss_newton_diagonal(self.Gamma, self.Upsilon, self.stage_hessians).max())


def feedback_law(model: StageModel, free: np.ndarray) -> np.ndarray | None:
    """The gains ``K_k`` (shape ``(N, m, n1)``) of ``model`` at ``mu = 0`` over the ``free``
    controls (flat mask), or ``None`` where the model is not positive definite there (away
    from a strict local minimum)."""
    factor = model.factor(0.0, free) if model.finite() else None
    return None if factor is None else factor.gains
