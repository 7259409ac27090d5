"""``parkour-eval``: the recorded episodes re-simulate to the reported costs on the task's own
system (with drag too, and on every registered system), every policy meets the same seeded
episodes, the conditions come from the system's convention, the planner policies reach the
planner's cost, and the CLI's errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from shipped import TASK_IDS

from agents.common import envs, models, run_folder
from agents.evaluation.episodes import (
    CONDITIONS,
    Policy,
    condition_options,
    evaluate,
    load_policies,
    resimulate,
)
from agents.evaluation.tables import markdown_table
from parkour_gym.files import RunExistsError
from parkour_gym.tasks import make_task, task_entry
from planners import plan

#: The juggler's tasks that are registered (none before the juggler is added).
JUGGLER_TASKS = [t for t in ("juggle", "juggle-walk", "juggle-height") if t in TASK_IDS]


class ConstantActor:
    """A policy that always takes the same wrapped action (on the ParkourBot ``a = 0.9`` fails at
    impact 1); a number fills every action component."""

    def __init__(self, action, size: int = 1):
        self.action = np.broadcast_to(np.asarray(action, np.float32), (size,)).copy()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.action, state


def constant(name, action, task="climb"):
    size = envs.make_env(task).action_space.shape[0]
    return Policy(name=name, kind="learned", source=name, task=task, group=name,
                  model=ConstantActor(action, size))


def assert_resimulates(results, env_kwargs=None):
    """Every episode of ``results`` re-simulates to its recorded cost within 1e-9."""
    env_kwargs = results["meta"]["env_kwargs"] if env_kwargs is None else env_kwargs
    for episode in results["episodes"]:
        cost, trajectory = resimulate(episode, env_kwargs)
        assert abs(cost - episode["cost"]) <= 1e-9, (episode["policy"], episode["condition"],
                                                     cost, episode["cost"])
        assert trajectory.n_impacts == episode["impacts"]


@pytest.fixture(scope="module")
def results():
    policies = [*load_policies(["planner", "mpc"]), constant("flat", -0.2), constant("bad", 0.9),
                constant("flat", -0.2, task="bounce")]
    return evaluate(policies, ["bounce", "climb"], n_episodes=3, seed=7)


def test_every_episode_is_recorded_and_resimulates_to_its_cost(results):
    keys = {"policy", "task", "condition", "seed", "inputs", "actions", "cost", "failure", "x0",
            "energies"}
    assert len(results["episodes"]) == (2 * 2 + 3) * (1 + 3 * 3)
    failures = 0
    for episode in results["episodes"]:
        assert keys <= set(episode)
        # the full inputs [theta, E] of every impact, the failed one's included
        assert np.shape(episode["inputs"]) == (episode["impacts"] + (episode["failure"] is not None), 2)
        assert episode["actions"] == [u[0] for u in episode["inputs"]]
        assert episode["energies"] == [u[1] for u in episode["inputs"]]
        cost, trajectory = resimulate(episode, results["meta"]["env_kwargs"])
        assert cost == pytest.approx(episode["cost"], rel=1e-9, abs=1e-14)
        failures += episode["failure"] is not None
    assert failures >= 10  # the "bad" policy fails every episode
    assert all(e["failure"] == "rebound_into_wall" for e in results["episodes"] if e["policy"] == "bad")


def test_resimulation_survives_a_json_round_trip(results, tmp_path):
    path = tmp_path / "evaluation.json"
    path.write_text(json.dumps(results))
    loaded = json.loads(path.read_text())
    for episode in loaded["episodes"][::7]:
        assert resimulate(episode, loaded["meta"]["env_kwargs"])[0] == pytest.approx(episode["cost"],
                                                                                     rel=1e-9, abs=1e-14)


def test_policies_meet_the_same_seeded_episodes(results):
    starts = {}
    for e in results["episodes"]:
        starts.setdefault((e["task"], e["condition"], e["seed"]), set()).add(tuple(e["x0"]))
    assert all(len(s) == 1 for s in starts.values())
    noisy = [e for e in results["episodes"] if e["condition"] == "start" and e["task"] == "climb"]
    assert len({tuple(e["x0"]) for e in noisy}) == 3  # seeds 7, 8, 9 differ
    energies = {}
    for e in results["episodes"]:
        if e["condition"] == "energy" and e["failure"] is None:
            energies.setdefault((e["task"], e["seed"]), []).append(e["energies"])
    for draws in energies.values():
        assert np.allclose(draws, draws[0])


@pytest.mark.parametrize("task", ["bounce", "climb"])
@pytest.mark.parametrize("policy", ["planner", "mpc"])
def test_planner_policies_reach_the_planner_cost_on_the_nominal_task(results, task, policy):
    expected = plan(make_task(task)).cost
    (row,) = [m for m in results["metrics"]
              if (m["task"], m["policy"], m["condition"]) == (task, policy, "nominal")]
    assert row["mean"] == pytest.approx(expected, rel=1e-3, abs=1e-10)
    assert row["success_rate"] == 1.0 and row["failures"] == {}


def test_metrics_and_table(results):
    (bad,) = [m for m in results["metrics"] if m["policy"] == "bad" and m["condition"] == "both"]
    assert bad["failures"] == {"rebound_into_wall": 3} and bad["success_rate"] == 0.0
    assert bad["mean"] == pytest.approx(6.0)  # penalty 1 for each of the 6 impacts not flown
    for m in results["metrics"]:
        assert m["q25"] <= m["median"] <= m["q75"] and m["decision_ms"] >= 0
    table = markdown_table(results)
    assert table.count("\n| climb | planner |") == 4 and "rebound_into_wall 3" in table
    assert "| climb | energy | bad | 6 |" in table  # the policy-vs-planner table
    assert "worse than planner; worse than mpc" in table
    assert set(results["meta"]["conditions"]) == set(CONDITIONS)
    # the options each condition used, per task: the ParkourBot's evaluation noise
    assert results["meta"]["conditions"]["energy"]["climb"] == {"start_noise": 0.0, "energy_noise": 0.02}
    assert results["meta"]["conditions"]["both"]["bounce"] == {"start_noise": 0.05, "energy_noise": 0.02}
    assert results["meta"]["conditions"]["nominal"]["bounce"] == {"start_noise": 0.0, "energy_noise": 0.0}
    assert results["meta"]["task_env_kwargs"]["climb"] == {"action_mode": "toward_wall"}


def test_conditions_come_from_the_system_convention():
    for task in TASK_IDS:
        convention = task_entry(task).convention
        start, noise = convention.evaluation_noise
        assert condition_options(task, "nominal") == {"start_noise": 0.0, convention.noise_keyword: 0.0}
        assert condition_options(task, "start") == {"start_noise": start, convention.noise_keyword: 0.0}
        assert condition_options(task, "energy") == {"start_noise": 0.0, convention.noise_keyword: noise}
        assert condition_options(task, "both") == {"start_noise": start, convention.noise_keyword: noise}
    assert condition_options("climb", "both") == {"start_noise": 0.05, "energy_noise": 0.02}
    with pytest.raises(ValueError, match="unknown condition"):
        condition_options("climb", "windy")
    with pytest.raises(ValueError, match="unknown task"):
        condition_options("jump", "nominal")


def test_episodes_with_drag_resimulate_on_the_drag_system():
    """With ``drag`` in the env keywords the record re-simulates on the integrated flight, not the
    drag-free one (which gives another cost), nominal and noisy, feasible and failed."""
    results = evaluate([*load_policies(["planner"]), constant("bad", 0.9, task="bounce")], ["bounce"],
                       ["nominal", "energy", "both"], n_episodes=2, seed=3, env_kwargs={"drag": 0.05})
    assert results["meta"]["env_kwargs"] == {"drag": 0.05}
    assert_resimulates(results)
    feasible = [e for e in results["episodes"] if e["failure"] is None]
    assert len(feasible) == 5 and all(e["policy"] == "planner" for e in feasible)
    assert all(e["failure"] == "rebound_into_wall" for e in results["episodes"] if e["policy"] == "bad")
    # the drag-free physics would not reproduce the recorded costs
    for episode in feasible:
        assert abs(resimulate(episode, {})[0] - episode["cost"]) > 1e-3


@pytest.mark.parametrize("task", TASK_IDS)
def test_every_registered_task_evaluates_and_resimulates(task):
    """The agents work on every system unchanged: planner policies and a constant action under
    every condition, each episode re-simulating to its cost on the task's own system."""
    results = evaluate([*load_policies(["planner", "mpc"]), constant("zero", 0.0, task=task)],
                       [task], n_episodes=2, seed=1)
    assert len(results["episodes"]) == 3 * (1 + 3 * 2)
    assert_resimulates(results)
    system = make_task(task).system
    for episode in results["episodes"]:
        assert np.shape(episode["inputs"])[1:] == (len(system.input_names),)
    nominal = {m["policy"]: m for m in results["metrics"] if m["condition"] == "nominal"}
    assert nominal["planner"]["failures"] == {}
    assert nominal["planner"]["mean"] == pytest.approx(plan(make_task(task)).cost, rel=1e-3, abs=1e-9)


