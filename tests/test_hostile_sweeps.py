"""The hostile campaign of issue 18 on the sweeps: ``parkour-tune`` and ``parkour-compare`` under
SIGINT and SIGTERM (the finished work kept, one line, exit 128 + the signal, the same command
resumes), ``parkour-tune``'s ``--out`` lock, and duplicate list values refused before any work.
Real subprocesses, real signals, tiny budgets."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from parkour_gym.files import LOCK_FILE, mark

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
#: A one-trial-at-a-time study of tiny SAC trials on bounce.
TUNE = ["--task", "bounce", "--algo", "sac", "--timesteps", "300", "--n-evaluations", "2",
        "--n-eval-episodes", "1", "--pruner", "none", "--sampler-seed", "1"]
#: parkour-compare with no training: the three planners on bounce, two conditions.
EVAL_ONLY = ["--tasks", "bounce", "--algos", "--noise-algos", "--conditions", "nominal", "start",
             "--no-progress"]


def start(module: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module, *args], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run(module: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def wait_for(condition, proc: subprocess.Popen, seconds: float = 240, what: str = ""):
    deadline = time.monotonic() + seconds
    while not condition():
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"the process ended ({proc.returncode}) before {what}: {err[-3000:]}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def one_line_error(done, *needles: str) -> None:
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
    for needle in needles:
        assert needle in done.stderr, done.stderr


def stopped_cleanly(stderr: str, prog: str, name: str) -> None:
    """No traceback; the last line says the command stopped on ``name`` and how to resume."""
    assert "Traceback" not in stderr, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith(f"{prog}: {name}: ") and "re-run the same command" in last, stderr


def unit_files(units: Path) -> list[Path]:
    """The evaluation units written whole (``glob`` also matches an atomic write's hidden
    ``.<stem>.<pid>.tmp.json`` while it is being written)."""
    return [p for p in units.glob("*.json") if not p.name.startswith(".")]


def hold(folder: Path, prog: str) -> subprocess.Popen:
    """A live process holding ``folder``'s lock under the name ``prog``."""
    proc = subprocess.Popen(
        [sys.executable, "-c", "import time\nfrom parkour_gym.files import folder_lock\n"
         f"with folder_lock({str(folder)!r}, {prog!r}):\n    print('held', flush=True)\n"
         "    time.sleep(600)\n"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def trials(out: Path):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(f"sqlite:///{out / 'study.db'}")
    return optuna.load_study(study_name="bounce-sac", storage=storage).get_trials()


def tune_log(out: Path) -> str:
    try:
        return (out / "tune.log").read_text()
    except OSError:
        return ""


# -- duplicate list values -------------------------------------------------------------------


@pytest.mark.parametrize("args, needle", [
    (["--tasks", "bounce", "climb", "bounce"], "--tasks repeats a value: bounce"),
    (["--algos", "ppo", "ppo"], "--algos repeats a value: ppo"),
    (["--noise-algos", "sac", "ppo", "sac"], "--noise-algos repeats a value: sac"),
    (["--seeds", "0", "1", "1"], "--seeds repeats a seed: 1"),
    (["--conditions", "nominal", "nominal"], "--conditions repeats a value: nominal"),
])
def test_compare_refuses_a_duplicate_before_any_folder(tmp_path, args, needle):
    out = tmp_path / "out"
    one_line_error(run("agents.evaluation.compare", "--quick", *args, "--out", str(out), timeout=120), needle)
    assert not out.exists()


# -- parkour-tune ----------------------------------------------------------------------------


def test_tune_refuses_an_out_another_process_writes(tmp_path):
    folder = tmp_path / "held"
    folder.mkdir()
    mark(folder, "study")
    (folder / "data.txt").write_text("keep me")
    holder = hold(folder, "holder")
    try:
        for extra in ([], ["--force"]):
            done = run("agents.training.tune", *TUNE, "--trials", "1", "--out", str(folder), *extra,
                       timeout=120)
            one_line_error(done, f"pid {holder.pid}")
    finally:
        holder.kill()
        holder.wait()
    assert (folder / "data.txt").read_text() == "keep me"


@pytest.mark.slow
def test_tune_sigterm_in_a_trial_fails_it_and_the_same_command_runs_it_again(tmp_path):
    out = tmp_path / "study"
    args = (*TUNE, "--trials", "1", "--out", str(out))
    proc = start("agents.training.tune", *args)
    wait_for(lambda: "trial 0: " in tune_log(out), proc, what="the first trial")
    # the worker holds its folder's lock: another command's --force onto it is refused
    lock = (out / LOCK_FILE).read_text().split()
    assert lock == [str(proc.pid), "parkour-tune"]
    refused = run("agents.training.train_cli", "--task", "bounce", "--algo", "sac", "--timesteps", "64",
                  "--out", str(out), "--force", timeout=120)
    one_line_error(refused, f"pid {proc.pid}")
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)  # a second one changes nothing
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    stopped_cleanly(stderr, "parkour-tune", "SIGTERM")
    assert not (out / LOCK_FILE).exists()
    states = [t.state.name for t in trials(out)]
    assert states == ["FAIL", "WAITING"], states  # never left RUNNING; its values queued again
    failed = trials(out)[0]
    assert failed.user_attrs["interrupted"] == "SIGTERM" and "error" not in failed.user_attrs

    done = run("agents.training.tune", *args)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    again = trials(out)
    assert [t.state.name for t in again] == ["FAIL", "COMPLETE"]
    assert again[1].params == failed.params and again[1].user_attrs["retry_of"] == 0
    assert json.loads((out / "best.json").read_text())["trial"] == 1


@pytest.mark.slow
def test_tune_sigint_keeps_the_finished_trials_and_resumes_the_missing_ones(tmp_path):
    out = tmp_path / "study"
    args = (*TUNE, "--trials", "2", "--baseline", "--out", str(out))
    proc = start("agents.training.tune", *args)
    wait_for(lambda: "trial 1: " in tune_log(out), proc, seconds=300, what="the second trial")
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    stopped_cleanly(stderr, "parkour-tune", "SIGINT")
    first = trials(out)
    assert [t.state.name for t in first] == ["COMPLETE", "FAIL", "WAITING"]
    assert first[0].user_attrs.get("baseline") and not (out / "best.json").exists()

    done = run("agents.training.tune", *args)
    assert done.returncode == 0, done.stderr
    assert "study bounce-sac: 2 complete, 1 fail" in done.stdout
    again = trials(out)
    assert again[0].datetime_complete == first[0].datetime_complete  # kept, not trained again
    assert again[2].params == first[1].params and again[2].state.name == "COMPLETE"
    # one training per finished trial, plus the interrupted one's folder
    assert len(list((out / "trials").glob("trial_*.log"))) == 3

    # a worker of the same study joins beside the live holder of the folder's lock; anything
    # else holding it is refused
    for prog, code in (("parkour-tune", 0), ("holder", 2)):
        proc = hold(out, prog)
        try:
            joined = run("agents.training.tune", *args)
        finally:
            proc.kill()
            proc.wait()
        assert joined.returncode == code, joined.stderr
        assert ("joining" in joined.stderr) == (code == 0) and f"pid {proc.pid}" in joined.stderr
        assert "Traceback" not in joined.stderr
    assert len(list((out / "trials").glob("trial_*.log"))) == 3  # nothing trained again


# -- parkour-compare -------------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGTERM, pytest.param(signal.SIGINT, marks=pytest.mark.slow)],
                         ids=["sigterm", "sigint"])  # (about 10 s each)
