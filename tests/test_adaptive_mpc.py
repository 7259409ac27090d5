"""adaptive-mpc and the model a planner is given: the parameter fit of
:mod:`planners.estimation` on synthetic climb impacts (a world with ``m = 1.3`` recovered, a
world equal to the model left at the model), adaptive-mpc's episodes in that world (its
estimates in the episode record, its cost between mpc's on the nominal and on the true model),
``model=`` reaching the planner, and the one-line refusals of ``--world``, ``--model`` and
``--parameter-noise``."""

from __future__ import annotations

import numpy as np
import pytest
from test_hostile_messages import in_process_error

from agents.common import envs
from agents.evaluation import compare, evaluate
from agents.evaluation.episodes import Policy, run_episode
from agents.evaluation.episodes import evaluate as evaluate_policies
from agents.evaluation.planner_policy import PlannerPolicy
from parkour_gym.tasks import make_task
from planners import plan
from planners.estimation import ObservedImpact, fit_parameters

WORLD = {"m": 1.3}


def synthetic_impacts(world: dict, count: int) -> list[ObservedImpact]:
    """``count`` impacts of the climb's nominal plan flown in ``world``, observed as float32."""
    task = make_task("climb")
    flown = task.system.with_params(**world)
    controls = plan(task).x
    x, out = np.array(task.x0, dtype=float), []
    for k in range(1, count + 1):
        u = np.array(task.system.impact_inputs(k, controls[k - 1]), dtype=float)
        x_plus = np.array(flown.step(k, x.tolist(), u.tolist())[2])
        out.append(ObservedImpact(k, x.astype(np.float32).astype(float), u,
                                  x_plus.astype(np.float32).astype(float)))
        x = x_plus
    return out


@pytest.mark.parametrize("names", [("m",), ("m", "g", "l", "d")])
def test_the_fit_recovers_the_world_mass_from_its_impacts(names):
    system = make_task("climb").system
    prior = {name: system.world_values()[name] for name in names}
    impacts = synthetic_impacts(WORLD, 3)
    estimate = None
    for j in range(1, 4):
        estimate = fit_parameters(system, impacts[:j], prior, dict.fromkeys(names, 0.3), start=estimate)
        assert abs(estimate["m"] - 1.3) < 1e-4 * 1.3, (j, estimate)
    for name in names[1:]:  # the parameters the world shares with the model stay
        assert abs(estimate[name] - prior[name]) < 1e-4 * abs(prior[name]), estimate


def test_the_fit_stays_at_the_model_when_the_world_is_the_model():
    system = make_task("climb").system
    estimate = fit_parameters(system, synthetic_impacts({}, 3), {"m": 1.0}, {"m": 0.3})
    assert abs(estimate["m"] - 1.0) < 1e-6, estimate


def test_the_noise_weighting_keeps_a_confounded_estimate_near_the_prior():
    """The ParkourBot's mass enters only as ``E / m``: weighing an energy noise of 0.02 that the
    impacts do not have leaves the estimate between the prior and the world (docs)."""
    system = make_task("climb").system
    estimate = fit_parameters(system, synthetic_impacts(WORLD, 1), {"m": 1.0}, {"m": 0.3},
                              noise_std=0.02)
    assert 1.0 < estimate["m"] < 1.3 - 0.01, estimate


@pytest.fixture(scope="module")
def world_episodes():
    """One nominal climb episode in the world ``m = 1.3`` of mpc, mpc given the world and
    adaptive-mpc: name -> (record, policy)."""
    env = envs.make_env("climb", {"world": WORLD})
    out = {}
    for name, mode, model in (("mpc", "mpc", None), ("mpc-true", "mpc", WORLD),
                              ("adaptive-mpc", "adaptive-mpc", None)):
        policy = PlannerPolicy(env, mode=mode, model=model)
        out[name] = (run_episode(env, policy, 0, {}), policy)
    env.close()
    return out


def test_adaptive_mpc_learns_the_mass_and_beats_mpc_on_the_nominal_model(world_episodes):
    record, policy = world_episodes["adaptive-mpc"]
    assert record["failure"] is None
    estimates = record["estimates"]
    assert len(estimates) == record["impacts"] and estimates[0]["m"] == 1.0
    assert abs(estimates[3]["m"] - 1.3) < 0.01 * 1.3, estimates[3]
    assert record["world"]["m"] == 1.3
    nominal, true = world_episodes["mpc"][0]["cost"], world_episodes["mpc-true"][0]["cost"]
    assert record["cost"] < nominal and record["cost"] <= 1.5 * true, (record["cost"], nominal, true)
    assert "estimates" not in world_episodes["mpc"][0]


