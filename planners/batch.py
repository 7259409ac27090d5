"""Many independent start states in one call (demonstrations, receding-horizon re-planning).

:func:`plan_batch` solves the same objective from each start state with :func:`planners.plan`,
one after another: every solve is a few milliseconds (Gauss-Newton, N = 6), so a loop is the
honest fast path; its result for each start is exactly what a single call returns.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.tasks import Task
from planners import plan
from planners.result import PlanResult


def plan_batch(
    task: Task,
    starts,
    initial_guesses=None,
    n_impacts: int | None = None,
    first_impact: int = 1,
    **plan_kwargs,
) -> list[PlanResult]:
    """Solve ``task`` from each start state.

    Args:
        task: the objective; each solve uses ``task.with_start(x0, n_impacts, first_impact)``.
        starts: start states, shape ``(B, n)``.
        initial_guesses: starting controls per start, shape ``(B, N, m)``; default
            :meth:`Task.guess_from <parkour_gym.tasks.Task.guess_from>` of each start (the
            ParkourBot's alternating guess from each start's first wall).
        n_impacts: impacts to plan (default: the task's, from ``first_impact`` on).
        first_impact: the first impact of ``task`` that each solve plans (1-based).
        **plan_kwargs: ``method``, ``tol``, ``maxiter``, ... of :func:`planners.plan`.

    Returns:
        One :class:`~planners.result.PlanResult` per start, in order.

    Raises:
        ValueError: naming the start whose shape or guess is wrong.
        ImpactError: from the first start whose guess is infeasible (its message names the
            impact; the start's index is added).
    """
    starts = np.asarray(starts, dtype=float)
    n = task.system.state_dim
    if starts.ndim != 2 or starts.shape[1] != n:
        raise ValueError(f"starts must have shape (B, {n}), got {starts.shape}")
    if initial_guesses is not None and len(initial_guesses) != len(starts):
        raise ValueError(f"{len(starts)} starts but {len(initial_guesses)} initial guesses")
    results = []
    for b, x0 in enumerate(starts):
        sub = task.with_start(x0, n_impacts, first_impact)
        if initial_guesses is None:
            guess = sub.guess_from(x0)
        else:
            guess = initial_guesses[b]
        try:
            results.append(plan(sub, initial_guess=guess, **plan_kwargs))
        except ValueError as exc:  # ImpactError is a ValueError
            exc.add_note(f"(start {b} of the batch: x0 = {x0.tolist()})")
            raise
    return results
