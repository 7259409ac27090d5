"""The ParkourBot with air drag: numerical flight, event root, implicit-function derivatives.

The same definition with its flight given as a vector field (``DRAG_SPEC``): its limit as the
drag vanishes is the closed-form ParkourBot; its slot derivatives and the planner's gradient
agree with finite differences to the integrator's tolerance and with the hand-written
integration (``tests/handwritten_drag.py``, once the package's); the planner optimizes it
unchanged, Newton's method too (its second derivatives: tests/test_flow_hessian.py).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from parkour_gym import errors
from parkour_gym.errors import FlightTooLong, ImpactError
from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.systems.parkourbot import DRAG_SPEC, parkourbot
from parkour_gym.tasks import make_task
from planners import plan
from planners.checks import check_gradient, finite_difference_gradient
from planners.derivatives import adjoint_gradient, linearize


def DragParkourBot(drag, **kwargs):
    """The integrated ParkourBot at drag ``c`` (also at ``c = 0``, where ``parkourbot`` gives the
    closed form)."""
    return SymbolicSystem(DRAG_SPEC, drag=drag, **kwargs)


offsets = st.lists(st.floats(-0.1, 0.1), min_size=6, max_size=6)


def feasible(fun, *args):
    try:
        return fun(*args)
    except ImpactError:
        assume(False)


def mech_energy(x, m=1.0, g=1.0):
    """``m (|qdot|^2 / 2 + g q2)``, written from the paper's model."""
    return m * (0.5 * (x[2] ** 2 + x[3] ** 2) + g * x[1])


@settings(max_examples=20)
@given(name=st.sampled_from(["bounce", "climb"]), offset=offsets)
def test_zero_drag_is_the_closed_form_parkourbot(name, offset):
    closed = make_task(name)
    # make_task(drag=0) is the closed form itself; build the integrated system at c = 0.
    drag = replace(closed, system=DragParkourBot(0.0, schedule=closed.system.schedule,
                                                 **closed.system.params.to_dict()))
    assert type(make_task(name, drag=0.0).system) is SymbolicSystem
    controls = closed.initial_guess[:, 0] + np.array(offset)
    a = feasible(closed.rollout, controls)
    b = drag.rollout(controls)
    np.testing.assert_allclose(b.x_plus, a.x_plus, atol=1e-9)
    np.testing.assert_allclose(b.taus, a.taus, atol=1e-9)
    np.testing.assert_allclose(adjoint_gradient(linearize(drag, controls)),
                               adjoint_gradient(linearize(closed, controls)), atol=1e-7)


def test_small_drag_converges_to_the_closed_form_linearly():
    closed = make_task("bounce")
    reference = closed.rollout(closed.initial_guess).x_plus

    def gap(drag):
        return np.abs(make_task("bounce", drag=drag).rollout(closed.initial_guess).x_plus
                      - reference).max()

    # O(c): the drag force is linear in c, so gap / c tends to a constant (the sensitivity).
    slopes = [gap(c) / c for c in (1e-3, 1e-5, 1e-7)]
    assert slopes[0] > 1.0
    np.testing.assert_allclose(slopes[1:], slopes[0], rtol=2e-2)


@settings(max_examples=15)
@given(drag=st.floats(0.01, 0.3), name=st.sampled_from(["bounce", "climb", "bounce-terminal"]),
       as_control=st.booleans(), offset=offsets)
