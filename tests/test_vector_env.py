"""The native vectorized ParkourBot: equal, step by step, to the single environment."""

from __future__ import annotations

import importlib.util
import math
import os

import gymnasium as gym
import numpy as np
import pytest
import shipped
from gymnasium.vector import AutoresetMode
from hypothesis import given
from hypothesis import strategies as st

from parkour_gym import errors
from parkour_gym.codegen import NO_NUMBA_VARIABLE
from parkour_gym.envs.impact import ImpactVectorEnv, _NormalStreams
from parkour_gym.envs.parkour import ParkourBotVectorEnv
from parkour_gym.systems.parkourbot import SPEC
from parkour_gym.tasks import task_entry

#: The ParkourBot's paper-convention ids (-v0); the -v1 ids are the same classes with other
#: defaults (every id's vector env is checked in test_systems_envs.py and test_info_schema.py).
IDS = [env_id for env_id, task in shipped.ENV_IDS.items()
       if task_entry(task).spec is SPEC and env_id.endswith("-v0")]
INFO_KEYS = ("state", "impact", "impact_time", "flight_time", "wall", "pre_impact_state", "angle",
             "energy", "inputs", "stage_cost", "failure")


def make_vec(env_id, n, **kwargs):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def assert_equal_to_singles(env_id, kwargs, actions, seed, options=None, fused=True):
    """Step the vector env and ``n`` single envs (sub-env ``i`` seeded ``seed + i``) together.

    The singles follow the vector env's NEXT_STEP autoreset: the step after an episode ends
    is a ``reset()`` (no seed, no options) whose action is ignored. ``fused``: the compiled
    one-pass step (the default where the system has it), else the numpy path.
    """
    n = actions.shape[1]
    venv = make_vec(env_id, n, **kwargs)
    numba = importlib.util.find_spec("numba") is not None and not os.environ.get(NO_NUMBA_VARIABLE)
    assert (venv._fused is not None) == numba
    if not fused:
        venv._fused = None
    singles = [gym.make(env_id, **kwargs) for _ in range(n)]
    obs, info = venv.reset(seed=seed, options=options)
    firsts = [env.reset(seed=seed + i, options=options) for i, env in enumerate(singles)]
    compare(obs, np.zeros(n), np.zeros(n, bool), info, [(o, 0.0, False, False, i) for o, i in firsts])
    done = np.zeros(n, dtype=bool)
    for step_actions in actions:
        obs, reward, terminated, truncated, info = venv.step(step_actions)
        expected = []
        for i, env in enumerate(singles):
            if done[i]:
                o, inf = env.reset()
                expected.append((o, 0.0, False, False, inf))
            else:
                expected.append(env.step(step_actions[i]))
        compare(obs, reward, terminated, info, expected)
        assert not truncated.any()
        done = terminated
    return venv


def compare(obs, reward, terminated, info, expected):
    for i, (o, r, te, _, inf) in enumerate(expected):
        assert np.array_equal(obs[i], o), (i, obs[i], o)
        assert reward[i] == r and terminated[i] == te
        for key in INFO_KEYS:
            assert np.array_equal(info[key][i], inf[key], equal_nan=True), (key, i)


def test_make_vec_gives_the_native_vector_env():
    venv = make_vec("ParkourBot-Climb-v0", 3, action_mode="toward_wall")
    assert isinstance(venv, ParkourBotVectorEnv) and isinstance(venv, ImpactVectorEnv)
    assert isinstance(venv, gym.vector.VectorEnv)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert venv.task.name == "climb" and venv.action_mode == "toward_wall"
    assert venv.action_space.shape == (3, 1) and venv.observation_space.shape == (3, 9)
    assert venv.single_action_space == gym.make("ParkourBot-Climb-v0",
                                                action_mode="toward_wall").action_space
    obs, info = venv.reset(seed=0)
    assert obs in venv.observation_space and info["state"].dtype == np.float64
    assert set(info) == set(INFO_KEYS) and info["inputs"].shape == (3, 2)
    assert np.isnan(info["inputs"]).all()
    info = venv.step(np.full((3, 1), 0.7))[4]
    assert info["inputs"][:, 0].tolist() == [0.7] * 3 == info["angle"].tolist()
    assert info["inputs"][:, 1].tolist() == [pytest.approx(0.15)] * 3


