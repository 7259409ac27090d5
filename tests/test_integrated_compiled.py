"""The compiled integrator of integrated flights (parkour_gym.codegen.integrator) against scipy.

The drag ParkourBot's compiled kernels (DOP853 with event location, generated in numba) give the
same flights, failure codes, pre- and post-impact states, ``Phi`` and impact-time derivatives as
the fallback (scipy's ``solve_ivp``, DOP853, the same tolerances, events on the guard) to about
1e-9, for flights from 1e-6 s to tens of seconds; the planner's gradient and the vector
environment run compiled.
"""

from __future__ import annotations

import math
import os
import pickle
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import parkour_gym  # noqa: F401  (registers the ids)
from parkour_gym.codegen import NO_NUMBA_VARIABLE, integrator
from parkour_gym.errors import ImpactError
from parkour_gym.symbolic import INTEGRATION_ATOL, INTEGRATION_RTOL, SymbolicSystem
from parkour_gym.systems.parkourbot import DRAG_SPEC
from parkour_gym.tasks import make_task
from planners.objective import Objective

pytestmark = pytest.mark.skipif(
    bool(os.environ.get(NO_NUMBA_VARIABLE)) or __import__("importlib").util.find_spec("numba") is None,
    reason="the compiled kernels need numba")

DRAG = 0.05


def scipy_twin(system: SymbolicSystem) -> SymbolicSystem:
    """The same system on the fallback: the numpy kernels and scipy's ``solve_ivp``."""
    twin = pickle.loads(pickle.dumps(system))
    twin._fast = twin._kernels
    return twin


@pytest.fixture(scope="module")
def pair():
    system = SymbolicSystem(DRAG_SPEC, controls=("theta", "E"), drag=DRAG)
    assert system.compiled_kernel("flight") is not None, "the integrated flight is not compiled"
    return system, scipy_twin(system)


@pytest.fixture(scope="module")
def deep_pair():
    """The pair with a floor no flight of 10**0.5 s reaches (falling at up to 3 m/s, g = 1)."""
    system = SymbolicSystem(DRAG_SPEC, controls=("theta", "E"), drag=DRAG, floor=-1e6)
    return system, scipy_twin(system)


def test_tolerances_are_the_fallbacks():
    assert (integrator._RTOL, integrator._ATOL) == (INTEGRATION_RTOL, INTEGRATION_ATOL)


def test_every_job_is_compiled(pair):
    system, twin = pair
    for name in ("flight", "step_batch", "flight_jacobian", "impact_jacobian", "linearize",
                 "gradient", "vector_step"):
        assert system.compiled_kernel(name) is not None, name
    assert twin.compiled_kernel("flight") is None
    assert system.second_order  # from a module of its own, made on demand
    assert system.compiled_kernel("flight_hessian") is None


def random_rows(rng, B):
    """Take-off states and inputs ``(theta, E)`` that reach every failure code and many
    feasible flights (the walls at +-1.21, the foot 0.3 long)."""
    X = np.column_stack([rng.uniform(-1.1, 1.1, B), rng.uniform(-2, 2, B),
                         rng.uniform(-3, 3, B), rng.uniform(-3, 3, B)])
    U = np.column_stack([rng.uniform(0, math.pi, B), rng.uniform(-0.6, 0.6, B)])
    X[::17, 2] = 0.0          # no_horizontal_velocity
    X[5::19, 2] = 1e-3        # flight_too_long: drifts 1e-3 m/s toward the wall
    X[7::23, 1] = -9.5        # below_floor for many
    X[3::29, 0] = np.nan      # non_finite_input
    return X, U


