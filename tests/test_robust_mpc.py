"""robust-mpc and the scenario planning behind it (:mod:`planners.robust`): the scenario cost's
exact gradient against finite differences, the margin the plans keep, determinism given the
seeds, no crash on the climb episodes where ``mpc`` rebounds into the wall, actions within the
action space, the juggler under restitution noise, and the refusals of bad arguments."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from dense_models import scenario_residuals
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shipped import TASK_IDS

from agents.common import envs
from agents.evaluation.episodes import condition_options, run_episode
from agents.evaluation.planner_policy import POLICY_NAMES, PlannerPolicy
from parkour_gym.tasks import make_task
from planners import plan
from planners.robust import ScenarioProblem, margin_draws, noisy_twin, recourse_draws, robust_plan

SIGMA = 0.02
#: Climb episodes (seeds of the ``energy`` condition) where mpc's last impact rebounds into the
#: wall: its one-impact tail optimum sits on the edge of the feasible set (measured, seeds 0-199:
#: 34, 48, 148, 166 and 186 with mpc's default re-solve budget, 13 seeds without it).
MPC_CRASH_SEEDS = (34, 48)


@pytest.fixture(scope="module")
def climb_env():
    return envs.make_env("climb")


@functools.cache
def nominal_plan(task: str):
    full = make_task(task)
    controls = plan(full).x
    return full, controls, full.rollout(controls)


def tail_problem(task: str, first: int, scenarios: int, seed: int, shift: float, recourse: bool):
    """``(problem, z, rng)``: the scenario problem of the nominal plan's tail from impact
    ``first`` (at most the task's last), ``scenarios`` standard-normal draws (or, with
    ``recourse``, Gauss-Hermite nodes of the first impact's noise), at the plan's controls
    shifted by ``shift`` standard-normal noise."""
    full, controls, trajectory = nominal_plan(task)
    first = min(first, full.n_impacts)
    rng = np.random.default_rng(seed)
    start = trajectory.x0 if first == 1 else trajectory.x_plus[first - 2]
    tail = full.with_start(start, first_impact=first)
    if recourse:
        draws, weights = recourse_draws(tail.n_impacts, max(scenarios, 1))
    else:
        draws, weights = rng.standard_normal((scenarios, tail.n_impacts)), None
    problem = ScenarioProblem(tail, SIGMA, draws, weights=weights, recourse=recourse)
    return problem, problem.variables(controls[first - 1:]) + shift * rng.standard_normal(problem.size), rng


@settings(max_examples=20)
@given(task=st.sampled_from(["bounce", "climb"]), first=st.integers(1, 5), scenarios=st.integers(0, 6),
       seed=st.integers(0, 2**16), shift=st.floats(-0.05, 0.05), recourse=st.booleans())
def test_scenario_gradient_matches_finite_differences(task, first, scenarios, seed, shift, recourse):
    """``D J_bar = R^T r`` from the batched exact derivatives, against central differences of
    ``J_bar`` itself (the same draws: common random numbers make it smooth), on tails of the
    nominal plan with shifted controls; with recourse over Gauss-Hermite nodes of the first
    impact's noise too (each node's own later controls)."""
    problem, z, _ = tail_problem(task, first, scenarios, seed, shift, recourse)
    base = problem.value(z)
    assume(math.isfinite(base))  # else a scenario is infeasible here: no derivative to check
    gradient = problem.gradient(z)
    h, compared = 1e-6, 0
    for j, e in enumerate(np.eye(len(z))):
        up, down = problem.value(z + h * e), problem.value(z - h * e)
        if math.isfinite(up) and math.isfinite(down):
            assert gradient[j] == pytest.approx((up - down) / (2 * h), rel=1e-4,
                                                abs=1e-7 * (1 + abs(base)))
            compared += 1
    assume(compared > 0)


def test_scenario_cost_is_the_mean_of_the_scenarios_flown_one_by_one():
    """``J_bar`` equals the task's own cost of each scenario, flown by ``system.step`` with the
    noise added to the noise input, averaged."""
    task = make_task("bounce")
    draws = np.random.default_rng(3).standard_normal((4, task.n_impacts))
    controls = plan(task).x
    problem = ScenarioProblem(task, SIGMA, draws)
    system = task.system
    noise = system.input_names.index(system.noise_input)
    costs = []
    for row in draws:
        x, tau, cost = list(task.x0), task.tau0, 0.0
        for k in range(1, task.n_impacts + 1):
            u = list(system.impact_inputs(k, controls[k - 1]))
            u[noise] += SIGMA * row[k - 1]
            duration, _, x = system.step(k, x, u)
            tau += duration
            cost += task.stage_cost(k, x, tau)
        costs.append(cost)
    assert problem.value(controls) == pytest.approx(np.mean(costs), rel=1e-12)


def test_recourse_draws_are_a_gauss_hermite_rule_of_the_first_impact():
    draws, weights = recourse_draws(4, 5)
    assert draws[0, 0] == 0 and not draws[:, 1:].any()
    assert weights.sum() == pytest.approx(1.0)
    # exact moments of a standard normal up to degree 2 * 5 - 1
    for degree, moment in ((1, 0.0), (2, 1.0), (4, 3.0), (6, 15.0), (8, 105.0)):
        assert weights @ draws[:, 0] ** degree == pytest.approx(moment, abs=1e-9)


def test_robust_plan_keeps_its_margin_at_every_impact():
    """Each impact of a robust plan survives ``+-margin sigma`` on its own noise input (the
    scenarios of :func:`margin_draws`), where the nominal plan of the same tail does not."""
    env = envs.make_env("climb")
    obs, info = env.reset(seed=MPC_CRASH_SEEDS[0], options=condition_options("climb", "energy"))
    mpc = PlannerPolicy(env, "mpc")
    for k in range(5):  # to the last impact, as mpc plays it
        action, _ = mpc.predict(obs, episode_start=np.array([k == 0]))
        obs, _, _, _, info = env.step(action)
    tail = env.unwrapped.task.with_start(info["state"], first_impact=6)
    nominal = plan(tail, initial_guess=tail.guess_from(tail.x0)).x
    robust = robust_plan(tail, SIGMA, np.zeros((0, 1)), [nominal, tail.guess_from(tail.x0)], margin=3.0)
    assert math.isfinite(robust.cost) and robust.margin == 3.0

    def survives(controls, eps):
        system = tail.system
        u = list(system.impact_inputs(1, controls[0]))
        u[system.input_names.index(system.noise_input)] += SIGMA * eps
        return system.step_batch(np.array([tail.x0]), np.array([u]))[3][0] == 0

    assert all(survives(robust.x, eps) for eps in margin_draws(1, 3.0)[:, 0])
    assert not survives(nominal, -3.0)


def test_robust_mpc_does_not_crash_where_mpc_rebounds_into_the_wall(climb_env):
    options = condition_options("climb", "energy")
    mpc, robust = PlannerPolicy(climb_env, "mpc"), PlannerPolicy(climb_env, "robust-mpc")
    for seed in MPC_CRASH_SEEDS:
        assert run_episode(climb_env, mpc, seed, options)["failure"] == "rebound_into_wall"
        episode = run_episode(climb_env, robust, seed, options)
        assert episode["failure"] is None and episode["impacts"] == 6


def test_robust_mpc_is_deterministic_given_the_seeds(climb_env):
    options = condition_options("climb", "both")
    first = [run_episode(climb_env, PlannerPolicy(climb_env, "robust-mpc", scenarios=4, seed=7), s,
                         options) for s in (0, 1)]
    again = [run_episode(climb_env, PlannerPolicy(climb_env, "robust-mpc", scenarios=4, seed=7), s,
                         options) for s in (0, 1)]
    assert [e["inputs"] for e in first] == [e["inputs"] for e in again]
    draws = {seed: PlannerPolicy(climb_env, "robust-mpc", scenarios=4, seed=seed).scenario_draws
             for seed in (7, 8)}
    assert not np.array_equal(draws[7], draws[8])


@pytest.mark.parametrize("task", [t for t in ("bounce", "climb", "juggle-walk") if t in TASK_IDS])
def test_robust_mpc_actions_stay_in_the_action_space(task):
    env = envs.make_env(task)
    policy = PlannerPolicy(env, "robust-mpc", scenarios=4)
    options = condition_options(task, "both")
    for seed in range(3):
        obs, _ = env.reset(seed=seed, options=options)
        done, first = False, True
        while not done:
            action, _ = policy.predict(obs, episode_start=np.array([first]))
            first = False
            assert env.action_space.contains(action), (task, seed, action)
            obs, _, terminated, truncated, info = env.step(action)
            assert not info["failure"]
            done = terminated or truncated


@pytest.mark.skipif("juggle-walk" not in TASK_IDS, reason="the juggler is not registered")
def test_juggler_restitution_is_the_planned_noise_input():
    """The juggler's twin system takes the restitution ``e`` as a control, and robust-mpc's
    episodes under restitution noise fly every impact."""
    system = make_task("juggle-walk").system
    twin, columns, noise_column = noisy_twin(system)
    assert twin.controls == (*system.controls, "e") and noise_column == 2
    np.testing.assert_array_equal(columns, [0, 1])
    env = envs.make_env("juggle-walk")
    policy = PlannerPolicy(env, "robust-mpc")
    for seed in range(3):
        episode = run_episode(env, policy, seed, condition_options("juggle-walk", "energy"))
        assert episode["failure"] is None


def test_bad_arguments_are_refused_before_any_solve(climb_env):
    assert POLICY_NAMES["robust-mpc"] == "robust_receding_horizon"
    for kwargs, message in (({"margin": -1.0}, "margin must be"),
                            ({"scenarios": -2}, "scenarios must"),
                            ({"scenarios": 1.5}, "scenarios must"),
                            ({"noise_std": math.nan}, "noise_std must")):
        with pytest.raises(ValueError, match=message):
            PlannerPolicy(climb_env, "robust-mpc", **kwargs)
    task = make_task("climb")
    with pytest.raises(ValueError, match="draws must be finite with shape"):
        ScenarioProblem(task, SIGMA, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="noise_std must be"):
        ScenarioProblem(task, -1.0, np.zeros((0, 6)))
    with pytest.raises(ValueError, match="weights must be 2 probabilities"):
        ScenarioProblem(task, SIGMA, np.zeros((2, 6)), weights=[0.7, 0.7])
    with pytest.raises(ValueError, match="recourse needs scenarios >= 1"):
        PlannerPolicy(climb_env, "robust-mpc", scenarios=0, recourse=True)


def test_parkour_eval_loads_robust_mpc_by_name():
    """``parkour-eval robust-mpc`` (:func:`agents.evaluation.episodes.load_policies` picks planner names from
    ``POLICY_NAMES``): evaluated beside mpc on the same seeded noisy episodes."""
    from agents.evaluation.episodes import evaluate, load_policies

    policies = load_policies(["mpc", "robust-mpc"])
    assert [(p.name, p.kind) for p in policies] == [("mpc", "planner"), ("robust-mpc", "planner")]
    results = evaluate(policies, ["climb"], ["energy"], n_episodes=2, seed=MPC_CRASH_SEEDS[0])
    rows = {row["policy"]: row for row in results["metrics"]}
    assert rows["mpc"]["failures"] == {"rebound_into_wall": 1}
    assert rows["robust-mpc"]["failures"] == {}
    with pytest.raises(ValueError, match="neither .*robust-mpc"):
        load_policies(["robust_mpc"])


@settings(max_examples=25)
@given(task=st.sampled_from(["bounce", "climb", "juggle-walk"]), first=st.integers(1, 5),
       scenarios=st.integers(0, 5), seed=st.integers(0, 2**16), shift=st.floats(-0.03, 0.03),
       recourse=st.booleans(), mu=st.floats(1e-6, 10.0))
def test_the_scenario_chain_equals_the_dense_stacked_residuals(task, first, scenarios, seed, shift,
                                                               recourse, mu):
    """The scenario problem as one chain of impacts (stacked scenario states, recourse's own
    controls block diagonal) gives the dense ``R^T r``, ``diag(R^T R)``, ``p.R^T R.p`` and
    Levenberg-Marquardt step ``-(R^T R + mu diag(scale))^{-1} g`` (to 1e-10; the step by its
    residual in that system) of ``tests/dense_models.py``'s ``scenario_residuals``."""
    problem, z, rng = tail_problem(task, first, scenarios, seed, shift, recourse)
    assume(math.isfinite(problem.value(z)))
    r, R = scenario_residuals(problem, z)
    H, g = R.T @ R, R.T @ r
    model = problem.model(z)
    size = 1.0 + np.abs(H).max()
    np.testing.assert_allclose(model.gradient, g, rtol=0, atol=1e-10 * (1 + np.abs(g).max()))
    np.testing.assert_allclose(model.diagonal, np.diag(H), rtol=0, atol=1e-10 * size)
    p = rng.standard_normal(problem.size)
    assert model.quadratic(p) == pytest.approx(p @ H @ p, rel=1e-10, abs=1e-10 * size)
    scale = np.maximum(np.diag(H), 1e-12)
    step = model.step(mu, scale)
    A = H + mu * np.diag(scale)
    assert step is not None
    # The step solves the dense system to rounding (its backward error: near the optimum the
    # climb's flat last angle makes A ill-conditioned, so the two solves differ more than that).
    residual = np.abs(A @ step + g).max()
    assert residual <= 1e-12 * (np.abs(g).max() + np.abs(A).max() * np.abs(step).max())
    dense = np.linalg.solve(A, -g)
    np.testing.assert_allclose(step, dense, rtol=0, atol=1e-6 * (1 + np.abs(dense).max()))