def test_the_aims_table_of_docs_adaptive_mpc_is_what_the_code_flies(world_episodes):
    """docs/adaptive-mpc.md's table (J at the digits printed, the failure, the estimates) is
    these episodes flown again with the code as it is."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "adaptive-mpc.md").read_text()
    rows = [line.split("|")[1:-1] for line in text.splitlines() if line.startswith("| ")]
    printed = {(cells[0].strip(), "world" in cells[1]): cells for cells in rows
               if cells[0].strip() in ("mpc", "adaptive-mpc") and len(cells) == 5}
    flown = {("mpc", False): "mpc", ("mpc", True): "mpc-true", ("adaptive-mpc", False): "adaptive-mpc"}
    assert set(printed) == set(flown), printed
    for key, name in flown.items():
        record = world_episodes[name][0]
        cells = printed[key]
        assert cells[2].strip() == f"{record['cost']:.3g}", (name, cells[2], record["cost"])
        assert cells[3].strip() == ("none" if record["failure"] is None else record["failure"])
    shown = [float(v) for v in printed[("adaptive-mpc", False)][4].split(",")]
    estimates = world_episodes["adaptive-mpc"][0]["estimates"]
    assert shown == [float(f"{e['m']:.8g}") for e in estimates[:len(shown)]], (shown, estimates)


def test_adaptive_mpc_in_the_model_world_is_mpc():
    env = envs.make_env("climb")
    mpc = run_episode(env, PlannerPolicy(env, mode="mpc"), 0, {})
    policy = PlannerPolicy(env, mode="adaptive-mpc", parameter_spread={"m": 0.3})
    adaptive = run_episode(env, policy, 0, {})
    env.close()
    assert all(abs(e["m"] - 1.0) < 1e-6 for e in adaptive["estimates"]), adaptive["estimates"]
    assert abs(adaptive["cost"] - mpc["cost"]) < 1e-9 * max(mpc["cost"], 1e-12)


def test_the_model_given_reaches_the_planner():
    """The open-loop planner given the world's model plans the world's optimum: its episode in
    that world costs what the planner finds on the world's task."""
    results = evaluate_policies([Policy("planner", "planner", "planner")], ["climb"], ["nominal"],
                                world=WORLD, model=WORLD)
    optimum = plan(make_task("climb").with_params(**WORLD)).cost
    episode = results["episodes"][0]
    assert abs(episode["cost"] - optimum) < 1e-9 + 1e-6 * optimum, (episode["cost"], optimum)
    assert results["meta"]["world"] == WORLD and results["meta"]["model"] == WORLD
    nominal = evaluate_policies([Policy("planner", "planner", "planner")], ["climb"], ["nominal"],
                                world=WORLD)["episodes"][0]["cost"]
    assert nominal > episode["cost"] + 1e-6


@pytest.mark.parametrize("flags, words", [
    (["--world", "x=1"], "--world names 'x', which is not a physical parameter"),
    (["--world", "m=-1"], "--world parameter 'm' must be > 0"),
    (["--model", "m=0"], "--model parameter 'm' must be > 0"),
    (["--parameter-noise", "m=-0.1"], "--parameter-noise['m'] must be a finite number >= 0"),
    (["--parameter-noise", "m=inf"], "the value must be finite"),
    (["--world", "m1.3"], "'m1.3' is not NAME=VALUE"),
    (["--model", "m=1,m=2"], "m is given twice"),
])
def test_mismatch_flags_are_one_line_errors(capsys, tmp_path, flags, words):
    err = in_process_error(capsys, evaluate.main,
                           ["adaptive-mpc", "--tasks", "climb", "--out", tmp_path / "e", *flags],
                           "parkour-eval")
    assert words in err, err
    assert not (tmp_path / "e").exists()
    err = in_process_error(capsys, compare.main, ["--tasks", "climb", "--out", tmp_path / "c", *flags],
                           "parkour-compare")
    assert words in err, err
    assert not (tmp_path / "c").exists()


def test_the_setup_makes_the_fits_first_call(monkeypatch):
    """adaptive-mpc's construction fits once (the nominal plan's first impact as the model
    flies it: the kernels' first calls, docs/adaptive-mpc.md), mpc's never; the fit leaves
    nothing behind (the episode's estimates start at the prior)."""
    from agents.evaluation import planner_policy

    calls = []

    def counted(system, impacts, *args, **kwargs):
        calls.append([i.k for i in impacts])
        return fit_parameters(system, impacts, *args, **kwargs)

    monkeypatch.setattr(planner_policy, "fit_parameters", counted)
    env = envs.make_env("climb", {"world": WORLD})
    PlannerPolicy(env, mode="mpc")
    assert calls == []
    policy = PlannerPolicy(env, mode="adaptive-mpc", parameter_spread={"m": 0.3})
    assert calls == [[1]] and policy.estimates == {}
    record = run_episode(env, policy, 0, {})
    env.close()
    # the setup's fit, then one after each impact seen before the last decision
    assert record["estimates"][0] == {"m": 1.0} and len(calls) == record["impacts"]
