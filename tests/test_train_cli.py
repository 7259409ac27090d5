"""``parkour-train`` end to end as a subprocess into a temporary folder (the Zoo's habit), and the
save / load / evaluate round trip of a run folder."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from shipped import TASK_IDS

from agents.common import envs, models, run_folder
from agents.evaluation.episodes import evaluate, load_policies
from agents.training import hyperparameters, train
from agents.training.hyperparameters import load_hyperparams
from agents.training.train_cli import main
from parkour_gym.files import MARKER_FILE
from parkour_gym.tasks import task_ids

TRAIN = [sys.executable, "-m", "agents.training.train_cli", "--no-progress", "--n-eval-episodes", "1"]
#: Off-policy algorithms start learning after 100 steps so a 300-step run does update.
SMALL = {"ppo": ["n_steps=32", "batch_size=32"], "sac": ["learning_starts=100", "batch_size=32"],
         "td3": ["learning_starts=100", "batch_size=32"]}


def train_cli(*args, check=True):
    proc = subprocess.run([*TRAIN, *args], capture_output=True, text=True, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_each_algo_trains_into_a_run_folder(tmp_path, algo):
    out = tmp_path / "run"
    proc = train_cli("--task", "climb", "--algo", algo, "--timesteps", "300", "--seed", "3",
                     "--n-envs", "2", "--eval-freq", "150", "--out", str(out),
                     "--env-kwargs", "penalty=2.0", "--hyperparams", *SMALL[algo])
    assert "final evaluation cost" in proc.stdout
    for name in (run_folder.MODEL_FILE, run_folder.CONFIG_FILE, run_folder.SUMMARY_FILE,
                 run_folder.EVALUATIONS_FILE):
        assert (out / name).is_file(), name
    assert sorted(p.name for p in (out / "monitor").iterdir()) == ["0.monitor.csv", "1.monitor.csv"]
    summary = json.loads((out / run_folder.SUMMARY_FILE).read_text())
    assert set(run_folder.SUMMARY_KEYS) <= set(summary)
    assert (summary["task"], summary["algo"], summary["seed"]) == ("climb", algo, 3)
    assert summary["env_steps"] >= 300 and summary["wall_time"] > 0
    config = yaml.safe_load((out / run_folder.CONFIG_FILE).read_text())
    assert config["env_kwargs"] == {"action_mode": "toward_wall", "penalty": 2.0}
    assert config["n_envs"] == 2 and config["timesteps"] == 300
    assert config["hyperparameters"]["batch_size"] == 32
    history = run_folder.load_evaluations(out)
    assert history["timesteps"][-1] == summary["env_steps"]
    assert summary["final_eval_cost"] == pytest.approx(-history["results"][-1].mean())


def test_subproc_vec_env(tmp_path):
    out = tmp_path / "run"
    train_cli("--task", "bounce", "--algo", "ppo", "--timesteps", "128", "--n-envs", "2",
              "--vec-env", "subproc", "--out", str(out), "--hyperparams", *SMALL["ppo"])
    assert run_folder.is_run_folder(out)
    assert len(list((out / "monitor").glob("*.monitor.csv"))) == 2


def test_tensorboard_logs_or_says_what_to_install(tmp_path):
    out = tmp_path / "run"
    proc = train_cli("--timesteps", "64", "--tensorboard", "--out", str(out), "--hyperparams",
                     *SMALL["ppo"], check=False)
    if importlib.util.find_spec("tensorboard") is None:
        assert proc.returncode == 2 and "pip install tensorboard" in proc.stderr
        assert not out.exists()
    else:
        assert proc.returncode == 0, proc.stderr
        assert any((out / run_folder.TENSORBOARD_DIR).rglob("events.out.tfevents*"))


@pytest.mark.parametrize("algo", ["ppo", "td3"])
def test_save_load_evaluate_round_trip(tmp_path, algo):
    """The loaded model acts as saved: its nominal cost is the run's final evaluation cost."""
    out = tmp_path / "run"
    train_cli("--task", "bounce", "--algo", algo, "--timesteps", "200", "--eval-freq", "200",
              "--out", str(out), "--hyperparams", *SMALL[algo])
    model, config, summary = models.load_run(out)
    assert config["algo"] == algo and summary["task"] == "bounce"
    results = evaluate(load_policies([str(out)]), conditions=["nominal"])
    (episode,) = results["episodes"]
    assert episode["cost"] == pytest.approx(summary["final_eval_cost"], rel=1e-6, abs=1e-12)
    env = envs.make_env("bounce")
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1,) and -1 <= float(action[0]) <= 1


