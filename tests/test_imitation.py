"""Imitation of the receding-horizon planner: demonstrations are the expert's labels, behaviour
cloning and DAgger come near the expert's nominal cost in a small budget, and the clone is a PPO
model that saves, loads (also as a run folder) and continues training."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from shipped import TASK_IDS
from stable_baselines3 import PPO

from agents.common import envs, models, run_folder
from agents.data.imitation import behaviour_cloning, collect_demonstrations, dagger, make_learner
from agents.evaluation.episodes import condition_options, run_episode
from agents.evaluation.planner_policy import PlannerPolicy

torch.set_num_threads(1)

#: A small PPO (its rollout fits the warm-start test).
PPO_KWARGS = {"n_steps": 32, "batch_size": 32, "n_epochs": 2, "gamma": 1.0,
              "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -1.0}}
#: The paper's initial guess costs 0.286 on bounce; the expert's nominal cost is ~1e-13.
NEAR_EXPERT = 1e-2


def nominal_cost(env, policy) -> float:
    options = condition_options(env.unwrapped.task.name, "nominal")
    return run_episode(env, policy, seed=0, options=options)["cost"]


@pytest.fixture(scope="module")
def clone():
    env = envs.make_env("bounce", seed=0)
    history: list[dict] = []
    model = behaviour_cloning(env, PlannerPolicy(env, "mpc"), n_episodes=10, seed=0,
                              ppo_kwargs=PPO_KWARGS, history=history, verbose=0,
                              gradient_steps=1000)
    return env, model, history


def test_demonstrations_are_the_expert_labels_of_the_visited_observations():
    env = envs.make_env("climb")
    expert = PlannerPolicy(env, "mpc")
    data = collect_demonstrations(env, expert, 3, seed=4, gamma=1.0)
    assert data.observations.shape == (18, 9) and data.actions.shape == (18, 1)
    assert data.observations.dtype == np.float32 and data.actions.dtype == np.float32
    # the starts are perturbed, and re-labelling the same observations in order gives the labels
    starts = data.observations[::6, :4]
    assert np.abs(starts - np.array([-1, -0.5, 1, 1])).max() > 1e-3
    relabel = PlannerPolicy(env, "mpc")
    np.testing.assert_array_equal(np.stack([relabel.predict(o)[0] for o in data.observations]),
                                  data.actions)
    # with gamma = 1 the return-to-go at a start is -J of its episode
    np.testing.assert_allclose(-data.returns[::6], data.episode_costs, rtol=1e-12)
    again = collect_demonstrations(env, PlannerPolicy(env, "mpc"), 3, seed=4)
    np.testing.assert_array_equal(again.observations, data.observations)


@pytest.mark.skipif("juggle" not in TASK_IDS, reason="the juggler is not registered")
def test_demonstrations_on_another_system():
    """The juggler's observations (its state, progress, target) and two-component actions."""
    env = envs.make_env("juggle")
    expert = PlannerPolicy(env, "mpc")
    data = collect_demonstrations(env, expert, 2, seed=0, gamma=1.0)
    n = env.unwrapped.task.system.state_dim
    assert data.observations.shape == (12, 2 * n + 1) and data.actions.shape == (12, 2)
    assert np.abs(data.actions).max() <= 1.0
    np.testing.assert_allclose(-data.returns[::6], data.episode_costs, rtol=1e-12)
    model = behaviour_cloning(env, expert, n_episodes=2, seed=0, ppo_kwargs=PPO_KWARGS, verbose=0,
                              gradient_steps=50)
    assert model.predict(data.observations, deterministic=True)[0].shape == (12, 2)


def test_mixture_rollouts_still_label_with_the_expert():
    env = envs.make_env("bounce")
    learner = make_learner(env, seed=0, ppo_kwargs=PPO_KWARGS)  # untrained: bad actions
    data = collect_demonstrations(env, PlannerPolicy(env, "mpc"), 2, seed=0, learner=learner,
                                  beta=0.0)
    learner_actions = learner.predict(data.observations, deterministic=True)[0]
    assert np.abs(learner_actions - data.actions).max() > 1e-2
    assert len(data) >= 2


