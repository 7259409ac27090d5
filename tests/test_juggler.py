"""The bat juggler, the hopper and a user's own system: models, derivatives, the guard-only path."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from parkour_gym import errors
from parkour_gym.symbolic import Equations, SymbolicSystem, SystemSpec
from parkour_gym.systems import hopper, juggler, parkourbot
from parkour_gym.tasks import make_task
from planners import plan
from planners.checks import check_gradient, check_hessian

ROOT = Path(__file__).resolve().parents[1]
V_STAR = math.sqrt(2 * 9.81)


# -- the juggler's model ------------------------------------------------------------------


def test_flight_and_impact_follow_the_issues_equations():
    system = juggler.juggler()
    x = np.array([0.1, 0.7, 0.3, 1.2])
    phi, u, e, g = 0.2, 0.4, 0.8, 9.81
    T = (x[3] + math.sqrt(x[3] ** 2 + 2 * g * x[1])) / g
    tau, x_minus = system.flight(1, x, 0.0, [phi, u])
    assert tau == pytest.approx(T, rel=1e-15)
    np.testing.assert_allclose(x_minus, [x[0] + x[2] * T, 0.0, x[2], x[3] - g * T], atol=1e-14)
    n = np.array([math.sin(phi), math.cos(phi)])
    v = x_minus[2:]
    expected = v - (1 + e) * (v @ n - u) * n
    np.testing.assert_allclose(system.impact_map(1, x_minus, [phi, u])[2:], expected, rtol=1e-14)


@pytest.mark.parametrize("h", [0.0, 0.13])
def test_a_ball_sent_down_fails_its_next_flight_whatever_the_rounding(h):
    """The impact puts the ball exactly at the paddle's height, so a ball that leaves the paddle
    moving down fails the next flight (`T <= 0`) at every state: with the flight's rounded
    `p2(T)` kept, about half of these flew a second impact after some 1e-14 s. The guard-only
    twin, whose impacts are found by root finding, agrees."""
    from parkour_gym.systems import twins  # noqa: F401  (registers juggle-guard)

    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(-0.3, 0.3, 400), h + rng.uniform(0.2, 1.5, 400),
                         rng.uniform(-0.5, 0.5, 400), rng.uniform(-1.0, 2.0, 400)])
    controls = np.column_stack([rng.uniform(-0.3, 0.3, 400), rng.uniform(-2.0, 2.0, 400)])
    for system in (juggler.juggler(h=h), make_task("juggle-guard", h=h).system):
        U = np.array([system.impact_inputs(1, c) for c in controls])
        _, _, x_plus, code = system.step_batch(X, U)
        flown = code == 0
        assert flown.sum() > 300
        assert (x_plus[flown, 1] == h).all()
        down = flown & (x_plus[:, 3] <= 0)
        assert down.sum() > 20
        _, _, _, next_code = system.step_batch(x_plus[down], U[down])
        assert {system.failure_reasons[c - 1] for c in next_code} == {"never_reaches_paddle"}


@pytest.mark.parametrize(("task", "initial"), [("juggle", 17.1946), ("juggle-walk", 17.2446),
                                               ("juggle-height", 26.8776)])
def test_initial_costs_match_the_independent_check_figures(task, initial):
    t = make_task(task)
    assert t.cost(t.initial_guess) == pytest.approx(initial, abs=1e-4)


def test_juggle_reaches_its_closed_form_optimum():
    result = plan(make_task("juggle"), method="newton")
    assert result.success and result.cost < 1e-20
    np.testing.assert_allclose(result.x[:, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(result.x[:, 1], (1 - 0.8) / (1 + 0.8) * V_STAR, rtol=1e-9)
    assert (1 - 0.8) / (1 + 0.8) * V_STAR == pytest.approx(0.4922, abs=1e-4)


@pytest.mark.parametrize("task", ["juggle", "juggle-walk", "juggle-height"])
@pytest.mark.parametrize("method", ["gauss-newton", "newton", "bfgs"])
def test_every_method_solves_the_juggling_tasks(task, method):
    result = plan(make_task(task), method=method)
    assert result.success and result.cost < 1e-10


@pytest.mark.parametrize(("x0", "controls", "reason"), [
    ([0.0, -0.5, 0.0, 1.0], [0.0, 0.0], "never_reaches_paddle"),
    ([0.0, 0.0, 0.0, -1.0], [0.0, 0.0], "never_reaches_paddle"),
    ([0.0, 1.0, 0.0, 0.0], [0.0, -5.0], "paddle_not_approaching"),
    ([0.9, 1.0, 1.0, 0.0], [0.0, 0.0], "outside_workspace"),
    ([0.0, 1.0, 0.0, 100.0], [0.0, 0.0], "flight_too_long"),
    ([0.0, math.nan, 0.0, 0.0], [0.0, 0.0], "non_finite_input"),
])
def test_each_failure_reason_is_raised_typed_and_batched(x0, controls, reason):
    system = juggler.juggler()
    with pytest.raises(errors.ImpactError) as info:
        system.step(1, x0, system.impact_inputs(1, controls))
    assert info.value.reason == reason and type(info.value) is errors.impact_error_type(reason)
    assert "impact 1" in str(info.value)
    _, _, _, code = system.step_batch(np.array([x0]), np.array([system.impact_inputs(1, controls)]))
    assert system.failure_reasons[code[0] - 1] == reason


@given(phi=st.floats(-0.3, 0.3), u=st.floats(-0.5, 1.5), h=st.floats(-0.2, 0.2),
       x=st.tuples(st.floats(-0.3, 0.3), st.floats(0.3, 1.5), st.floats(-0.5, 0.5), st.floats(-1, 2)))
def test_first_and_second_derivatives_against_finite_differences(phi, u, h, x):
    task = make_task("juggle", n_impacts=3, x0=x, h=h, height_as_control=True)
    guess = np.tile([phi, u, h], (3, 1))
    try:
        task.cost(guess)
    except errors.ImpactError:
        return
    assert check_gradient(task, guess) < 1e-5
    error = check_hessian(task, guess)
    if error >= 1e-4:
        # Near a ball that barely clears the paddle the third derivatives are large and the
        # central difference's truncation error dominates: it must then fall as eps^2.
        from planners.checks import DEFAULT_EPS

        assert check_hessian(task, guess, eps=DEFAULT_EPS / 4) < error / 8


def test_restitution_noise_perturbs_e_and_is_recorded():
    env = gym.make("Juggler-v0", restitution_noise=0.05)
    env.reset(seed=0)
    info = env.step([0.0, 0.49])[4]
    assert info["restitution"] != 0.8 and info["inputs"][2] == info["restitution"]
    assert env.unwrapped.restitution_noise == 0.05


def test_height_action_adds_the_paddle_height():
    env = gym.make("Juggler-v0", height_action=True)
    assert env.action_space.shape == (3,)
    env.reset(seed=0)
    info = env.step([0.0, 0.49, 0.2])[4]
    assert info["paddle_height"] == pytest.approx(0.2)
    assert info["pre_impact_state"][1] == pytest.approx(0.2)


# -- the guard-only path: the implicit function theorem -----------------------------------


def guard_only_parkourbot():
    """The ParkourBot's definition with the closed-form duration replaced by its guard."""

    def equations(s):
        import sympy as sp

        closed = parkourbot.equations(s)
        wall = next(iter(closed.constants))
        conditions = [c for c in closed.flight_conditions if c[0] != "foot_cannot_reach"]
        return Equations(flight=closed.flight, impact_map=closed.impact_map,
                         guard=wall * (s.q1 + s.l * sp.cos(s.theta)) - s.d,
                         constants=closed.constants, flight_conditions=conditions,
                         impact_conditions=closed.impact_conditions)

    spec = SystemSpec(name="parkourbot-guard", state=parkourbot.SPEC.state,
                      inputs=parkourbot.SPEC.inputs, parameters=parkourbot.SPEC.parameters,
                      equations=equations, controls=("theta",))
    return SymbolicSystem(spec, schedule={"E": 0.15})