def test_drag_gradient_matches_finite_differences(drag, name, as_control, offset):
    task = make_task(name, drag=drag, energy_as_control=as_control)
    controls = task.initial_guess.copy()
    controls[:, 0] += np.array(offset)
    feasible(task.cost, controls)
    scale = max(1.0, float(np.abs(adjoint_gradient(linearize(task, controls))).max()))
    # The adaptive integrator's cost is smooth only to ~1e-10 (its step sequence changes with
    # the controls), so a difference step of 1e-6 sees 1e-4 of that noise (hypothesis found
    # drag 0.244 on bounce); at 1e-4 the noise and the truncation are both ~1e-6, but where the
    # cost's third derivative is large the truncation is more (hypothesis found 1.6e-5 at drag
    # 0.0156 on bounce, the closed form's own 1.8e-5 there, falling as the step squared). So the
    # bound adds the truncation's estimate from the step halved: error(h) ~ 4/3 |fd(h) - fd(h/2)|.
    truncation = 4.0 / 3.0 * float(np.abs(
        feasible(finite_difference_gradient, task, controls, 1e-4)
        - feasible(finite_difference_gradient, task, controls, 5e-5)).max())
    assert feasible(check_gradient, task, controls, 1e-4) < 1e-6 * scale + 2.0 * truncation


@settings(max_examples=20)
@given(state=st.tuples(st.floats(-0.8, 0.5), st.floats(-1.0, 1.0), st.floats(0.5, 1.5),
                       st.floats(-1.0, 1.5)),
       theta=st.floats(0.4, 1.2), drag=st.floats(0.0, 0.5))
def test_flight_slot_derivatives_match_finite_differences(state, theta, drag):
    bot = DragParkourBot(drag=drag)
    x_prev, xi = np.array(state), np.array([theta])
    tau, x_minus = feasible(bot.flight, 1, x_prev, 0.0, xi)
    fl = bot.flight_derivatives(1, x_prev, 0.0, xi, tau, x_minus)
    eps = 1e-6

    def flight(x, th):
        t, xm = bot.flight(1, x, 0.0, np.array([th]))
        return np.append(xm, t)

    columns = []
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps
        columns.append((feasible(flight, x_prev + e, theta) - feasible(flight, x_prev - e, theta))
                       / (2 * eps))
    fd_state = np.array(columns).T
    alpha = fl.phi + np.outer(fl.f_end, fl.d_tau_d_state)  # eq. 11, d x^- / d x_prev
    # Central differences through an adaptive integrator: its step sequence changes with the
    # perturbation, an error of about rtol / eps ~ 1e-5 (seen: 1.5e-6 on an entry that is
    # exactly 1). The exact agreement is with the hand-written integration (last test).
    np.testing.assert_allclose(fd_state[:4], alpha, atol=1e-5)
    np.testing.assert_allclose(fd_state[4], fl.d_tau_d_state, atol=1e-5)
    fd_theta = (feasible(flight, x_prev, theta + eps) - feasible(flight, x_prev, theta - eps)) / (2 * eps)
    np.testing.assert_allclose(fd_theta[4], fl.d_tau_d_control[0], atol=1e-5)
    np.testing.assert_allclose(fd_theta[:4], fl.f_end * fl.d_tau_d_control[0], atol=1e-5)
    # The flow is autonomous: Phi carries the flow at take-off to the flow at impact.
    np.testing.assert_allclose(fl.phi @ fl.f_start, fl.f_end, atol=1e-8)


def test_drag_dissipates_energy_in_flight():
    bot, closed = DragParkourBot(drag=0.2), parkourbot()
    x0 = np.array([-1.0, -0.5, 1.0, 1.0])
    _, x_minus = bot.flight(1, x0, 0.0, np.array([math.pi / 4]))
    assert mech_energy(x_minus) < mech_energy(x0) - 1e-3
    _, x_closed = closed.flight(1, x0, 0.0, np.array([math.pi / 4]))
    assert mech_energy(x_closed) == pytest.approx(mech_energy(x0), abs=1e-12)


@pytest.mark.parametrize("method", ["gauss-newton", "l-bfgs-b"])
def test_the_planner_optimizes_the_drag_system_unchanged(method):
    task = make_task("bounce", drag=0.05, energy_as_control=True)
    result = plan(task, method)
    assert result.success, result.message
    assert result.cost < 0.2 * result.initial_cost
    reference = plan(task, "gauss-newton")
    np.testing.assert_allclose(result.x, reference.x, atol=1e-3)


