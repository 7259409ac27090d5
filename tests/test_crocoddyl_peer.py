"""planners.bench.crocoddyl_peer: Crocoddyl's shooting problem is the task's (its cost, its
impact-to-impact map and their derivatives, its box and guess), and FDDP and box-FDDP reach the
project's Gauss-Newton optimum.

Timings are printed by ``parkour-bench-plan``, never asserted here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import make_task
from planners import plan
from planners.bounds import control_bounds
from planners.derivatives import linearize
from planners.paper import PAPER_TASKS

crocoddyl = pytest.importorskip("crocoddyl")

from planners.bench.crocoddyl_peer import SOLVERS, ImpactActionModel, ShootingPeer  # noqa: E402


def _perturbed(task, offset):
    controls = task.initial_guess.copy()
    controls[:, 0] += np.asarray(offset[:task.n_impacts])
    try:
        task.cost(controls)
    except ImpactError:
        assume(False)
    return controls


@settings(max_examples=20, deadline=None)
@given(name=st.sampled_from(PAPER_TASKS), n_impacts=st.sampled_from([1, 4, 7]),
       as_control=st.booleans(), time_weight=st.sampled_from([0.0, 0.4]),
       scheduled=st.booleans(), offset=st.lists(st.floats(-0.1, 0.1), min_size=7, max_size=7))
def test_the_shooting_problem_is_the_tasks_cost_map_and_derivatives(name, n_impacts, as_control,
                                                                     time_weight, scheduled,
                                                                     offset):
    # scheduled: an energy per impact, so that each node's one-impact kernel must be impact k's
    energy = [0.02 * (k % 3) for k in range(n_impacts)] if scheduled and not as_control else None
    task = make_task(name, n_impacts=n_impacts, energy_as_control=as_control,
                     time_weight=time_weight, energy=energy)
    controls = _perturbed(task, offset)
    peer = ShootingPeer(task)
    assert peer.cost(controls) == pytest.approx(task.cost(controls), rel=1e-12, abs=1e-15)
    lin = linearize(task, controls)
    xs, us = peer.trajectory(controls)
    N, n = task.n_impacts, task.system.state_dim
    for k, model in enumerate(peer.models, start=1):
        for compiled in (True, False):  # the one-impact kernel and the batched fallback
            if not compiled:
                model._kernel = None
            data = model.createData()
            u = us[k - 1] if k <= N else None
            model.calc(data, xs[k - 1], u)
            model.calcDiff(data, xs[k - 1], u)
            if k <= N:  # the impact-to-impact map and its Jacobians: the planner's
                np.testing.assert_allclose(data.xnext, np.append(lin.trajectory.x_plus[k - 1],
                                                                 lin.trajectory.taus[k - 1]),
                                           rtol=1e-13, atol=1e-13)
                np.testing.assert_allclose(data.Fx, lin.Gamma[k - 1], rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(np.reshape(data.Fu, (n + 1, -1)), lin.Upsilon[k - 1],
                                           rtol=1e-12, atol=1e-12)
            if k >= 2:  # the stage cost of impact k-1, paid at node k: C_{k-1}, its Hessian
                np.testing.assert_allclose(data.Lx, lin.C[k - 2], rtol=1e-12, atol=1e-14)
                np.testing.assert_array_equal(data.Lxx, task.stage_cost_hessians()[k - 2])
            else:
                assert data.cost == 0.0


def test_an_impact_that_cannot_happen_is_nan_and_the_nodes_are_checked():
    task = make_task("climb")
    model = ImpactActionModel(task, 1)
    data = model.createData()
    model.calc(data, np.append(task.x0, task.tau0), np.array([0.6 * math.pi]))  # points away
    assert math.isnan(data.cost) and np.isnan(data.xnext).all()
    with pytest.raises(ValueError, match=r"node k must be in 1\.\.7, got 8"):
        ImpactActionModel(task, 8)
    with pytest.raises(ValueError, match="solver must be one of FDDP, BoxFDDP"):
        ShootingPeer(task).solve("DDP")


@pytest.mark.parametrize("N", [6, 30])
@pytest.mark.parametrize("solver", list(SOLVERS))
def test_fddp_reaches_the_gauss_newton_optimum_within_the_box(N, solver):
    task = make_task("climb", n_impacts=N)
    peer = ShootingPeer(task)
    lo, hi = control_bounds(task)
    for model, low, high in zip(peer.models, lo, hi, strict=False):
        assert model.u_lb[0] == low and model.u_ub[0] == high  # the planners' box
    out = peer.solve(solver)
    assert out["success"] and out["iterations"] > 0 and out["seconds"] > 0
    assert out["x"].shape == task.initial_guess.shape
    assert out["cost"] == task.cost(out["x"])  # the project's rollout accepts its controls
    assert out["crocoddyl_cost"] == pytest.approx(out["cost"], rel=1e-12)
    gn = task.cost(plan(task, "gauss-newton").x)
    assert abs(out["cost"] - gn) <= 1e-5 * gn  # the 6-impact climb's minima differ by 2.5e-6
    calls, seconds = out["callbacks"], out["callback_seconds"]
    assert calls[0] > calls[1] >= (N + 1) * out["iterations"]  # a line search, a pass per step
    assert 0 < sum(seconds) < out["seconds"]
    if solver == "BoxFDDP":
        assert np.all(out["x"].ravel() >= lo) and np.all(out["x"].ravel() <= hi)
