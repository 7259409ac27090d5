"""Run folders are data, interrupted training resumes, and bad input is refused before any work:
the commands as a careful user runs them (subprocess, exit code, one stderr line, nothing
deleted, nothing executed)."""

from __future__ import annotations

import base64
import contextlib
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.common import envs, models
from agents.common import run_folder as run_files
from agents.training.train import TrainConfig, train

ROOT = Path(__file__).resolve().parent.parent


def command(module: str, *args, cwd: Path | None = None, timeout: float = 300):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", f"agents.{module}", *map(str, args)], cwd=cwd or ROOT,
                          capture_output=True, text=True, timeout=timeout, env=env)


def in_process(module: str, *args, capsys, cwd: Path | None = None):
    """``python -m agents.<module> args`` run in this process (its ``main``): a
    ``CompletedProcess``-like result, for the many refusals that need no fresh process."""
    import importlib

    main = importlib.import_module(f"agents.{module}").main
    old = Path.cwd()
    capsys.readouterr()
    try:
        if cwd is not None:
            os.chdir(cwd)
        try:
            code = main([str(a) for a in args]) or 0
        except SystemExit as exc:
            code = exc.code
    finally:
        os.chdir(old)
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out, err)


def refused(proc, *words):
    """Exit 2 with one line ``prog: error: ...`` naming ``words``, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and ": error: " in lines[0], proc.stderr
    for word in words:
        assert word in lines[0], lines[0]


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "ppo"
    train(TrainConfig(task="bounce", algo="ppo", timesteps=256, eval_freq=0, n_eval_episodes=1,
                      out=str(out), hyperparams={"n_steps": 64, "batch_size": 32}, n_envs=2))
    return out


class _Payload:
    """Unpickling this runs ``touch <path>``."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


def poisoned_copy(source: Path, dest: Path, witness: Path) -> Path:
    """A copy of a run whose model.zip's ``policy_class`` entry unpickles to a shell command."""
    shutil.copytree(source, dest)
    model = dest / run_files.MODEL_FILE
    with zipfile.ZipFile(model) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(_Payload(witness))).decode()
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(model, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return dest


def test_a_poisoned_model_zip_is_evaluated_and_warm_started_without_running(run_folder, tmp_path):
    witness = tmp_path / "executed"
    run = poisoned_copy(run_folder, tmp_path / "poisoned", witness)
    proc = command("evaluation.evaluate", run, "--conditions", "nominal", "--out", tmp_path / "eval",
                   "--no-figures", "--quiet")
    assert proc.returncode == 0, proc.stderr
    warm = command("training.train_cli", "--task", "bounce", "--warm-start", run, "--timesteps", 64,
                   "--hyperparams", "n_steps=32", "batch_size=32", "--n-envs", 2, "--eval-freq", 0,
                   "--n-eval-episodes", 1, "--out", tmp_path / "warm")
    assert warm.returncode == 0, warm.stderr
    assert not witness.exists()
    # the payload is real: SB3's own load (behind the explicit flag) runs it, and then fails on
    # the policy class the payload replaced (os.system's exit status)
    with contextlib.suppress(TypeError):
        models.load_run(run, allow_pickle=True)
    assert witness.exists()


def test_the_rebuilt_model_acts_as_the_saved_one(run_folder):
    from stable_baselines3 import PPO

    model, config, summary = models.load_run(run_folder)
    original = PPO.load(run_folder / run_files.MODEL_FILE, device="cpu")  # our own file, in a test
    obs = np.random.default_rng(0).normal(size=(16, *model.observation_space.shape)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0],
                                  original.predict(obs, deterministic=True)[0])
    assert summary["status"] == "complete" and run_files.run_status(run_folder) == "complete"


