"""The explicit first derivative of the cost (paper, Section V and Appendix).

For every impact ``k`` the system's slot derivatives give (eqs. 11-12)::

    alpha_k = Phi_{k-1} + f_{k-1}(x_k^-) D2 tau_k^T                      (n, n)
    beta_k  = f_{k-1}(x_k^-) D3 tau_k - Phi_{k-1} f_{k-1}(x_{k-1}^+)     (n,)
    Gamma_k = [[D1 Delta_k alpha_k, D1 Delta_k beta_k],
               [D2 tau_k^T,         D3 tau_k        ]]                   (n+1, n+1)
    Upsilon_k^k = [[D1 Delta_k f_{k-1}(x_k^-) D1 tau_k + D2 Delta_k],
                   [D1 tau_k                                      ]]    (n+1, m)  (eqs. 23-25)
    C_k = [D1 L_k, D2 L_k]                                               (n+1,)

``Upsilon_k^i = [D_{xi_i} x_k^+; D_{xi_i} tau_k]`` is the derivative of the ``k``-th post-impact
state and impact time with respect to the ``i``-th control: ``Gamma_k ... Gamma_{i+1}
Upsilon_i^i`` for ``k > i`` and 0 for ``k < i`` (eq. 11). The gradient is ``D_{xi_i} J =
sum_{k >= i} C_k Upsilon_k^i`` (eq. 12).

:func:`paper_gradient` evaluates eqs. (11)-(12) as written, O(N^2), and returns the whole
Jacobian too; :func:`adjoint_gradient` sums the same products from the last impact backward,
``lambda_N = C_N, lambda_{k-1} = C_{k-1} + lambda_k Gamma_k``, ``D_{xi_k} J = lambda_k
Upsilon_k^k``, in O(N).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parkour_gym.rollout import Trajectory
from parkour_gym.tasks import Task


@dataclass(frozen=True, eq=False)
class Linearization:
    """The per-impact quantities of Section V along one trajectory.

    Attributes:
        trajectory: the rollout.
        stage_costs: ``L_k(x_k^+, tau_k)``, shape ``(N,)``.
        C: ``C_k``, shape ``(N, n+1)``.
        Gamma: ``Gamma_k``, shape ``(N, n+1, n+1)`` (``Gamma_1`` maps perturbations of the
            start, which are zero; it is kept for uniform indexing).
        Upsilon: ``Upsilon_k^k``, shape ``(N, n+1, m)``.
    """

    trajectory: Trajectory
    stage_costs: np.ndarray
    C: np.ndarray
    Gamma: np.ndarray
    Upsilon: np.ndarray

    @property
    def cost(self) -> float:
        return float(self.stage_costs.sum())


def linearize(task: Task, controls) -> Linearization:
    """Roll out ``controls`` and compute ``C_k``, ``Gamma_k`` and ``Upsilon_k^k`` for every k.

    Raises:
        ImpactError: if the controls are infeasible.
    """
    system = task.system
    traj = task.rollout(controls)
    N, n, m = traj.n_impacts, system.state_dim, system.control_dim
    stage = np.empty(N)
    C = np.empty((N, n + 1))
    Gamma = np.empty((N, n + 1, n + 1))
    Upsilon = np.empty((N, n + 1, m))
    for k in range(1, N + 1):
        x_prev, tau_prev = traj.start_of(k)
        xi, tau, x_minus, x_plus = (
            traj.controls[k - 1], traj.taus[k - 1], traj.x_minus[k - 1], traj.x_plus[k - 1]
        )
        fl = system.flight_derivatives(k, x_prev, tau_prev, xi, tau, x_minus)
        im = system.impact_map_derivatives(k, x_minus, xi)
        alpha = fl.phi + np.outer(fl.f_end, fl.d_tau_d_state)
        beta = fl.f_end * fl.d_tau_d_time - fl.phi @ fl.f_start
        G = Gamma[k - 1]
        G[:n, :n] = im.d_state @ alpha
        G[:n, n] = im.d_state @ beta
        G[n, :n] = fl.d_tau_d_state
        G[n, n] = fl.d_tau_d_time
        U = Upsilon[k - 1]
        U[:n] = np.outer(im.d_state @ fl.f_end, fl.d_tau_d_control) + im.d_control
        U[n] = fl.d_tau_d_control
        stage[k - 1] = task.stage_cost(k, x_plus, tau)
        dx, dtau = task.stage_cost_gradient(k, x_plus, tau)
        C[k - 1, :n] = dx
        C[k - 1, n] = dtau
    return Linearization(traj, stage, C, Gamma, Upsilon)


def paper_gradient(lin: Linearization) -> tuple[np.ndarray, np.ndarray]:
    """The gradient by eqs. (11)-(12) as written, and the full Jacobian.

    Returns:
        ``(gradient, jacobian)``: ``gradient[i-1] = D_{xi_i} J``, shape ``(N, m)``;
        ``jacobian[k-1, :, i-1, :] = Upsilon_k^i``, shape ``(N, n+1, N, m)``: rows ``:n`` are
        ``d x_k^+ / d xi_i``, row ``n`` is ``d tau_k / d xi_i``.
    """
    N, n1, m = lin.Upsilon.shape
    jac = np.zeros((N, n1, N, m))
    grad = np.zeros((N, m))
    for i in range(N):
        U = lin.Upsilon[i]  # Upsilon_i^i (eq. 11b)
        for k in range(i, N):
            if k > i:
                U = lin.Gamma[k] @ U  # eq. (11a), one factor at a time
            jac[k, :, i, :] = U
            grad[i] += lin.C[k] @ U  # eq. (12)
    return grad, jac


def adjoint_gradient(lin: Linearization) -> np.ndarray:
    """The same gradient as :func:`paper_gradient` by one backward sweep, O(N); shape ``(N, m)``."""
    N, n1, m = lin.Upsilon.shape
    grad = np.empty((N, m))
    lam = np.zeros(n1)
    for k in range(N - 1, -1, -1):
        lam = lin.C[k] + (lam @ lin.Gamma[k + 1] if k + 1 < N else 0.0)
        grad[k] = lam @ lin.Upsilon[k]
    return grad


def state_jacobian(lin: Linearization) -> np.ndarray:
    """``d [x_k^+; tau_k] / d xi`` as a matrix of shape ``(N (n+1), N m)`` (Gauss-Newton)."""
    _, jac = paper_gradient(lin)
    N, n1, _, m = jac.shape
    return jac.reshape(N * n1, N * m)
