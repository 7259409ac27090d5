"""The second-order loops in one compiled call each, with the Python loop's result and counts.

:func:`compiled_minimize` (Levenberg-Marquardt, :class:`planners.second_order.Damping`) and
:func:`compiled_newton` (trust-region Newton, :class:`planners.second_order.TrustRegion`) run
:mod:`planners.compiled_solver`'s loops through :func:`planners.compiled.compiled_call` and hand
back :func:`planners.second_order.model_minimize`'s result, the evaluations counted on the
:class:`~planners.objective.Objective`; ``None`` where the system has no compiled planner kernels
(the caller then runs the Python loop).
"""

from __future__ import annotations

import numpy as np

from planners.compiled import compiled_call
from planners.objective import Objective
from planners.second_order import Damping, TrustRegion, stop_message


def compiled_minimize(objective: Objective, z0, lo, hi, tol: float, maxiter: int, rule: Damping):
    """:func:`planners.second_order.model_minimize` on the Gauss-Newton model with ``rule``, in
    one compiled call (:func:`planners.compiled_solver.levenberg_marquardt`), with the same
    result and counts; ``None`` where the system has no compiled planner kernels (the caller
    then runs the Python loop). ``z0`` must be the point of ``objective``'s last evaluation
    (:meth:`Objective.start`)."""
    if objective.gradient_form != "adjoint" or rule.mu is not None:
        return None
    out = _loop(objective, "levenberg_marquardt", z0, lo, hi, tol, maxiter,
                float(rule.relative_mu), float(rule.max_step))
    if out is None:
        return None
    z, f, g, nit, ending, history, nfev, njev, nhev, rule.mu, rule.nu, last, last_value = out
    if rule.mu < 0.0:  # no step was proposed
        rule.mu = None
    return _finish(objective, rule, tol, maxiter, z, f, g, nit, ending, history, nfev, njev, nhev,
                   last, last_value)


def compiled_newton(objective: Objective, z0, lo, hi, tol: float, maxiter: int, rule: TrustRegion):
    """:func:`planners.second_order.model_minimize` on the exact Hessian with ``rule``, in one
    compiled call (:func:`planners.compiled_solver.trust_region_newton`), with the same result
    and counts; ``None`` where the system has no compiled planner kernels. ``z0`` feasible."""
    if objective.gradient_form != "adjoint":
        return None
    out = _loop(objective, "trust_region_newton", z0, lo, hi, tol, maxiter, float(rule.radius),
                float(rule.max_radius))
    if out is None:
        return None
    z, f, g, nit, ending, history, nfev, njev, nhev, rule.radius, last, last_value = out
    return _finish(objective, rule, tol, maxiter, z, f, g, nit, ending, history, nfev, njev, nhev,
                   last, last_value)


def _loop(objective: Objective, job: str, z0, lo, hi, tol: float, maxiter: int, *settings):
    """The compiled loop ``job`` from ``z0`` in ``[lo, hi]`` with the rule's ``settings``,
    noting every iterate in ``objective.progress`` as it goes."""
    task, c = objective.task, np.ascontiguousarray
    return compiled_call(task, job, z0, float(objective.value(z0)), c(lo, dtype=float),
                         c(hi, dtype=float), float(tol), int(maxiter), *settings,
                         objective.progress, int(objective.first_iteration), cost_arguments=True)


def _finish(objective, rule, tol, maxiter, z, f, g, nit, ending, history, nfev, njev, nhev, last,
            last_value):
    """A compiled loop's outputs as :func:`planners.second_order.model_minimize`'s result, its
    counts and last evaluation added to ``objective``'s."""
    objective.remember(last, float(last_value))
    objective.nfev += int(nfev)
    objective.njev += int(njev)
    objective.nhev += int(nhev)
    ending = ("exhausted", "converged", "collapsed")[int(ending)]
    return (z, float(f), g, int(nit), ending == "converged", stop_message(ending, tol, maxiter, rule),
            list(map(tuple, history.tolist())))