@pytest.mark.skipif(not JUGGLER_TASKS, reason="the juggler is not registered")
@pytest.mark.parametrize("task", JUGGLER_TASKS)
def test_juggler_episodes_resimulate_under_restitution_noise(task):
    """The juggler's ``energy`` condition is restitution noise; every episode re-simulates."""
    results = evaluate([*load_policies(["planner", "mpc"]), constant("zero", 0.0, task=task)],
                       [task], n_episodes=3, seed=5)
    assert_resimulates(results)
    assert results["meta"]["conditions"]["energy"][task] == {"start_noise": 0.0,
                                                             "restitution_noise": 0.02}
    system = make_task(task).system
    e = system.input_names.index("e")
    by_seed = {}
    for episode in results["episodes"]:
        restitution = [u[e] for u in episode["inputs"]]
        if episode["condition"] in ("nominal", "start"):
            assert restitution == [0.8] * len(restitution)
        else:  # noisy, the same draws for every policy (impact for impact, while both fly)
            assert max(abs(r - 0.8) for r in restitution) > 1e-4
            by_seed.setdefault((episode["condition"], episode["seed"]), []).append(restitution)
    for draws in by_seed.values():
        shortest = min(len(d) for d in draws)
        assert all(d[:shortest] == draws[0][:shortest] for d in draws)


