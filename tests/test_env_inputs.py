"""Every input a user may hand the environments: a finite step or one clear ValueError.

Property-based (Hypothesis) over ``reset`` options and actions of every type (Python numbers,
numpy scalars and arrays of any dtype, lists, tuples, complex, booleans, text, wrong shapes,
NaN and infinities), on one id of each system, single and vectorized: either a one-line
``ValueError`` naming what is wrong, with the env unchanged, or a finite observation and
reward and an info of the fixed schema.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import parkour_gym  # noqa: F401 (registers the ids)

#: One id of each system.
IDS = ["ParkourBot-Bounce-v1", "Juggler-v1", "Hopper-Stones-v1"]

_ENVS: dict = {}


def env_of(env_id: str, vector: bool = False):
    """One env per id and kind, made once (the tests reset it before use)."""
    key = (env_id, vector)
    if key not in _ENVS:
        _ENVS[key] = (gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
                      if vector else gym.make(env_id).unwrapped)
    return _ENVS[key]


_REASONABLE = st.floats(-50.0, 50.0, allow_nan=False)
_EXTREME = st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e39])
_NUMBER = st.one_of(_REASONABLE, _EXTREME, st.integers(-5, 5))
_DTYPES = st.sampled_from([np.float16, np.float32, np.float64, np.int8, np.int32, np.int64,
                           np.uint8, np.complex128, np.bool_])


def _values(shape: tuple[int, ...]):
    """Actions of every type: mostly of ``shape``, some of other shapes and kinds."""
    size = math.prod(shape)
    numbers = st.lists(_NUMBER, min_size=size, max_size=size)
    return st.one_of(
        numbers.map(lambda v: np.array(v, dtype=float).reshape(shape)),
        st.tuples(numbers, _DTYPES).map(lambda p: _cast(p[0], p[1], shape)),
        numbers.map(list), numbers.map(tuple),
        _NUMBER, st.complex_numbers(max_magnitude=10), st.booleans(),
        st.sampled_from(["0.5", None, {"a": 1}, b"1", [[0.1, 0.2]], [], [0.1] * (size + 1)]),
        st.tuples(_REASONABLE, _DTYPES).map(lambda p: _cast([p[0]], p[1], ())),
    )


def _cast(values, dtype, shape):
    with np.errstate(all="ignore"):
        return np.array(np.array(values, dtype=float).astype(dtype)).reshape(shape)


def _options(n: int):
    noise = st.one_of(st.floats(0.0, 0.5), _EXTREME, st.just(-1.0), st.just("0.1"), st.just(1j))
    x0 = st.one_of(st.lists(st.one_of(_REASONABLE, _EXTREME, st.just(0.0)), min_size=n, max_size=n),
                   st.lists(_REASONABLE, min_size=n + 1, max_size=n + 1),
                   st.just("origin"), st.just([1j] * n))
    return st.one_of(
        st.none(), st.just({}),
        st.fixed_dictionaries({}, optional={"x0": x0, "start_noise": noise}),
        st.just({"x_0": [0.0] * n}), st.just([("x0", [0.0] * n)]))


def _one_line_error(err: ValueError) -> None:
    message = str(err)
    assert message and "\n" not in message


def _check_info(env, info, vector: bool) -> None:
    reference = env_of(env.spec.id if not vector else env.spec.id, vector)
    assert set(info) >= {"state", "impact", "failure", "stage_cost", "inputs"}
    failure = np.asarray(info["failure"])
    assert ((failure >= 0) & (failure <= len(reference.unwrapped.failure_reasons))).all()
    assert np.isfinite(info["state"]).all() and np.isfinite(info["stage_cost"]).all()


def _same_state(env):
    return (env._state, env._k, env._done, env._tau)


@pytest.mark.parametrize("env_id", IDS)
@given(data=st.data())
def test_single_env_reset_options_and_actions(env_id, data):
    env = env_of(env_id)
    n = env.task.system.state_dim
    env.reset(seed=0)
    options = data.draw(_options(n), label="options")
    before = _same_state(env)
    try:
        obs, info = env.reset(seed=1, options=options)
    except ValueError as err:
        _one_line_error(err)
        assert _same_state(env) == before  # refused before any state changed
        obs, info = env.reset(seed=1)
    assert np.isfinite(obs).all()
    _check_info(env, info, False)
    for _ in range(3):
        action = data.draw(_values(env.action_space.shape), label="action")
        before = _same_state(env)
        try:
            obs, reward, terminated, truncated, info = env.step(action)
        except ValueError as err:
            _one_line_error(err)
            assert _same_state(env) == before
            continue
        assert obs.dtype == np.float32 and np.isfinite(obs).all() and math.isfinite(reward)
        _check_info(env, info, False)
        if terminated or truncated:
            break


@pytest.mark.parametrize("env_id", IDS)
@given(data=st.data())
def test_vector_env_reset_options_and_actions(env_id, data):
    venv = env_of(env_id, vector=True)
    n = venv.unwrapped.task.system.state_dim
    venv.reset(seed=0)
    options = data.draw(_options(n), label="options")
    try:
        obs, info = venv.reset(seed=1, options=options)
    except ValueError as err:
        _one_line_error(err)
        obs, info = venv.reset(seed=1)
    assert np.isfinite(obs).all()
    for _ in range(3):
        actions = data.draw(_values(venv.action_space.shape), label="actions")
        x = venv.unwrapped._x.copy()
        try:
            obs, reward, terminated, truncated, info = venv.step(actions)
        except ValueError as err:
            _one_line_error(err)
            assert np.array_equal(venv.unwrapped._x, x)
            continue
        assert obs.dtype == np.float32 and np.isfinite(obs).all() and np.isfinite(reward).all()
        _check_info(venv, info, True)


def test_messages_name_what_is_wrong():
    env = env_of("ParkourBot-Bounce-v1")
    env.reset(seed=0)
    cases = [
        ({"x0": [-1, -0.5, 1e300, 1]}, "v1 = 1e+300"),
        ({"x0": [-1, -0.5, 0.0, 1]}, "no_horizontal_velocity"),
        ({"x0": [-1, -0.5, math.nan, 1]}, "entry [2] is nan"),
        ({"x0": [-1, -0.5, 1]}, "shape (4,)"),
        ({"x0": "origin"}, "real numbers"),
        ({"start_noise": -1.0}, "start_noise"),
        ({"energy_noise": 1e300}, "energy_noise = 1e+300 is too large"),
        ({"x_0": [0, 0, 1, 1]}, "unknown reset option(s) ['x_0']"),
    ]
    for options, expected in cases:
        with pytest.raises(ValueError, match=None) as err:
            env.reset(options=options)
        assert expected in str(err.value), (options, str(err.value))
    env.reset(seed=0)
    for action, expected in [(0.5 + 1j, "complex"), ("0.5", "str"), ([0.1, 0.2], "shape (1,)"),
                             (np.array([np.inf]), "entry [0] is inf"), (True, "boolean"),
                             (None, "real numbers")]:
        with pytest.raises(ValueError) as err:
            env.step(action)
        assert expected in str(err.value), (action, str(err.value))
    # Every accepted type of one number gives the same step.
    results = []
    for action in (0.5, 1, np.float32(0.5), np.array(0.5), [0.5], (0.5,), np.array([0.5], np.float16),
                   np.array([1], np.int64)):
        env.reset(seed=0)
        results.append(env.step(action)[1])
    assert results[0] == results[2] == results[3] == results[4] == results[5] == results[6]
    assert results[1] == results[7]


def test_the_x0_keyword_passes_the_reset_options_checks():
    with pytest.raises(ValueError, match=r"^x0 = .* exceeds float32's range"):
        gym.make("ParkourBot-Climb-v1", x0=[-1, -0.5, 1e300, 1])
    with pytest.raises(ValueError, match=r"^x0 must be 4 finite numbers"):
        gym.make("Juggler-v1", x0=[0, 1, float("nan"), 0])
    env = gym.make("ParkourBot-Climb-v1", x0=[-1, -0.5, 1.5, 1])
    assert env.reset(seed=0)[1]["state"].tolist() == [-1, -0.5, 1.5, 1]
