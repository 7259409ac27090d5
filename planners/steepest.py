"""Steepest descent with Armijo backtracking (the paper's Section VI method)."""

from __future__ import annotations

import numpy as np

from planners.objective import Objective

#: Armijo sufficient-decrease constant ``c1``: accept ``t`` when ``J(z - t g) <= J(z) - c1 t |g|^2``.
ARMIJO_C1 = 1e-4
#: Backtracking factor: ``t <- shrink * t`` after a rejected trial.
ARMIJO_SHRINK = 0.5
#: Growth of the first trial step over the last accepted one.
ARMIJO_GROW = 2.0
#: First trial step of the first iteration.
ARMIJO_FIRST_STEP = 1.0
#: Smallest trial step before the line search gives up.
ARMIJO_MIN_STEP = 1e-16


def armijo_step(objective: Objective, z, f, g, direction, t0) -> tuple[float, np.ndarray, float]:
    """Backtrack from ``t0`` along ``direction`` until the Armijo condition holds.

    A trial step into an infeasible region has ``J = inf`` and fails the test.

    Returns:
        ``(t, z_new, f_new)``; ``t = 0`` (and ``z`` unchanged) if no step was accepted.
    """
    slope = float(g @ direction)
    t = t0
    while t >= ARMIJO_MIN_STEP:
        z_new = z + t * direction
        f_new = objective.value(z_new)
        if f_new <= f + ARMIJO_C1 * t * slope:
            return t, z_new, f_new
        t *= ARMIJO_SHRINK
    return 0.0, z, f


def steepest_descent(objective: Objective, z0, tol: float, maxiter: int, callback=None):
    """Minimize ``objective`` from ``z0`` by steepest descent with Armijo backtracking.

    The first trial step of each iteration is ``ARMIJO_GROW`` times the last accepted step.

    Returns:
        ``(z, f, g, iterations, success, message, history)``.
    """
    z = np.asarray(z0, dtype=float)
    f = objective.value(z)
    g = objective.gradient(z)
    history = [(f, float(np.linalg.norm(g)))]
    t = ARMIJO_FIRST_STEP / ARMIJO_GROW
    for it in range(1, maxiter + 1):
        if history[-1][1] < tol:
            return z, f, g, it - 1, True, f"gradient norm below {tol:g}", history
        t, z, f = armijo_step(objective, z, f, g, -g, ARMIJO_GROW * t)
        if t == 0.0:
            return z, f, g, it - 1, False, "line search found no decrease", history
        g = objective.gradient(z)
        history.append((f, float(np.linalg.norm(g))))
        if callback is not None:
            callback(it, z, f, g)
    success = history[-1][1] < tol
    msg = f"gradient norm below {tol:g}" if success else f"maximum iterations ({maxiter}) reached"
    return z, f, g, maxiter, success, msg, history
