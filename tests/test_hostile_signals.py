"""The hostile campaign of issue 18: locks and signals. Real subprocesses, real signals, small
budgets (a 64-step PPO with an 8-unit net on bounce); each command's start (imports) takes most
of a test's time."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from parkour_gym.files import (
    LOCK_FILE,
    MARKER_FILE,
    FolderLockedError,
    check_output,
    folder_lock,
    lock_holder,
    mark,
    new_folder,
)

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
#: A tiny PPO: one 64-step rollout per update, an 8-unit net.
TINY = ["--task", "bounce", "--algo", "ppo", "--n-envs", "1", "--hyperparams", "n_steps=64",
        "batch_size=64", "policy_kwargs=dict(net_arch=[8])"]


def start(module: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module, *args], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run(module: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def wait_for(condition, proc: subprocess.Popen | None = None, seconds: float = 240, what: str = ""):
    deadline = time.monotonic() + seconds
    while not condition():
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the process ended ({proc.returncode}) before {what}: {err[-3000:]}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def summary(folder: Path) -> dict:
    try:
        return json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return {}


def evaluations(folder: Path) -> np.ndarray:
    with np.load(folder / "evaluations.npz") as data:
        return data["timesteps"]


def one_line_error(done, *needles: str) -> None:
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
    for needle in needles:
        assert needle in done.stderr, done.stderr


def hold(folder: Path) -> subprocess.Popen:
    """A live process holding ``folder``'s lock."""
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom parkour_gym.files import folder_lock\n"
         f"with folder_lock({str(folder)!r}, 'holder'):\n    print('held', flush=True)\n"
         "    time.sleep(600)\n"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


@pytest.fixture
def holder(tmp_path):
    """A live process holding the lock of ``tmp_path/held`` (a marked folder with a file)."""
    folder = tmp_path / "held"
    folder.mkdir()
    mark(folder, "run")
    (folder / "data.txt").write_text("keep me")
    proc = hold(folder)
    yield folder, proc
    proc.kill()
    proc.wait()


# -- locks -----------------------------------------------------------------------------------


def test_a_held_lock_refuses_a_second_writer_and_force_naming_the_pid(holder):
    folder, proc = holder
    assert lock_holder(folder) == f"pid {proc.pid}, holder"
    for force in (False, True):
        with pytest.raises(FolderLockedError, match=f"pid {proc.pid}"):
            check_output(folder, force=force)
        with pytest.raises(FolderLockedError, match=f"pid {proc.pid}"):
            new_folder(folder, force=force)
    with pytest.raises(FolderLockedError, match=f"pid {proc.pid}"), folder_lock(folder):
        pass
    assert (folder / "data.txt").read_text() == "keep me"


def test_a_dead_holders_lock_is_taken_over(holder):
    folder, proc = holder
    proc.kill()
    proc.wait()
    assert (folder / LOCK_FILE).exists()  # left behind by the killed process
    assert lock_holder(folder) is None
    with folder_lock(folder, "next"):
        assert (folder / LOCK_FILE).read_text().split() == [str(os.getpid()), "next"]
        new_folder(folder, force=True)  # --force keeps working, and keeps the lock it holds
        assert sorted(os.listdir(folder)) == sorted([LOCK_FILE, MARKER_FILE])
    assert os.listdir(folder) == [MARKER_FILE]


def test_a_folder_holding_only_a_lock_counts_as_empty(tmp_path):
    with folder_lock(tmp_path / "new"):
        check_output(tmp_path / "new")
        new_folder(tmp_path / "new", kind="run")
    assert os.listdir(tmp_path / "new") == [MARKER_FILE]
    with folder_lock(tmp_path / "unused"):
        pass
    assert not (tmp_path / "unused").exists()