def test_newton_optimizes_the_drag_system_on_its_exact_hessian():
    task = make_task("bounce", drag=0.05)
    result, reference = plan(task, "newton"), plan(task, "gauss-newton")
    assert result.success, result.message
    np.testing.assert_allclose(result.x, reference.x, atol=1e-4)


def test_bad_drag_and_unreachable_walls_are_named():
    with pytest.raises(ValueError, match="'drag' must be >= 0"):
        DragParkourBot(drag=-1.0)
    with pytest.raises(ValueError, match="drag must be a finite number >= 0"):
        parkourbot(drag=float("nan"))
    with pytest.raises(ValueError, match="drag must be a finite number >= 0"):
        parkourbot(drag=True)
    bot = DragParkourBot(50.0, max_flight_time=1.0)
    with pytest.raises(FlightTooLong, match="impact 1"):
        bot.flight(1, np.array([-1.0, 0.0, 1.0, 0.0]), 0.0, np.array([math.pi / 4]))


def test_system_factory_for_the_environments():
    assert type(parkourbot(drag=0.0)) is SymbolicSystem
    system = parkourbot(drag=0.1, energy_as_control=True)
    assert system.spec is DRAG_SPEC and system.control_dim == 2 and system.params.drag == 0.1
    assert system.failure_reasons == errors.FAILURE_REASONS
    lo, hi = system.control_bounds
    assert (lo[1], hi[1]) == parkourbot().params.energy_bounds
    tau, x_minus = system.flight(1, np.array([-1.0, -0.5, 1.0, 1.0]), 0.0, np.array([0.8, 0.1]))
    x_plus = system.impact_map(1, x_minus, np.array([0.8, 0.1]))
    assert tau > 0 and x_plus[2] < 0


def step_rows():
    """Take-off states and inputs ``[theta, E]``: near the paper's orbit, and one row per
    failure the flight or the impact can have."""
    rng = np.random.default_rng(5)
    n = 12
    x = np.column_stack([rng.uniform(-1.1, -0.8, n), rng.uniform(-1, 1, n), rng.uniform(0.6, 1.4, n),
                         rng.uniform(-0.5, 1.5, n)])
    u = np.column_stack([rng.uniform(0.5, 1.1, n), rng.uniform(-0.1, 0.2, n)])
    RIGHT, LEFT = math.pi / 4, 3 * math.pi / 4
    failing = [
        ((math.nan, -0.5, 1.0, 1.0), (RIGHT, 0.0)),  # non_finite_input
        ((-1.0, -0.5, 1.0, 1.0), (RIGHT, math.inf)),  # non_finite_input (the energy)
        ((0.0, 0.0, 0.0, 1.0), (RIGHT, 0.0)),  # no_horizontal_velocity
        ((-1.0, -0.5, 1.0, 1.0), (LEFT, 0.0)),  # leg_points_away
        ((1.1, -0.5, 1.0, 1.0), (RIGHT, 0.0)),  # foot_cannot_reach
        ((-1.0, -0.5, 0.05, 1.0), (RIGHT, 0.0)),  # flight_too_long
        ((-1.0, -0.5, 1.0, -10.0), (RIGHT, 0.0)),  # below_floor
        ((-1.0, -0.5, 1.0, 3.5), (RIGHT, 0.0)),  # leg_not_compressed
        ((-1.0, -0.5, 1.0, 1.0), (RIGHT, -1.5)),  # insufficient_energy
        ((-1.0, -0.5, 1.0, 1.0), (1.4, 0.0)),  # rebound_into_wall
    ]
    x = np.vstack([x, [r[0] for r in failing]])
    u = np.vstack([u, [r[1] for r in failing]])
    return x, u