def test_existing_folder_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    proc = train_cli("--timesteps", "64", "--out", str(out), check=False)
    assert proc.returncode != 0
    assert "already exists" in proc.stderr and "Traceback" not in proc.stderr
    assert (out / "keep.txt").exists()
    # --force replaces only a folder the project made: this one is the user's.
    proc = train_cli("--timesteps", "64", "--out", str(out), "--force", check=False)
    assert proc.returncode == 2 and "not made by parkour-gym" in proc.stderr
    assert (out / "keep.txt").exists()
    run = tmp_path / "made"
    train_cli("--timesteps", "64", "--out", str(run), "--hyperparams", *SMALL["ppo"])
    train_cli("--timesteps", "64", "--out", str(run), "--force", "--hyperparams", *SMALL["ppo"])
    assert run_folder.is_run_folder(run) and (run / MARKER_FILE).is_file()


@pytest.mark.parametrize("args, message", [
    (["--task", "jump"], "unknown task"),
    (["--algo", "dqn"], "unknown algo"),
    (["--env-kwargs", "bogus=1"], "bad environment keyword"),
    (["--env-kwargs", "start_noise"], "key=value"),
    (["--env-kwargs", "start_noise=-1"], "start_noise must be"),
    (["--hyperparams", "not_an_arg=3"], "not_an_arg"),
    (["--timesteps", "0"], "timesteps must be >= 1"),
    (["--hyperparams", "normalize=true"], "does not support VecNormalize"),
    (["--hyperparams", "frame_stack=4"], "frame_stack"),
    (["--hyperparams", "env_wrapper=[gymnasium.wrappers.ClipAction]"], "parkour-train applies only"),
    (["--hyperparams", "learning_rate=cos_1e-3"], "lin_<value>"),
    (["--hyperparams", "reward_scale=0"], "scale must be a finite number > 0"),
])
def test_bad_input_gives_a_message_not_a_traceback(tmp_path, capsys, args, message):
    """Bad input exits with status 2 and one line on stderr (the CLI's own ``main``)."""
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path / "run"), "--timesteps", "64", "--no-progress", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("parkour-train: error:") and message in err


def test_wrapped_env_action_convention():
    """``action_from_inputs`` / ``inputs_from_action`` (the env's layout, then the wrapper's affine
    map) invert each other and match what the env applies."""
    env = envs.make_env("climb")
    obs, info = env.reset(seed=0)
    x = obs[:4]
    for theta in (0.3, 0.697, 1.2):
        (a,) = envs.action_from_inputs(env, [theta], x)
        assert -1 <= a <= 1 and envs.inputs_from_action(env, [a], x) == pytest.approx([theta], abs=1e-6)
        assert a == pytest.approx(4 * theta / np.pi - 1, abs=1e-6)  # moving right: phi = theta
    obs, _, _, _, info = env.step(envs.action_from_inputs(env, [0.697], x))
    assert info["angle"] == pytest.approx(0.697, abs=1e-6)
    assert info["inputs"][0] == info["angle"]
    a = envs.action_from_inputs(env, [2.572], obs[:4])  # moving left: theta > pi/2
    assert a[0] == pytest.approx(4 * (np.pi - 2.572) / np.pi - 1, abs=1e-6)
    _, _, _, _, info = env.step(a)
    assert info["angle"] == pytest.approx(2.572, abs=1e-6)
    # a leg pointing away from the wall ahead maps outside [-1, 1] and is clipped, as the env clips
    assert envs.action_from_inputs(env, [2.0], [0, 0, 1.0, 0])[0] == 1.0


def test_base_env_kwargs_come_from_the_system_convention():
    assert envs.base_env_kwargs("climb") == {"action_mode": "toward_wall"}
    assert envs.resolve_env_kwargs("bounce", {"penalty": 2.0}) == {"action_mode": "toward_wall",
                                                                   "penalty": 2.0}
    assert envs.resolve_env_kwargs("bounce", {"action_mode": "paper"}) == {"action_mode": "paper"}
    # read when used: the tasks registered now (other tests' imports add theirs)
    assert set(envs.TASK_ENV_IDS) == set(task_ids())
    for task in TASK_IDS:  # the built-in tasks, as collected
        env = envs.make_env(task)
        convention = env.unwrapped.convention
        assert env.unwrapped.action_mode == convention.agents_mode
        assert (env.action_space.low == -1).all() and (env.action_space.high == 1).all()
    with pytest.raises(ValueError, match="unknown task"):
        envs.base_env_kwargs("jump")


