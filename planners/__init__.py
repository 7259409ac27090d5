"""Planners for hybrid systems with impacts: the paper's explicit gradient and its optimizers.

>>> from parkour_gym.tasks import make_task
>>> from planners import plan
>>> result = plan(make_task("bounce"))
>>> result.grad_norm < 1e-5
True
"""

from __future__ import annotations

import time

import numpy as np

from parkour_gym.tasks import Task
from planners.objective import Objective
from planners.result import PlanResult
from planners.steepest import steepest_descent

#: Methods :func:`plan` accepts.
METHODS = ("steepest",)
DEFAULT_METHOD = "steepest"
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
        method: one of :data:`METHODS`.
        initial_guess: starting controls, shape ``(N, m)`` or ``(N,)``; default the task's.
        tol: stop when the gradient norm is below ``tol``.
        maxiter: most iterations.
        gradient: ``"adjoint"`` or ``"paper"`` form of the exact gradient.
        callback: ``callback(iteration, z, cost, gradient)`` after every iteration.

    Raises:
        ImpactError: if the initial guess is infeasible (naming the impact and the reason).
        ValueError: for an unknown method or a malformed guess.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    guess = task.initial_guess if initial_guess is None else initial_guess
    from parkour_gym.rollout import as_controls

    z0 = as_controls(guess, task.n_impacts, task.system.control_dim).ravel()
    objective = Objective(task, gradient)
    start = time.perf_counter()
    initial_cost = task.cost(z0.reshape(task.initial_guess.shape))  # raises if infeasible
    z, f, g, nit, success, message, history = steepest_descent(
        objective, z0, tol, maxiter, callback
    )
    seconds = time.perf_counter() - start
    shape = task.initial_guess.shape
    return PlanResult(
        task=task.name, method=method, x=z.reshape(shape), cost=float(f),
        initial_cost=float(initial_cost), gradient=g.reshape(shape),
        grad_norm=float(np.linalg.norm(g)), iterations=nit, nfev=objective.nfev,
        njev=objective.njev, nhev=objective.nhev, seconds=seconds, success=success,
        message=message, history=history,
    )
