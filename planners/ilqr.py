"""Iterative LQR: Gauss-Newton steps of the Riccati recursion, flown with their feedback law.

Levenberg-Marquardt (:mod:`planners.least_squares`) tries the open-loop point ``z + p``. Over a
long chain of impacts that point is far from what the linear model predicts: a change of the
early controls moves every later state, and where the impacts are neutrally stable (the
ParkourBot bouncing in place, whose post-impact states neither grow nor shrink a deviation) the
later states' errors add up along the chain. The 10000-impact bounce's open-loop trial points
left the region the model describes at every step (Levenberg-Marquardt collapsed at ``J`` 427,
its gradient 1e11). iLQR (Li and Todorov 2004; Tassa, Erez and Todorov 2012), which DDP,
Crocoddyl's FDDP and aligator share, flies the same Riccati factorization's law instead::

    xi_k = z_k + alpha k_k + K_k (y_{k-1} - ybar_{k-1}),       y_0 = ybar_0

``k_k`` the feedforward terms and ``K_k`` the gains of ``(R^T R + mu I) p = -g``
(:meth:`planners.riccati.Factorization.step`, O(N)), ``y = [x^+; tau]`` the flown impact's
state and time and ``ybar`` those of ``z``: each impact corrects the deviation the earlier ones
left, so the trial stays where the model holds. To first order the trial is ``z + alpha p``.

Each iteration: the Gauss-Newton chain at ``z`` (controls held at a bound removed, as in
:mod:`planners.second_order`), its factors at ``mu``, ``alpha`` the largest of ``1, 1/2, ...``
whose flown trial decreases ``J`` by at least :data:`planners.second_order.ACCEPT_RATIO` of the
model's prediction ``-(alpha g.p + alpha^2 p.H.p / 2)``, each control clipped into its bounds
as it is flown. A trial that fails an impact costs ``+inf``. After a step ``mu`` shrinks
threefold (not below its first value); where no ``alpha`` down to :data:`MIN_ALPHA` decreases
``J``, ``mu`` grows tenfold and the iteration counts as one; above :data:`COLLAPSED_MU` times
its first value the solve stops ("collapsed"). ``mu`` starts at ``relative_mu`` times the
smallest diagonal entry of ``R^T R`` on the free controls: the early controls' entries grow
with the horizon (2.5e12 at N = 100000 on the bounce, the last impact's 8.2), and a damping on
their scale (Levenberg-Marquardt's) leaves the late impacts no gains. Gauss-Newton hands a
solve whose gradient norm grew over its first iterations to :func:`ilqr`
(:func:`planners.least_squares.gauss_newton`).

Iterates are flown by the system's ``step`` one impact at a time (Python; the cost of a
trial and the derivatives are the compiled kernels'), so it pays on long horizons; on the
paper's six impacts Gauss-Newton's compiled loop is faster.
"""

from __future__ import annotations

import math

import numpy as np

from parkour_gym.errors import ImpactError
from planners.bounds import free_variables, projected_gradient
from planners.hessian import has_second_derivatives
from planners.newton import newton_trust_region
from planners.objective import Objective
from planners.second_order import ACCEPT_RATIO, Damping, continue_with, stop_message

#: The first damping over the smallest curvature (:func:`ilqr`'s ``relative_mu``, its default
#: and Gauss-Newton's hand-over's).
RELATIVE_MU = 1e-3
#: The smallest step fraction the line search tries before it raises the damping.
MIN_ALPHA = 2.0**-10
#: The solve stops when ``mu`` exceeds its first value this many times.
COLLAPSED_MU = 1e16


def feedback_rollout(task, z: np.ndarray, y_bar: np.ndarray, feedforward: np.ndarray,
                     gains: np.ndarray, alpha: float, lo: np.ndarray, hi: np.ndarray):
    """The controls ``(N, m)`` flown by the law ``xi_k = clip(z_k + alpha k_k + K_k (y_{k-1} -
    ybar_{k-1}), lo_k, hi_k)`` from the task's start, or ``None`` where an impact fails.

    Args:
        task: the :class:`~parkour_gym.tasks.Task` (its system, ``x0``, ``tau0``).
        z: the controls the law is built around, ``(N, m)``.
        y_bar: their post-impact states and impact times ``[x_k^+, tau_k]``, ``(N, n + 1)``.
        feedforward, gains: ``k_k`` ``(N, m)`` and ``K_k`` ``(N, m, n + 1)``.
        alpha: the feedforward's fraction.
        lo, hi: the controls' bounds, ``(N, m)``.
    """
    system = task.system
    x, tau = [float(v) for v in task.x0], float(task.tau0)
    start = np.array([*x, tau])
    out = np.empty_like(z)
    for k in range(1, len(z) + 1):
        y = np.array([*x, tau])
        shift = y - (start if k == 1 else y_bar[k - 2])
        xi = np.clip(z[k - 1] + alpha * feedforward[k - 1] + gains[k - 1] @ shift,
                     lo[k - 1], hi[k - 1])
        out[k - 1] = xi
        try:
            duration, _, x_plus = system.step(k, x, system.impact_inputs(k, xi.tolist()))
        except ImpactError:
            return None
        x, tau = list(x_plus), tau + duration
    return out