def test_hyperparameters_are_read_as_rl_zoo_reads_them(tmp_path, monkeypatch):
    """The entry of the task's env id, else ``default``, whole (no merging), as RL Zoo does."""
    for algo in train.ALGOS:  # every shipped file has an entry for every task's id
        for task in TASK_IDS:
            assert train.entry_key(algo, envs.TASK_ENV_IDS[task]) == envs.TASK_ENV_IDS[task]
    (tmp_path / "ppo.yml").write_text("ParkourBot-Climb-v0:\n  n_timesteps: 10\n"
                                      "default:\n  n_timesteps: 20\n  n_envs: 2\n")
    monkeypatch.setattr(hyperparameters, "HYPERPARAMS_DIR", tmp_path)
    assert load_hyperparams("ppo", "climb") == {"n_timesteps": 10}
    assert load_hyperparams("ppo", "bounce") == {"n_timesteps": 20, "n_envs": 2}
    assert load_hyperparams("ppo", "ParkourBot-Climb-v0", {"n_envs": 3}) == {"n_timesteps": 10, "n_envs": 3}
    (tmp_path / "ppo.yml").write_text("ParkourBot-Climb-v0:\n  n_timesteps: 10\n")
    with pytest.raises(ValueError, match="no entry for 'ParkourBot-Bounce-v0' and no 'default'"):
        load_hyperparams("ppo", "bounce")


def test_the_files_keep_the_tuned_values():
    """The tuning study's settings (README), now in RL Zoo's keys: PPO on the ParkourBot with
    rewards x100 and a training penalty of 20, the juggler x10 and log_std_init -1 (juggle-walk
    learning from 5e-4); SAC and TD3
    unscaled; every agent in its system's agents' action mode."""
    climb = load_hyperparams("ppo", "climb")
    assert train.zoo_settings(climb) == {"action_mode": "toward_wall", "reward_scale": 100.0,
                                         "env_kwargs": {"penalty": 20.0}}
    assert (climb["learning_rate"], climb["n_steps"], climb["batch_size"], climb["n_envs"],
            climb["policy_kwargs"]) == ("lin_1e-3", 64, 128, 8, {"net_arch": [64, 64], "log_std_init": -2.0})
    for task, rate in (("juggle", "lin_1e-3"), ("juggle-walk", "lin_5e-4"), ("juggle-height", "lin_1e-3")):
        entry = load_hyperparams("ppo", task)
        assert train.reward_scale(entry) == 10.0 and entry["policy_kwargs"]["log_std_init"] == -1.0
        assert entry["learning_rate"] == rate, task  # juggle-walk's own: at 1e-3 seeds crashed
    for algo in ("sac", "td3"):
        entry = load_hyperparams(algo, "climb")
        assert train.zoo_settings(entry)["reward_scale"] == 1.0 and entry["n_timesteps"] == 40000
    assert load_hyperparams("td3", "climb")["learning_rate"] == 3.0e-4
    for algo in train.ALGOS:
        for task in TASK_IDS:
            mode = train.zoo_settings(load_hyperparams(algo, task))["action_mode"]
            assert mode in (None, envs.base_env_kwargs(task)["action_mode"]), (algo, task)


def test_sb3_kwargs_translate_rl_zoo_keys():
    kwargs = train.sb3_kwargs("td3", {
        "n_timesteps": 10, "n_envs": 2, "policy": "MlpPolicy", "normalize": False,
        "env_wrapper": [{train.SCALE_REWARD: {"scale": 2.0}}], "env_kwargs": {"penalty": 3.0},
        "learning_rate": "lin_1e-3", "train_freq": [1, "episode"], "noise_type": "ornstein-uhlenbeck",
        "noise_std": 0.2, "policy_kwargs": "dict(net_arch=[32, 32], activation_fn=nn.Tanh)"},
        action_shape=(2,))
    assert set(kwargs) == {"learning_rate", "train_freq", "action_noise", "policy_kwargs"}
    assert kwargs["learning_rate"](0.5) == pytest.approx(5e-4)
    assert kwargs["train_freq"] == (1, "episode")
    import torch

    assert kwargs["policy_kwargs"] == {"net_arch": [32, 32], "activation_fn": torch.nn.Tanh}
    assert type(kwargs["action_noise"]).__name__ == "OrnsteinUhlenbeckActionNoise"
    for text in ("__import__('os').system('true')", "dict(a=os.sep)", "[1, 2]"):
        with pytest.raises(ValueError, match="policy_kwargs"):
            train.parse_policy_kwargs(text)