def test_behaviour_cloning_comes_near_the_expert_on_the_nominal_task(clone):
    env, model, history = clone
    expert = nominal_cost(env, PlannerPolicy(env, "mpc"))
    assert expert < 1e-10
    cost = nominal_cost(env, model)
    assert cost < expert + NEAR_EXPERT
    assert history[-1]["nominal_cost"] == pytest.approx(cost)
    assert history[-1]["samples"] == 60 and history[-1]["mse"] < 1e-3


def test_dagger_aggregates_every_round_and_comes_near_the_expert():
    env = envs.make_env("bounce", seed=1)
    history: list[dict] = []
    model = dagger(env, PlannerPolicy(env, "mpc"), n_episodes=12, seed=1, n_iterations=3,
                   ppo_kwargs=PPO_KWARGS, history=history, verbose=0, gradient_steps=1000)
    assert [r["iteration"] for r in history] == [0, 1, 2]
    assert [r["samples"] for r in history] == sorted(r["samples"] for r in history)
    assert history[0]["samples"] == 24
    assert nominal_cost(env, model) < NEAR_EXPERT
    with pytest.raises(ValueError, match="at least n_iterations"):
        dagger(env, PlannerPolicy(env, "mpc"), n_episodes=2, n_iterations=3)


def test_the_clone_saves_loads_and_continues_training_as_ppo(clone, tmp_path):
    env, model, _ = clone
    obs = np.stack([env.reset(seed=i, options={"start_noise": 0.05})[0] for i in range(5)])
    before = model.predict(obs, deterministic=True)[0]
    folder = models.save_run(run_folder.new_run_folder(tmp_path / "bc"), model,
                           {"task": "bounce", "algo": "bc", "seed": 0},
                           {"task": "bounce", "algo": "bc", "seed": 0, "env_steps": 60,
                            "wall_time": 0.0, "final_eval_cost": 0.0})
    loaded, config, _ = models.load_run(folder)
    assert isinstance(loaded, PPO) and config["algo"] == "bc"
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], before)
    # warm-starting PPO: load with an env and keep training
    warm = PPO.load(folder / run_folder.MODEL_FILE, env=envs.make_env("bounce", seed=3), device="cpu")
    weights = [p.detach().clone() for p in warm.policy.parameters()]
    warm.learn(total_timesteps=32)
    assert warm.num_timesteps >= 32
    assert any((p != w).any() for p, w in zip(warm.policy.parameters(), weights, strict=True))


