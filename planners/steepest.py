"""Steepest descent with Armijo backtracking (the paper's Section VI method), kept in the box.

The trial points follow the projected gradient path ``z(t) = clip(z - t g, lo, hi)``
(:mod:`planners.bounds`); away from the bounds it is the paper's straight step ``z - t g``.
"""

from __future__ import annotations

import numpy as np

from planners.bounds import projected_gradient
from planners.objective import Objective


def armijo_step(objective: Objective, z, f, g, t0, lo, hi, *, c1: float, shrink: float,
                min_step: float) -> tuple[float, np.ndarray, float]:
    """Backtrack from ``t0`` along the projected path until the Armijo condition holds.

    Accepts the first ``t = t0 shrink^j`` with ``J(z(t)) <= J(z) + c1 g.(z(t) - z)``, where
    ``z(t) = clip(z - t g, lo, hi)`` (``J(z) - c1 t |g|^2`` when no bound is met). A trial step
    into an infeasible region has ``J = inf`` and fails the test.

    Args:
        objective: the cost.
        z, f, g: the point, shape ``(N m,)``, its cost and gradient.
        t0: first trial step (radians per unit gradient for leg angles).
        lo, hi: the box, each shape ``(N m,)``.
        c1: sufficient-decrease constant.
        shrink: ``t <- shrink t`` after a rejected trial.
        min_step: smallest trial step before giving up.

    Returns:
        ``(t, z_new, f_new)``; ``t = 0`` (and ``z`` unchanged) if no step was accepted.
    """
    t = t0
    while t >= min_step:
        z_new = np.clip(z - t * g, lo, hi)
        f_new = objective.value(z_new)
        if f_new <= f + c1 * float(g @ (z_new - z)):
            return t, z_new, f_new
        t *= shrink
    return 0.0, z, f


def steepest_descent(objective: Objective, z0, lo, hi, tol: float, maxiter: int, callback=None,
                     *, c1: float, shrink: float, grow: float, first_step: float,
                     min_step: float):
    """Minimize ``objective`` from ``z0`` by projected steepest descent with Armijo backtracking.

    The first trial step of each iteration is ``grow`` times the last accepted step
    (``first_step`` at the start); see :func:`armijo_step` for ``c1``, ``shrink``, ``min_step``.
    Stops when the projected gradient norm is below ``tol``.

    Returns:
        ``(z, f, g, iterations, success, message, history)``.
    """
    z = np.asarray(z0, dtype=float)
    f = objective.value(z)
    g = objective.gradient(z)
    history = [(f, float(np.linalg.norm(g)))]
    t = first_step / grow
    for it in range(1, maxiter + 1):
        if np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol:
            return z, f, g, it - 1, True, f"gradient norm below {tol:g}", history
        t, z, f = armijo_step(objective, z, f, g, grow * t, lo, hi, c1=c1, shrink=shrink,
                              min_step=min_step)
        if t == 0.0:
            return z, f, g, it - 1, False, "line search found no decrease", history
        g = objective.gradient(z)
        history.append((f, float(np.linalg.norm(g))))
        objective.note(it, *history[-1])
        if callback is not None:
            callback(it, z, f, g)
    success = bool(np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol)
    msg = f"gradient norm below {tol:g}" if success else f"maximum iterations ({maxiter}) reached"
    return z, f, g, maxiter, success, msg, history