def test_reward_scale_override_sets_the_wrapper(tmp_path):
    entry = load_hyperparams("ppo", "climb", {"reward_scale": 10})
    assert entry["env_wrapper"] == [{train.AGENT_ACTIONS: {"action_mode": "toward_wall"}},
                                    {train.SCALE_REWARD: {"scale": 10.0}}]
    out = tmp_path / "run"
    train_cli("--task", "climb", "--timesteps", "64", "--out", str(out), "--hyperparams",
              "reward_scale=1", *SMALL["ppo"])
    config = yaml.safe_load((out / run_folder.CONFIG_FILE).read_text())
    assert config["reward_scale"] == 1.0
    assert (config["hyperparams_file"], config["hyperparams_entry"]) == ("agents/hyperparams/ppo.yml",
                                                                        "ParkourBot-Climb-v0")
    assert config["hyperparameters"]["env_kwargs"] == {"penalty": 20.0}
    assert config["eval_env_kwargs"] == {"action_mode": "toward_wall"}  # the task's own penalty


@pytest.mark.skipif("juggle" not in TASK_IDS, reason="the juggler is not registered")
@pytest.mark.parametrize("algo", ["ppo", "td3"])
def test_another_system_trains_and_evaluates(tmp_path, algo):
    """The juggler's two-component action (TD3's action noise has its shape), its default
    action mode and hyperparameters, and its run folder evaluated by ``parkour-eval``'s loop."""
    out = tmp_path / "run"
    train_cli("--task", "juggle", "--algo", algo, "--timesteps", "200", "--eval-freq", "200",
              "--out", str(out), "--hyperparams", *SMALL[algo])
    model, config, summary = models.load_run(out)
    assert config["env_kwargs"] == {"action_mode": envs.base_env_kwargs("juggle")["action_mode"],
                                     "penalty": 20.0}
    assert config["hyperparameters"]["n_timesteps"] == load_hyperparams(algo, "juggle")["n_timesteps"]
    results = evaluate(load_policies([str(out)]), conditions=["nominal", "energy"], n_episodes=2)
    assert results["meta"]["tasks"] == ["juggle"]
    (nominal,) = [e for e in results["episodes"] if e["condition"] == "nominal"]
    assert nominal["cost"] == pytest.approx(summary["final_eval_cost"], rel=1e-6, abs=1e-12)
    assert np.shape(nominal["inputs"])[1] == 4


def test_warm_start_continues_from_a_saved_model(tmp_path):
    """PPO continues from a run folder's model (e.g. an imitation run): the first evaluation,
    before any update, is the saved model's cost."""
    from stable_baselines3 import PPO

    summary = {"task": "climb", "algo": "bc", "seed": 0, "env_steps": 0, "wall_time": 0.0,
               "final_eval_cost": 1.0}
    source = models.save_run(run_folder.new_run_folder(tmp_path / "bc"),
                           PPO("MlpPolicy", envs.make_env("climb"), seed=1),
                           {"task": "climb", "algo": "bc"}, summary)
    saved = evaluate(load_policies([str(source)]), conditions=["nominal"])["episodes"][0]["cost"]
    out = tmp_path / "run"
    train_cli("--task", "climb", "--warm-start", str(source), "--timesteps", "64", "--n-envs", "2",
              "--eval-freq", "32", "--out", str(out), "--hyperparams", *SMALL["ppo"])
    config = yaml.safe_load((out / run_folder.CONFIG_FILE).read_text())
    assert config["warm_start"] == str(source)
    history = run_folder.load_evaluations(out)
    assert -history["results"][0].mean() == pytest.approx(saved, rel=1e-6)


@pytest.mark.parametrize("args, message", [
    (["--algo", "sac"], "sac cannot continue from it"),
    (["--task", "bounce"], "was trained on climb"),
])
def test_warm_start_refuses_another_class_or_task(tmp_path, capsys, args, message):
    folder = run_folder.new_run_folder(tmp_path / "bc")
    (folder / run_folder.MODEL_FILE).write_bytes(b"")
    (folder / run_folder.CONFIG_FILE).write_text(yaml.safe_dump({"task": "climb", "algo": "bc"}))
    with pytest.raises(SystemExit):
        main(["--warm-start", str(folder), "--out", str(tmp_path / "run"), "--no-progress", *args])
    assert message in capsys.readouterr().err