@pytest.mark.parametrize("command", [
    ("agents.training.train_cli", *TINY, "--timesteps", "64", "--out", "{held}", "--force"),
    ("agents.training.train_cli", "--resume", "{held}"),
    ("agents.evaluation.evaluate", "planner", "--out", "{held}", "--force", "--quiet"),
    ("agents.evaluation.compare", "--tasks", "bounce", "--timesteps", "64", "--out", "{held}", "--force"),
], ids=["train-force", "train-resume", "eval", "compare"])
def test_commands_refuse_a_folder_another_process_writes(holder, command):
    folder, proc = holder
    one_line_error(run(*(arg.format(held=folder) for arg in command)), f"pid {proc.pid}")
    assert (folder / "data.txt").read_text() == "keep me"


def test_a_second_dataset_writer_of_one_id_is_refused(tmp_path, monkeypatch):
    pytest.importorskip("minari")
    from agents.data import datasets

    root = tmp_path / "minari" / "datasets"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    work = datasets.work_folder("tests/climb-v0")
    proc = hold(work)
    try:
        command, env = _dataset_command(root)
        done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=300)
        one_line_error(done, f"pid {proc.pid}")
    finally:
        proc.kill()
        proc.wait()


# -- parkour-train and signals ---------------------------------------------------------------


@pytest.mark.slow
def test_two_ctrl_c_50_ms_apart_save_the_run_and_resume_continues(tmp_path):
    out = tmp_path / "run"
    proc = start("agents.training.train_cli", *TINY, "--timesteps", "1000000", "--eval-freq", "64",
                 "--n-eval-episodes", "50", "--checkpoint-every", "1", "--out", str(out))
    wait_for(lambda: summary(out).get("status") == "checkpoint", proc, what="a checkpoint")
    # a second training process on the same folder is refused while this one runs
    one_line_error(run("agents.training.train_cli", "--resume", str(out)), f"pid {proc.pid}")
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "--resume" in stderr, stderr
    saved = summary(out)
    assert saved["status"] == "interrupted" and 0 < saved["env_steps"] < 1000000
    assert not (out / LOCK_FILE).exists()
    done = run("agents.training.train_cli", "--resume", str(out),
               "--timesteps", str(saved["env_steps"] + 128))
    assert done.returncode == 0, done.stderr
    assert summary(out)["status"] == "complete"
    steps = evaluations(out)
    assert len(steps) == len(set(steps.tolist())) and (np.diff(steps) > 0).all()


@pytest.mark.slow
def test_two_sigterms_during_checkpoints_exit_143_with_the_run_saved(tmp_path):
    out = tmp_path / "run"
    proc = start("agents.training.train_cli", *TINY, "--timesteps", "1000000", "--eval-freq", "64",
                 "--n-eval-episodes", "1", "--checkpoint-every", "1", "--out", str(out))
    wait_for(lambda: summary(out).get("status") == "checkpoint", proc, what="a checkpoint")
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr and "RuntimeError" not in stderr, stderr
    assert summary(out)["status"] == "interrupted"
    from agents.common import models

    models.load_run(out)  # every file whole


@pytest.mark.slow
def test_sigterm_in_the_final_evaluation_stops_and_resume_finishes_it(tmp_path):
    out = tmp_path / "run"
    # the periodic evaluation at the last step is a checkpoint; the final evaluation follows
    proc = start("agents.training.train_cli", *TINY, "--timesteps", "64", "--eval-freq", "64",
                 "--n-eval-episodes", "400", "--checkpoint-every", "1", "--out", str(out))
    wait_for(lambda: summary(out).get("env_steps") == 64, proc, what="the last checkpoint")
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr, stderr
    assert summary(out)["status"] == "interrupted" and summary(out)["env_steps"] == 64
    done = run("agents.training.train_cli", "--resume", str(out))  # the same timesteps: the final evaluation
    assert done.returncode == 0, done.stderr
    assert summary(out)["status"] == "complete"
    assert evaluations(out).tolist() == [64]