# -- parameter scenarios: robust-mpc's parameter spread ------------------------------------------

PARAMS = [{"m": 1.08}, {"m": 0.93}, {"m": 1.15}]


@pytest.fixture(scope="module")
def parameter_problem():
    """The climb's scenario problem at its nominal plan with three cost scenarios, each flying
    its own mass, and a margin of 2 (margin scenarios on the nominal mass and on each)."""
    task = make_task("climb")
    draws = np.random.default_rng(5).standard_normal((3, task.n_impacts))
    return task, draws, plan(task).x, ScenarioProblem(task, SIGMA, draws, margin=2.0, params=PARAMS)


def test_parameter_scenarios_fly_their_own_systems(parameter_problem):
    """``J_bar`` with ``params`` is the mean of each scenario's cost flown one by one on
    ``system.with_params(**params[s])``, not the nominal system's; every margin row flies the
    nominal mass (first) or a scenario's, as ``system.step`` of that system says."""
    task, draws, controls, problem = parameter_problem
    N = task.n_impacts
    noise = task.system.input_names.index(task.system.noise_input)

    def fly(system, eps):
        x, tau, cost, failed_at = list(task.x0), task.tau0, 0.0, 0
        for k in range(1, N + 1):
            u = list(system.impact_inputs(k, controls[k - 1]))
            u[noise] += SIGMA * eps[k - 1]
            failure = system.step_batch(np.array([x]), np.array([u]))[3][0]
            if failure:
                return math.inf, k
            duration, _, x = system.step(k, x, u)
            tau += duration
            cost += task.stage_cost(k, x, tau)
        return cost, failed_at

    systems = [task.system] + [task.system.with_params(**p) for p in PARAMS]
    costs = [fly(systems[1 + s], row)[0] for s, row in enumerate(draws)]
    assert problem.value(controls) == pytest.approx(np.mean(costs), rel=1e-12)
    nominal = ScenarioProblem(task, SIGMA, draws, margin=2.0).value(controls)
    assert abs(problem.value(controls) - nominal) > 1e-3 * nominal  # the masses matter
    flight = problem.fly(controls)
    margins = margin_draws(N, 2.0)
    expected = [fly(system, eps)[1] for system in systems for eps in margins]
    np.testing.assert_array_equal(flight.failed_at[3:], expected)
    assert len(expected) == 4 * 2 * N


