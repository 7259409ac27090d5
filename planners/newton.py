"""Newton's method with a trust region on the exact second derivative of ``J``.

The model is ``J(z) + g.p + p.H.p / 2`` with the exact ``H`` as the chain of impacts
(:meth:`planners.objective.Objective.model`, a Riccati recursion: O(N) per factorization, the
structured Newton of DDP); the step solves the trust-region subproblem
(:class:`planners.second_order.TrustRegion`), so an indefinite ``H`` away from the optimum still
gives a descent step. Near a nondegenerate
optimum the steps are Newton's, and convergence is quadratic. Where the system has compiled
planner kernels the loop is one compiled call (:func:`planners.compiled_loops.compiled_newton`), the
same iterates as the Python loop, which runs with a ``callback``.
"""

from __future__ import annotations

import numpy as np

from planners.compiled_loops import compiled_newton
from planners.hessian import has_second_derivatives
from planners.objective import Objective
from planners.second_order import TrustRegion, model_minimize


def newton_trust_region(objective: Objective, z0, lo, hi, tol: float, maxiter: int, callback=None,
                        *, initial_trust_radius: float, max_trust_radius: float):
    """Minimize ``objective`` by trust-region Newton from ``z0`` within ``[lo, hi]``.

    Args:
        initial_trust_radius: first trust radius (Euclidean norm over the controls; radians
            for leg angles).
        max_trust_radius: largest trust radius.

    Returns:
        ``(z, f, g, iterations, success, message, history)``.

    Raises:
        NotImplementedError: when the system has no second slot derivatives.
    """
    z0 = np.asarray(z0, dtype=float)
    rule = TrustRegion(initial_trust_radius, max_trust_radius)
    compiled = callback is None and has_second_derivatives(objective.task.system)
    out = compiled_newton(objective, z0, lo, hi, tol, maxiter, rule) if compiled else None
    return out or model_minimize(objective, z0, lambda z: objective.model(z, exact=True), rule,
                                 lo, hi, tol, maxiter, callback)
