"""Sweeps against a real PostgreSQL server (issue 12): two ``parkour-tune`` workers on one study,
one of them SIGKILLed mid-trial, and ``parkour-compare --storage`` with two workers.

``.ci/run`` starts a server and exports its URL as ``PARKOUR_GYM_TEST_POSTGRES``
(``postgresql://postgres@127.0.0.1:PORT/postgres``); without it these tests are skipped.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid

import pytest

from agents.common import run_folder
from agents.evaluation.compare import result_rows

URL = os.environ.get("PARKOUR_GYM_TEST_POSTGRES")
pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    not URL, reason="PARKOUR_GYM_TEST_POSTGRES is not set (.ci/run starts a PostgreSQL server and sets it)")]

TUNE = [sys.executable, "-m", "agents.training.tune", "--task", "bounce", "--algo", "sac",
        "--n-evaluations", "2", "--n-eval-episodes", "1", "--pruner", "none", "--heartbeat", "1"]


def load_study(name: str):
    import optuna

    from agents.training.tune import open_storage, storage_url

    return optuna.load_study(study_name=name, storage=open_storage(storage_url(URL, None), 1))


def worker(args: list[str], log) -> subprocess.Popen:
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, text=True)


def trained(folders) -> list[str]:
    """The trial run folders that finished training, over the workers' ``--out`` folders."""
    return sorted(p.name for out in folders for p in (out / "trials").glob("trial_*")
                  if p.is_dir() and (p / run_folder.SUMMARY_FILE).is_file())


def test_two_tune_workers_finish_exactly_n_trials(tmp_path):
    from optuna.trial import TrialState

    study, n = f"two-{uuid.uuid4().hex[:8]}", 3
    outs = [tmp_path / "a", tmp_path / "b"]
    common = [*TUNE, "--trials", str(n), "--timesteps", "300", "--storage", URL, "--study", study]
    with open(tmp_path / "log", "w") as log:
        procs = [worker([*common, "--sampler-seed", str(i), "--out", str(out)], log)
                 for i, out in enumerate(outs)]
        for p in procs:
            assert p.wait(timeout=600) == 0, (tmp_path / "log").read_text()
    trials = load_study(study).get_trials()
    finished = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    assert len(finished) == n
    others = [t for t in trials if t not in finished]
    assert all(t.state == TrialState.FAIL and t.user_attrs.get("surplus") for t in others)
    # no trial trained twice: one run folder per finished trial, each in its worker's --out
    folders = [t.user_attrs["run_folder"] for t in finished]
    assert len(set(folders)) == n and len(trained(outs)) == n
    assert all((out / "best.json").is_file() for out in outs)  # each worker wrote the result


def test_a_killed_worker_s_trial_is_retried(tmp_path):
    from optuna.trial import TrialState

    study, n = f"kill-{uuid.uuid4().hex[:8]}", 2
    outs = [tmp_path / "victim", tmp_path / "survivor"]
    common = [*TUNE, "--trials", str(n), "--timesteps", "1500", "--storage", URL, "--study", study]
    with open(tmp_path / "log", "w") as log:
        victim = worker([*common, "--sampler-seed", "0", "--out", str(outs[0])], log)
        deadline = time.monotonic() + 300
        while not list((outs[0] / "trials").glob("trial_*/progress.log")):  # mid-trial: evaluated once
            assert victim.poll() is None and time.monotonic() < deadline, (tmp_path / "log").read_text()
            time.sleep(0.1)
        survivor = worker([*common, "--sampler-seed", "1", "--out", str(outs[1])], log)
        victim.send_signal(signal.SIGKILL)
        victim.wait()
        assert survivor.wait(timeout=600) == 0, (tmp_path / "log").read_text()
    trials = load_study(study).get_trials()
    finished = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    assert len(finished) == n and not any(t.state == TrialState.RUNNING for t in trials)
    killed = [t for t in trials if t.state == TrialState.FAIL and not t.user_attrs.get("surplus")]
    assert len(killed) == 1
    retried = [t for t in finished if t.system_attrs.get("failed_trial") == killed[0].number]
    assert len(retried) == 1 and retried[0].params == killed[0].params
    assert retried[0].user_attrs["worker"] != killed[0].user_attrs["worker"]
    assert len(trained(outs)) == n  # the killed trial's folder never finished


QUICK = ["--quick", "--no-progress", "--tasks", "bounce", "--conditions", "nominal", "start"]


def test_two_compare_workers_give_one_worker_s_table(tmp_path):
    one = subprocess.run([sys.executable, "-m", "agents.evaluation.compare", *QUICK,
                          "--out", str(tmp_path / "one")], capture_output=True, text=True, timeout=600)
    assert one.returncode == 0, one.stderr
    out, study = tmp_path / "shared", f"grid-{uuid.uuid4().hex[:8]}"
    args = [sys.executable, "-m", "agents.evaluation.compare", *QUICK, "--storage", URL, "--study", study,
            "--heartbeat", "1", "--out", str(out)]
    first = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while not (out / "grid.json").is_file():
        assert first.poll() is None, first.communicate()[1]
        time.sleep(0.05)
    second = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = [p.communicate(timeout=600) for p in (first, second)]
    for p, (_, stderr) in zip((first, second), results, strict=True):
        assert p.returncode == 0, stderr
    for stdout, _ in results:
        assert result_rows(stdout) == result_rows(one.stdout)
    # every unit done once, between the two workers
    trainings = [line for _, stderr in results for line in stderr.splitlines()
                 if line.startswith("training ")]
    assert sorted(trainings) == ["training bounce_ppo-noise_s0 ...", "training bounce_ppo_s0 ..."]
    units = [t.user_attrs["unit"] for t in load_study(study).get_trials() if t.state.name == "COMPLETE"]
    assert len(units) == len(set(units)) == json.loads((out / "compare.json").read_text())["units"]


def test_two_workers_fill_one_mismatch_curve(tmp_path):
    """``parkour-compare --mismatch ... --storage``: two workers train and fly the units of one
    curve between them (each once) and draw one worker's curve."""
    from shared_curve import MISMATCH_CURVE, flown_units, fly_alone, workers

    from agents.evaluation.crossover import MISMATCH_PLANNERS, Mismatch, curve_units

    table = fly_alone(tmp_path / "one", MISMATCH_CURVE)
    study = f"curve-{uuid.uuid4().hex[:8]}"
    results = workers(tmp_path / "shared", URL, study, curve=MISMATCH_CURVE)
    assert [stdout for stdout, _ in results] == [table, table]
    assert flown_units(results) == 2 * (len(MISMATCH_PLANNERS) + 3)  # levels x groups, once each
    assert json.loads((tmp_path / "shared" / "evaluation.json").read_text()) == json.loads(
        (tmp_path / "one" / "evaluation.json").read_text())
    units = [t.user_attrs["unit"] for t in load_study(study).get_trials() if t.state.name == "COMPLETE"]
    assert sorted(units) == sorted(u.id for u in curve_units(["bounce"], [0.0, 0.3],
                                                      Mismatch.parse("m:0,0.3")))