def _smallest_curvature(model, free: np.ndarray) -> float:
    """The smallest positive diagonal entry of ``R^T R`` on the ``free`` controls, else the
    largest entry (``1e-12`` where all are 0)."""
    diagonal = model.diagonal().ravel()[free]
    positive = diagonal[diagonal > 0.0]
    return float(positive.min()) if positive.size else max(model.max_diagonal(), 1e-12)


def ilqr(objective: Objective, z0, lo, hi, tol: float, maxiter: int, callback=None, *,
         relative_mu: float, newton_after: int, initial_trust_radius: float,
         max_trust_radius: float):
    """Minimize ``objective`` by iLQR from ``z0`` within ``[lo, hi]`` (the module's loop); a
    solve not converged after ``newton_after`` iterations continues with trust-region Newton
    (or, where the system has no second slot derivatives, more iLQR from a fresh damping).

    Args:
        relative_mu: the first ``mu`` over the smallest diagonal entry of ``R^T R`` on the
            free controls (the largest where every entry is 0).
        newton_after, initial_trust_radius, max_trust_radius: the hand-over's, as
            :func:`planners.least_squares.gauss_newton`'s.

    Returns:
        ``(z, f, g, iterations, success, message, history)``, as
        :func:`planners.second_order.model_minimize`.
    """
    first = min(maxiter, newton_after)
    z, f, g, nit, success, message, history = _loop(objective, z0, lo, hi, tol, first, callback,
                                                    relative_mu)
    if success or nit < first or nit == maxiter:
        return z, f, g, nit, success, message, history

    def rest(z, iterations, callback):
        if has_second_derivatives(objective.task.system):
            return newton_trust_region(objective, z, lo, hi, tol, iterations, callback,
                                       initial_trust_radius=initial_trust_radius,
                                       max_trust_radius=max_trust_radius)
        return _loop(objective, z, lo, hi, tol, iterations, callback, relative_mu)

    return continue_with(objective, z, nit, history, maxiter, callback, rest)


def _loop(objective: Objective, z0, lo, hi, tol: float, maxiter: int, callback,
          relative_mu: float):
    """At most ``maxiter`` iLQR iterations (the module's) from ``z0``."""
    task = objective.task
    shape = objective.shape

    def message_for(ending: str) -> str:  # in the words of Levenberg-Marquardt's damping
        return stop_message(ending, tol, maxiter, Damping)

    lo2, hi2 = np.reshape(lo, shape), np.reshape(hi, shape)
    z = np.asarray(z0, dtype=float)
    f = objective.value(z)
    g = objective.gradient(z)
    history = [(f, float(np.linalg.norm(g)))]
    mu = first_mu = None
    for it in range(1, maxiter + 1):
        if np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol:
            return z, f, g, it - 1, True, message_for("converged"), history
        model = objective.model(z, exact=False)
        if not model.finite():
            return z, f, g, it - 1, False, "the Gauss-Newton chain is not finite", history
        free = free_variables(z, g, lo, hi)
        if mu is None:
            mu = first_mu = relative_mu * _smallest_curvature(model, free)
        factor = model.factor(mu, free)
        while factor is None and mu <= COLLAPSED_MU * first_mu:
            mu *= 10.0
            factor = model.factor(mu, free)
        if factor is None:
            return z, f, g, it - 1, False, message_for("collapsed"), history
        p, feedforward = factor.step(np.where(free, g, 0.0))
        p = p.ravel()
        alpha = 1.0
        slope, curvature = float(g @ p), model.quadratic(p)
        trajectory = objective.linearization(z).trajectory
        y_bar = np.column_stack([trajectory.x_plus, trajectory.taus])
        accepted = False
        while alpha >= MIN_ALPHA and not accepted:
            predicted = -(alpha * slope + 0.5 * alpha**2 * curvature)
            trial = feedback_rollout(task, z.reshape(shape), y_bar, feedforward, factor.gains,
                                     alpha, lo2, hi2)
            f_new = math.inf if trial is None else objective.value(trial.ravel())
            accepted = predicted > 0.0 and f - f_new >= ACCEPT_RATIO * predicted
            if not accepted:
                alpha *= 0.5
        if accepted:
            z, f = trial.ravel(), f_new
            g = objective.gradient(z)
            mu = max(mu / 3.0, first_mu)
        else:
            mu *= 10.0
            if mu > COLLAPSED_MU * first_mu:
                history.append(history[-1])
                return z, f, g, it, False, message_for("collapsed"), history
        history.append((f, float(np.linalg.norm(g))))
        objective.note(it, *history[-1])
        if callback is not None:
            callback(it, z, f, g)
    success = bool(np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol)
    return z, f, g, maxiter, success, message_for("converged" if success else "exhausted"), history
