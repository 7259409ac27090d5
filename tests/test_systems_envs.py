"""The environment contract on every registered system: checkers, determinism, vector = singles.

The ParkourBot's environments have their own, more detailed tests (``test_env.py``,
``test_vector_env.py``); these run the same contract over every id the registry holds, so a new
system's environment is held to it without a line of test code.
"""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
import shipped
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from parkour_gym.tasks import task_entry

IDS = list(shipped.ENV_IDS)


def noise_kwargs(env_id: str) -> dict:
    """Start and impact noise in the keyword the system's convention names."""
    keyword = task_entry(shipped.ENV_IDS[env_id]).convention.noise_keyword
    return {"start_noise": 0.01, keyword: 0.02}


def episode(env, actions, seed):
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, info)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, info))
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_both_checkers_pass(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the infinite observation bounds are by design
        check_env(gym.make(env_id, **noise_kwargs(env_id)).unwrapped, skip_render_check=True)
        sb3_check_env(gym.make(env_id), warn=False)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode_and_pickle_round_trip(env_id):
    env = gym.make(env_id, **noise_kwargs(env_id))
    actions = [env.action_space.sample() for _ in range(10)]
    first, second = episode(env, actions, 3), episode(env, actions, 3)
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    third = episode(clone, actions, 3)
    for a, b, c in zip(first, second, third, strict=True):
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[0], c[0])
        assert a[1] == b[1] == c[1] and a[2] == b[2] == c[2]
        assert a[3]["failure"] == b[3]["failure"] == c[3]["failure"]
        assert np.array_equal(a[3]["inputs"], c[3]["inputs"], equal_nan=True)


@pytest.mark.parametrize("env_id", IDS)
def test_return_is_minus_the_planners_cost(env_id):
    """Replaying the planned controls in the env: each action lies in the action space (for a
    -v2 id: the optimum maps into [-1, 1]), the return is -J times the id's reward scale."""
    from planners import plan

    env = gym.make(env_id)
    base = env.unwrapped
    task = base.task
    result = plan(task)
    obs, _ = env.reset(seed=0)
    total, x = 0.0, task.x0
    for k, controls in enumerate(result.x, start=1):
        u = task.system.impact_inputs(k, controls)
        action = base.action_from_inputs([u[i] for i in base.layout.inputs], x)
        assert env.action_space.contains(action.astype(np.float32)) or np.allclose(
            np.clip(action, env.action_space.low, env.action_space.high), action, atol=1e-6)
        obs, reward, terminated, _, info = env.step(action)
        assert info["failure"] == 0
        total += reward
        x = info["state"]
    assert terminated
    assert total == pytest.approx(-base.reward_scale * result.cost, abs=1e-9)


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_equals_the_single_envs_step_by_step(env_id):
    n = 5
    kwargs = noise_kwargs(env_id)
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs) for _ in range(n)]
    rng = np.random.default_rng(0)
    space = singles[0].action_space
    obs, info = venv.reset(seed=11)
    for i, env in enumerate(singles):
        o, inf = env.reset(seed=11 + i)
        assert np.array_equal(obs[i], o)
    done = np.zeros(n, dtype=bool)
    for _ in range(15):
        actions = rng.uniform(space.low, space.high, size=(n, *space.shape)).astype(np.float32)
        obs, reward, terminated, truncated, info = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                o, inf = env.reset()
                r, te = 0.0, False
            else:
                o, r, te, _, inf = env.step(actions[i])
            assert np.array_equal(obs[i], o), (i, obs[i], o)
            assert reward[i] == r and terminated[i] == te
            assert info["failure"][i] == inf["failure"]
            for key in ("state", "pre_impact_state", "inputs", "impact_time", "stage_cost"):
                assert np.array_equal(info[key][i], inf[key], equal_nan=True), (key, i)
        done = terminated
        assert not truncated.any()


@pytest.mark.parametrize("env_id", IDS)
@settings(max_examples=25)
@given(data=st.data())
def test_fuzzed_actions_never_give_nan_or_raise(env_id, data):
    env = gym.make(env_id)
    shape = env.action_space.shape
    env.reset(seed=data.draw(st.integers(0, 1000)))
    for _ in range(8):
        action = np.array(data.draw(st.lists(st.floats(-1e6, 1e6), min_size=shape[0],
                                             max_size=shape[0])))
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.isfinite(obs).all() and np.isfinite(reward)
        assert 0 <= info["failure"] <= len(env.unwrapped.task.system.failure_reasons)
        if terminated:
            break


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_array_frame(env_id):
    pytest.importorskip("matplotlib")
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()
    env.close()
