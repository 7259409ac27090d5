"""JAX RL clients on ``parkour_gym.jax.make`` as they come (issue 37): rejax's PPO
(:mod:`agents.clients.rejax_ppo`) trains on the twin with nothing in between, in float32 and
with ``jax_enable_x64`` on. rejax is not a dependency (it needs gymnax, which pins
``gymnasium < 1.4``): without it the training test skips, naming why."""

from __future__ import annotations

import importlib.util

import gymnasium as gym
import numpy as np
import pytest

from agents.clients import rejax_ppo

ID = "ParkourBot-Climb-v1"


@pytest.mark.parametrize(("absent", "message"), [
    ("rejax", "rejax is not installed: "), ("gymnax", "gymnax is not installed (rejax needs it): ")])
def test_missing_names_what_is_absent_and_the_install(monkeypatch, absent, message):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: (
        None if name == absent else real("json") if name in rejax_ppo.MODULES else real(name, *a)))
    reason = rejax_ppo.missing()
    assert reason == message + rejax_ppo.INSTALL
    assert "\n" not in reason and "rejax==0.1.3 gymnax==1.0.1" in reason


@pytest.mark.parametrize(("steps", "seed", "message"), [
    (0, 0, "steps must be a whole number >= 1, got 0"),
    (2.5, 0, "steps must be a whole number >= 1, got 2.5"),
    (True, 0, "steps must be a whole number >= 1, got True"),
    (64, "0", "seed must be a whole number, got '0'"),
])
def test_bad_arguments_are_one_line_before_any_work(steps, seed, message):
    with pytest.raises(ValueError) as info:
        rejax_ppo.run("no-such-id", steps, seed)
    assert str(info.value) == message


@pytest.mark.slow  # 26-58 s each here, where rejax is installed
@pytest.mark.parametrize("x64", [False, True], ids=["float32", "float64"])
def test_rejax_ppo_trains_on_the_twin_with_no_glue(x64):
    reason = rejax_ppo.missing()
    if reason is not None:
        pytest.skip(reason)
    import jax

    with jax.enable_x64(x64):
        policy = rejax_ppo.run(ID, 4096, 0)  # one rejax iteration: 64 envs x 64 impacts
        env = gym.make(ID)
        obs, _ = env.reset(seed=0)
        actions = []
        for _ in range(3):
            action = policy(obs)
            assert action.dtype == np.float32 and action in env.action_space
            actions.append(action)
            obs, _, terminated, _, _ = env.step(action)
            if terminated:
                obs, _ = env.reset(seed=1)
        assert policy(obs).tolist() == policy(obs).tolist()  # deterministic


def test_gymnasiums_checks_pass_on_the_functional_twin():
    """Gymnasium's own client of a FuncEnv: ``check_env`` on ``JaxToNumpy(FunctionalJaxEnv)``,
    whose array conversion imports ``array_api_compat`` (in the ``jax`` extra)."""
    pytest.importorskip("array_api_compat", reason="pip install -e '.[jax]' brings it")
    import jax
    from gymnasium.envs.functional_jax_env import FunctionalJaxEnv
    from gymnasium.utils.env_checker import check_env
    from gymnasium.wrappers import JaxToNumpy

    import parkour_gym.jax as pj

    with jax.enable_x64(True):
        fenv, _ = pj.func_env(ID)
        env = JaxToNumpy(FunctionalJaxEnv(fenv))
        check_env(env, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        assert isinstance(obs, np.ndarray) and obs in env.observation_space
