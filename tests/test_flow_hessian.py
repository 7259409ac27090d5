"""Second derivatives of integrated flights (the second-order variational equation and the
implicit function theorem on the guard, parkour_gym.codegen.flow_hessian).

On the drag ParkourBot and on a rimless wheel from outside the package (tests/rimless_wheel.py,
a nonlinear stance flow whose guard and impact map depend on the control): the flight's second
slot derivatives against second central differences of the flight itself; the exact Hessian of
J against central differences of the exact gradient, at random feasible controls, where it
differs from the Gauss-Newton matrix by far more than the check's error; against two
independent forms, the closed-form ParkourBot's Hessian at zero drag and forward-over-forward
``jax.jacfwd`` of the JAX twin's cost; the Python fallback's numbers against numba's; the module
made only when a second-order method asks; newton and trust-exact converging where Gauss-Newton
does.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from dense_models import residual_jacobian
from hypothesis import given, settings
from hypothesis import strategies as st
from rimless_wheel import make_roll_task
from second_differences import EPS2, feasible, second_differences

from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.systems.parkourbot import DRAG_SPEC, parkourbot
from parkour_gym.tasks import make_task
from planners import plan
from planners.checks import check_hessian
from planners.derivatives import linearize
from planners.hessian import hessian


def flight_check(system, x_prev, xi, tau_prev=0.3):
    """The exact flight second derivatives and their second differences at one flight."""
    n = system.state_dim
    tau, x_minus = feasible(system.flight, 1, x_prev, tau_prev, xi)

    def flight_map(w):
        t, x = system.flight(1, w[:n], w[n], w[n + 1:])
        return np.append(x, t)

    w = np.concatenate([x_prev, [tau_prev], xi])
    # One Richardson step cancels the differences' eps^2 error (a slow flight in strong drag has
    # entries of 1e4 whose truncation error at EPS2 alone is 1e-4 of them), from steps large
    # enough that the integrator's rounding, divided by eps^2, stays below 1e-7 of the entries.
    fd = (4 * feasible(second_differences, flight_map, w, 2 * EPS2)
          - feasible(second_differences, flight_map, w, 4 * EPS2)) / 3
    exact = system.flight_second_derivatives(np.array([1]), x_prev[None], np.array([tau_prev]),
                                             xi[None], np.array([tau]), x_minus[None])[0]
    np.testing.assert_array_equal(exact, np.swapaxes(exact, 1, 2))
    return exact, fd


@settings(max_examples=20)
@given(state=st.tuples(st.floats(-0.8, 0.8), st.floats(-1.0, 1.0), st.floats(0.5, 1.5),
                       st.floats(-1.0, 1.5)),
       theta=st.floats(0.4, 1.2), energy=st.floats(-0.1, 0.3), drag=st.floats(0.01, 0.5),
       as_control=st.booleans())
def test_drag_flight_second_derivatives_match_second_differences(state, theta, energy, drag,
                                                                 as_control):
    bot = parkourbot(drag=drag, energy=0.0 if as_control else energy,
                     energy_as_control=as_control)
    xi = np.array([theta, energy] if as_control else [theta])
    exact, fd = flight_check(bot, np.array(state), xi)
    np.testing.assert_allclose(exact, fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


@settings(max_examples=20)
@given(q=st.floats(-0.5, -0.2), w=st.floats(0.8, 1.6), alpha=st.floats(0.2, 0.5))
def test_wheel_flight_second_derivatives_match_second_differences(q, w, alpha):
    system = make_roll_task().system
    exact, fd = flight_check(system, np.array([q, w]), np.array([alpha]))
    assert np.abs(exact[:, :, -1]).max() > 0.1  # the guard's control terms are there
    np.testing.assert_allclose(exact, fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


def drag_task(name, n_impacts, as_control):
    return make_task(name, n_impacts=n_impacts, drag=0.1, energy_as_control=as_control)


def assert_hessian_checks(task, controls):
    """The Hessian against central differences of the exact gradient, where its second-order
    part (Hessian less Gauss-Newton) is far above the check's error."""
    lin = linearize(task, controls)
    H = hessian(task, lin)
    R = residual_jacobian(task, lin)
    error = feasible(check_hessian, task, controls)
    scale = max(1.0, np.abs(H).max())
    assert error <= 1e-5 * scale
    assert np.abs(H - R.T @ R).max() > 100 * error
    np.testing.assert_array_equal(H, H.T)


@settings(max_examples=15)
@given(name=st.sampled_from(["bounce", "climb"]), n_impacts=st.sampled_from([1, 2, 4]),
       as_control=st.booleans(),
       offsets=st.lists(st.floats(-0.15, 0.15), min_size=4, max_size=4),
       energies=st.lists(st.floats(-0.05, 0.1), min_size=4, max_size=4))
def test_drag_hessian_matches_differences_of_the_exact_gradient(name, n_impacts, as_control,
                                                                offsets, energies):
    task = drag_task(name, n_impacts, as_control)
    controls = task.initial_guess.copy()
    controls[:, 0] += np.array(offsets[:n_impacts])
    if as_control:
        controls[:, 1] += np.array(energies[:n_impacts])
    feasible(task.cost, controls)
    assert_hessian_checks(task, controls)


