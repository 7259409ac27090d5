"""The exact second derivative of J against finite differences.

The ParkourBot's second slot derivatives (flight and impact map; the product's system, generated
from its definition) against second central differences of the maps themselves; the assembled
Hessian (planners.hessian) against central differences of the exact gradient
(planners.checks.check_hessian), at random feasible controls, for every ParkourBot task, several
N, with and without the energy as a control and the time term; the Gauss-Newton pieces
(residuals, R^T R) against J and the Hessian.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dense_models import residual_jacobian, residuals
from hypothesis import assume, given
from hypothesis import strategies as st
from second_differences import feasible, second_differences
from shipped import TASK_IDS

from parkour_gym.system import HybridImpactSystem
from parkour_gym.systems.parkourbot import SPEC, parkourbot
from parkour_gym.tasks import make_task, task_entry
from planners.checks import check_gradient, check_hessian
from planners.derivatives import adjoint_gradient, linearize
from planners.hessian import hessian

#: The ParkourBot's registered tasks (the paper's three cases).
PARKOURBOT_TASKS = tuple(t for t in TASK_IDS if task_entry(t).spec is SPEC)


states = st.tuples(
    st.floats(-0.8, 0.8), st.floats(-1.0, 1.0), st.floats(0.5, 1.5), st.floats(-1.0, 1.5),
)
right_angles = st.floats(0.4, 1.2)


@given(state=states, theta=right_angles, energy=st.floats(-0.1, 0.3), as_control=st.booleans())
def test_flight_second_derivatives_match_second_differences(state, theta, energy, as_control):
    bot = parkourbot(energy=0.0 if as_control else energy, energy_as_control=as_control)
    xi = np.array([theta, energy] if as_control else [theta])
    x_prev = np.array(state)
    tau, x_minus = feasible(bot.flight, 1, x_prev, 0.3, xi)

    def flight_map(w):
        t, x = bot.flight(1, w[:4], w[4], w[5:])
        return np.append(x, t)

    w = np.concatenate([x_prev, [0.3], xi])
    feasible(second_differences, flight_map, w)
    exact = bot.flight_second_derivatives(np.array([1]), x_prev[None], np.array([0.3]), xi[None],
                                          np.array([tau]), x_minus[None])[0]
    fd = second_differences(flight_map, w)
    np.testing.assert_allclose(exact, fd, atol=2e-6 * max(1.0, np.abs(fd).max()))
    np.testing.assert_allclose(exact, np.swapaxes(exact, 1, 2))


@given(v=st.tuples(st.floats(0.3, 1.5), st.floats(-1.5, 0.5)), theta=right_angles,
       energy=st.floats(-0.1, 0.3), as_control=st.booleans())
def test_impact_map_second_derivatives_match_second_differences(v, theta, energy, as_control):
    bot = parkourbot(energy=0.0 if as_control else energy, energy_as_control=as_control)
    xi = np.array([theta, energy] if as_control else [theta])
    x_minus = np.array([1.0, 0.2, *v])
    feasible(bot.impact_map, 1, x_minus, xi)
    radial = -math.cos(theta) * v[0] + math.sin(theta) * v[1]
    assume(radial**2 + 2 * energy > 0.05)  # away from rdot^+ = 0, where D2 Delta is infinite

    def impact(w):
        return bot.impact_map(1, w[:4], w[4:])

    w = np.concatenate([x_minus, xi])
    fd = feasible(second_differences, impact, w)
    exact = bot.impact_map_second_derivatives(np.array([1]), x_minus[None], xi[None])[0]
    np.testing.assert_allclose(exact, fd, atol=2e-5 * max(1.0, np.abs(fd).max()))


def random_task_and_controls(name, n_impacts, as_control, time_weight, offsets, energies):
    task = make_task(name, n_impacts=n_impacts, energy_as_control=as_control,
                     time_weight=time_weight)
    controls = task.initial_guess.copy()
    controls[:, 0] += np.array(offsets[:n_impacts])
    if as_control:
        controls[:, 1] += np.array(energies[:n_impacts])
    feasible(task.cost, controls)
    return task, controls


@given(
    name=st.sampled_from(PARKOURBOT_TASKS),
    n_impacts=st.sampled_from([1, 2, 3, 6, 10]),
    as_control=st.booleans(),
    time_weight=st.sampled_from([0.0, 0.5]),
    offsets=st.lists(st.floats(-0.15, 0.15), min_size=10, max_size=10),
    energies=st.lists(st.floats(-0.05, 0.1), min_size=10, max_size=10),
)
def test_hessian_matches_differences_of_the_exact_gradient(name, n_impacts, as_control,
                                                           time_weight, offsets, energies):
    task, controls = random_task_and_controls(name, n_impacts, as_control, time_weight, offsets,
                                              energies)
    H = hessian(task, linearize(task, controls))
    error = feasible(check_hessian, task, controls)
    assert error <= 1e-6 * max(1.0, np.abs(H).max())
    np.testing.assert_array_equal(H, H.T)


@given(name=st.sampled_from(PARKOURBOT_TASKS), n_impacts=st.sampled_from([1, 3, 6]),
       as_control=st.booleans(),
       offsets=st.lists(st.floats(-0.15, 0.15), min_size=10, max_size=10),
       energies=st.lists(st.floats(-0.05, 0.1), min_size=10, max_size=10))
def test_check_gradient_is_small_for_a_correct_system(name, n_impacts, as_control, offsets,
                                                      energies):
    task, controls = random_task_and_controls(name, n_impacts, as_control, 0.5, offsets, energies)
    assert feasible(check_gradient, task, controls) < 1e-6


@given(name=st.sampled_from(PARKOURBOT_TASKS), as_control=st.booleans(),
       offsets=st.lists(st.floats(-0.15, 0.15), min_size=10, max_size=10),
       energies=st.lists(st.floats(-0.05, 0.1), min_size=10, max_size=10))
def test_residuals_square_to_the_cost_and_their_jacobian_is_the_gauss_newton_matrix(
        name, as_control, offsets, energies):
    task, controls = random_task_and_controls(name, 6, as_control, 0.5, offsets, energies)
    lin = linearize(task, controls)
    r = residuals(task, lin)
    assert 0.5 * r @ r == pytest.approx(task.trajectory_cost(lin.trajectory), rel=1e-12, abs=1e-15)
    R = residual_jacobian(task, lin)
    # J = |r|^2 / 2, so D J = R^T r.
    np.testing.assert_allclose(R.T @ r, adjoint_gradient(lin).ravel(), atol=1e-12)


def test_gauss_newton_matrix_is_the_hessian_at_a_zero_residual():
    task = make_task("bounce")
    exact = np.tile([math.pi / 4, 3 * math.pi / 4], 3)
    lin = linearize(task, exact)
    assert task.trajectory_cost(lin.trajectory) < 1e-20
    R = residual_jacobian(task, lin)
    np.testing.assert_allclose(R.T @ R, hessian(task, lin), atol=1e-9)


def test_hessian_differs_from_gauss_newton_away_from_the_optimum():
    task = make_task("bounce")
    lin = linearize(task, task.initial_guess)
    R = residual_jacobian(task, lin)
    assert np.abs(R.T @ R - hessian(task, lin)).max() > 0.1


class FirstOrderOnly(HybridImpactSystem):
    """The ParkourBot behind only the interface's required methods, as a new system would be at
    first: no batched and no second slot derivatives."""

    state_dim, control_dim = 4, 1

    def __init__(self):
        self.bot = parkourbot()
        self.input_names = self.bot.input_names
        self.controls = self.bot.controls
        self.failure_reasons = self.bot.failure_reasons

    def flight(self, k, x_prev, tau_prev, xi):
        return self.bot.flight(k, x_prev, tau_prev, xi)

    def impact_map(self, k, x_minus, xi):
        return self.bot.impact_map(k, x_minus, xi)

    def flight_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus):
        return self.bot.flight_derivatives(k, x_prev, tau_prev, xi, tau, x_minus)

    def impact_map_derivatives(self, k, x_minus, xi):
        return self.bot.impact_map_derivatives(k, x_minus, xi)

    def impact_inputs(self, k, xi):
        return self.bot.impact_inputs(k, xi)

    def impact_inputs_batch(self, k, xi):
        return self.bot.impact_inputs_batch(k, xi)

    def step(self, k, x, u):
        return self.bot.step(k, x, u)

    def step_batch(self, x, u):
        return self.bot.step_batch(x, u)

    def input_bounds(self, name):
        return self.bot.input_bounds(name)


def test_a_system_without_second_derivatives_names_what_is_missing():
    from dataclasses import replace

    task = replace(make_task("bounce"), system=FirstOrderOnly())
    assert check_gradient(task) < 1e-6  # the default batched first derivatives loop
    with pytest.raises(NotImplementedError, match="flight_second_derivatives"):
        check_hessian(task)
