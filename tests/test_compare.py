"""``parkour-compare --quick``: the main job end to end, smoke-sized."""

from __future__ import annotations

import json
import subprocess
import sys

import yaml

from agents.common import run_folder


def test_compare_quick_writes_table_json_and_figures(tmp_path):
    out = tmp_path / "results"
    proc = subprocess.run([sys.executable, "-m", "agents.evaluation.compare", "--quick", "--no-progress",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    table = (out / "table.md").read_text()
    assert table in proc.stdout
    for task in ("bounce", "climb"):
        for policy in ("planner", "mpc", "robust-mpc", "ppo", "ppo-noise"):
            for condition in ("nominal", "start", "energy", "both"):
                assert f"| {task} | {policy} | {condition} |" in table
        for stem in ("trajectories", "learning", "costs"):
            assert (out / f"{stem}-{task}.png").stat().st_size > 1000
        assert run_folder.is_run_folder(out / "runs" / f"{task}_ppo_s0")
        noisy = yaml.safe_load((out / "runs" / f"{task}_ppo-noise_s0" / run_folder.CONFIG_FILE).read_text())
        assert noisy["env_kwargs"]["energy_noise"] > 0 and "energy_noise" not in noisy["eval_env_kwargs"]
    results = json.loads((out / "evaluation.json").read_text())
    assert {e["policy"] for e in results["episodes"]} == {"planner", "mpc", "robust-mpc", "ppo", "ppo-noise"}
    assert results["meta"]["conditions"]["energy"]["climb"] == {"start_noise": 0.0, "energy_noise": 0.02}
    job = json.loads((out / "compare.json").read_text())
    assert job["total_wall_time"] > 0 and job["seeds"] == [0]
    assert job["units_done_by_this_run"] == job["units"]
    assert len(list((out / "units").glob("*.json"))) == 2 * 5 * 4  # task x policy x condition
    # the -noise agents trained under each task's 'both' condition (the ParkourBot's noise)
    assert job["training_noise"] == {task: {"start_noise": 0.05, "energy_noise": 0.02}
                                     for task in ("bounce", "climb")}
    # the same --out with other settings is refused before any work (the same settings resume it:
    # tests/test_compare_resume.py)
    again = subprocess.run([sys.executable, "-m", "agents.evaluation.compare", "--quick", "--seeds", "1",
                            "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "holds a comparison of other settings (seeds: [0] there" in again.stderr
    assert json.loads((out / "compare.json").read_text()) == job