@pytest.mark.parametrize("kwargs", [
    {},
    {"action_mode": "toward_wall", "start_noise": 0.02, "energy_noise": 0.03},
    {"energy_action": True, "energy_noise": 0.02},
    {"Q": [1.0, 2.0, 0.5, 0.0], "time_weight": 0.3},  # other weights, an impact-time term
])
@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_equals_single_envs_through_failures_and_autoresets(env_id, kwargs):
    rng = np.random.default_rng(7)
    venv = make_vec(env_id, 1, **kwargs)
    low, high = venv.single_action_space.low, venv.single_action_space.high
    n = 6
    actions = rng.uniform(low, high, size=(20, n, len(low)))
    # Near-optimal angles on half the sub-environments, so that episodes also run to the end.
    if kwargs.get("action_mode") == "toward_wall":
        actions[:, ::2, 0] = rng.uniform(0.6, 0.9, size=(20, n // 2))
    else:
        actions[:, ::2, 0] = np.where(np.arange(20)[:, None] % 2 == 0, 0.7, 2.45)
    assert_equal_to_singles(env_id, kwargs, actions, seed=3)


@pytest.mark.parametrize("kwargs", [{"action_mode": "toward_wall", "start_noise": 0.02,
                                     "energy_noise": 0.03}, {"energy_action": True}])
def test_the_numpy_vector_step_equals_the_single_envs_too(kwargs):
    rng = np.random.default_rng(11)
    venv = make_vec("ParkourBot-Bounce-v0", 1, **kwargs)
    low, high = venv.single_action_space.low, venv.single_action_space.high
    actions = rng.uniform(low, high, size=(16, 4, len(low)))
    actions[:, ::2, 0] = 0.7 if "action_mode" in kwargs else np.where(
        np.arange(16)[:, None] % 2 == 0, 0.7, 2.45)
    assert_equal_to_singles("ParkourBot-Bounce-v0", kwargs, actions, seed=5, fused=False)


@given(seed=st.integers(0, 2**20), data=st.data())
def test_fuzz_vector_equals_single(seed, data):
    env_id = data.draw(st.sampled_from(IDS))
    n = data.draw(st.integers(1, 4))
    steps = data.draw(st.integers(1, 14))
    kwargs = {"action_mode": "toward_wall", "energy_noise": data.draw(st.sampled_from([0.0, 0.05])),
              "start_noise": data.draw(st.sampled_from([0.0, 0.02]))}
    actions = np.array(data.draw(st.lists(st.lists(st.floats(-0.5, 2.0), min_size=n, max_size=n),
                                          min_size=steps, max_size=steps)))[:, :, None]
    assert_equal_to_singles(env_id, kwargs, actions, seed=seed)


def test_reset_options_apply_to_every_sub_env_until_its_autoreset():
    actions = np.full((3, 2, 1), 0.7)
    venv = assert_equal_to_singles("ParkourBot-Bounce-v0", {"n_impacts": 1, "action_mode":
                                   "toward_wall"}, actions, seed=0,
                                   options={"x0": [-1.0, -0.4, 1.0, 1.0], "start_noise": 0.1})
    assert venv.reset(options={"x0": [-1.0, 0.0, 1.0, 1.0]})[1]["state"][:, 1].tolist() == [0, 0]


def test_seed_list_seeds_each_sub_env():
    kwargs = {"start_noise": 0.1}
    venv = make_vec("ParkourBot-Bounce-v0", 2, **kwargs)
    states = venv.reset(seed=[5, 9])[1]["state"]
    for i, s in enumerate((5, 9)):
        single = gym.make("ParkourBot-Bounce-v0", **kwargs)
        assert np.array_equal(states[i], single.reset(seed=s)[1]["state"])
    with pytest.raises(ValueError, match="one seed per sub-environment"):
        venv.reset(seed=[1, 2, 3])


def test_same_seed_same_actions_identical_and_no_draws_without_noise():
    actions = np.full((8, 4, 1), 0.7)
    runs = []
    for _ in range(2):
        venv = make_vec("ParkourBot-Climb-v0", 4, action_mode="toward_wall", energy_noise=0.05)
        venv.reset(seed=1)
        runs.append([venv.step(a)[4]["state"] for a in actions])
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))
    quiet = make_vec("ParkourBot-Climb-v0", 4)
    quiet.reset(seed=1)
    quiet.step(np.full((4, 1), 0.7))
    assert (quiet._streams.cursor == quiet._streams.block).all()  # nothing drawn


def test_normal_streams_continue_each_generator_exactly():
    streams = _NormalStreams([1, 2, 3], block=5)
    rows = np.array([0, 2])
    drawn = np.hstack([streams.take(rows, 4), streams.take(rows, 1), streams.take(rows, 3)])
    for i, s in enumerate((1, 3)):  # 8 draws across the block boundary
        assert np.array_equal(drawn[i], np.random.default_rng(s).standard_normal(8))
    assert np.array_equal(streams.take(np.array([1]), 2)[0],
                          np.random.default_rng(2).standard_normal(2))


def test_every_failure_ends_its_sub_env_cleanly():
    from test_env import FAILURES  # the same table as the single env (tests/ is on sys.path)

    for reason, case in FAILURES.items():
        if case is None:  # refused at reset (test_env.REFUSED)
            continue
        kwargs, x0, angle = case
        venv = make_vec("ParkourBot-Bounce-v0", 2, penalty=2.0, **kwargs)
        obs0, _ = venv.reset(seed=0, options=None if x0 is None else {"x0": x0})
        obs, reward, terminated, truncated, info = venv.step(np.array([[angle], [angle]]))
        code = 1 + venv.failure_reasons.index(reason)
        assert info["failure"].tolist() == [code, code] and info["failure"].dtype == np.int64
        assert terminated.all() and reward.tolist() == [-12.0, -12.0]
        assert np.isfinite(obs).all() and np.array_equal(obs, obs0)
    assert set(FAILURES) == set(errors.FAILURE_REASONS)


def test_actions_are_checked_and_clipped():
    venv = make_vec("ParkourBot-Bounce-v0", 2, energy_action=True)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 2)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be finite.*entry \[1, 0\] is nan"):
        venv.step(np.array([[0.7, 0.0], [math.nan, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 2)))
    info = venv.step(np.array([[0.7, 9.0], [0.7, -9.0]]))[4]
    assert info["energy"].tolist() == [0.5, -0.5]


def test_info_arrays_are_read_only():
    venv = make_vec("ParkourBot-Bounce-v0", 2)
    venv.reset(seed=0)
    info = venv.step(np.full((2, 1), math.pi / 4))[4]
    with pytest.raises(ValueError, match="read-only"):
        info["state"][0, 0] = 5.0


def test_rendering_is_refused():
    with pytest.raises(ValueError, match="does not render"):
        make_vec("ParkourBot-Bounce-v0", 2, render_mode="rgb_array")
