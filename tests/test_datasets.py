"""Minari datasets of the project's policies (``parkour-dataset``, :mod:`agents.data.datasets`):
``minari.load_dataset`` loads them, the recovered env replays every episode's actions to the same
rewards bit for bit (noise included, from the episode's seed), ``info`` keeps the fixed schema,
the actions are the raw env's, and the command refuses bad input before doing anything."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

minari = pytest.importorskip("minari")

from agents.common import envs, models, run_folder  # noqa: E402
from agents.data import datasets  # noqa: E402
from agents.evaluation.episodes import condition_options, run_episode  # noqa: E402
from agents.evaluation.planner_policy import PlannerPolicy  # noqa: E402


@pytest.fixture(autouse=True)
def datasets_root(tmp_path, monkeypatch):
    """Every test writes into its own Minari datasets folder."""
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def make(env_id, policy, n, condition="nominal", seed=0, dataset_id="tests/data-v0"):
    return datasets.write_dataset(dataset_id, datasets.collect(env_id, policy, n, condition, seed))


def replay(dataset, episode, seed):
    """Reset the recovered env with ``seed`` and step the episode's actions (Minari's API only)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the -v0 ids' "out of date"
        env = dataset.recover_environment()
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    for action in episode.actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        rewards.append(reward)
    assert terminated or truncated
    return np.stack(observations), np.array(rewards)


@pytest.mark.parametrize("condition", ["nominal", "both"])
@pytest.mark.parametrize("policy", ["planner", "random"])
@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v1", "Juggler-v1"])
def test_replaying_the_actions_in_the_recovered_env_reproduces_the_rewards(env_id, policy, condition):
    n = 3
    make(env_id, policy, n, condition, seed=5)
    dataset = minari.load_dataset("tests/data-v0")
    assert dataset.total_episodes == n
    seeds = [m["seed"] for m in dataset.storage.get_episode_metadata(range(n))]
    assert seeds == [5, 6, 7]
    episodes = list(dataset.iterate_episodes())
    for episode, seed in zip(episodes, seeds, strict=True):
        observations, rewards = replay(dataset, episode, seed)
        np.testing.assert_array_equal(rewards, episode.rewards)
        np.testing.assert_array_equal(observations, episode.observations)
    assert all(r["rewards_equal"] and r["observations_equal"] for r in datasets.replay_dataset(dataset))
    if condition == "both":
        # the noise comes from the seed: another seed draws another start and other noise
        observations, rewards = replay(dataset, episodes[0], seeds[0] + 100)
        assert not np.array_equal(observations[0], episodes[0].observations[0])
        assert not np.array_equal(episodes[0].observations[0], episodes[1].observations[0])
    elif policy == "planner":
        # nominal and deterministic: every episode is the same
        np.testing.assert_array_equal(episodes[0].rewards, episodes[1].rewards)


def test_the_env_spec_holds_the_condition_noise_and_recovers_the_same_env():
    had_jax = "jax" in sys.modules
    dataset = make("ParkourBot-Climb-v1", "planner", 1, "energy")
    spec = dataset.env_spec
    registered = gym.spec("ParkourBot-Climb-v1").kwargs
    assert spec.id == "ParkourBot-Climb-v1"
    assert spec.kwargs == {**registered, **condition_options("climb", "energy")}
    env = dataset.recover_environment().unwrapped
    assert (env.start_noise, env.energy_noise, env.penalty, env.action_mode) == (0.0, 0.02, 100.0,
                                                                                 "toward_wall")
    assert dataset.recover_environment(eval_env=True).spec == spec
    meta = dataset.storage.metadata[datasets.METADATA_KEY]
    assert meta["writer"] == datasets.WRITER and meta["condition"] == "energy"
    assert meta["env_kwargs"] == condition_options("climb", "energy")
    # built from EpisodeBuffers, not with Minari's DataCollector, so no jax (unless another test
    # in this process imported it first: the bench extra's peer)
    assert "jax" not in sys.modules or had_jax


