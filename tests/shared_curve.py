"""A tiny crossover curve (``parkour-compare --backend jax``) flown by one worker, then by two
workers sharing its units through ``--storage``; shared by tests/test_crossover.py (sqlite) and
tests/test_sweeps_postgres.py (PostgreSQL)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

from agents.evaluation.crossover import SETTINGS_FILE

#: The curve's command: two seeds, 1024 env steps, two levels, two episodes (about 15 s alone).
CURVE = [sys.executable, "-m", "agents.evaluation.compare", "--backend", "jax", "--tasks", "bounce",
         "--seeds", "0-1", "--timesteps", "1024", "--noise-levels", "0,0.02", "--n-episodes", "2"]
#: The same budgets on the mismatch curve's axis (three learned groups to train, four planners).
MISMATCH_CURVE = [*CURVE[:-4], "--mismatch", "m:0,0.3", "--n-episodes", "2"]
#: What a worker logs for each evaluation unit it flies (evaluate_levels' line).
FLOWN = "bounce level "


def fly_alone(out: Path, curve: list[str] = CURVE) -> str:
    """One worker's ``curve`` in ``out``; its table (stdout)."""
    done = subprocess.run([*curve, "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


def trained_copy(alone: Path, out: Path) -> Path:
    """``alone`` copied to ``out`` with its training kept, its evaluations and curve removed."""
    shutil.copytree(alone, out)
    shutil.rmtree(out / "units")
    for name in ("crossover.md", "evaluation.json", "crossover-bounce.png"):
        (out / name).unlink()
    return out


def workers(out: Path, storage: str, study: str, n: int = 2,
            curve: list[str] = CURVE) -> list[tuple[str, str]]:
    """``n`` workers of the same ``curve`` on ``storage``'s ``study``; their (stdout, stderr).
    The first makes ``out`` (as for the main job's workers, the others join a folder that
    exists: they start once its settings file does)."""
    args = [*curve, "--storage", storage, "--study", study, "--heartbeat", "1", "--out", str(out)]
    procs = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)]
    while not (out / SETTINGS_FILE).is_file():
        assert procs[0].poll() is None, procs[0].communicate()[1]
        time.sleep(0.05)
    procs += [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
              for _ in range(n - 1)]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (_, stderr) in zip(procs, results, strict=True):
        assert p.returncode == 0, stderr
    return results


def flown_units(results: list[tuple[str, str]]) -> int:
    """How many evaluation units the workers flew between them."""
    return sum(line.startswith(FLOWN) for _, stderr in results for line in stderr.splitlines())