def test_parameter_scenarios_gradient_is_exact(parameter_problem):
    """The gradient with per-scenario systems (one derivative call per system) against central
    differences of ``J_bar`` and the dense stacked residuals."""
    task, draws, controls, _ = parameter_problem
    problem = ScenarioProblem(task, SIGMA, draws, params=PARAMS)
    z = problem.variables(controls) + 0.01 * np.random.default_rng(2).standard_normal(problem.size)
    assert math.isfinite(problem.value(z))
    gradient = problem.gradient(z)
    r, R = scenario_residuals(problem, z)
    np.testing.assert_allclose(gradient, R.T @ r, rtol=0, atol=1e-10 * (1 + np.abs(gradient).max()))
    h = 1e-6
    numeric = [(problem.value(z + h * e) - problem.value(z - h * e)) / (2 * h)
               for e in np.eye(len(z))]
    np.testing.assert_allclose(gradient, numeric, rtol=1e-4, atol=1e-7)


@pytest.fixture(scope="module")
def spread_policies(climb_env):
    return {seed: PlannerPolicy(climb_env, "robust-mpc", parameter_spread={"m": 0.1}, seed=seed)
            for seed in (3, 4)}


def test_parameter_draws_are_seeded_truncated_normal_draws(climb_env, spread_policies):
    """The draws are ``m (1 + 0.1 z)`` from the policy's seed after the noise draws (so those
    stay what they are without a spread), reproducible, other for another seed."""
    from agents.evaluation.planner_policy import DEFAULT_PARAMETER_SCENARIOS

    policy = spread_policies[3]
    N = policy.task.n_impacts
    rng = np.random.default_rng(3)
    noise = rng.standard_normal((DEFAULT_PARAMETER_SCENARIOS, N))
    np.testing.assert_array_equal(policy.scenario_draws, noise)
    masses = [1.0 * (1 + 0.1 * rng.standard_normal()) for _ in range(DEFAULT_PARAMETER_SCENARIOS)]
    assert [d["m"] for d in policy.parameter_draws] == masses
    again = PlannerPolicy(climb_env, "robust-mpc", parameter_spread={"m": 0.1}, seed=3)
    assert again.parameter_draws == policy.parameter_draws
    np.testing.assert_array_equal(again.robust_controls, policy.robust_controls)
    assert spread_policies[4].parameter_draws != policy.parameter_draws


