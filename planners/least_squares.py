"""Gauss-Newton (Levenberg-Marquardt) for the least-squares costs of the paper.

Every stage cost of :class:`~parkour_gym.tasks.Task` is a sum of squares: ``J = |r|^2 / 2``
with residuals, per impact ``k``,::

    r_k = [Q_k^{1/2} (x_k^+ - x_{k,d});  sqrt(w_k) (tau_k - tau_{k,d})]      (n + 1,)

whose Jacobian is ``blockdiag(Q_k^{1/2}, sqrt(w_k))`` times the Jacobian of the post-impact
states and impact times that the explicit derivative already yields (eq. 11). The Gauss-Newton
matrix ``R^T R = sum_k S_k^T D^2 L_k S_k`` needs no second derivative of the system and is never
formed: it is the chain of impacts of :mod:`planners.riccati` without curvature, and each step
``(R^T R + mu I) p = -g`` is one Riccati recursion, O(N) (``tests/dense_models.py`` keeps the
dense ``R`` as the cross-check). The steps are damped (:class:`planners.second_order.Damping`),
so a rank-deficient problem (the terminal-cost case has 4 residuals for 6 angles) is solved too.
Where the system has compiled planner kernels the whole loop is one compiled call
(:func:`planners.compiled_loops.compiled_minimize`), the same iterates as the Python loop
(:func:`planners.second_order.model_minimize`), which runs with a ``callback``.

Gauss-Newton converges quadratically only where the residual vanishes at the optimum. Where it
does not (a climb from a perturbed start: ``J`` of 1e-2 at the optimum) it converges linearly,
in hundreds of iterations; so a solve that has not converged after ``newton_after``
iterations continues from where it is with trust-region Newton on the exact Hessian
(:func:`planners.newton.newton_trust_region`), when the system has second slot derivatives.
Over a long neutrally stable chain (the 100000-impact bounce) it is the open-loop trial that
fails, and the gradient norm grows under the accepted steps: such a solve continues with iLQR
(:mod:`planners.ilqr`), the same step flown with its feedback law.
"""

from __future__ import annotations

import numpy as np

from planners.compiled_loops import compiled_minimize
from planners.hessian import has_second_derivatives
from planners.ilqr import RELATIVE_MU, ilqr
from planners.newton import newton_trust_region
from planners.objective import Objective
from planners.second_order import Damping, continue_with, model_minimize


def gauss_newton(objective: Objective, z0, lo, hi, tol: float, maxiter: int, callback=None, *,
                 newton_after: int, relative_mu: float, max_step: float,
                 initial_trust_radius: float, max_trust_radius: float):
    """Minimize ``objective`` by Levenberg-Marquardt on ``R^T R`` from ``z0`` within ``[lo, hi]``.

    Args:
        newton_after: Levenberg-Marquardt iterations before an unconverged solve hands over.
        relative_mu, max_step: the damping (:class:`planners.second_order.Damping`).
        initial_trust_radius, max_trust_radius: Newton's after the hand-over
            (:func:`planners.newton.newton_trust_region`).

    After ``newton_after`` iterations without convergence the solve continues
    (:func:`planners.second_order.continue_with`) with :func:`planners.ilqr.ilqr` where the
    gradient norm grew over them (the open-loop trials left the region the model holds in: the
    long bounces, 56x over 10 iterations at N = 1000), else with trust-region Newton if the
    system has second slot derivatives (the perturbed climbs, whose gradient norm fell to 0.08
    or less of the guess's), else with more Levenberg-Marquardt; iterations, evaluations and
    history run on across the switch. Each
    evaluation of ``R^T R`` or of the Hessian counts as one Hessian evaluation
    (``objective.nhev``).

    Returns:
        ``(z, f, g, iterations, success, message, history)``.
    """

    def model(z: np.ndarray):
        return objective.model(z, exact=False)

    rule = Damping(relative_mu, max_step)
    z0 = np.asarray(z0, dtype=float)
    out = None if callback is not None else compiled_minimize(
        objective, z0, lo, hi, tol, min(maxiter, newton_after), rule)
    z, f, g, nit, success, message, history = out or model_minimize(
        objective, z0, model, rule, lo, hi, tol, min(maxiter, newton_after), callback)
    if success or nit < min(maxiter, newton_after) or nit == maxiter:
        return z, f, g, nit, success, message, history

    def rest(z, iterations, callback):
        if history[-1][1] > history[0][1]:  # the open-loop steps left the model's region
            return ilqr(objective, z, lo, hi, tol, iterations, callback, relative_mu=RELATIVE_MU,
                        newton_after=newton_after, initial_trust_radius=initial_trust_radius,
                        max_trust_radius=max_trust_radius)
        if has_second_derivatives(objective.task.system):
            return newton_trust_region(objective, z, lo, hi, tol, iterations, callback,
                                       initial_trust_radius=initial_trust_radius,
                                       max_trust_radius=max_trust_radius)
        return model_minimize(objective, z, model, rule, lo, hi, tol, iterations, callback)

    return continue_with(objective, z, nit, history, maxiter, callback, rest)