def test_env_kwargs_go_into_the_spec_but_not_the_noise():
    dataset = datasets.write_dataset("tests/short-v0", datasets.collect(
        "Juggler-v1", "mpc", 2, "start", env_kwargs={"n_impacts": 3}))
    assert dataset.env_spec.kwargs["n_impacts"] == 3 and dataset.total_steps == 6
    assert all(r["rewards_equal"] for r in datasets.replay_dataset(dataset))
    with pytest.raises(datasets.DatasetError, match="the condition sets the noise"):
        datasets.collect("Juggler-v1", "mpc", 1, "start", env_kwargs={"start_noise": 0.1})


def test_the_episodes_are_parkour_evals_episodes_of_the_condition():
    """Noise as env keywords draws what parkour-eval's reset options draw, seed for seed."""
    collection = datasets.collect("ParkourBot-Climb-v1", "mpc", 3, "both", seed=2)
    env = envs.make_env("climb", {"penalty": 100.0})  # the v1 id's keywords
    expert = PlannerPolicy(env, "mpc")
    for i, record in enumerate(collection.records):
        again = run_episode(env, expert, seed=2 + i, options=condition_options("climb", "both"))
        assert again["cost"] == record["cost"] and again["x0"] == record["x0"]
        assert -sum(collection.buffers[i].rewards) == pytest.approx(record["cost"], rel=1e-15)


def test_info_is_recorded_with_the_fixed_schema():
    dataset = make("ParkourBot-Climb-v1", "random", 8, "start")
    env = gym.make("ParkourBot-Climb-v1")
    _, reset_info = env.reset(seed=0)
    reasons = dataset.storage.metadata[datasets.METADATA_KEY]["failure_reasons"]
    assert tuple(reasons) == env.unwrapped.failure_reasons
    failures = 0
    for episode, meta in zip(dataset.iterate_episodes(),
                             dataset.storage.get_episode_metadata(range(8)), strict=True):
        steps = len(episode)
        assert set(episode.infos) == set(reset_info)
        for key, value in episode.infos.items():
            assert value.dtype in (np.float64, np.int64), key
            assert value.shape == (steps + 1, *np.shape(reset_info[key])), key
        assert episode.actions.dtype == np.float32 and episode.observations.dtype == np.float32
        codes = episode.infos["failure"]
        assert (codes[:-1] == 0).all()
        failures += codes[-1] > 0
        assert meta["failure"] == (reasons[codes[-1] - 1] if codes[-1] else "")
        assert meta["cost"] == pytest.approx(-episode.rewards.sum())
        np.testing.assert_array_equal(episode.infos["state"][:, :4].astype(np.float32),
                                      episode.observations[:, :4])
    assert failures > 0  # random angles fail on climb: the failed step is recorded too


def test_actions_are_the_raw_envs_actions():
    """On the paper's id (v0: the paper angle in [0, pi]) the policy acts toward the wall in
    [-1, 1], the dataset holds the paper angles the env received, and they replay exactly."""
    dataset = make("ParkourBot-Climb-v0", "mpc", 2, "start")
    raw = envs.make_raw_env("ParkourBot-Climb-v0").action_space
    assert dataset.action_space == raw
    actions = np.concatenate([e.actions for e in dataset.iterate_episodes()])
    assert all(raw.contains(a) for a in actions)
    assert actions.max() > np.pi / 2 > actions.min()  # both walls: theta and pi - theta
    assert all(r["rewards_equal"] for r in datasets.replay_dataset(dataset))
    np.testing.assert_allclose(-dataset[0].rewards.sum(), next(
        dataset.storage.get_episode_metadata([0]))["cost"], rtol=1e-15)


def test_write_refuses_an_existing_id_and_force_replaces_only_its_own(datasets_root):
    make("Juggler-v1", "planner", 1, dataset_id="tests/own-v0")
    with pytest.raises(datasets.DatasetError, match="already exists"):
        make("Juggler-v1", "planner", 1, dataset_id="tests/own-v0")
    collection = datasets.collect("Juggler-v1", "random", 2)
    assert datasets.write_dataset("tests/own-v0", collection, force=True).total_episodes == 2
    foreign = datasets_root / "tests" / "foreign-v0"
    foreign.mkdir(parents=True)
    (foreign / "notes.txt").write_text("not a parkour-dataset")
    with pytest.raises(datasets.DatasetError, match="not written by"):
        datasets.write_dataset("tests/foreign-v0", collection, force=True)
    assert (foreign / "notes.txt").is_file()


