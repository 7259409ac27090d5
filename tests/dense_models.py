"""The dense forms of the planners' second-order models: the cross-check of planners.riccati.

The planners never form these (they solve the chain of impacts by a Riccati recursion); the
tests compare the recursion's steps, quadratic forms and gains with them. ``J = |r|^2 / 2`` with
the residuals ``r`` of :mod:`planners.least_squares`, ``R = d r / d z``, the Gauss-Newton matrix
``R^T R``; the exact Hessian is :func:`planners.hessian.hessian`.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.tasks import Task
from planners.derivatives import Linearization, state_jacobian


def _weight_roots(task: Task) -> np.ndarray:
    """``blockdiag(Q_k^{1/2}, sqrt(w_k))`` per impact, shape ``(N, n+1, n+1)``."""
    eig, vec = np.linalg.eigh(task.weights)
    roots = vec * np.sqrt(np.clip(eig, 0.0, None))[:, None, :] @ np.swapaxes(vec, 1, 2)
    N, n = task.n_impacts, task.system.state_dim
    out = np.zeros((N, n + 1, n + 1))
    out[:, :n, :n] = roots
    out[:, n, n] = np.sqrt(task.time_weights)
    return out


def residuals(task: Task, lin: Linearization) -> np.ndarray:
    """The residuals ``r``, shape ``(N (n+1),)``, with ``J = |r|^2 / 2``."""
    traj = lin.trajectory
    errors = np.concatenate(
        [traj.x_plus - task.targets, (traj.taus - task.time_targets)[:, None]], axis=1
    )
    return (_weight_roots(task) @ errors[:, :, None]).ravel()


def residual_jacobian(task: Task, lin: Linearization, roots: np.ndarray | None = None) -> np.ndarray:
    """``d r / d z``, shape ``(N (n+1), N m)``; ``roots`` is :func:`_weight_roots` if known."""
    N, n1, m = lin.Upsilon.shape
    jac = state_jacobian(lin).reshape(N, n1, N * m)
    roots = _weight_roots(task) if roots is None else roots
    return (roots @ jac).reshape(N * n1, N * m)


def scenario_residuals(problem, z) -> tuple[np.ndarray, np.ndarray]:
    """The stacked residuals ``r`` (``J_bar = |r|^2 / 2``) of a
    :class:`planners.robust.ScenarioProblem` and ``R = d r / d z``, formed densely.

    Returns:
        ``(r, R)``: shapes ``(S' N (n+1),)`` and ``(S' N (n+1), size)``, scenario-major, each
        scenario's rows :func:`residuals`' times ``sqrt(w_s)``.
    """
    from planners.robust import scenario_linearization

    task = problem.task
    S, N = problem.noise.shape
    flight = problem.cost_flight(z)
    Gamma, Upsilon = scenario_linearization(task, problem._twins, flight, problem._columns,
                                            problem.groups[:S])
    n1, m = Upsilon.shape[2], Upsilon.shape[3]
    jac = np.zeros((S, N, n1, N * m))
    for k in range(N):
        if k > 0:
            jac[:, k, :, :k * m] = Gamma[:, k] @ jac[:, k - 1, :, :k * m]
        jac[:, k, :, k * m:(k + 1) * m] = Upsilon[:, k]
    n = n1 - 1
    errors = np.concatenate([flight.x_plus - task.targets,
                             (flight.taus - task.time_targets)[..., None]], axis=2)
    roots = _weight_roots(task)
    r = (roots @ errors[..., None])[..., 0]
    R = roots @ jac
    scale = np.sqrt(problem.weights)[:, None, None, None]
    R = (scale * R).reshape(S, N * n1, N * m)
    if problem.recourse:  # the first impact's columns are shared, the others each scenario's
        shared, own = R[:, :, :m], R[:, :, m:]
        R = np.zeros((S, N * n1, problem.size))
        R[:, :, :m] = shared
        for s in range(S):
            R[s, :, m + s * (N - 1) * m: m + (s + 1) * (N - 1) * m] = own[s]
    assert n == task.system.state_dim
    return (scale[:, :, :, 0] * r).ravel(), R.reshape(S * N * n1, problem.size)