def test_no_spread_is_robust_mpc_as_it_was(climb_env, spread_policies):
    """No spread (none given, none declared by the env, or zero stds) gives the same episode as
    robust-mpc's defaults; a spread gives another plan; an env's parameter_noise is the default
    spread."""
    options = condition_options("climb", "energy")
    plain = PlannerPolicy(climb_env, "robust-mpc")
    assert plain.parameter_draws is None and plain.scenario_draws.shape[0] == 0
    zero = PlannerPolicy(climb_env, "robust-mpc", parameter_spread={"m": 0.0})
    assert zero.parameter_spread == {} and zero.parameter_draws is None
    assert run_episode(climb_env, plain, 1, options)["inputs"] == run_episode(
        climb_env, zero, 1, options)["inputs"]
    assert not np.array_equal(spread_policies[3].robust_controls, plain.robust_controls)
    noisy = envs.make_env("climb", {"parameter_noise": {"m": 0.05}})
    declared = PlannerPolicy(noisy, "robust-mpc")
    assert declared.parameter_spread == {"m": 0.05} and len(declared.parameter_draws) == 8


def test_bad_parameter_spreads_are_one_line_errors(climb_env):
    for kwargs, message in (
            ({"parameter_spread": {"mass": 0.1}}, "names 'mass', which is not a physical parameter"),
            ({"parameter_spread": {"m": -0.1}}, r"parameter_spread\['m'\]"),
            ({"parameter_spread": {"m": 0.1}, "scenarios": 0}, "needs scenarios >= 1"),
            ({"parameter_spread": {"m": 0.1}, "scenarios": 3, "recourse": True}, "without recourse"),
            ({"parameter_spread": {"drag": 0.1}}, "model value is 0")):
        with pytest.raises(ValueError, match=message) as raised:
            PlannerPolicy(climb_env, "robust-mpc", **kwargs)
        assert "\n" not in str(raised.value)
    with pytest.raises(ValueError, match="parameter_spread is for robust-mpc and adaptive-mpc"):
        PlannerPolicy(climb_env, "mpc", parameter_spread={"m": 0.1})
    task = make_task("climb")
    with pytest.raises(ValueError, match="params must give 2 scenarios"):
        ScenarioProblem(task, SIGMA, np.zeros((2, 6)), params=PARAMS)


