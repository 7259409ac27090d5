"""``parkour-tune`` on its embedded storage: the search spaces, the baseline trial, the CLI's
checks, a tiny study end to end (the shared-storage tests: tests/test_sweeps_postgres.py)."""

from __future__ import annotations

import importlib.util
import inspect
import json
import subprocess
import sys

import pytest
import stable_baselines3
import yaml

from agents.common import run_folder
from agents.training.train import ALGOS, load_hyperparams, zoo_settings
from agents.training.tune import (
    entry_params,
    load_search_space,
    overrides,
    search_space_path,
    storage_url,
    train_command,
    zoo_entry,
)

pytest.importorskip("optuna")

TINY = ["--timesteps", "300", "--n-evaluations", "2", "--n-eval-episodes", "1", "--pruner", "none"]


def tune(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "agents.training.tune", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("task", ["bounce", "climb"])
def test_baseline_trial_is_the_shipped_entry(algo, task):
    space = load_search_space(search_space_path(algo))
    values = {k: (space[k]["categorical"][v] if isinstance(space[k].get("categorical"), dict) else v)
              for k, v in entry_params(algo, task, space).items()}
    shipped = load_hyperparams(algo, task)
    entry = zoo_entry(algo, task, values, shipped["n_timesteps"])
    defaults = inspect.signature(getattr(stable_baselines3, run_folder.ALGO_CLASSES[algo])).parameters
    for key, value in entry.items():
        if key == "env_wrapper":
            assert zoo_settings(entry) == zoo_settings(shipped)
        elif key in shipped:
            assert value == shipped[key], key
        else:  # a key the shipped entry leaves to SB3
            assert value == defaults[key].default, key


def test_dotted_keys_merge_into_the_entry():
    result = overrides("ppo", "climb", {"policy_kwargs.net_arch": [256, 256], "n_steps": 128})
    assert result == {"policy_kwargs": {"net_arch": [256, 256], "log_std_init": -2.0}, "n_steps": 128}


def test_train_command_round_trips_the_values(tmp_path):
    from agents.training.train_cli import parse_key_values

    settings = {"task": "climb", "algo": "ppo", "timesteps": 1000, "n_evaluations": 4, "n_eval_episodes": 1,
                "seed": 3}
    values = {"policy_kwargs.net_arch": [64, 64], "learning_rate": "lin_3e-4", "ent_coef": 1e-8,
              "reward_scale": 10}
    command = train_command(settings, values, tmp_path / "run")
    assert command[command.index("--eval-freq") + 1] == "250"
    given = parse_key_values(command[command.index("--hyperparams") + 1:], "--hyperparams")
    assert given == overrides("ppo", "climb", values)


def test_a_trial_imports_what_its_worker_imported(tmp_path, monkeypatch):
    """``parkour-tune --import M`` passes ``--import M`` on to every trial's ``parkour-train``."""
    from parkour_gym import plugins

    settings = {"task": "climb", "algo": "ppo", "timesteps": 1000, "n_evaluations": 4, "n_eval_episodes": 1,
                "seed": 3}
    monkeypatch.setattr(plugins, "_IMPORTED", {})  # whatever this worker's other tests imported
    assert "--import" not in train_command(settings, {}, tmp_path / "run")
    monkeypatch.setitem(plugins._IMPORTED, "/elsewhere/my_system.py", plugins)
    command = train_command(settings, {}, tmp_path / "run")
    assert command[command.index("--import") + 1] == "/elsewhere/my_system.py"


@pytest.mark.parametrize("text, message", [
    ("lr: {float: [1, 0]}", "lr: expected [low, high]"),
    ("lr: {float: [0, 1], log: true}", "low > 0 with log"),
    ("lr: {uniform: [0, 1]}", "lr: expected one of"),
    ("arch: {categorical: []}", "arch: categorical needs"),
    ("[1, 2]", "expected a mapping"),
])
def test_bad_search_space_is_named(tmp_path, text, message):
    path = tmp_path / "space.yml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message.replace("[", r"\[")):
        load_search_space(path)


def test_storage_urls(tmp_path):
    assert storage_url(None, tmp_path) == f"sqlite:///{tmp_path.resolve() / 'study.db'}"
    assert storage_url("postgresql://u:p@h:5/db", tmp_path) == "postgresql+psycopg://u:p@h:5/db"
    with pytest.raises(ValueError, match="expected postgresql://"):
        storage_url("mysql://h/db", tmp_path)


@pytest.mark.parametrize("args, message", [
    (["--trials", "0"], "--trials must be >= 1, got 0"),
    (["--timesteps", "0"], "--timesteps must be >= 1, got 0"),
    (["--algo", "a2c"], "unknown algo 'a2c'"),
    (["--task", "nope"], "unknown task 'nope'"),
    (["--seed", "-1"], "seeds must be >= 0, got -1"),
    (["--n-evaluations", "400"], "--n-evaluations 400 exceeds --timesteps 300"),
    (["--storage", "mysql://h/db"], "--storage 'mysql://h/db'"),
    (["--storage", "postgresql://nobody@127.0.0.1:1/none"], "cannot open the storage"),
    (["--study", " "], "--study must not be empty"),
    (["--n-startup-trials", "-1"], "--n-startup-trials must be >= 0, got -1"),
])
def test_bad_arguments_are_refused_before_any_work(tmp_path, capsys, args, message):
    from agents.training.tune import main

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        main(["--task", "bounce", "--algo", "sac", "--trials", "2", *TINY, *args, "--out", str(out)])
    stderr = capsys.readouterr().err
    assert exit_info.value.code == 2, stderr
    assert stderr.startswith("parkour-tune: error: ") and message in stderr
    assert len(stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_tiny_study_writes_a_zoo_entry_and_plots(tmp_path):
    out = tmp_path / "study"
    args = ["--task", "bounce", "--algo", "sac", "--trials", "3", *TINY, "--baseline", "--sampler-seed", "1",
            "--out", str(out)]
    proc = tune(*args)
    assert proc.returncode == 0, proc.stderr
    assert "study bounce-sac: 3 complete" in proc.stdout
    best = json.loads((out / "best.json").read_text())
    assert best["counts"] == {"COMPLETE": 3}
    table = yaml.safe_load((out / "sac.yml").read_text())
    assert list(table) == ["ParkourBot-Bounce-v0"]
    entry = table["ParkourBot-Bounce-v0"]
    assert entry == best["entry"]["ParkourBot-Bounce-v0"] and entry["n_timesteps"] == 300
    assert zoo_settings(entry)["action_mode"] == "toward_wall"
    trial = out / "trials" / f"trial_{best['trial']:04d}"
    summary = json.loads((trial / run_folder.SUMMARY_FILE).read_text())
    assert summary["final_eval_cost"] == pytest.approx(best["J"])
    assert yaml.safe_load((trial / run_folder.CONFIG_FILE).read_text())["hyperparameters"] == {
        **entry, "n_timesteps": load_hyperparams("sac", "bounce")["n_timesteps"]}
    for name in ("optimization_history", "param_importances", "intermediate_values"):
        assert (out / f"{name}.png").stat().st_size > 1000
    # the entry as parkour-train --conf-file and RL Zoo read it
    from agents.training.train import TrainConfig, train

    run = train(TrainConfig(task="bounce", algo="sac", timesteps=200, conf_file=str(out / "sac.yml"),
                            out=str(tmp_path / "from-entry")))
    assert yaml.safe_load((run / run_folder.CONFIG_FILE).read_text())["hyperparameters"] == entry
    if importlib.util.find_spec("rl_zoo3") is not None:
        from agents.training import zoo

        model, _ = zoo.check_entry("sac", "ParkourBot-Bounce-v0", conf_file=out / "sac.yml",
                                   log_folder=tmp_path / "zoo")
        assert model.batch_size == entry["batch_size"] and model.tau == entry["tau"]
    log = (out / "tune.log").read_text()
    assert "queued the baseline trial" in log and "best / baseline = " in log

    again = tune(*args)  # the same command joins the finished study: nothing more to do
    assert again.returncode == 0, again.stderr
    assert len(list((out / "trials").glob("trial_*.log"))) == 3
    other = tune(*[("600" if a == "300" else a) for a in args], timeout=60)
    assert other.returncode == 2
    assert "holds a study of other settings (timesteps: 300 there, 600 now)" in other.stderr