def test_eval_cli_writes_json_table_and_figures(tmp_path):
    out = tmp_path / "eval"
    proc = subprocess.run([sys.executable, "-m", "agents.evaluation.evaluate", "planner", "--tasks", "climb",
                           "--n-episodes", "2", "--out", str(out)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "| climb | planner | nominal |" in proc.stdout
    assert "climb" in proc.stderr  # progress lines
    assert (out / "table.md").read_text() in proc.stdout
    assert {p.name for p in out.glob("*.png")} == {"trajectories-climb.png", "costs-climb.png"}
    assert json.loads((out / "evaluation.json").read_text())["episodes"]
    table = (out / "table.md").read_text()
    again = subprocess.run([sys.executable, "-m", "agents.evaluation.evaluate", "planner", "--tasks", "climb",
                            "--conditions", "nominal", "--out", str(out)], capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 2 and "already exists" in again.stderr
    assert "Traceback" not in again.stderr and (out / "table.md").read_text() == table


@pytest.mark.parametrize("args, message", [
    (["nothing-here"], "is neither one of planner, mpc"),
    (["planner", "--tasks", "jump"], "unknown task"),
    (["planner", "--n-episodes", "0"], "--n-episodes must be >= 1"),
])
def test_eval_cli_bad_input(tmp_path, args, message):
    proc = subprocess.run([sys.executable, "-m", "agents.evaluation.evaluate", *args,
                           "--out", str(tmp_path / "e")], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_a_planner_that_cannot_be_built_is_refused_before_any_episode(tmp_path):
    """robust-mpc's own check (a relative spread around a model value of 0) refuses it before
    the planner listed first flies an episode: one line, no progress line, no folder."""
    proc = subprocess.run([sys.executable, "-m", "agents.evaluation.evaluate", "planner", "robust-mpc",
                           "--tasks", "bounce", "--conditions", "nominal", "--parameter-spread",
                           "drag=0.1", "--out", str(tmp_path / "e")], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and proc.stderr.splitlines() == [
        "parkour-eval: error: --parameter-spread names drag, whose model value is 0: a relative "
        "spread around 0 draws no robust-mpc scenario"], proc.stderr
    assert not (tmp_path / "e").exists()


def test_compare_refuses_a_robust_spread_around_zero_before_training(tmp_path, capsys):
    """The same check in parkour-compare, whose robust-mpc takes ``--parameter-noise`` as its
    spread: refused before the first run trains, not after it."""
    from agents.evaluation.compare import main

    with pytest.raises(SystemExit) as err:
        main(["--tasks", "bounce", "--parameter-noise", "drag=0.1", "--out", str(tmp_path / "c")])
    assert err.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "parkour-compare: error: --parameter-noise names drag, whose model value is 0: a relative "
        "spread around 0 draws no robust-mpc scenario"]
    assert not (tmp_path / "c").exists()


def test_run_folder_of_another_algo_is_loaded_by_its_class(tmp_path):
    """Imitation runs (algo bc/dagger) save a PPO model and load like any run folder."""
    from stable_baselines3 import PPO

    env = envs.make_env("bounce")
    folder = run_folder.new_run_folder(tmp_path / "bc")
    models.save_run(folder, PPO("MlpPolicy", env, n_steps=32, batch_size=32),
                    {"task": "bounce", "algo": "bc"},
                    {"task": "bounce", "algo": "bc", "seed": 0, "env_steps": 0, "wall_time": 0.0,
                     "final_eval_cost": 1.0})
    (policy,) = load_policies([str(folder)])
    assert (policy.name, policy.task, policy.kind) == ("bc", "bounce", "learned")
    with pytest.raises(RunExistsError):
        run_folder.new_run_folder(folder)


def test_several_seeds_of_one_algo_get_an_aggregate_table():
    policies = [Policy(name=f"flat-s{seed}", kind="learned", source="x", task="climb", group="flat",
                       model=ConstantActor(action), summary={"seed": seed, "env_steps": 10})
                for seed, action in ((0, -0.2), (1, -0.25))]
    results = evaluate(policies, conditions=["nominal", "energy"], n_episodes=2)
    table = markdown_table(results)
    assert "| climb | flat | energy | 2 |" in table  # seeds-aggregated row
    assert "x planner" not in table  # no planner evaluated: no policy-vs-planner table


def test_a_run_that_cannot_act_in_the_evaluation_env_is_refused(tmp_path):
    from stable_baselines3 import PPO

    env = envs.make_env("bounce")
    summary = {"task": "bounce", "algo": "ppo", "seed": 0, "env_steps": 0, "wall_time": 0.0,
               "final_eval_cost": 1.0}
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32)
    other = models.save_run(run_folder.new_run_folder(tmp_path / "n4"), model,
                          {"task": "bounce", "algo": "ppo", "env_kwargs": {"n_impacts": 4}}, summary)
    noisy = models.save_run(run_folder.new_run_folder(tmp_path / "noisy"), model,
                          {"task": "bounce", "algo": "ppo",
                           "env_kwargs": {"penalty": 20.0, "energy_noise": 0.02}}, summary)
    with pytest.raises(ValueError, match="n_impacts=4"):
        evaluate(load_policies([str(other)]), conditions=["nominal"])
    with pytest.raises(ValueError, match="not among the tasks evaluated"):
        evaluate(load_policies([str(noisy)]), tasks=["climb"], conditions=["nominal"])
    assert evaluate(load_policies([str(noisy)]), conditions=["nominal"])["episodes"]


def test_the_versus_table_has_a_column_pair_per_planner_evaluated():
    from agents.evaluation.tables import versus_table

    def metric(policy, kind, mean):
        return {"task": "bounce", "policy": policy, "condition": "energy", "kind": kind,
                "mean": mean, "median": mean}

    results = {"metrics": [metric("planner", "planner", 2.0), metric("robust-mpc", "planner", 4.0),
                           metric("ppo", "learned", 1.0)],
               "episodes": [{"task": "bounce", "policy": p, "condition": "energy", "seed": s, "cost": c}
                            for p, c in (("planner", 2.0), ("robust-mpc", 4.0), ("ppo", 1.0))
                            for s in range(3)]}
    header, rule, row = versus_table(results).splitlines()
    assert header.count("|") == rule.count("|") == row.count("|") == 11  # 10 columns
    assert "wins vs robust-mpc" in header and "wins vs mpc" not in header
    assert row.endswith("| beats planner; beats robust-mpc |") and "0.25 / 0.25" in row