def test_step_batch_equals_scipy_with_every_failure_code(pair):
    system, twin = pair
    X, U = random_rows(np.random.default_rng(0), 400)
    T, x_minus, x_plus, code = system.step_batch(X, U)
    T_ref, x_minus_ref, x_plus_ref, code_ref = twin.step_batch(X, U)
    np.testing.assert_array_equal(code, code_ref)
    reasons = {system.failure_reasons[c - 1] for c in code if c}
    assert reasons == set(system.failure_reasons), set(system.failure_reasons) - reasons
    assert (code == 0).sum() > 50
    np.testing.assert_allclose(T, T_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(x_minus, x_minus_ref, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(x_plus, x_plus_ref, rtol=1e-9, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(q1=st.floats(-1.1, 1.1), q2=st.floats(-3, 3), v1=st.floats(-4, 4), v2=st.floats(-4, 4),
       theta=st.floats(0.0, math.pi), E=st.floats(-0.5, 0.5))
def test_step_equals_scipy(pair, q1, q2, v1, v2, theta, E):
    system, twin = pair
    x, u = [q1, q2, v1, v2], [theta, E]

    def outcome(s):
        try:
            return s.step(1, x, u)
        except ImpactError as err:
            return err.reason

    got, want = outcome(system), outcome(twin)
    if isinstance(want, str):
        assert got == want
        return
    assert not isinstance(got, str), got
    assert got[0] == pytest.approx(want[0], rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(got[2], want[2], rtol=1e-9, atol=1e-10)


def crossing(system, twin, x, theta):
    """The flight of both systems from ``x``: the same impact time and state, on the guard."""
    T, x_minus, _ = system.step(1, x, [theta, 0.0])
    T_ref, x_minus_ref, _ = twin.step(1, x, [theta, 0.0])
    assert T == pytest.approx(T_ref, rel=1e-9, abs=1e-15)
    np.testing.assert_allclose(x_minus, x_minus_ref, rtol=1e-9, atol=1e-12)
    # on the guard to rounding: the foot at the wall
    gap = x_minus[0] + system.params.l * math.cos(theta) - system.params.d
    assert gap == pytest.approx(0.0, abs=1e-14)
    return T


@pytest.mark.parametrize("duration", [1e-6, 1e-5, 1e-4, 1e-2, 1.0])
def test_the_event_is_found_for_short_flights(pair, duration):
    """A flight toward the right wall whose foot is ``v1 duration`` short of it."""
    system, twin = pair
    theta = math.pi / 4
    x = [system.params.d - system.params.l * math.cos(theta) - duration, 0.0, 1.0, 0.0]
    assert crossing(system, twin, x, theta) == pytest.approx(duration, rel=0.1)


@settings(max_examples=40, deadline=None)
@given(exponent=st.floats(-6.0, 0.5), v1=st.floats(0.2, 3.0), v2=st.floats(-3.0, 3.0),
       theta=st.floats(0.05, math.pi / 2 - 0.05), right=st.booleans())
def test_the_event_is_found_for_any_duration(deep_pair, exponent, v1, v2, theta, right):
    """The foot ``v1 10^exponent`` short of the wall ahead (right or left, mirrored): the
    crossing of both systems agrees, near that duration while drag has not acted yet (through
    a deep floor: the shallow one ends a 3 s flight falling at 2 m/s before the wall)."""
    system, twin = deep_pair
    gap = v1 * 10.0**exponent
    side = 1.0 if right else -1.0
    x = [side * (system.params.d - system.params.l * math.cos(theta) - gap), 0.0, side * v1, v2]
    theta = theta if right else math.pi - theta
    T, x_minus = system.flight(1, x, 0.0, [theta, 0.0])  # the flight alone (no impact checks)
    T_ref, x_minus_ref = twin.flight(1, x, 0.0, [theta, 0.0])
    assert T == pytest.approx(T_ref, rel=1e-9, abs=1e-15)
    np.testing.assert_allclose(x_minus, x_minus_ref, rtol=1e-9, atol=1e-12)
    if exponent < -2:
        assert T == pytest.approx(10.0**exponent, rel=1e-2)


def test_the_event_is_found_for_long_flights():
    """Drifting 0.05 m/s toward a wall 0.3 away, through a deep floor: about 9.7 s (drag slows
    the drift as the body falls; 0.4 away it never arrives within the 20 s)."""
    system = SymbolicSystem(DRAG_SPEC, controls=("theta", "E"), drag=DRAG, floor=-1e6)
    theta = math.pi / 4
    x = [system.params.d - system.params.l * math.cos(theta) - 0.3, 0.0, 0.05, 0.0]
    assert 9.0 < crossing(system, scipy_twin(system), x, theta) < 10.0


def test_no_crossing_within_max_flight_time(pair):
    system, twin = pair
    x, u = [0.0, 0.0, 1e-3, 0.0], [math.pi / 4, 0.0]
    for s in (system, twin):
        with pytest.raises(ImpactError) as err:
            s.step(1, x, u)
        assert err.value.reason == "flight_too_long"  # the drag ParkourBot's no_impact_reason


def test_a_non_finite_flow_ends_the_integration(pair):
    """A flow that overflows fails as the fallback fails (``no_impact``), and a NaN Jacobian
    gives a NaN row; neither hangs (a NaN step size is rejected to the end)."""
    system, twin = pair
    x, u = [0.0, 0.0, 1e200, 1e200], [0.7, 0.0]
    for s in (system, twin):
        with pytest.raises(ImpactError) as err, np.errstate(all="ignore"):
            s.step(1, x, u)
        assert err.value.reason == "flight_too_long"
    d_tau_d_state = system.compiled_kernel("flight_jacobian")(
        np.zeros((1, 4)), np.zeros((1, 2)), np.ones(1), system._P)[0]
    assert np.isnan(d_tau_d_state).all()


def test_flight_derivatives_equal_scipy(pair):
    system, twin = pair
    X, U = random_rows(np.random.default_rng(1), 200)
    T, x_minus, _, code = system.step_batch(X, U)
    ok = code == 0
    args = (np.ones(ok.sum(), dtype=int), X[ok], np.zeros(ok.sum()), U[ok], T[ok], x_minus[ok])
    got, want = system.flight_derivatives_batch(*args), twin.flight_derivatives_batch(*args)
    for name in ("d_tau_d_state", "d_tau_d_control", "phi", "f_start", "f_end"):
        a, b = getattr(got, name), getattr(want, name)
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-9 * max(1.0, np.abs(b).max()),
                                   err_msg=name)


@pytest.mark.parametrize("name", ["bounce", "climb"])
def test_gradient_equals_scipy(name):
    task = make_task(name, drag=DRAG, energy_as_control=True)
    twin = replace(task, system=scipy_twin(task.system))
    z = task.initial_guess.ravel()
    got = Objective(task).gradient(z)
    want = Objective(twin).gradient(z)
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-9 * np.abs(want).max())


def test_vector_env_steps_compiled_and_equals_the_single_env():
    vec = gym.make_vec("ParkourBot-Bounce-v1", num_envs=4, vectorization_mode="vector_entry_point",
                       drag=DRAG)
    assert vec.unwrapped._fused is not None, "the vector env does not step the compiled kernel"
    singles = [gym.make("ParkourBot-Bounce-v1", drag=DRAG) for _ in range(4)]
    vec.reset(seed=5)
    for i, env in enumerate(singles):
        env.reset(seed=5 + i)
    # angles below the horizontal toward the wall ahead (v1's action); 1.5 rad fails soon
    angles = np.array([[0.6, 0.7, 0.8, 1.5], [0.7, 0.6, 0.9, 1.5], [0.6, 0.8, 0.7, 1.5]])
    done = np.zeros(4, dtype=bool)
    for k in range(3):
        obs, reward, terminated, _, info = vec.step(angles[k][:, None])
        for i, env in enumerate(singles):
            if done[i]:
                continue
            o, r, t, _, inf = env.step(np.array([angles[k, i]]))
            done[i] = t
            np.testing.assert_allclose(obs[i], o, rtol=1e-9, atol=1e-9)
            assert reward[i] == pytest.approx(r, rel=1e-9, abs=1e-12)
            assert info["failure"][i] == inf["failure"] and terminated[i] == t
