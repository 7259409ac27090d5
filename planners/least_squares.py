"""Gauss-Newton (Levenberg-Marquardt) for the least-squares costs of the paper.

Every stage cost of :class:`~parkour_gym.tasks.Task` is a sum of squares: ``J = |r|^2 / 2``
with residuals, per impact ``k``,::

    r_k = [Q_k^{1/2} (x_k^+ - x_{k,d});  sqrt(w_k) (tau_k - tau_{k,d})]      (n + 1,)

whose Jacobian is ``blockdiag(Q_k^{1/2}, sqrt(w_k))`` times the Jacobian of the post-impact
states and impact times that the explicit derivative already yields (eq. 11,
:func:`planners.derivatives.state_jacobian`). The Gauss-Newton matrix ``R^T R`` needs no second
derivative of the system; the steps are damped (:class:`planners.second_order.Damping`), so a
rank-deficient problem (the terminal-cost case has 4 residuals for 6 angles) is solved too.

Gauss-Newton converges quadratically only where the residual vanishes at the optimum. Where it
does not (a climb from a perturbed start: ``J`` of 1e-2 at the optimum) it converges linearly,
in hundreds of iterations; so a solve that has not converged after ``newton_after``
iterations continues from where it is with trust-region Newton on the exact Hessian
(:func:`planners.newton.newton_trust_region`), when the system has second slot derivatives.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.tasks import Task
from planners.derivatives import Linearization, state_jacobian
from planners.hessian import has_second_derivatives
from planners.newton import newton_trust_region
from planners.objective import Objective
from planners.second_order import Damping, model_minimize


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


def gauss_newton(objective: Objective, z0, lo, hi, tol: float, maxiter: int, callback=None, *,
                 newton_after: int, relative_mu: float, max_step: float,
                 initial_trust_radius: float, max_trust_radius: float):
    """Minimize ``objective`` by Levenberg-Marquardt on ``R^T R`` from ``z0`` within ``[lo, hi]``.

    Args:
        newton_after: Levenberg-Marquardt iterations before an unconverged solve hands over.
        relative_mu, max_step: the damping (:class:`planners.second_order.Damping`).
        initial_trust_radius, max_trust_radius: Newton's after the hand-over
            (:func:`planners.newton.newton_trust_region`).

    After ``newton_after`` iterations without convergence the solve continues with
    trust-region Newton if the system has second slot derivatives (else with more
    Levenberg-Marquardt); iterations, evaluations and history run on across the switch. Each
    evaluation of ``R^T R`` or of the Hessian counts as one Hessian evaluation
    (``objective.nhev``).

    Returns:
        ``(z, f, g, iterations, success, message, history)``.
    """

    roots = _weight_roots(objective.task)

    def model(z: np.ndarray) -> np.ndarray:
        objective.nhev += 1
        R = residual_jacobian(objective.task, objective.linearization(z), roots)
        return R.T @ R

    rule = Damping(relative_mu, max_step)
    z, f, g, nit, success, message, history = model_minimize(
        objective, np.asarray(z0, dtype=float), model, rule, lo, hi, tol,
        min(maxiter, newton_after), callback,
    )
    if success or nit < min(maxiter, newton_after) or nit == maxiter:
        return z, f, g, nit, success, message, history

    def shifted(it, *args):  # the callback sees one iteration count across the switch
        callback(nit + it, *args)

    rest = maxiter - nit
    if has_second_derivatives(objective.task.system):
        out = newton_trust_region(objective, z, lo, hi, tol, rest, callback and shifted,
                                  initial_trust_radius=initial_trust_radius,
                                  max_trust_radius=max_trust_radius)
    else:
        out = model_minimize(objective, z, model, rule, lo, hi, tol, rest, callback and shifted)
    z, f, g, more, success, message, tail = out
    return z, f, g, nit + more, success, message, history + tail[1:]
