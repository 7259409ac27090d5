"""``parkour-compare`` resumes: a SIGINT after the first run folder, a re-run with the same
``--out``, and the table of an uninterrupted run (issue 10); settings checked before any work."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from agents.common import run_folder
from agents.evaluation.compare import result_rows
from parkour_gym.files import MARKER_FILE

#: One task and two conditions keep the three runs of this file small.
QUICK = ["--quick", "--no-progress", "--tasks", "bounce", "--conditions", "nominal", "start"]


def compare(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "agents.evaluation.compare", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.slow
def test_sigint_then_resume_gives_the_uninterrupted_table(tmp_path):
    whole = compare(*QUICK, "--out", str(tmp_path / "whole"))
    assert whole.returncode == 0, whole.stderr

    out = tmp_path / "resumed"
    proc = subprocess.Popen([sys.executable, "-m", "agents.evaluation.compare", *QUICK, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = out / "runs" / "bounce_ppo_s0"
    deadline = time.monotonic() + 300
    while not (run_folder.is_run_folder(first) and (first / run_folder.SUMMARY_FILE).is_file()):
        assert proc.poll() is None and time.monotonic() < deadline, "the first run never completed"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "re-run the same command to resume" in stderr
    assert not (out / "table.md").exists()
    model_time = (first / run_folder.MODEL_FILE).stat().st_mtime_ns

    again = compare(*QUICK, "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert "kept train/bounce_ppo_s0" in again.stderr
    assert (first / run_folder.MODEL_FILE).stat().st_mtime_ns == model_time  # kept, not retrained
    assert result_rows(again.stdout) == result_rows(whole.stdout)
    job = json.loads((out / "compare.json").read_text())
    assert 0 < job["units_done_by_this_run"] < job["units"]

    # once finished, a re-run keeps every unit and prints the same table
    third = compare(*QUICK, "--out", str(out))
    assert third.returncode == 0, third.stderr
    assert json.loads((out / "compare.json").read_text())["units_done_by_this_run"] == 0
    assert result_rows(third.stdout) == result_rows(whole.stdout)


@pytest.mark.slow
def test_unfinished_run_folder_is_retrained(tmp_path):
    out = tmp_path / "out"
    first = compare(*QUICK, "--algos", "--noise-algos", "ppo", "--out", str(out))
    assert first.returncode == 0, first.stderr
    folder = out / "runs" / "bounce_ppo-noise_s0"
    (folder / run_folder.SUMMARY_FILE).unlink()  # as a run killed before its end leaves it
    (out / "units" / "bounce__bounce_ppo-noise_s0__start.json").unlink()
    again = compare(*QUICK, "--algos", "--noise-algos", "ppo", "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert "training bounce_ppo-noise_s0 ... (replacing its unfinished folder)" in again.stderr
    assert result_rows(again.stdout) == result_rows(first.stdout)


@pytest.mark.parametrize("args, message", [
    (["--n-episodes", "-1"], "--n-episodes must be >= 1, got -1"),
    (["--n-episodes", "0"], "--n-episodes must be >= 1, got 0"),
    (["--seeds", "-1"], "--seeds must be >= 0, got -1"),
    (["--seeds", "0", "0"], "--seeds repeats a seed"),
    (["--timesteps", "0"], "--timesteps must be >= 1, got 0"),
    (["--algos", "a2c"], "unknown algo 'a2c'"),
    (["--storage", "postgresql://nobody@127.0.0.1:1/none"], "--storage and --study go together"),
    (["--storage", "mysql://x/y", "--study", "s"], "--storage 'mysql://x/y'"),
    (["--storage", "sqlite:///x.db", "--study", "s", "--force"], "--force with --storage"),
])
def test_bad_settings_are_refused_before_any_work(tmp_path, capsys, args, message):
    from agents.evaluation.compare import main

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        main([*QUICK, *args, "--out", str(out)])
    stderr = capsys.readouterr().err
    assert exit_info.value.code == 2, stderr
    assert stderr.startswith("parkour-compare: error: ") and message in stderr
    assert len(stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_other_settings_on_a_comparison_folder_are_refused(tmp_path, capsys):
    from agents.evaluation.compare import main

    out = tmp_path / "out"
    out.mkdir()
    (out / MARKER_FILE).write_text(json.dumps({"kind": "comparison", "version": 1}))
    (out / "grid.json").write_text(json.dumps({"tasks": ["climb"]}))
    before = sorted(os.listdir(out))
    with pytest.raises(SystemExit) as exit_info:
        main([*QUICK, "--out", str(out)])
    stderr = capsys.readouterr().err
    assert exit_info.value.code == 2 and "holds a comparison of other settings" in stderr
    assert "tasks: ['climb'] there, ['bounce'] now" in stderr
    assert sorted(os.listdir(out)) == before
