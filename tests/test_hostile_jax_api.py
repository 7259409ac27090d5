"""The hostile review of cfe2ad4 (issue 34), the JAX API and memory cases: the JAX twin checks its
inputs where the Gymnasium env does (X2, X4, X5), and SB3 training estimates its memory before
it allocates (M1, M2)."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

import parkour_gym  # noqa: E402,F401  (registers the ids)
import parkour_gym.jax as pj  # noqa: E402


def _one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert text and "\n" not in text, text
    return text


# -- X2: an id that is no parkour-gym env ------------------------------------------------------


def test_x2_a_foreign_id_is_refused_with_the_documented_one_line_value_error():
    with pytest.raises(ValueError) as info:
        pj.make("CartPole-v1")
    assert _one_line(info) == ("CartPole-v1: CartPoleEnv is not a parkour-gym ImpactEnv, so it "
                               "has no JAX twin")


# -- X4: an infinite action is a failure in jit, as NaN is --------------------------------------


@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v1", "ParkourBot-Climb-v2"])
def test_x4_an_infinite_action_fails_the_impact_as_nan_does(env_id):
    env, params = pj.func_env(env_id)
    key = jax.random.PRNGKey(0)
    _, state = env.reset(key, params)
    step = jax.jit(env.step)
    code = env.failure_reasons.index("non_finite_input") + 1
    penalty = -float(params.reward_scale) * float(params.penalty) * env.N
    for value in (np.nan, np.inf, -np.inf):
        _, _, reward, done, info = step(key, state, jnp.array([value]), params)
        assert (int(info["failure"]), bool(done)) == (code, True), value
        assert float(reward) == pytest.approx(penalty, rel=1e-6), value
    # the Gymnasium twin refuses the same action before flying
    gym_env = gym.make(env_id).unwrapped
    gym_env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        gym_env.step(np.array([np.inf], np.float32))


# -- X5: the params are checked where they are concrete ---------------------------------------


def test_x5_bad_params_are_refused_by_reset_step_and_check_params():
    env, params = pj.func_env("ParkourBot-Climb-v1")
    key = jax.random.PRNGKey(0)
    _, state = env.reset(key, params)
    action = jnp.zeros(1)
    cases = {
        "params.penalty must be a finite number >= 0, got -5.0": params._replace(penalty=-5.0),
        "params.x0 must be finite, got [nan, 0.0, 1.0, 1.0]: entry [0] is nan":
            params._replace(x0=jnp.array([np.nan, 0.0, 1.0, 1.0])),
        "params.reward_scale must be > 0, got 0.0": params._replace(reward_scale=jnp.asarray(0.0)),
        "params.impact_noise must be a finite number >= 0, got -0.5":
            params._replace(impact_noise=jnp.asarray(-0.5)),
        "params.model: parkourbot parameter 'm' must be > 0, got -1.0":
            params._replace(model=params.model.at[0].set(-1.0)),
    }
    for message, bad in cases.items():
        for call in (lambda p: env.check_params(p), lambda p: env.reset(key, p),
                     lambda p: env.step(key, state, action, p)):
            with pytest.raises(ValueError) as info:
                call(bad)
            assert _one_line(info) == message
    # the defaults, and params varied within range, pass
    env.check_params(params._replace(impact_noise=jnp.asarray(0.02), penalty=jnp.asarray(0.0)))
    obs, _ = env.reset(key, params._replace(x0=jnp.array([-1.0, -0.5, 1.0, 1.5])))
    assert np.isfinite(np.asarray(obs)).all()


# -- M1, M2: SB3 training's memory is estimated before anything is allocated --------------------


def _refused_train(tmp_path, capsys, monkeypatch, *args) -> str:
    """``parkour-train --task bounce --timesteps 64 ARGS --out OUT`` in this process: exit 2 with
    one ``parkour-train: error:`` line, no ``OUT`` left and no SB3 model or vector env built (the
    refusal comes before anything is allocated); returns the line."""
    from stable_baselines3.common import buffers, policies, vec_env

    from agents.training import train_cli

    def built(*args, **kwargs):
        raise AssertionError("a buffer, network or vector env was built before the memory check")

    monkeypatch.setattr(buffers.RolloutBuffer, "reset", built)
    monkeypatch.setattr(policies.ActorCriticPolicy, "_build", built)
    monkeypatch.setattr(vec_env.DummyVecEnv, "__init__", built)
    out = tmp_path / "run"
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        train_cli.main(["--task", "bounce", "--timesteps", "64", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2
    assert err.startswith("parkour-train: error: ") and err.count("\n") == 1, err
    assert not out.exists()
    return err


def test_m1_a_rollout_buffer_larger_than_the_memory_is_refused_before_it_is_allocated(
        tmp_path, capsys, monkeypatch):
    # The largest rollout the ranges allow (2**20 steps x 1024 envs x (9 observation + 1 action
    # + 6 scalars) x 4 bytes = 64 GiB, the review's command) on the review's 8 GB (its ulimit).
    import planners

    monkeypatch.setattr(planners, "available_memory", lambda: 8 * 10**9)
    err = _refused_train(tmp_path, capsys, monkeypatch, "--n-envs", "1024", "--hyperparams",
                         "n_steps=1048576", "batch_size=64")
    assert re.fullmatch(r"parkour-train: error: PPO needs about 64 GiB \(the rollout buffer "
                        r"64 GiB, the network [0-9.e+-]+ GiB, a minibatch's activations "
                        r"[0-9.e+-]+ GiB\), more than the 7\.45 GiB of memory available; use a "
                        r"smaller n_steps x n_envs, buffer_size, net_arch or batch_size\n", err), err


def test_m1_the_jax_backend_counts_every_seed_before_the_first_progress_line(
        tmp_path, capsys, monkeypatch):
    # 64 seeds of 2**16 steps x 256 envs (1 GiB of rollout each) beside the SB3 model: 65 GiB
    import planners

    monkeypatch.setattr(planners, "available_memory", lambda: 8 * 10**9)
    err = _refused_train(tmp_path, capsys, monkeypatch, "--backend", "jax", "--seeds", "0-63",
                         "--n-envs", "256", "--hyperparams", "n_steps=65536", "batch_size=64")
    assert "PPO (65 copies) needs about 65" in err and "7.45 GiB of memory available" in err, err


def test_m2_a_network_larger_than_the_memory_is_refused_before_it_is_built(tmp_path, capsys,
                                                                          monkeypatch):
    # two 1e6 x 1e6 layers per network, policy and value: 2e12 parameters x 16 bytes = 29.8e3 GiB
    err = _refused_train(tmp_path, capsys, monkeypatch, "--n-envs", "1", "--hyperparams",
                         "policy_kwargs=dict(net_arch=[1000000, 1000000])", "n_steps=64",
                         "batch_size=64")
    assert re.search(r"PPO needs about 2.98e\+04 GiB \(the rollout buffer [0-9.e+-]+ GiB, the "
                     r"network 2.98e\+04 GiB, ", err), err


def test_m_the_estimate_counts_what_sb3_allocates():
    from gymnasium import spaces

    from agents.common.models import memory_estimate

    obs, act = spaces.Box(-1, 1, (9,), np.float32), spaces.Box(-1, 1, (1,), np.float32)
    # the review's M1: SB3 asked for (1048576, 1024, 9) float32 observations alone (36 GiB)
    parts = memory_estimate("ppo", {"n_steps": 2**20}, obs, act, 1024)
    assert parts["buffer"] == 2**20 * 1024 * (9 + 1 + 6) * 4
    # the review's M2: 40000 x 40000 float32 weights are the 6.4e9 bytes torch asked for
    parts = memory_estimate("ppo", {"policy_kwargs": {"net_arch": [40000, 40000]}}, obs, act, 1)
    mlp = (9 + 1) * 40000 + (40000 + 1) * 40000
    assert parts["network"] == 16 * (mlp + (40000 + 1) * 1 + 1 + mlp + (40000 + 1) * 1)
    # SAC: buffer_size transitions of 2 observations, an action, 3 scalars; 2 critics + targets
    parts = memory_estimate("sac", {"buffer_size": 10**6, "policy_kwargs": {"net_arch": [8]}},
                            obs, act, 4)
    assert parts["buffer"] == 10**6 * (2 * 9 + 1 + 3) * 4
    critic = (10 + 1) * 8 + (8 + 1) * 1
    assert parts["network"] == 16 * ((9 + 1) * 8 + (8 + 1) * 2 + 2 * critic) + 4 * 2 * critic