def test_cli_writes_a_run_folder_that_loads_like_any_run(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "agents.data.imitation", "--task", "climb", "--algo", "dagger",
         "--episodes", "4", "--iterations", "2", "--gradient-steps", "100", "--seed", "0",
         "--log-std", "-4", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "round 2/2" in proc.stdout and "saved" in proc.stdout
    model, config, summary = models.load_run(out)
    assert config["algo"] == "dagger" and config["task"] == "climb"
    assert summary["env_steps"] == 24 and len(summary["rounds"]) == 2
    assert run_folder.load_evaluations(out)["results"].shape == (2, 1)
    assert config["n_envs"] == 8 and config["model"]["policy"] == "MlpPolicy"
    assert config["imitation"]["log_std"] == -4.0
    assert torch.all(model.policy.log_std == -4.0)
    again = subprocess.run([sys.executable, "-m", "agents.data.imitation", "--out", str(out)],
                           capture_output=True, text=True, timeout=120)
    assert again.returncode != 0 and "already exists" in again.stderr
    assert "Traceback" not in again.stderr


@pytest.mark.parametrize("args, message", [
    (["--episodes", "0"], "--episodes must be >= 1"),
    (["--algo", "dagger", "--episodes", "2", "--iterations", "3"], "must be at least --iterations"),
    (["--beta", "1.5"], "--beta must be in [0, 1]"),
])
def test_cli_names_bad_input_and_leaves_no_folder(tmp_path, args, message):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "agents.data.imitation", *args, "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


@pytest.mark.slow
def test_behaviour_cloning_on_climb_with_the_cli_defaults():
    """Climb's expert labels have several modes; the Huber fit keeps the clone near the expert."""
    env = envs.make_env("climb", seed=0)
    model = behaviour_cloning(env, PlannerPolicy(env, "mpc"), n_episodes=40, seed=0,
                              ppo_kwargs=PPO_KWARGS, verbose=0)
    expert = nominal_cost(env, PlannerPolicy(env, "mpc"))
    assert nominal_cost(env, model) < expert + 5e-3


@pytest.fixture
def climb_dataset(tmp_path, monkeypatch):
    """A small Minari dataset of the receding-horizon planner on climb (40 episodes from starts
    perturbed as behaviour cloning's, ``parkour-dataset``'s ``start`` condition)."""
    pytest.importorskip("minari")
    from agents.data import datasets

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    collection = datasets.collect("ParkourBot-Climb-v1", "mpc", 40, "start", seed=0)
    return datasets.write_dataset("parkourbot/climb/mpc-v0", collection)


def test_behaviour_cloning_from_a_minari_dataset_comes_near_the_expert_on_climb(climb_dataset):
    from agents.data.imitation import bc_from_dataset, demonstrations_from_dataset

    env = envs.make_env("climb")
    data = demonstrations_from_dataset("parkourbot/climb/mpc-v0", env, gamma=1.0)
    assert data.observations.shape == (240, 9) and data.actions.shape == (240, 1)
    # the dataset's raw angles, back in the agents' [-1, 1]: the expert's own labels
    relabel = PlannerPolicy(env, "mpc")
    np.testing.assert_allclose(np.stack([relabel.predict(o)[0] for o in data.observations]),
                               data.actions, atol=1e-6)
    np.testing.assert_allclose(-data.returns[::6], data.episode_costs, rtol=1e-12)
    history: list[dict] = []
    model = bc_from_dataset(climb_dataset, env, seed=0, ppo_kwargs=PPO_KWARGS, history=history,
                            verbose=0, gradient_steps=2000, learning_rate=1e-3)
    expert = nominal_cost(env, PlannerPolicy(env, "mpc"))
    cost = nominal_cost(env, model)
    # an untrained clone costs 0.02-0.04; model seeds 0-5 gave 3e-4 .. 2.9e-3 (expert 1.6e-4)
    assert np.isfinite(cost) and cost < expert + 5e-3
    assert history[-1]["nominal_cost"] == pytest.approx(cost) and history[-1]["samples"] == 240


def test_cli_clones_a_dataset_into_a_run_folder(climb_dataset, tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, "-m", "agents.data.imitation", "--dataset", "parkourbot/climb/mpc-v0",
               "--gradient-steps", "50", "--out", str(out)]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "dataset parkourbot/climb/mpc-v0: 240 samples" in proc.stdout
    model, config, summary = models.load_run(out)
    assert config["task"] == "climb" and config["algo"] == "bc"
    assert config["imitation"]["dataset"] == "parkourbot/climb/mpc-v0"
    assert config["imitation"]["episodes"] == 40 and summary["env_steps"] == 240
    for args, message in ((["--dataset", "parkourbot/climb/none-v0"], "cannot load dataset"),
                          (["--dataset", "parkourbot/climb/mpc-v0", "--algo", "dagger"], "bc only"),
                          (["--dataset", "parkourbot/climb/mpc-v0", "--task", "bounce"],
                           "is of task climb")):
        bad = subprocess.run([sys.executable, "-m", "agents.data.imitation", *args, "--out",
                              str(tmp_path / "bad")], capture_output=True, text=True, timeout=120)
        assert bad.returncode == 2 and message in bad.stderr and "Traceback" not in bad.stderr
        assert not (tmp_path / "bad").exists()
