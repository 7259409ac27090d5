"""planners.bench.casadi_peer: CasADi + IPOPT on the multiple-shooting formulation is the same model
and reaches the project's Gauss-Newton optimum.

Timings are printed by ``parkour-bench-plan``, never asserted here.
"""

from __future__ import annotations

import numpy as np
import pytest

from parkour_gym.tasks import make_task
from planners import plan
from planners.bench.casadi_peer import MultipleShooting, impact_step, solve_ipopt

casadi = pytest.importorskip("casadi")

CASES = [("bounce", {}), ("climb", {"n_impacts": 10})]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c[0]}{c[1].get('n_impacts', '')}")
def solved(request):
    name, kwargs = request.param
    task = make_task(name, **kwargs)
    return task, plan(task, "gauss-newton"), MultipleShooting(task)


def test_ipopt_reaches_the_gauss_newton_cost_with_feasible_controls(solved):
    task, result, problem = solved
    out = problem.solve()
    assert out["success"], out["status"]
    assert out["x"].shape == task.initial_guess.shape
    cost = task.cost(out["x"])  # the project's rollout accepts IPOPT's controls
    assert out["cost"] == cost
    gn = task.cost(result.x)
    assert abs(cost - gn) <= max(1e-6 * abs(gn), 1e-10)
    assert abs(out["ipopt_cost"] - cost) <= max(1e-6 * abs(gn), 1e-10)
    assert out["iterations"] > 0 and out["seconds"] > 0 and out["build_seconds"] > 0


def test_the_constraints_vanish_on_the_projects_optimal_trajectory(solved):
    task, result, problem = solved
    w = problem.pack(result.x)  # the controls and task.rollout(result.x)'s states
    assert np.abs(problem.residuals(w)).max() <= 1e-10
    assert (problem.condition_values(w) > 0).all()  # feasible: every condition holds
    np.testing.assert_array_equal(problem.unpack(w), result.x)


def test_the_step_is_the_projects_step_with_energy_and_time_as_controls():
    task = make_task("bounce", n_impacts=4, energy_as_control=True, time_weight=0.4)
    traj = task.rollout(task.initial_guess)
    step = impact_step(task.system)
    x = task.x0
    for k in range(task.n_impacts):
        u = task.system.impact_inputs(k + 1, traj.controls[k])
        x_plus, T, _ = step(x, u)
        np.testing.assert_allclose(np.asarray(x_plus).ravel(), traj.x_plus[k], rtol=0, atol=1e-13)
        start = task.tau0 if k == 0 else traj.taus[k - 1]
        assert float(T) == pytest.approx(traj.taus[k] - start, abs=1e-13)
        x = traj.x_plus[k]
    problem = MultipleShooting(task)
    assert problem.timed and problem.width == 2 + 4 + 1
    assert np.abs(problem.residuals(problem.pack(task.initial_guess))).max() <= 1e-12


@pytest.mark.parametrize("name, kwargs, why", [
    ("hop", {}, "guard-only"),
    ("bounce", {"drag": 0.1}, "integrated flight"),
])
def test_a_system_without_a_closed_form_impact_time_is_refused_in_one_line(name, kwargs, why):
    task = make_task(name, **kwargs)
    with pytest.raises(ValueError, match=why) as info:
        solve_ipopt(task)
    assert "\n" not in str(info.value)
