"""A system from outside the package through every command (docs/systems.md, "Your own system
through every command"): ``tests/outside_system.py``, a guard-only 3D bat juggler that
``parkour_gym`` does not register, loaded with ``--import``, ``PARKOUR_GYM_IMPORT`` or an entry
point. Every command runs as a user runs it: a subprocess into a temporary folder.

This module never imports the outside system itself, so the other tests' task tables stay the
built-in ones.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from parkour_gym import plugins
from parkour_gym.tasks import task_ids

OUTSIDE = Path(__file__).resolve().parent / "outside_system.py"
TASK, ENV_ID = "bat3d-walk", "Bat3D-Walk-v0"
BIN = Path(sys.executable).parent


def command(name: str, *args, cwd: Path, timeout: int = 600, env: dict | None = None):
    return subprocess.run([str(BIN / name), *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout, env=env)


def one_line_error(proc, prog: str) -> str:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), proc.stderr
    return lines[0]


def test_the_outside_system_is_not_registered_by_parkour_gym():
    assert TASK not in task_ids()
    assert str(OUTSIDE) not in plugins.imported()


def test_gym_make_of_its_ids_after_one_register_task(tmp_path):
    """Importing the module (one ``register_task``) registers every version's Gymnasium id with
    its defaults; no ``gym.register`` by hand."""
    script = f"""
import gymnasium as gym
import parkour_gym
from parkour_gym.plugins import import_systems
assert "{ENV_ID}" not in gym.registry
import_systems([{str(OUTSIDE)!r}])
import_systems([{str(OUTSIDE)!r}])  # once per process
env = gym.make("{ENV_ID}")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample() * 0)
v1 = gym.make("Bat3D-Walk-v1")
print(gym.spec("Bat3D-Walk-v1").kwargs["penalty"], v1.unwrapped.task.name,
      env.observation_space.contains(obs),
      "{ENV_ID}" in parkour_gym.ENV_IDS, "{TASK}" in parkour_gym.TASK_IDS)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["50.0", TASK, "True", "True", "True"]


