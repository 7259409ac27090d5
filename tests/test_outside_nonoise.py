"""A system from outside the package that declares no impact-noise input, through every command
(docs/systems.md, "A system without impact noise"): ``tests/outside_system_nonoise.py``, a ball
on a paddle in closed form, loaded with ``--import``. Each command runs as a user runs it, a
subprocess into a temporary folder, with tiny budgets; the one training run is shared.

On such a system the noisy conditions are its start noise alone, robust-mpc plans against no
impact noise, the ``-noise`` agents train under the start noise (each said in one line before
any work), and an impact-noise std above 0 is refused in one line (env, vector env, JAX twin,
``--noise-levels``). Like tests/test_outside_system.py, this module never imports the outside
system itself, so the other tests' task tables stay the built-in ones.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from test_outside_system import command, one_line_error

from parkour_gym import plugins
from parkour_gym.tasks import task_ids

OUTSIDE = Path(__file__).resolve().parent / "outside_system_nonoise.py"
TASK, ENV_ID = "ball-heights", "BallHeights-v0"
#: The task's start and its systems' evaluation start-noise std (the convention's default).
X0, START_NOISE = [1.0, 0.0], 0.05
#: The first words of the line parkour-eval and parkour-compare say before any work.
NOTE = f"{TASK}: its system declares no impact-noise input: "
REFUSED = f"the system of task '{TASK}' declares no impact-noise input"


def script(text: str, cwd: Path, env: dict | None = None) -> str:
    """Run ``text`` in a fresh interpreter that imports the outside system first; its stdout."""
    prelude = f"from parkour_gym.plugins import import_systems\nimport_systems([{str(OUTSIDE)!r}])\n"
    proc = subprocess.run([sys.executable, "-c", prelude + text], capture_output=True, text=True,
                          cwd=cwd, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """One tiny PPO run on the task (64 env steps), shared by the commands that read a run."""
    folder = tmp_path_factory.mktemp("nonoise") / "run"
    proc = command("parkour-train", "--import", OUTSIDE, "--task", TASK, "--algo", "ppo",
                   "--timesteps", 64, "--n-envs", 2, "--hyperparams", "n_steps=32", "batch_size=32",
                   "--eval-freq", 0, "--n-eval-episodes", 1, "--no-progress", "--out", folder,
                   cwd=folder.parent)
    assert proc.returncode == 0, proc.stderr
    return folder


def test_the_system_is_not_registered_by_parkour_gym():
    assert TASK not in task_ids()
    assert str(OUTSIDE) not in plugins.imported()


def test_impact_noise_is_one_line_refused_by_every_env(tmp_path):
    """``reset(options={"impact_noise": s > 0})``, the keyword and the JAX twin's params: a
    ValueError naming that the system has no impact-noise input; 0 passes, and the env refused
    is unchanged (its episode flies on)."""
    out = script(f"""
import gymnasium as gym, jax, numpy as np
import parkour_gym.jax as pj

def refused(call):
    try:
        call()
    except ValueError as exc:
        return str(exc)
    raise AssertionError("not refused")

env = gym.make({ENV_ID!r})
env.reset(seed=0)
print(refused(lambda: env.reset(seed=0, options={{"impact_noise": 0.02}})))
print(refused(lambda: gym.make({ENV_ID!r}, impact_noise=0.02)))
vec = gym.make_vec({ENV_ID!r}, num_envs=3, vectorization_mode="vector_entry_point")
print(refused(lambda: vec.reset(seed=0, options={{"impact_noise": 0.5}})))
twin, params = pj.make({ENV_ID!r})
print(refused(lambda: twin.reset(jax.random.key(0), params._replace(impact_noise=0.02))))
obs, reward, terminated, truncated, info = env.step(np.array([0.5], np.float32))
assert info["impact"] == 1 and info["failure"] == 0 and np.isfinite(reward)
obs, info = env.reset(seed=0, options={{"impact_noise": 0.0, "start_noise": 0.0}})
assert info["state"].tolist() == {X0!r}
vec.reset(seed=0, options={{"impact_noise": 0.0}})
twin.reset(jax.random.key(0), params)
""", tmp_path)
    lines = out.strip().splitlines()
    assert [line.split(":")[0] for line in lines] == [
        "reset option impact_noise = 0.02", "impact_noise = 0.02", "reset option impact_noise = 0.5",
        "params.impact_noise = 0.02"]
    assert all(REFUSED in line for line in lines), lines


def test_robust_planning_without_a_noise_input_is_its_parameter_scenarios(tmp_path):
    """``planners.robust`` on the system: the scenario cost is the mean of the scenarios' own
    costs (each flown by ``Task.with_params(...).rollout``, an independent form), the margin is
    none (nothing of an impact is perturbed), and a noise std above 0 is refused."""
    out = script("""