def run_cli(*args, root):
    env = {**os.environ, "MINARI_DATASETS_PATH": str(root)}
    return subprocess.run([sys.executable, "-m", "agents.data.datasets", *args], capture_output=True,
                          text=True, timeout=120, env=env)


def test_cli_writes_a_dataset_that_loads_and_replays(datasets_root):
    args = ["--env", "ParkourBot-Climb-v1", "--policy", "mpc", "--episodes", "3",
            "--dataset-id", "parkourbot/climb/mpc-v0", "--condition", "start", "--seed", "4"]
    proc = run_cli(*args, "--check", "--quiet", root=datasets_root)
    assert proc.returncode == 0, proc.stderr
    assert "wrote parkourbot/climb/mpc-v0: 3 episodes, 18 steps" in proc.stdout
    assert "replay: 3/3 episodes reproduce" in proc.stdout
    metadata = json.loads((datasets_root / "parkourbot/climb/mpc-v0/data/metadata.json").read_text())
    assert metadata["parkour_dataset"]["seed"] == 4 and metadata["algorithm_name"] == "mpc"
    dataset = minari.load_dataset("parkourbot/climb/mpc-v0")
    assert dataset.total_episodes == 3 and dataset.total_steps == 18
    again = run_cli(*args, root=datasets_root)
    assert again.returncode == 2 and "already exists" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    forced = run_cli(*args, "--force", "--quiet", "--episodes", "1", root=datasets_root)
    assert forced.returncode == 0, forced.stderr
    assert minari.load_dataset("parkourbot/climb/mpc-v0").total_episodes == 1


@pytest.mark.parametrize("change, message", [
    ({"--env": "ParkourBot-Climb-v9"}, "unknown env"),
    ({"--dataset-id": "climb mpc"}, "bad dataset id"),
    ({"--dataset-id": "parkourbot/climb/mpc"}, "bad dataset id"),
    ({"--episodes": "0"}, "--episodes must be >= 1"),
    ({"--policy": "no-such-folder"},
     "neither planner, mpc, robust-mpc, adaptive-mpc, random nor a run folder"),
])
def test_cli_names_bad_input_and_does_nothing(datasets_root, change, message):
    args = {"--env": "ParkourBot-Climb-v1", "--policy": "mpc", "--episodes": "2",
            "--dataset-id": "parkourbot/climb/mpc-v0", **change}
    proc = run_cli(*[x for item in args.items() for x in item], root=datasets_root)
    assert proc.returncode == 2 and message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not datasets_root.exists() or not any(datasets_root.iterdir())


def test_a_run_folder_acts_in_its_training_action_mode(tmp_path):
    """A learned policy (a BC clone saved as a run folder) records the raw env's actions."""
    from agents.data.imitation import behaviour_cloning

    env = envs.make_env("bounce", seed=0)
    model = behaviour_cloning(env, PlannerPolicy(env, "mpc"), n_episodes=2, seed=0, verbose=0,
                              gradient_steps=20, ppo_kwargs={"n_steps": 32, "batch_size": 32})
    folder = models.save_run(run_folder.new_run_folder(tmp_path / "bc"), model,
                           {"task": "bounce", "algo": "bc", "seed": 0,
                            "env_kwargs": envs.resolve_env_kwargs("bounce")},
                           {"task": "bounce", "algo": "bc", "seed": 0, "env_steps": 12,
                            "wall_time": 0.0, "final_eval_cost": 0.0})
    collection = datasets.collect("ParkourBot-Bounce-v0", str(folder), 2, "start")
    assert collection.metadata["policy_action_mode"] == "toward_wall"
    dataset = datasets.write_dataset("tests/bc-v0", collection)
    assert all(r["rewards_equal"] for r in datasets.replay_dataset(dataset))
    # the clone's [-1, 1] action at the first observation, through the agents' wrapper, is the
    # first recorded paper angle (to float32 rounding)
    obs, info = env.reset(seed=0, options={"start_noise": 0.05})
    action = model.predict(obs, deterministic=True)[0]
    values = envs.inputs_from_action(env, action, info["state"])
    np.testing.assert_allclose(dataset[0].actions[0], values, atol=1e-6)
    with pytest.raises(datasets.DatasetError, match="trained on bounce"):
        datasets.collect("ParkourBot-Climb-v1", str(folder), 1)
