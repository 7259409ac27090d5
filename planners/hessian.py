"""The exact second derivative of the cost with respect to the impact controls.

The paper stops at the first derivative (Section VII names the second as the next step). Write
``y_k = [x_k^+; tau_k]`` (shape ``(n+1,)``) and ``w_k = (y_{k-1}, xi_k)`` (shape ``(p,)``, ``p =
n + 1 + m``). One impact is the step map ``y_k = F_k(w_k)``: the flight ``G_k: w_k -> (x_k^-,
tau_k)`` (eqs. 6 and 8) followed by the impact map ``x_k^+ = Delta_k(x_k^-, xi_k)`` (eq. 7). Its
first derivatives are ``D F_k = [Gamma_k, Upsilon_k^k]`` (eq. 11). Differentiating the
recursion ``d y_k = Gamma_k d y_{k-1} + Upsilon_k^k d xi_k`` once more gives::

    d^2 y_k = Gamma_k d^2 y_{k-1} + D^2 F_k (d w_k, d w_k)

and, summed against the costates ``lambda_k`` of the backward sweep
(:func:`planners.derivatives.adjoints`), the Hessian::

    D^2 J = sum_k S_k^T D^2 L_k S_k  +  sum_k W_k^T (lambda_k . D^2 F_k) W_k

with ``S_k = d y_k / d xi`` (the Jacobian of eq. 11, ``S_0 = 0``) and ``W_k = d w_k / d xi =
[S_{k-1}; E_k]`` (``E_k`` picks ``xi_k``). The first sum is the Gauss-Newton matrix. ``D^2 F_k``
follows from the system's second slot derivatives by the chain rule::

    D^2 Delta_k(u(w)) = Du^T D^2 Delta_k Du + D Delta_k . D^2 u,   u = (x_k^-, xi_k),

with ``Du``, ``D^2 u`` from the flight's first derivatives (``alpha_k, beta_k, f D1 tau_k``) and
second derivatives (:meth:`~parkour_gym.system.HybridImpactSystem.flight_second_derivatives`).

Every function takes the task and a :class:`~planners.derivatives.Linearization`;
:func:`hessian` returns an ``(N m, N m)`` matrix over the flattened controls ``z =
xi.ravel()``, the others per-impact pieces.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.system import HybridImpactSystem
from parkour_gym.tasks import Task
from planners.derivatives import (
    Linearization,
    adjoints,
    flight_jacobian,
    state_jacobian,
    trajectory_starts,
)


def has_second_derivatives(system: HybridImpactSystem) -> bool:
    """Whether ``system`` provides the optional second slot derivatives of the interface.

    A system says so with a ``second_order`` attribute, else by overriding both methods.
    """
    if hasattr(system, "second_order"):
        return bool(system.second_order)
    cls = type(system)
    return (cls.flight_second_derivatives is not HybridImpactSystem.flight_second_derivatives
            and cls.impact_map_second_derivatives
            is not HybridImpactSystem.impact_map_second_derivatives)


def step_curvature(task: Task, lin: Linearization, lam: np.ndarray) -> np.ndarray:
    """``M_k = lambda_k . D^2 F_k``: the costate-weighted second derivative of every step map.

    Args:
        task: the task whose system supplies the second slot derivatives.
        lin: the linearization.
        lam: the costates ``lambda_k``, shape ``(N, n+1)``.

    Returns:
        Shape ``(N, p, p)``, symmetric, over ``w_k = (x_{k-1}^+, tau_{k-1}, xi_k)``.
    """
    system = task.system
    traj = lin.trajectory
    N, n1, m = lin.Upsilon.shape
    n = n1 - 1
    k = np.arange(1, N + 1)
    x_prev, tau_prev = trajectory_starts(traj)
    flight_h = system.flight_second_derivatives(k, x_prev, tau_prev, traj.controls, traj.taus,
                                                traj.x_minus)
    impact_h = system.impact_map_second_derivatives(k, traj.x_minus, traj.controls)
    # u = (x_k^-, xi_k) as a function of w_k: its Jacobian, shape (N, n+m, p).
    du = np.zeros((N, n + m, n1 + m))
    du[:, :n] = flight_jacobian(lin.flight)[:, :n]
    du[:, n:, n1:] = np.eye(m)
    lam_x, lam_tau = lam[:, :n], lam[:, n]
    weighted_impact = np.einsum("ki,kiab->kab", lam_x, impact_h)
    curvature = np.swapaxes(du, 1, 2) @ weighted_impact @ du
    # D Delta_k . D^2 u: only x_k^- has a second derivative (that of the flight).
    nu = np.empty((N, n1))
    nu[:, :n] = (lam_x[:, None, :] @ lin.impact.d_state)[:, 0]
    nu[:, n] = lam_tau
    curvature += np.einsum("ki,kipq->kpq", nu, flight_h)
    return curvature


def stage_hessians(task: Task, lin: Linearization) -> np.ndarray:
    """``D^2 L_k`` over ``y_k = [x_k^+; tau_k]`` for every impact, shape ``(N, n+1, n+1)``
    (:meth:`~parkour_gym.tasks.Task.stage_cost_hessians`)."""
    return task.stage_cost_hessians()


def _gauss_newton_from_jacobian(task, lin, jac) -> np.ndarray:
    """``sum_k S_k^T D^2 L_k S_k`` (the Gauss-Newton matrix) from the Jacobian ``S``."""
    N, n1, m = lin.Upsilon.shape
    weighted = (stage_hessians(task, lin) @ jac.reshape(N, n1, N * m)).reshape(N * n1, N * m)
    return jac.T @ weighted


def hessian(task: Task, lin: Linearization) -> np.ndarray:
    """The exact ``D^2 J`` with respect to the flattened impact controls, shape ``(N m, N m)``.

    Raises:
        NotImplementedError: when the system does not provide second slot derivatives.
    """
    N, n1, m = lin.Upsilon.shape
    jac = state_jacobian(lin)
    out = _gauss_newton_from_jacobian(task, lin, jac)
    curvature = step_curvature(task, lin, adjoints(lin))
    # W_k = [S_{k-1}; E_k]: S_{k-1} rows (shifted Jacobian) and the columns of xi_k.
    prev = np.zeros((N, n1, N * m))
    prev[1:] = jac.reshape(N, n1, N * m)[:-1]
    m_yy, m_yx, m_xx = curvature[:, :n1, :n1], curvature[:, :n1, n1:], curvature[:, n1:, n1:]
    out += prev.reshape(N * n1, N * m).T @ (m_yy @ prev).reshape(N * n1, N * m)
    cross = np.einsum("kai,kab->ikb", prev, m_yx).reshape(N * m, N * m)
    out += cross + cross.T
    idx = np.arange(N * m).reshape(N, m)
    out[idx[:, :, None], idx[:, None, :]] += m_xx
    return 0.5 * (out + out.T)