def test_guard_only_derivatives_equal_the_closed_form_ones():
    guard = guard_only_parkourbot()
    closed = parkourbot.parkourbot(energy=0.15)
    task = make_task("climb")
    traj = task.rollout(task.initial_guess)
    k = np.arange(1, 7)
    x_prev = np.vstack([traj.x0, traj.x_plus[:-1]])
    tau_prev = np.concatenate([[0.0], traj.taus[:-1]])
    args = (k, x_prev, tau_prev, traj.controls, traj.taus, traj.x_minus)
    for kk in range(6):
        tau, x_minus = guard.flight(kk + 1, x_prev[kk], tau_prev[kk], traj.controls[kk])
        assert tau == pytest.approx(traj.taus[kk], rel=1e-13)
        np.testing.assert_allclose(x_minus, traj.x_minus[kk], rtol=1e-12, atol=1e-12)
    a, b = guard.flight_derivatives_batch(*args), closed.flight_derivatives_batch(*args)
    for name in ("d_tau_d_control", "d_tau_d_state", "phi", "f_start", "f_end"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(guard.flight_second_derivatives(*args),
                               closed.flight_second_derivatives(*args), rtol=1e-10, atol=1e-10)


def test_hopper_plans_with_checked_derivatives_and_fits_in_80_lines():
    lines = (ROOT / "parkour_gym" / "systems" / "hopper.py").read_text().count("\n")
    assert lines <= 80
    task = make_task("hop")
    assert check_gradient(task, task.initial_guess) < 1e-6
    assert check_hessian(task, task.initial_guess) < 1e-5
    result = plan(task)
    assert result.success and result.cost < 0.5 * result.initial_cost
    assert hopper.SPEC.name in task.system.kernel_path


def test_the_readmes_own_system_example_runs_and_is_the_file():
    source = (ROOT / "docs" / "examples" / "own_system.py").read_text()
    code = source.split('"""', 2)[2].lstrip("\n")
    assert code in (ROOT / "README.md").read_text()
    out = subprocess.run([sys.executable, str(ROOT / "docs" / "examples" / "own_system.py")],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    energies = [float(v) for v in out.split("energies: [")[1].split("]")[0].split()]
    g = 9.81
    np.testing.assert_allclose(energies, [0.0, 0.5 * g, 0.5 * g, -0.5 * g], atol=1e-3)
    assert float(out.split("cost:")[1].split()[0]) < 1e-8