def test_compare_signal_in_the_evaluation_units_keeps_them_and_resumes(tmp_path, sig):
    out = tmp_path / "compare"
    args = (*EVAL_ONLY, "--n-episodes", "10", "--out", str(out))
    proc = start("agents.evaluation.compare", *args)
    units = out / "units"
    wait_for(lambda: len(unit_files(units)) >= 2, proc, what="two evaluation units")
    proc.send_signal(sig)
    time.sleep(0.05)
    proc.send_signal(sig)  # a second one never interrupts the exit
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, stderr
    stopped_cleanly(stderr, "parkour-compare", sig.name)
    kept = {p.name: p.stat().st_mtime_ns for p in unit_files(units)}
    assert kept.keys() == {p.name for p in units.glob("*.json")}  # no write left half done
    assert 2 <= len(kept) < 6 and not (out / "table.md").exists()
    assert not (out / LOCK_FILE).exists()
    for path in unit_files(units):
        json.loads(path.read_text())  # every kept unit whole

    done = run("agents.evaluation.compare", *args)
    assert done.returncode == 0, done.stderr
    assert done.stderr.count("kept evaluate/bounce/") == len(kept)
    assert {p.name: p.stat().st_mtime_ns for p in unit_files(units) if p.name in kept} == kept
    assert len(unit_files(units)) == 6
    job = json.loads((out / "compare.json").read_text())
    assert job["units_done_by_this_run"] == 6 - len(kept)