@settings(max_examples=15)
@given(n_impacts=st.sampled_from([1, 3, 5]),
       alphas=st.lists(st.floats(0.2, 0.5), min_size=5, max_size=5))
def test_wheel_hessian_matches_differences_of_the_exact_gradient(n_impacts, alphas):
    task = make_roll_task(n_impacts=n_impacts, rate=1.6)
    controls = np.array(alphas[:n_impacts])
    feasible(task.cost, controls)
    assert_hessian_checks(task, controls)


def test_at_zero_drag_the_integrated_hessian_is_the_closed_forms():
    closed = make_task("climb", n_impacts=4, energy_as_control=True)
    integrated = SymbolicSystem(DRAG_SPEC, controls=("theta", "E"),
                                **{**closed.system.params.to_dict(), "drag": 0.0})
    at_zero = replace(closed, system=integrated)
    controls = closed.initial_guess + 0.05
    expected = hessian(closed, linearize(closed, controls))
    actual = hessian(at_zero, linearize(at_zero, controls))
    np.testing.assert_allclose(actual, expected, atol=1e-8 * np.abs(expected).max())


def jax_twin_hessian(task, controls) -> np.ndarray:
    """``D^2 J`` by forward-over-forward ``jax.jacfwd`` of the task's cost through the JAX twin's
    step (``step_checked_jax``: the compiled integrator's steps, in JAX), in float64.
    ``jax.hessian`` (reverse over forward) does not apply: the twin's step loop is a
    ``lax.while_loop``, which JAX differentiates only forward."""
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    system = task.system
    N, m = task.n_impacts, system.control_dim
    step, P = system.checked_jax_step()
    inputs = system.impact_inputs_batch(np.arange(1, N + 1), np.zeros((N, m)))
    columns = np.array([system.input_names.index(c) for c in system.controls])

    def cost(z):
        x, tau, total = jnp.asarray(task.x0, dtype=jnp.float64), float(task.tau0), 0.0
        for k in range(N):
            u = jnp.asarray(inputs[k]).at[columns].set(z[k * m:(k + 1) * m])
            _, T, _, x = step(x, u, jnp.asarray(P))
            tau = tau + T
            error = x - task.targets[k]
            total = total + 0.5 * error @ (task.weights[k] @ error) \
                + 0.5 * task.time_weights[k] * (tau - task.time_targets[k]) ** 2
        return total

    z = jnp.asarray(np.ravel(controls), dtype=jnp.float64)
    return np.asarray(jax.jit(jax.jacfwd(jax.jacfwd(cost)))(z))


@pytest.mark.slow  # JAX compiles the twin's integrator under two forward passes: 12 s
def test_the_hessian_is_forward_over_forward_jax_of_the_twin():
    pytest.importorskip("jax")
    task = make_task("climb", n_impacts=1, drag=0.1, time_weight=0.5, energy_as_control=True)
    controls = task.initial_guess + 0.05
    exact = hessian(task, linearize(task, controls))
    np.testing.assert_allclose(jax_twin_hessian(task, controls), exact,
                               atol=1e-7 * np.abs(exact).max())


def test_the_python_fallback_gives_numbas_numbers():
    task = make_roll_task(n_impacts=3)
    python = SymbolicSystem(task.system.spec)
    python._fast = python._kernels  # no numba: the second-order module's source run by Python
    controls = np.array([0.25, 0.35, 0.3])
    traj = task.rollout(controls)
    args = (np.arange(1, 4), np.vstack([task.x0, traj.x_plus[:-1]]),
            np.concatenate([[task.tau0], traj.taus[:-1]]), controls[:, None], traj.taus,
            traj.x_minus)
    np.testing.assert_allclose(python.flight_second_derivatives(*args),
                               task.system.flight_second_derivatives(*args), rtol=1e-13,
                               atol=1e-13)
    assert python._flow_hessian.__name__.endswith("_python")
    # The whole Hessian, the first-order parts from scipy's integration: to its tolerance.
    fallback = replace(task, system=python)
    np.testing.assert_allclose(hessian(fallback, linearize(fallback, controls)),
                               hessian(task, linearize(task, controls)), rtol=1e-9)


def test_the_second_order_module_is_made_only_when_a_second_order_method_asks():
    task = make_roll_task(n_impacts=3)
    system = SymbolicSystem(task.system.spec)
    task = replace(task, system=system)
    first = plan(task, "l-bfgs-b")  # its feedback law is the Gauss-Newton matrix's
    assert first.success and first.gains is not None
    assert system._flow_hessian is None
    second = plan(task, "newton")
    assert system._flow_hessian is not None
    assert second.success and second.cost == pytest.approx(first.cost, rel=1e-6)


@pytest.mark.parametrize("method", ["newton", "trust-exact"])
@pytest.mark.parametrize("case", ["drag-climb", "wheel"])
def test_second_order_methods_converge_on_integrated_flights(method, case):
    task = make_task("climb", drag=0.05) if case == "drag-climb" else make_roll_task(
        n_impacts=5, rate=1.6)
    result, reference = plan(task, method), plan(task, "gauss-newton")
    assert result.success, result.message
    assert result.cost == pytest.approx(reference.cost, rel=1e-6)
    np.testing.assert_allclose(result.x, reference.x, atol=1e-4)
    if method == "newton":
        assert result.iterations < reference.iterations
