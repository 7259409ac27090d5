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

The sweeps are compiled with numba (a core dependency; ``cache=True``), in
:mod:`planners.riccati_kernels`, imported on first use.
"""

from __future__ import annotations

import numpy as np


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
        from planners.riccati_kernels import solve

        solve(mdl.Gamma, mdl.Upsilon, self.gains, self._L, self._Quy, self._free,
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
        from planners.riccati_kernels import factor

        failed = factor(self.Gamma, self.Upsilon, self.stage_hessians, self.curvature,
                         float(mu), free, K, L, Quy)
        return None if failed else Factorization(self, free, K, L, Quy)

    def quadratic(self, p: np.ndarray) -> float:
        """``p.H.p`` for a flat step ``p`` (shape ``(N m,)``)."""
        from planners.riccati_kernels import quadratic

        return float(quadratic(self.Gamma, self.Upsilon, self.stage_hessians, self.curvature,
                                np.ascontiguousarray(np.reshape(p, self.shape), dtype=float)))

    def diagonal(self) -> np.ndarray:
        """The Gauss-Newton matrix's diagonal, shape ``(N, m)`` (whatever the curvature)."""
        from planners.riccati_kernels import gauss_newton_diagonal

        return gauss_newton_diagonal(self.Gamma, self.Upsilon, self.stage_hessians)

    def max_diagonal(self) -> float:
        """The largest diagonal entry of the Gauss-Newton matrix (Levenberg-Marquardt's scale)."""
        return float(self.diagonal().max())


def feedback_law(model: StageModel, free: np.ndarray) -> np.ndarray | None:
    """The gains ``K_k`` (shape ``(N, m, n1)``) of ``model`` at ``mu = 0`` over the ``free``
    controls (flat mask), or ``None`` where the model is not positive definite there (away
    from a strict local minimum)."""
    factor = model.factor(0.0, free) if model.finite() else None
    return None if factor is None else factor.gains
