"""iLQR (planners.ilqr): its feedback rollout against the linear model, its long horizons."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from parkour_gym.tasks import make_task
from planners import plan
from planners.bounds import control_bounds
from planners.ilqr import feedback_rollout
from planners.objective import Objective


def _law(task):
    """The Gauss-Newton step's law at the task's guess: ``(z, y_bar, p, k, K, lo, hi)``."""
    objective = Objective(task)
    z = task.initial_guess.ravel()
    g = objective.gradient(z)
    model = objective.model(z, exact=False)
    factor = model.factor(1e-3 * model.max_diagonal())
    p, feedforward = factor.step(g)
    trajectory = objective.linearization(z).trajectory
    y_bar = np.column_stack([trajectory.x_plus, trajectory.taus])
    lo, hi = (np.reshape(b, task.initial_guess.shape) for b in control_bounds(task))
    return z.reshape(task.initial_guess.shape), y_bar, p, feedforward, factor.gains, lo, hi


@pytest.mark.parametrize("name", ["bounce", "climb", "juggle-walk", "hop"])
def test_the_feedback_rollout_is_the_open_loop_step_to_first_order(name):
    """At alpha = 0 the law flies ``z`` itself; the flown controls differ from ``z + alpha p``
    by O(alpha^2) (halving alpha quarters the gap), because along the linear model the law's
    feedback term is the step's own ``K_k dy_{k-1}``."""
    task = make_task(name)
    z, y_bar, p, feedforward, gains, lo, hi = _law(task)
    np.testing.assert_allclose(feedback_rollout(task, z, y_bar, feedforward, gains, 0.0, lo, hi),
                               z, atol=1e-12)
    gaps = []
    for alpha in (1e-2, 5e-3, 2.5e-3):
        flown = feedback_rollout(task, z, y_bar, feedforward, gains, alpha, lo, hi)
        gaps.append(np.abs(flown - (z + alpha * p)).max())
    assert gaps[0] > 0.0
    assert 3.0 < gaps[0] / gaps[1] < 5.0 and 3.0 < gaps[1] / gaps[2] < 5.0, gaps


@pytest.mark.parametrize("name", ["bounce", "bounce-terminal", "climb", "juggle", "hop"])
def test_ilqr_finds_gauss_newtons_optimum(name):
    task = make_task(name)
    ours, theirs = plan(task, "ilqr"), plan(task, "gauss-newton")
    assert ours.success and ours.iterations <= 10
    assert ours.cost == pytest.approx(theirs.cost, rel=1e-4, abs=1e-10)  # both at tol 1e-5
    assert [c for c, _ in ours.history] == sorted((c for c, _ in ours.history), reverse=True)


def test_a_long_bounce_converges_in_a_few_iterations():
    """Over 3000 impacts the paper's guess wanders (gradient norm 2e4 there); the open-loop
    Levenberg-Marquardt steps leave the model's region (89 iterations at N = 1000, 1036 with the
    hand-over: docs/planners.md), the feedback rollout stays in it."""
    result = plan(make_task("bounce", n_impacts=3000), "ilqr")
    assert result.success and result.iterations <= 8
    assert result.cost < 1e-12


def test_ilqr_refuses_a_bad_option_before_any_work():
    with pytest.raises(ValueError, match="option relative_mu must be in"):
        plan(make_task("bounce"), "ilqr", options={"relative_mu": -1.0})
    with pytest.raises(ValueError, match="unknown option 'max_step' for method 'ilqr'"):
        plan(make_task("bounce"), "ilqr", options={"max_step": 0.1})


def test_ilqr_plans_a_system_written_outside_the_package():
    """The linear-inverted-pendulum walker of tests/outside_lipm.py (its own file, registered on
    import, as tests/test_outside_lipm.py imports it; the bat juggler of outside_system.py must
    stay unregistered in this process)."""
    here = Path(__file__).resolve().parent
    sys.path.insert(0, str(here))
    try:
        import outside_lipm
    finally:
        sys.path.remove(str(here))
    task = make_task(outside_lipm.TASK)
    ours, theirs = plan(task, "ilqr"), plan(task, "gauss-newton")
    assert ours.success and ours.cost == pytest.approx(theirs.cost, rel=1e-4, abs=1e-10)


def test_gauss_newton_hands_a_long_bounce_to_ilqr_and_a_perturbed_climb_to_newton(monkeypatch):
    """After ``newton_after`` iterations: where the gradient norm grew (the open-loop trials
    left the model's region) the solve continues with ilqr, else with Newton."""
    import planners.least_squares as least_squares

    calls = []

    def counted(*args, **kwargs):
        calls.append(len(args[1]))
        return ilqr(*args, **kwargs)

    ilqr = least_squares.ilqr
    monkeypatch.setattr(least_squares, "ilqr", counted)
    long_bounce = plan(make_task("bounce", n_impacts=1000))
    assert calls == [1000] and long_bounce.success and long_bounce.iterations <= 20
    assert long_bounce.history[10][1] > long_bounce.history[0][1]
    climb = plan(make_task("climb", x0=[-1.1163, -0.5109, 0.9377, 0.9634]))
    assert calls == [1000] and climb.success and climb.iterations > 10  # handed to Newton
    assert climb.history[10][1] < climb.history[0][1]
