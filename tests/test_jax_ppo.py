"""The JAX PPO backend (agents/training/jax_ppo.py): seeds, the SB3 network it mirrors, the run folders."""

from __future__ import annotations

import json

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("optax")
pytest.importorskip("stable_baselines3")
jax.config.update("jax_enable_x64", True)

from agents.common import models, run_folder  # noqa: E402
from agents.training import jax_ppo  # noqa: E402
from agents.training.train import TrainConfig, resolve  # noqa: E402
from agents.training.train_cli import main as train_main  # noqa: E402


def test_seeds_are_ranges_or_lists():
    assert jax_ppo.parse_seeds(["0-3"]) == [0, 1, 2, 3]
    assert jax_ppo.parse_seeds(["2", "0", "1,5"]) == [0, 1, 2, 5]
    for bad, match in ((["3-1"], "empty"), (["x"], "not a seed"), (["0-99999"], "at most")):
        with pytest.raises(ValueError, match=match):
            jax_ppo.parse_seeds(bad)


@pytest.mark.parametrize("task", ["climb", "juggle"])
def test_the_jax_network_is_the_sb3_policy_it_is_saved_as(task):
    """Random JAX weights loaded into the SB3 MlpPolicy give the same mean action and value."""
    import torch

    resolved = resolve(TrainConfig(task=task, algo="ppo", timesteps=1000))
    model, eval_env = jax_ppo._sb3_model(resolved)
    settings = jax_ppo.settings_of(model, 1000, resolved["n_envs"], resolved["reward_scale"])
    obs_dim, act_dim = model.observation_space.shape[0], model.action_space.shape[0]
    params = jax_ppo.init_params(jax.random.PRNGKey(3), settings, obs_dim, act_dim)
    params["log_std"] = params["log_std"] + 0.3  # not the initial value
    state = {k: torch.as_tensor(np.array(v)) for k, v in jax_ppo.to_sb3_state_dict(params).items()}
    model.policy.load_state_dict(state, strict=True)
    obs = np.random.default_rng(0).standard_normal((50, obs_dim)).astype(np.float32)
    mean, value = jax_ppo._forward(params, jax.numpy.asarray(obs), settings.activation)
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.as_tensor(obs))
        sb3_mean = dist.distribution.mean.numpy()
        sb3_value = model.policy.predict_values(torch.as_tensor(obs)).numpy()[:, 0]
        sb3_std = dist.distribution.stddev.numpy()
    np.testing.assert_allclose(np.asarray(mean), sb3_mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(value), sb3_value, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.exp(np.asarray(params["log_std"])) * np.ones_like(sb3_mean),
                               sb3_std, rtol=1e-6)
    eval_env.close()


def test_the_initial_weights_are_orthogonal_with_sb3s_gains():
    """Drawn on the host (a QR batched over seeds deadlocks XLA's CPU pool): each layer's
    columns (or rows, when it widens) orthonormal times SB3's gain, the seeds' draws differ."""
    resolved = resolve(TrainConfig(task="climb", algo="ppo", timesteps=1000))
    model, eval_env = jax_ppo._sb3_model(resolved)
    settings = jax_ppo.settings_of(model, 1000, resolved["n_envs"], resolved["reward_scale"])
    obs_dim, act_dim = model.observation_space.shape[0], model.action_space.shape[0]
    eval_env.close()
    first, second = (jax_ppo.init_params(jax.random.PRNGKey(k), settings, obs_dim, act_dim)
                     for k in (0, 1))
    layers = [(lay, np.sqrt(2)) for lay in first["pi"] + first["vf"]]
    layers += [(first["action"], 0.01), (first["value"], 1.0)]
    for lay, gain in layers:
        w = np.asarray(lay["w"], np.float64)
        small = w.T @ w if w.shape[0] >= w.shape[1] else w @ w.T
        np.testing.assert_allclose(small, gain ** 2 * np.eye(len(small)), atol=1e-5 * gain ** 2)
        assert not np.any(np.asarray(lay["b"]))
    assert not np.allclose(first["pi"][0]["w"], second["pi"][0]["w"])


def test_unsupported_settings_are_refused_before_any_work(tmp_path):
    out = tmp_path / "runs"
    with pytest.raises(SystemExit) as err:
        train_main(["--backend", "jax", "--seeds", "0-1", "--timesteps", "512", "--out", str(out),
                    "--hyperparams", "target_kl=0.01"])
    assert err.value.code == 2 and not out.exists()
    with pytest.raises(SystemExit):
        train_main(["--backend", "jax", "--algo", "sac", "--out", str(out)])
    assert not out.exists()


def test_jax_seeds_write_sb3_run_folders_that_parkour_eval_reads(tmp_path):
    import os
    import subprocess
    import sys

    from parkour_gym.threads import JAX_DEVICES_VARIABLE

    out = tmp_path / "seeds"
    # In a process of its own, as a user runs it (a test worker's earlier work stays out of it);
    # three seeds on two CPU devices: the second device's padding seed is dropped.
    done = subprocess.run([sys.executable, "-m", "agents.training.train_cli", "--task", "bounce", "--backend",
                           "jax", "--seeds", "0", "1", "2", "--timesteps", "1024", "--out", str(out),
                           "--n-eval-episodes", "1"], capture_output=True, text=True, timeout=900,
                          env={**os.environ, JAX_DEVICES_VARIABLE: "2"})
    assert done.returncode == 0, done.stderr[-2000:]
    printed = done.stdout
    assert "device cpu x 2" in (out / "train.log").read_text()
    assert all(f"seed-{seed}" in printed for seed in (0, 1, 2)) and "seed-3" not in printed
    assert not (out / "seed-3").exists()
    assert (out / "train.log").read_text().count("env steps per seed") >= 1
    costs = []
    for seed in (0, 1, 2):
        folder = out / f"seed-{seed}"
        summary = json.loads((folder / run_folder.SUMMARY_FILE).read_text())
        assert summary["backend"] == "jax" and summary["seed"] == seed
        assert summary["env_steps"] == 1024 and summary["status"] == "complete"
        assert np.isfinite(summary["final_eval_cost"])
        curve = np.load(folder / jax_ppo.LEARNING_CURVE_FILE)["mean_training_return"]
        assert curve.shape == (2,)  # 1024 steps of 64 x 8 per update
        model, config, _ = models.load_run(folder)  # no unpickling
        assert config["backend"] == "jax"
        costs.append(summary["final_eval_cost"])
    assert len(set(costs)) == 3  # the seeds differ
    from agents.evaluation.evaluate import main as eval_main

    eval_out = tmp_path / "eval"
    eval_main([str(out / "seed-0"), "--conditions", "nominal", "--out", str(eval_out),
               "--no-figures", "--quiet"])
    assert (eval_out / "evaluation.json").is_file()