def test_parkour_dataset_takes_every_planner_policy_name():
    from agents.data.datasets import POLICY_NAMES as DATASET_POLICIES

    assert set(POLICY_NAMES) < set(DATASET_POLICIES) and "adaptive-mpc" in DATASET_POLICIES


def _flown_row(world: dict, noise: dict, seed: int) -> list[str]:
    """One row of docs/robust-mpc.md's parameter table flown again: the nominal episode of
    ``seed`` of mpc, robust-mpc without a spread and robust-mpc with ``m`` 0.1, in a climb env of
    ``world`` and ``parameter_noise``, each J at three digits (``parkour-eval``'s episode)."""
    from agents.evaluation.episodes import Policy, condition_options

    env = envs.make_env("climb", {**({"world": world} if world else {}),
                                  **({"parameter_noise": noise} if noise else {})})
    options = condition_options("climb", "nominal")
    cells = []
    for source, spread in (("mpc", None), ("robust-mpc", {"m": 0.0}), ("robust-mpc", {"m": 0.1})):
        actor = Policy(name=source, kind="planner", source=source).actor(env, None, spread)
        record = run_episode(env, actor, seed, options)
        assert record["failure"] is None
        cells.append(f"{record['cost']:.3g}")
    env.close()
    return cells


@pytest.mark.parametrize("label, world, noise, seed", [
    ("`--world m=1.3`", {"m": 1.3}, None, 0),
    ("seed 3 (m = 1.204)", None, {"m": 0.1}, 3),
    ("seed 7 (m = 1.000)", None, {"m": 0.1}, 7),
])
def test_the_parameter_table_of_docs_robust_mpc_is_what_the_code_flies(label, world, noise, seed):
    """Three rows of docs/robust-mpc.md's table of parameter scenarios (the world far from the
    model, a drawn world far from it, one at the model's own mass), re-derived."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "robust-mpc.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith(f"| {label} |"))
    assert [c.strip() for c in row.split("|")[2:-1]] == _flown_row(world, noise, seed), row
