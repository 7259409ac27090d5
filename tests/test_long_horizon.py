"""Long horizons and batches: a 100-impact climb solves; batched solving equals one by one."""

from __future__ import annotations

import numpy as np
import pytest

from parkour_gym.tasks import make_task
from planners import plan
from planners.batch import plan_batch
from planners.derivatives import adjoint_gradient, linearize, paper_gradient, state_jacobian


@pytest.mark.parametrize("method", ["gauss-newton", "newton"])
def test_a_100_impact_climb_solves(method):
    task = make_task("climb", n_impacts=100)
    result = plan(task, method)
    assert result.success, result.message
    assert result.cost < 1e-3 * result.initial_cost
    heights = task.rollout(result.x).x_plus[:, 1]
    # After the first impacts the climb follows its targets q2_0 + (k-1) h to millimetres.
    np.testing.assert_allclose(heights[5:], task.targets[5:, 1], atol=1e-3)


@pytest.mark.slow
def test_a_1000_impact_climb_solves():
    task = make_task("climb", n_impacts=1000)
    result = plan(task, "gauss-newton")
    assert result.success, result.message
    assert result.cost < 1e-3 * result.initial_cost


def test_long_horizon_adjoint_and_forward_jacobian_agree_with_the_paper_form():
    task = make_task("climb", n_impacts=120)
    lin = linearize(task, task.initial_guess)
    grad, jac = paper_gradient(lin)
    np.testing.assert_allclose(adjoint_gradient(lin), grad, rtol=1e-9, atol=1e-9 * np.abs(grad).max())
    forward = state_jacobian(lin)
    np.testing.assert_allclose(forward, jac.reshape(forward.shape), rtol=1e-12,
                               atol=1e-12 * np.abs(jac).max())


@pytest.mark.parametrize("method", ["gauss-newton", "l-bfgs-b"])
def test_batched_solving_equals_one_by_one(method):
    task = make_task("bounce")
    starts = task.x0 + np.random.default_rng(3).normal(scale=0.05, size=(4, 4))
    batch = plan_batch(task, starts, method=method)
    for x0, result in zip(starts, batch, strict=True):
        single = plan(task.with_start(x0), method, initial_guess=task.initial_guess)
        assert result.success
        np.testing.assert_array_equal(result.x, single.x)
        assert result.cost == single.cost and result.iterations == single.iterations


def test_batch_plans_the_tail_of_a_task_from_each_start():
    task = make_task("climb", n_impacts=8)
    full = plan(task)
    tail_start = task.rollout(full.x).x_plus[2]
    (tail,) = plan_batch(task, [tail_start], first_impact=4, initial_guesses=[full.x[3:]])
    # The tail of an optimal plan is optimal for the tail problem (Bellman).
    np.testing.assert_allclose(tail.x, full.x[3:], atol=1e-4)


def test_batch_names_the_bad_start():
    task = make_task("bounce")
    with pytest.raises(ValueError, match=r"shape \(B, 4\)"):
        plan_batch(task, [1.0, 2.0])
    starts = np.array([task.x0, [-1.0, -0.5, 0.0, 1.0]])  # no horizontal velocity
    with pytest.raises(ValueError) as info:
        plan_batch(task, starts)
    assert "start 1 of the batch" in "".join(info.value.__notes__)