def _corrupt(folder: Path, what: str) -> None:
    if what == "truncated model":
        data = (folder / run_files.MODEL_FILE).read_bytes()
        (folder / run_files.MODEL_FILE).write_bytes(data[: len(data) // 2])
    elif what == "truncated config":
        config = folder / run_files.CONFIG_FILE
        config.write_text(config.read_text()[:40] + "\n  - [")
    elif what == "yaml list":
        (folder / run_files.CONFIG_FILE).write_text("- 1\n- 2\n")
    elif what == "empty config":
        (folder / run_files.CONFIG_FILE).write_text("")
    elif what in ("no task", "wrong algo"):
        config = yaml.safe_load((folder / run_files.CONFIG_FILE).read_text())
        if what == "no task":
            del config["task"]
        else:
            config["algo"] = "a2c"
        (folder / run_files.CONFIG_FILE).write_text(yaml.safe_dump(config))
    elif what == "summary list":
        (folder / run_files.SUMMARY_FILE).write_text("[1, 2]")
    elif what == "corrupt evaluations":
        (folder / run_files.EVALUATIONS_FILE).write_bytes(b"PK\x03\x04 not a zip")


CORRUPTIONS = {
    "truncated model": "model.zip", "truncated config": "config.yaml", "yaml list": "mapping",
    "empty config": "mapping", "no task": "'task'", "wrong algo": "a2c",
    "summary list": "summary.json", "corrupt evaluations": "evaluations.npz",
}


@pytest.mark.parametrize("what", list(CORRUPTIONS))
def test_a_corrupt_run_folder_is_named_not_a_traceback(run_folder, tmp_path, what, capsys):
    run = tmp_path / "run"
    shutil.copytree(run_folder, run)
    _corrupt(run, what)
    proc = in_process("evaluation.evaluate", run, "--conditions", "nominal", "--out",
                      tmp_path / "eval", "--quiet", capsys=capsys)
    refused(proc, CORRUPTIONS[what])
    assert not (tmp_path / "eval").exists()


BAD_TRAIN = [
    (["--seed", "-1"], "seed"),
    (["--hyperparams", "n_steps=-1"], "n_steps"),
    (["--hyperparams", "batch_size=0"], "batch_size"),
    (["--hyperparams", "gamma=1.5"], "gamma"),
    (["--hyperparams", "learning_rate=abc"], "learning_rate"),
    (["--hyperparams", "not_a_key=1"], "not_a_key"),
    (["--algo", "sac", "--hyperparams", "noise_type=normal"], "noise_std"),
    (["--env-kwargs", "x0=[1,"], "x0"),
    (["--timesteps", "0"], "timesteps"),
    (["--n-envs", "0"], "n_envs"),
    (["--out", "/proc/x"], "/proc"),
    (["--out", ""], "current directory"),
    (["--conf-file", "/nonexistent.yml"], "conf-file"),
    (["--resume", "/nonexistent"], "resume"),
    (["--task", "nope"], "nope"),
]


@pytest.mark.parametrize("args,word", BAD_TRAIN, ids=[" ".join(a) for a, _ in BAD_TRAIN])
def test_train_refuses_bad_input_before_any_work(tmp_path, args, word, capsys):
    out = [] if "--out" in args else ["--out", str(tmp_path / "run")]
    steps = [] if "--timesteps" in args else ["--timesteps", "64"]
    proc = in_process("training.train_cli", *args, *out, *steps, cwd=tmp_path, capsys=capsys)
    refused(proc, word)
    assert not (tmp_path / "run").exists()


def test_resume_refuses_other_settings(run_folder, capsys):
    refused(in_process("training.train_cli", "--resume", run_folder, "--algo", "sac", capsys=capsys),
            "--algo")


def test_imitate_refuses_non_finite_noise(tmp_path, capsys):
    refused(in_process("data.imitation", "--start-noise", "inf", "--out", tmp_path / "x", capsys=capsys),
            "--start-noise")
    refused(in_process("data.imitation", "--out", "/proc/x", capsys=capsys), "/proc")
    assert not (tmp_path / "x").exists()


def test_eval_refuses_bad_counts(tmp_path):
    # one subprocess, as a user runs it: the console script's exit code and stderr
    refused(command("evaluation.evaluate", "planner", "--n-episodes", "-1", "--out", tmp_path / "e"),
            "--n-episodes")


def test_eval_refuses_bad_outputs(tmp_path, capsys):
    refused(in_process("evaluation.evaluate", "planner", "--out", "/proc/x", capsys=capsys), "/proc")
    refused(in_process("evaluation.evaluate", "planner", "--out", "", capsys=capsys), "current directory")


def test_sigint_saves_and_resume_continues(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "agents.training.train_cli", "--task", "bounce", "--algo", "sac",
         "--timesteps", "100000",
         "--eval-freq", "100", "--n-eval-episodes", "1", "--n-envs", "1", "--checkpoint-every", "1",
         "--hyperparams", "learning_starts=50", "buffer_size=5000", "--out", str(out)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline and run_files.run_status(out) != "checkpoint":
        time.sleep(0.2)
    assert run_files.run_status(out) == "checkpoint", proc.stderr.read() if proc.poll() is not None else ""
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "--resume" in stderr and "Traceback" not in stderr
    summary = run_files.read_summary(out)
    assert summary["status"] == "interrupted" and 0 < summary["env_steps"] < 100000
    assert (out / run_files.REPLAY_BUFFER_FILE).is_file()
    model, _, _ = models.load_run(out)
    before = run_files.load_evaluations(out)["timesteps"]
    done = summary["env_steps"]
    resumed = command("training.train_cli", "--resume", out, "--timesteps", done + 200)
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed" in resumed.stdout
    summary = run_files.read_summary(out)
    assert summary["status"] == "complete" and summary["env_steps"] == done + 200
    assert summary["resumed"] == [{"from_env_steps": done}]
    after = run_files.load_evaluations(out)["timesteps"]
    np.testing.assert_array_equal(after[: len(before)], before)
    assert after[-1] == done + 200 and np.all(np.diff(after) > 0)


def test_the_replay_buffer_round_trips(tmp_path):
    from stable_baselines3.common.buffers import ReplayBuffer

    env = envs.make_env("bounce")
    buffer = ReplayBuffer(50, env.observation_space, env.action_space)
    rng = np.random.default_rng(1)
    for _ in range(30):
        obs = rng.normal(size=(1, *env.observation_space.shape)).astype(np.float32)
        buffer.add(obs, obs + 1, rng.uniform(-1, 1, size=(1, *env.action_space.shape)), rng.normal(size=1),
                   np.array([False]), [{}])
    run_files.save_replay_buffer(buffer, tmp_path / "rb.npz")
    again = ReplayBuffer(50, env.observation_space, env.action_space)
    run_files.load_replay_buffer(again, tmp_path / "rb.npz")
    assert again.pos == 30 and not again.full
    np.testing.assert_array_equal(again.observations[:30], buffer.observations[:30])
    np.testing.assert_array_equal(again.rewards, buffer.rewards)
    small = ReplayBuffer(10, env.observation_space, env.action_space)
    with pytest.raises(run_files.RunFolderError, match="shape"):
        run_files.load_replay_buffer(small, tmp_path / "rb.npz")