import numpy as np
import planners
from parkour_gym.tasks import make_task
from planners.robust import ScenarioProblem, robust_plan

task = make_task("ball-heights")
controls = planners.plan(task).x
draws = [{"e": 0.7}, {"e": 0.85}, {"e": 0.9}]
problem = ScenarioProblem(task, 0.0, np.zeros((3, task.n_impacts)), margin=3.0, params=draws)
z = controls.ravel()
own = np.mean([task.with_params(**d).cost(controls) for d in draws])
assert np.isclose(problem.value(z), own, rtol=1e-12, atol=0), (problem.value(z), own)
assert problem.value(z) > 1e-3  # the nominal plan misses the targets in the other worlds
assert len(problem.groups) == 3  # no margin scenarios
result = robust_plan(task, 0.0, np.zeros((3, task.n_impacts)), [controls], params=draws, maxiter=20)
assert result.cost < problem.value(z) - 0.05, (result.cost, problem.value(z))
assert np.isclose(result.cost, np.mean([task.with_params(**d).cost(result.x) for d in draws]), rtol=1e-12)
try:
    ScenarioProblem(task, 0.02, np.zeros((0, task.n_impacts)))
except ValueError as exc:
    print(exc)
""", tmp_path)
    assert out.strip() == ("noise_std = 0.02: the system of task 'ball-heights' declares no noise "
                           "input; plan it with noise_std 0")


def test_parkour_plan_solves_it(tmp_path):
    proc = command("parkour-plan", "--import", OUTSIDE, "--task", TASK, "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["success"] and out["cost"] < 1e-9 < out["initial_cost"]  # 3 speeds, 3 targets
    assert len(out["controls"]) == 3


def test_parkour_train_trains_it_and_refuses_impact_noise(run, tmp_path):
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["task"] == TASK and config["env_id"] == ENV_ID
    proc = command("parkour-train", "--import", OUTSIDE, "--task", TASK, "--algo", "ppo",
                   "--timesteps", 64, "--env-kwargs", "impact_noise=0.02", "--out", tmp_path / "x",
                   cwd=tmp_path)
    assert REFUSED in one_line_error(proc, "parkour-train")
    assert not (tmp_path / "x").exists()


def test_parkour_eval_flies_every_policy_and_condition(run, tmp_path):
    """The note first; energy and both are the start noise (the start condition's episodes,
    seed for seed); robust-mpc flies; no record carries an impact-noise input."""
    proc = command("parkour-eval", "--import", OUTSIDE, run, "planner", "mpc", "robust-mpc",
                   "adaptive-mpc", "--n-episodes", 2, "--no-figures", "--out", tmp_path / "eval",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    first = proc.stderr.splitlines()[0]
    assert first.startswith(NOTE) and "energy and both fly its start noise alone" in first, first
    assert "robust-mpc plans against no impact noise" in first and "ppo-noise" not in first
    results = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    conditions = results["meta"]["conditions"]
    assert conditions["nominal"][TASK] == {"start_noise": 0.0}
    assert conditions["start"][TASK] == conditions["energy"][TASK] == conditions["both"][TASK] == {
        "start_noise": START_NOISE}
    episodes = results["episodes"]
    assert {(e["policy"], e["condition"]) for e in episodes} == {
        (p, c) for p in ("ppo", "planner", "mpc", "robust-mpc", "adaptive-mpc")
        for c in ("nominal", "start", "energy", "both")}
    starts = {(e["policy"], e["condition"], e["seed"]): e["x0"] for e in episodes}
    for (policy, condition, seed), x0 in starts.items():
        assert (x0 == X0) == (condition == "nominal"), (policy, condition, x0)
        if condition != "nominal":
            assert x0 == starts[(policy, "start", seed)]
    assert not any("energies" in e for e in episodes)
    robust = [e for e in episodes if e["policy"] == "robust-mpc"]
    assert all(e["failure"] is None and e["cost"] < 1e-9 for e in robust)


def test_parkour_eval_robust_mpc_plans_against_a_parameter_spread(tmp_path):
    """With ``--parameter-noise`` its worlds vary, and robust-mpc plans against that spread (its
    parameter scenarios): the episodes record the worlds flown."""
    proc = command("parkour-eval", "--import", OUTSIDE, "robust-mpc", "--tasks", TASK,
                   "--conditions", "both", "--n-episodes", 2, "--parameter-noise", "e=0.1",
                   "--no-figures", "--quiet", "--out", tmp_path / "eval", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    results = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    worlds = [e["world"]["e"] for e in results["episodes"]]
    assert len(set(worlds)) == 2 and all(w != 0.8 for w in worlds)
    assert all(e["failure"] is None for e in results["episodes"])


def test_parkour_compare_runs_its_whole_grid(tmp_path):
    """The default planners (robust-mpc among them) and ppo-noise, which trains under the
    start noise alone; the note is the first line."""
    proc = command("parkour-compare", "--import", OUTSIDE, "--tasks", TASK, "--quick", "--no-progress",
                   "--out", tmp_path / "cmp", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    first = proc.stderr.splitlines()[0]
    assert first.startswith(NOTE) and first.endswith(
        f"ppo-noise trains under its start noise alone (start_noise {START_NOISE:g})"), first
    table = (tmp_path / "cmp" / "table.md").read_text()
    for policy in ("planner", "mpc", "robust-mpc", "ppo", "ppo-noise"):
        for condition in ("nominal", "start", "energy", "both"):
            assert f"| {TASK} | {policy} | {condition} |" in table
    config = yaml.safe_load((tmp_path / "cmp" / "runs" / f"{TASK}_ppo-noise_s0" / "config.yaml").read_text())
    assert config["env_kwargs"]["start_noise"] == START_NOISE and "impact_noise" not in config["env_kwargs"]
    job = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert job["training_noise"] == {TASK: {"start_noise": START_NOISE}}


def test_the_noise_curve_is_refused_before_any_work(tmp_path):
    proc = command("parkour-compare", "--import", OUTSIDE, "--tasks", TASK, "--backend", "jax",
                   "--noise-levels", "0,0.02", "--out", tmp_path / "x", cwd=tmp_path)
    line = one_line_error(proc, "parkour-compare")
    assert "declares no impact-noise input" in line and "--mismatch" in line
    assert not (tmp_path / "x").exists()


def test_parkour_dataset_and_imitate(run, tmp_path):
    """A dataset under ``both`` (its start noise alone, said first) replays exactly; parkour-imitate
    clones it, and DAgger trains on the task."""
    env = dict(os.environ, MINARI_DATASETS_PATH=str(tmp_path / "minari"))
    proc = command("parkour-dataset", "--import", OUTSIDE, "--env", ENV_ID, "--policy", "robust-mpc",
                   "--episodes", 2, "--condition", "both", "--dataset-id", "ball/heights/rmpc-v0",
                   "--check", cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith(f"[parkour-dataset] {NOTE}both fly its start noise alone"), lines[0]
    assert "replay: 2/2 episodes reproduce" in proc.stdout
    meta = json.loads(script("""
import json, minari
print(json.dumps(minari.load_dataset("ball/heights/rmpc-v0").storage.metadata["parkour_dataset"]))
""", tmp_path, env))
    assert meta["env_kwargs"] == {"start_noise": START_NOISE}
    for args in (["--dataset", "ball/heights/rmpc-v0"],
                 ["--task", TASK, "--algo", "dagger", "--episodes", 2, "--iterations", 2]):
        out = tmp_path / f"imitate-{len(args)}"
        proc = command("parkour-imitate", "--import", OUTSIDE, *args, "--gradient-steps", 10,
                       "--out", out, cwd=tmp_path, env=env)
        assert proc.returncode == 0, proc.stderr
        assert yaml.safe_load((out / "config.yaml").read_text())["task"] == TASK