@pytest.mark.slow
def test_sigkill_between_checkpoints_then_resume_repeats_no_evaluation_timestep(tmp_path):
    out = tmp_path / "run"
    proc = start("agents.training.train_cli", *TINY, "--timesteps", "1000000", "--eval-freq", "64",
                 "--n-eval-episodes", "20", "--checkpoint-every", "3", "--out", str(out))

    def evaluated_past_checkpoint():
        try:
            return summary(out).get("status") == "checkpoint" and len(evaluations(out)) % 3 == 1
        except (OSError, ValueError, KeyError):
            return False

    wait_for(evaluated_past_checkpoint, proc, what="an evaluation after a checkpoint")
    proc.kill()
    proc.wait()
    done_steps = summary(out)["env_steps"]
    assert evaluations(out)[-1] > done_steps  # recorded after the checkpoint the run resumes from
    done = run("agents.training.train_cli", "--resume", str(out), "--timesteps", str(done_steps + 256))
    assert done.returncode == 0, done.stderr  # the dead process's lock is taken over
    steps = evaluations(out).tolist()
    assert len(steps) == len(set(steps)) and steps == sorted(steps), steps


# -- parkour-eval ----------------------------------------------------------------------------


@pytest.mark.slow
def test_eval_sigint_keeps_the_batches_done_and_the_same_command_resumes(tmp_path):
    out = tmp_path / "eval"
    args = ("planner", "mpc", "--tasks", "bounce", "--n-episodes", "30", "--out", str(out),
            "--no-figures", "--quiet")
    proc = start("agents.evaluation.evaluate", *args)
    wait_for(lambda: len(list((out / "partial").glob("batch-*.json"))) >= 2, proc,
             what="two finished batches")
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert stderr.count("\n") == 1 and "re-run the same command" in stderr, stderr
    kept = [json.loads(p.read_text()) for p in sorted((out / "partial").glob("batch-*.json"))]
    assert kept and not (out / "evaluation.json").exists()
    done = run("agents.evaluation.evaluate", *args[:-1])
    assert done.returncode == 0, done.stderr
    assert f"{len(kept)} batches kept" in done.stderr
    results = json.loads((out / "evaluation.json").read_text())
    assert len(results["episodes"]) == 2 * (1 + 3 * 30)
    assert not (out / "partial").exists() and not (out / LOCK_FILE).exists()
    for part in kept:  # used as they were, not flown again
        assert all(e in results["episodes"] for e in part["episodes"])


# -- parkour-dataset -------------------------------------------------------------------------


def _dataset_command(root: Path, *extra: str):
    args = ("agents.data.datasets", "--env", "ParkourBot-Climb-v1", "--policy", "mpc", "--episodes",
            "40", "--dataset-id", "tests/climb-v0", "--condition", "start", "--quiet", *extra)
    env = {**ENV, "MINARI_DATASETS_PATH": str(root)}
    return [sys.executable, "-m", *args], env


@pytest.mark.slow
@pytest.mark.parametrize("how", ["sigint", "sigkill"])
def test_an_interrupted_dataset_keeps_its_episodes_and_the_same_command_resumes(tmp_path, how,
                                                                                monkeypatch):
    pytest.importorskip("minari")
    from agents.data import datasets

    root = tmp_path / "minari" / "datasets"
    command, env = _dataset_command(root)
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    work = datasets.work_folder("tests/climb-v0") / "episodes"
    wait_for(lambda: len(list(work.glob("episode-*.json"))) >= 3, proc, what="three episodes")
    if how == "sigint":
        proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
    else:
        proc.kill()
    _, stderr = proc.communicate(timeout=120)
    if how == "sigint":
        assert proc.returncode == 130, stderr
        assert stderr.count("\n") == 1 and "re-run the same command" in stderr, stderr
    kept = len(list(work.glob("episode-*.json")))
    assert 3 <= kept < 40
    assert not (root / "tests" / "climb-v0").exists()  # no half dataset at the id
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    import minari

    dataset = minari.load_dataset("tests/climb-v0")
    assert dataset.total_episodes == 40
    assert datasets.episode_seeds(dataset) == list(range(40))
    assert not datasets.work_folder("tests/climb-v0").exists()