def test_drag_step_batch_is_its_step_row_by_row():
    bot = parkourbot(drag=0.1)
    x, u = step_rows()
    duration, x_minus, x_plus, code = bot.step_batch(x, u)
    # The failures that do not depend on the flight's dynamics (the others may not happen with
    # drag: the rows are the closed form's, see the next test).
    assert {1, 2, 3, 4, 5} <= set(code[-10:].tolist()) and (code[:-10] == 0).all()
    assert np.isfinite(x_minus).all() and np.isfinite(x_plus).all()
    for i in range(len(x)):
        try:
            T, xm, xp = bot.step(1, x[i].tolist(), u[i].tolist())
        except ImpactError as err:
            assert code[i] == 1 + bot.failure_reasons.index(err.reason)
            assert duration[i] == 0.0 and (x_plus[i] == np.nan_to_num(x[i])).all()
            continue
        assert code[i] == 0 and duration[i] == T
        assert tuple(x_minus[i]) == xm and tuple(x_plus[i]) == xp


def test_zero_drag_step_batch_is_the_closed_forms():
    x, u = step_rows()
    integrated = DragParkourBot(0.0).step_batch(x, u)
    closed = parkourbot().step_batch(x, u)
    assert closed[3][-10:].tolist() == [1, 1, *range(2, len(errors.FAILURE_REASONS) + 1)]
    np.testing.assert_array_equal(integrated[3], closed[3])
    for a, b in zip(integrated[:3], closed[:3], strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_the_drag_system_pickles():
    import pickle

    bot = parkourbot(drag=0.1, energy=(0.1, 0.0), l=0.35)
    clone = pickle.loads(pickle.dumps(bot))
    assert clone.spec == DRAG_SPEC and clone.params.drag == 0.1 and clone.params == bot.params
    x = [-1.0, -0.5, 1.0, 1.0]
    assert clone.step(1, x, [0.8, 0.1]) == bot.step(1, x, [0.8, 0.1])


def test_parkour_plan_drag_option(capsys):
    import json

    from planners.cli import main as plan_main

    assert plan_main(["--task", "bounce", "--drag", "0.05", "--energy-as-control", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    closed = plan(make_task("bounce", energy_as_control=True))
    assert data["grad_norm"] < 1e-5 and data["cost"] > 100 * closed.cost  # drag costs energy
    assert plan_main(["--task", "bounce", "--drag", "0.05", "--energy-as-control", "--json",
                      "--method", "newton"]) == 0
    newton = json.loads(capsys.readouterr().out)
    assert newton["grad_norm"] < 1e-5 and newton["cost"] == pytest.approx(data["cost"], rel=1e-6)


def test_the_generated_integration_equals_the_hand_written_one():
    """The vector field's kernels against the former hand-written drag flight (now a test
    reference): states, impact times and every first slot derivative, to 1e-12."""
    from handwritten_drag import DragParkourBot as HandWritten

    from planners.derivatives import trajectory_starts

    task = make_task("climb", drag=0.05)
    traj = task.rollout(task.initial_guess)
    reference = HandWritten(0.05, schedule={"E": 0.15})
    k = np.arange(1, 7)
    x_prev, tau_prev = trajectory_starts(traj)
    for i in range(6):
        T, x_minus, x_plus = reference.step(i + 1, x_prev[i].tolist(), [traj.controls[i, 0], 0.15])
        assert T == pytest.approx(traj.taus[i] - tau_prev[i], abs=1e-12)
        np.testing.assert_allclose(x_plus, traj.x_plus[i], atol=1e-12)
    args = (k, x_prev, tau_prev, traj.controls, traj.taus, traj.x_minus)
    a, b = task.system.flight_derivatives_batch(*args), reference.flight_derivatives_batch(*args)
    for name in ("d_tau_d_control", "d_tau_d_state", "phi", "f_start", "f_end"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-12)
    assert task.system.failure_reasons == reference.failure_reasons
