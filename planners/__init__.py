"""Planners for hybrid systems with impacts: the paper's explicit gradient and its optimizers.

>>> from parkour_gym.tasks import make_task
>>> from planners import plan
>>> result = plan(make_task("bounce"))  # Gauss-Newton; method="newton", "bfgs", ...
>>> result.grad_norm < 1e-5
True
"""

from __future__ import annotations

import time

import numpy as np

from parkour_gym.rollout import as_controls
from parkour_gym.tasks import Task
from planners.bounds import check_within, control_bounds, has_system_bounds
from planners.least_squares import gauss_newton
from planners.newton import newton_trust_region
from planners.objective import Objective
from planners.result import PlanResult
from planners.scipy_methods import BOUNDED, SCIPY_METHODS, scipy_minimize
from planners.steepest import steepest_descent

#: Methods :func:`plan` accepts.
METHODS = ("steepest", "gauss-newton", "newton", *SCIPY_METHODS)
#: Methods that keep the controls within bounds (the others refuse a bounded system).
BOUNDED_METHODS = ("gauss-newton", "newton", *BOUNDED)
#: The fastest method that solved every benchmark case (``parkour-bench-plan``).
DEFAULT_METHOD = "gauss-newton"
#: The paper's stopping test: ``||D J|| < 1e-5``.
DEFAULT_TOL = 1e-5


def plan(
    task: Task,
    method: str = DEFAULT_METHOD,
    initial_guess=None,
    tol: float = DEFAULT_TOL,
    maxiter: int = 20000,
    gradient: str = "adjoint",
    callback=None,
) -> PlanResult:
    """Find locally optimal impact controls for ``task``.

    Args:
        task: the task (system, start, costs).
        method: one of :data:`METHODS`: ``"steepest"`` (the paper's), ``"gauss-newton"``
            (Levenberg-Marquardt on the residuals), ``"newton"`` (trust region, exact
            Hessian), or scipy's ``"bfgs"``, ``"l-bfgs-b"``, ``"trust-exact"`` with the exact
            derivatives.
        initial_guess: starting controls, shape ``(N, m)`` or ``(N,)``; default the task's.
        tol: stop when the (projected) gradient norm is below ``tol``.
        maxiter: most iterations.
        gradient: ``"adjoint"`` or ``"paper"`` form of the exact gradient.
        callback: ``callback(iteration, z, cost, gradient)`` after every iteration.

    Raises:
        ImpactError: if the initial guess is infeasible (naming the impact and the reason).
        ValueError: for an unknown method, a malformed guess, a guess outside the bounds, or a
            method that cannot keep a bounded control (the energy) within its bounds.
        NotImplementedError: for ``newton`` or ``trust-exact`` on a system without second slot
            derivatives.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method not in BOUNDED_METHODS and has_system_bounds(task):
        lo, hi = task.system.control_bounds
        raise ValueError(
            f"method {method!r} cannot keep the bounded controls within their bounds (lower "
            f"{lo.tolist()}, upper {hi.tolist()} per impact); use one of "
            f"{', '.join(BOUNDED_METHODS)}"
        )
    if not (tol > 0.0):
        raise ValueError(f"tol must be > 0, got {tol!r}")
    if not isinstance(maxiter, int) or maxiter < 0:
        raise ValueError(f"maxiter must be a non-negative integer, got {maxiter!r}")
    shape = task.initial_guess.shape
    guess = task.initial_guess if initial_guess is None else initial_guess
    z0 = as_controls(guess, task.n_impacts, task.system.control_dim).ravel()
    lo, hi = control_bounds(task)
    objective = Objective(task, gradient)
    start = time.perf_counter()
    initial_cost = task.cost(z0.reshape(shape))  # raises if infeasible
    if method in BOUNDED_METHODS:
        check_within(task, z0, lo, hi)
    if method == "steepest":
        out = steepest_descent(objective, z0, tol, maxiter, callback)
    elif method == "gauss-newton":
        out = gauss_newton(objective, z0, lo, hi, tol, maxiter, callback)
    elif method == "newton":
        out = newton_trust_region(objective, z0, lo, hi, tol, maxiter, callback)
    else:
        out = scipy_minimize(objective, z0, lo, hi, tol, maxiter, method, callback)
    z, f, g, nit, success, message, history = out
    seconds = time.perf_counter() - start
    return PlanResult(
        task=task.name, method=method, x=z.reshape(shape), cost=float(f),
        initial_cost=float(initial_cost), gradient=g.reshape(shape),
        grad_norm=float(np.linalg.norm(g)), iterations=nit, nfev=objective.nfev,
        njev=objective.njev, nhev=objective.nhev, seconds=seconds, success=success,
        message=message, history=history, result_keys=task.system.result_keys,
    )
