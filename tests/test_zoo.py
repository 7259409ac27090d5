"""RL Baselines3 Zoo reads the project's hyperparameter files as they are: RL Zoo's own
preprocessing accepts every entry, ``python -m rl_zoo3.train`` runs on every registered id (as a
subprocess into a temporary folder, the Zoo's habit), and its runs evaluate in the project's
env convention."""

from __future__ import annotations

import subprocess

import gymnasium as gym
import numpy as np
import pytest
import shipped
import yaml
from shipped import TASK_IDS

from agents.common import envs
from agents.common.wrappers import ActionModeWrapper, AgentActions
from agents.training import train, zoo
from parkour_gym.tasks import task_entry

pytest.importorskip("rl_zoo3", reason="needs the zoo extra: pip install -e '.[zoo]'")

ENV_IDS = list(shipped.ENV_IDS)


def _fast_ids() -> set[str]:
    """One id per system, the newest version of its first task; the rest run with -m slow."""
    first: dict[str, str] = {}
    for task in TASK_IDS:
        first.setdefault(task_entry(task).spec.name, task)
    return {task_entry(task).latest_env_id for task in first.values()}


FAST_IDS = _fast_ids()


def run_zoo(algo: str, env_id: str, log_folder, *extra: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        zoo.zoo_command(algo, env_id, "--log-folder", str(log_folder), "--seed", "0",
                        "--num-threads", "1", *extra),
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.mark.parametrize("algo", train.ALGOS)
def test_every_registered_id_has_its_own_entry(algo):
    table = yaml.safe_load(train.hyperparams_path(algo).read_text())
    assert set(ENV_IDS) <= set(table), f"{algo}.yml lacks {sorted(set(ENV_IDS) - set(table))}"
    assert set(table) <= {*ENV_IDS, "default"}, "an entry for an id that is not registered"
    for key, entry in table.items():
        assert not {"reward_scale", "train_env_kwargs"} & set(entry), key  # keys RL Zoo rejects


@pytest.mark.parametrize("algo", train.ALGOS)
def test_rl_zoo_preprocessing_accepts_every_entry(tmp_path, algo):
    """RL Zoo's ``ExperimentManager`` (schedules, wrappers, action noise, env, SB3 model) on
    every entry, the ``default`` one included (through an id the file does not list)."""
    for env_id in ENV_IDS:
        model, saved = zoo.check_entry(algo, env_id, log_folder=tmp_path)
        entry = train.load_hyperparams(algo, env_id)
        # SAC adds use_sde to the policy_kwargs it was given (the dict RL Zoo saved)
        assert dict(saved, policy_kwargs=None) == dict(entry, policy_kwargs=None)
        assert entry.get("policy_kwargs", {}).items() <= (saved.get("policy_kwargs") or {}).items()
        assert model.action_space == gym.spaces.Box(-1.0, 1.0, model.action_space.shape, np.float32)
    table = yaml.safe_load(train.hyperparams_path(algo).read_text())
    conf = tmp_path / "default-only.yml"
    conf.write_text(yaml.safe_dump({"default": table["default"]}))
    model, _ = zoo.check_entry(algo, "Hopper-Stones-v0", conf_file=conf, log_folder=tmp_path)
    assert model.n_envs == table["default"]["n_envs"]


@pytest.mark.parametrize("env_id", [
    pytest.param(env_id, marks=() if env_id in FAST_IDS else pytest.mark.slow) for env_id in ENV_IDS])
def test_rl_zoo_trains_ppo_on_every_id(tmp_path, env_id):
    run_zoo("ppo", env_id, tmp_path, "-n", "2000", "--eval-freq", "-1")
    folder = tmp_path / "ppo" / f"{env_id}_1"
    assert (folder / f"{env_id}.zip").is_file()
    saved = zoo.read_zoo_yaml(folder / env_id / "config.yml")
    assert saved == train.load_hyperparams("ppo", env_id)
    result = zoo.evaluate_zoo_run(folder)
    assert result["env_id"] == env_id and np.isfinite(result["mean_cost"])


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_rl_zoo_trains_off_policy_algos(tmp_path, algo):
    """1200 steps: past ``learning_starts`` (1000), so the off-policy algorithms update."""
    env_id = task_entry("climb").latest_env_id
    run_zoo(algo, env_id, tmp_path, "-n", "1200", "--eval-freq", "600", "--eval-episodes", "1")
    folder = tmp_path / algo / f"{env_id}_1"
    with np.load(folder / "evaluations.npz") as history:
        assert list(history["timesteps"]) == [600, 1200]
    assert np.isfinite(zoo.evaluate_zoo_run(folder)["mean_cost"])


@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v0", "ParkourBot-Climb-v1", "Juggler-v0"])
def test_the_zoo_chain_is_the_agents_env(env_id):
    """RL Zoo's env of an entry (``gym.make(env_id)`` and its ``env_wrapper``) steps exactly as
    :func:`agents.common.envs.make_env` for the task: on ``-v0`` (the paper's angle) ``AgentActions``
    converts from the leg angle toward the wall, so both see the same actions and rewards."""
    task = shipped.ENV_IDS[env_id]
    entry = train.load_hyperparams("ppo", env_id)
    zoo_env = zoo.zoo_eval_env(env_id, entry)
    defaults = {k: v for k, v in gym.spec(env_id).kwargs.items() if k != "task"}  # the id's version
    ours = envs.make_env(task, defaults)
    assert zoo_env.action_space == ours.action_space
    rng = np.random.default_rng(0)
    for episode in range(20):
        a, _ = zoo_env.reset(seed=episode)
        b, _ = ours.reset(seed=episode)
        done = False
        while not done:
            action = rng.uniform(-1, 1, ours.action_space.shape).astype(np.float32)
            if episode % 4 == 0:
                action[:] = 1.0  # the top of the space
            a, reward_a, done, _, info_a = zoo_env.step(action)
            b, reward_b, done_b, _, info_b = ours.step(action)
            assert (a == b).all() and reward_a == reward_b and done == done_b
            assert info_a["failure"] == info_b["failure"]


def test_action_mode_wrapper_converts_the_side():
    env = ActionModeWrapper(gym.make("ParkourBot-Climb-v0"), "toward_wall")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.float32([0.7]))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.float32([0.7]))
    assert info["angle"] == pytest.approx(0.7) and info["wall"] == 1  # moving right: theta = a
    _, _, _, _, info = env.step(np.float32([0.7]))
    assert info["angle"] == pytest.approx(np.pi - 0.7) and info["wall"] == -1
    with pytest.raises(ValueError, match="action_mode"):
        AgentActions(gym.make("Juggler-v0"), "toward_wall")


def test_read_zoo_yaml_reads_ordered_dicts_without_objects(tmp_path):
    from collections import OrderedDict

    path = tmp_path / "config.yml"
    path.write_text(yaml.dump(OrderedDict([("n_envs", 8), ("policy_kwargs", {"net_arch": [64]})])))
    assert zoo.read_zoo_yaml(path) == {"n_envs": 8, "policy_kwargs": {"net_arch": [64]}}
    path.write_text("!!python/object/apply:os.system ['echo hi']\n")
    with pytest.raises(yaml.YAMLError):
        zoo.read_zoo_yaml(path)
