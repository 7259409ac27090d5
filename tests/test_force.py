"""``--force`` replaces only a folder the project made (its marker), and never ., "", a parent
of the working directory, the home directory or a file; refused before any work."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from parkour_gym.files import MARKER_FILE, RunExistsError, check_output, new_folder

EVAL = [sys.executable, "-c", "from agents.evaluation.evaluate import main; main()", "planner", "--tasks",
        "bounce", "--conditions", "nominal", "--no-figures", "--quiet"]


def evaluate(cwd, out, *extra):
    return subprocess.run([*EVAL, "--out", out, *extra], cwd=cwd, capture_output=True, text=True)


def test_force_replaces_a_folder_the_project_made(tmp_path):
    first = evaluate(tmp_path, "eval")
    assert first.returncode == 0, first.stderr
    assert (tmp_path / "eval" / MARKER_FILE).is_file()
    assert evaluate(tmp_path, "eval").returncode == 2  # exists, no --force
    again = evaluate(tmp_path, "eval", "--force")
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "eval" / "evaluation.json").is_file()


@pytest.mark.parametrize("out", [".", "", "notes", "mine", ".."])
def test_force_refuses_what_the_project_did_not_make(tmp_path, out):
    work = tmp_path / "work"
    (work / "mine").mkdir(parents=True)
    (work / "mine" / "thesis.tex").write_text("years of work")
    (work / "notes").write_text("a file")
    proc = evaluate(work, out, "--force")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "refuses" in proc.stderr
    assert (work / "mine" / "thesis.tex").read_text() == "years of work"
    assert (work / "notes").read_text() == "a file"
    assert not list(work.glob("**/evaluation.json"))


def test_new_folder_marks_and_checks(tmp_path):
    folder = new_folder(tmp_path / "a", kind="evaluation")
    assert (folder / MARKER_FILE).read_text().strip() == '{"kind": "evaluation", "version": 1}'
    with pytest.raises(RunExistsError, match="already exists"):
        check_output(folder)
    check_output(folder, force=True)
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x").write_text("")
    with pytest.raises(RunExistsError, match="not made by parkour-gym"):
        new_folder(tmp_path / "b", force=True)
    assert (tmp_path / "b" / "x").exists()
    with pytest.raises(RunExistsError, match="home directory"):
        check_output(Path.home(), force=True)