def test_import_order_does_not_decide_whether_a_task_is_seen(tmp_path):
    """Every table is read when used: modules imported before the outside system see it."""
    script = f"""
from agents.common import envs
from parkour_gym import tasks
import parkour_gym
from planners.cli import build_parser
parser = build_parser()  # built before the import: its --task check reads the registry
from parkour_gym.plugins import import_systems
import_systems([{str(OUTSIDE)!r}])
assert envs.TASK_ENV_IDS[{TASK!r}] == {ENV_ID!r} and {TASK!r} in envs.TASK_IDS
assert {TASK!r} in tasks.TASK_IDS and parkour_gym.ENV_IDS["Bat3D-Walk-v1"] == {TASK!r}
assert envs.check_task({TASK!r}) == {TASK!r}
assert parser.parse_args(["--task", {TASK!r}]).task == {TASK!r}
print("ok")
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path,
                          timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


def test_a_task_without_a_threshold_succeeds_within_twice_its_optimal_cost():
    """``success_threshold=None``: ``max(1e-3, 2 J*)``, ``J*`` the default plan's cost; a set
    threshold (every built-in task's) is kept."""
    import dataclasses

    import planners
    from agents.evaluation.episodes import MIN_SUCCESS_THRESHOLD, success_threshold
    from parkour_gym.tasks import make_task, task_entry

    # the first impact cannot come before the drop's 0.45 s: J* > 0
    built_in = make_task("juggle", n_impacts=2, time_weight=1.0, time_targets=[0.3, 1.0])
    assert success_threshold(built_in) == built_in.success_threshold
    assert built_in.success_threshold == task_entry("juggle").success_threshold == 1e-3
    task = dataclasses.replace(built_in, success_threshold=None)
    optimum = planners.plan(task).cost
    assert optimum > MIN_SUCCESS_THRESHOLD / 2  # so the rule, not its floor, decides
    assert success_threshold(task) == pytest.approx(2 * optimum, rel=1e-9)
    solved = dataclasses.replace(make_task("juggle", n_impacts=2), success_threshold=None)
    assert planners.plan(solved).cost < 1e-6 and success_threshold(solved) == MIN_SUCCESS_THRESHOLD


def test_parkour_plan_with_import_plans_it(tmp_path):
    proc = command("parkour-plan", "--import", OUTSIDE, "--task", TASK, "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["task"] == TASK and out["success"]
    assert 0 < out["cost"] < out["initial_cost"]
    assert len(out["controls"]) == 3 * 3  # tilt-x, tilt-y, paddle speed at each of 3 impacts


def test_the_import_variable_loads_it_in_every_process(tmp_path):
    """What ``--import`` passes on to the processes a command starts."""
    env = dict(os.environ, **{plugins.IMPORT_VARIABLE: str(OUTSIDE)})
    script = f"import parkour_gym; print({TASK!r} in parkour_gym.TASK_IDS)"
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path,
                          env=env, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "True", proc.stderr


@pytest.mark.parametrize("name", ["parkour-plan", "parkour-train", "parkour-imitate", "parkour-tune"])
def test_an_unknown_task_names_the_known_ones_and_the_import_option(name, tmp_path):
    args = {"parkour-plan": ["--task", TASK], "parkour-train": ["--task", TASK],
            "parkour-imitate": ["--task", TASK, "--out", tmp_path / "x"],
            "parkour-tune": ["--task", TASK, "--algo", "ppo", "--trials", 1, "--timesteps", 10,
                             "--out", tmp_path / "x"]}[name]
    line = one_line_error(command(name, *args, cwd=tmp_path, timeout=120), name)
    assert f"unknown task '{TASK}'" in line and "climb" in line and "--import MODULE" in line
    assert not (tmp_path / "x").exists()


def test_an_unknown_env_id_names_the_import_option(tmp_path):
    from agents.data.datasets import DatasetError, check_env_id
    from parkour_gym.tasks import env_task

    for check, error in ((env_task, ValueError), (check_env_id, DatasetError)):
        with pytest.raises(error, match=r"unknown environment id 'Bat3D-Walk-v0'; choose one of "
                                        r"ParkourBot-BounceTerminal-v0, .*--import MODULE"):
            check(ENV_ID)


@pytest.mark.parametrize(("module", "word"), [
    ("no_such_module_xyz", "no module named 'no_such_module_xyz'"),
    ("missing.py", "no such file"),
    ("broken.py", "ZeroDivisionError: division by zero"),
])
def test_a_module_that_cannot_be_imported_is_one_line_naming_it(module, word, tmp_path):
    (tmp_path / "broken.py").write_text("x = 1 / 0\n")
    line = one_line_error(command("parkour-plan", "--task", "juggle", "--import", module, cwd=tmp_path,
                                  timeout=120), "parkour-plan")
    assert f"--import {module}" in line and word in line, line


@pytest.mark.parametrize(("name", "args"), [
    ("parkour-eval", ["planner", "--out", "e"]), ("parkour-compare", ["--out", "e"]),
    ("parkour-bench-env", []), ("parkour-bench-plan", []), ("parkour-paper", ["--out", "e"]),
    ("parkour-dataset", ["--env", ENV_ID, "--policy", "planner", "--episodes", 1, "--dataset-id", "a/b-v0"]),
])
def test_every_command_takes_import_before_any_work(name, args, tmp_path):
    line = one_line_error(command(name, *args, "--import", "no_such_module_xyz", cwd=tmp_path,
                                  timeout=120), name)
    assert "--import no_such_module_xyz: no module named 'no_such_module_xyz'" in line
    assert not (tmp_path / "e").exists()


def test_installed_entry_points_load_and_a_broken_one_warns_in_one_line(monkeypatch):
    group = plugins.ENTRY_POINT_GROUP
    points = [importlib.metadata.EntryPoint("fine", "colorsys", group),
              importlib.metadata.EntryPoint("broken", "no_such_plugin_xyz", group)]
    asked = []

    def entry_points(group):
        asked.append(group)
        return points

    monkeypatch.setattr(plugins.importlib.metadata, "entry_points", entry_points)
    monkeypatch.delitem(sys.modules, "colorsys", raising=False)
    monkeypatch.delenv(plugins.IMPORT_VARIABLE, raising=False)
    with pytest.warns(plugins.PluginWarning) as caught:
        plugins.load_plugins()
    assert asked == [group] and "colorsys" in sys.modules
    assert len(caught) == 1
    message = str(caught[0].message)
    assert "'broken' (no_such_plugin_xyz) failed to load: ModuleNotFoundError" in message
    assert "\n" not in message


def train_command(tmp_path, out, *extra):
    return command("parkour-train", "--import", OUTSIDE, "--task", TASK, "--algo", "ppo",
                   "--timesteps", 64, "--n-envs", 2, "--hyperparams", "n_steps=32", "batch_size=32",
                   "--eval-freq", 0, "--n-eval-episodes", 1, "--no-progress", "--out", out, *extra,
                   cwd=tmp_path)


@pytest.mark.slow
def test_the_walk_train_eval_compare_with_import(tmp_path):
    """docs/systems.md's walk: parkour-train, parkour-eval and parkour-compare on the outside
    system; its task has no success_threshold, so the evaluation uses twice the optimal plan's
    cost, and the planner's own plan succeeds."""
    proc = train_command(tmp_path, tmp_path / "run")
    assert proc.returncode == 0, proc.stderr
    config = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert config["task"] == TASK and config["env_id"] == ENV_ID

    proc = command("parkour-eval", "--import", OUTSIDE, tmp_path / "run", "planner", "--tasks", TASK,
                   "--conditions", "nominal", "--no-figures", "--quiet", "--out", tmp_path / "eval",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    results = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    threshold = results["meta"]["success_thresholds"][TASK]
    planner = [e for e in results["episodes"] if e["policy"] == "planner"]
    assert len(planner) == 1 and planner[0]["failure"] is None
    assert 0.0 < planner[0]["cost"] < threshold <= 2 * planner[0]["cost"] * (1 + 1e-6)
    assert planner[0]["cost"] > 1e-3  # the old default threshold (1e-3) would call it a failure
    assert {e["policy"] for e in results["episodes"]} == {"planner", "ppo"}

    proc = command("parkour-compare", "--import", OUTSIDE, "--tasks", TASK, "--quick", "--algos", "ppo",
                   "--noise-algos", "--conditions", "nominal", "--no-progress", "--out", tmp_path / "cmp",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = (tmp_path / "cmp" / "table.md").read_text()
    for policy in ("planner", "mpc", "ppo"):
        assert f"| {TASK} | {policy} | nominal |" in table


@pytest.mark.slow
def test_import_reaches_the_subprocvecenv_workers(tmp_path):
    """The workers are fresh processes: they find the outside task only through the import the
    command passed on (PARKOUR_GYM_IMPORT), as the parent did not hand them the registry."""
    env = {k: v for k, v in os.environ.items() if k != plugins.IMPORT_VARIABLE}
    proc = subprocess.run(
        [str(BIN / "parkour-train"), "--import", str(OUTSIDE), "--task", TASK, "--algo", "ppo",
         "--timesteps", "64", "--n-envs", "2", "--vec-env", "subproc", "--hyperparams", "n_steps=32",
         "batch_size=32", "--eval-freq", "0", "--n-eval-episodes", "1", "--no-progress",
         "--out", str(tmp_path / "run")], capture_output=True, text=True, cwd=tmp_path, env=env,
        timeout=600)
    assert proc.returncode == 0, proc.stderr
    config = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert config["vec_env"] == "subproc" and config["n_envs"] == 2
    assert len(list((tmp_path / "run" / "monitor").glob("*.monitor.csv"))) == 2
