"""The planner policies: the planner's cost on the nominal tasks in every action convention
(and with the energy as an action, and on the other systems), SB3-style ``predict`` (single and
batch), episode detection, timing records, and fallbacks that never crash."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from shipped import TASK_IDS

import parkour_gym  # noqa: F401  (registers the environments)
from agents.common import envs
from agents.evaluation.episodes import condition_options, resimulate, run_episode
from agents.evaluation.planner_policy import PlannerPolicy, action_for_controls
from parkour_gym.tasks import task_entry
from planners import plan

MODES = ("open_loop", "receding_horizon", "robust_receding_horizon")
NOMINAL = {"start_noise": 0.0, "energy_noise": 0.0}
#: The tasks of the systems other than the ParkourBot that are registered.
OTHER_TASKS = [t for t in TASK_IDS if task_entry(t).spec.name != "parkourbot"]
JUGGLER_TASKS = [t for t in ("juggle", "juggle-walk", "juggle-height") if t in TASK_IDS]


def planner_cost(env) -> float:
    return plan(env.unwrapped.task).cost


@pytest.mark.parametrize("task", ["bounce", "climb"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("env_kind", ["paper", "toward_wall", "make_env"])
def test_planner_policies_reach_the_planner_cost_on_the_nominal_tasks(task, mode, env_kind):
    env = (envs.make_env(task) if env_kind == "make_env"
           else gym.make(envs.TASK_ENV_IDS[task], action_mode=env_kind))
    episode = run_episode(env, PlannerPolicy(env, mode), seed=0, options=NOMINAL)
    assert episode["failure"] is None and episode["impacts"] == 6
    # float32 actions and observations move J by far less than the planner's own tolerance
    assert episode["cost"] == pytest.approx(planner_cost(env), rel=1e-6, abs=1e-10)


def test_actions_follow_the_wrapped_env_convention():
    """The planner's controls of impact k -> its full inputs -> the layout's components -> the
    layout's action (mirrored toward the wall ahead) -> the wrapper's affine map."""
    wrapped, paper = envs.make_env("climb"), gym.make("ParkourBot-Climb-v0")
    task = paper.unwrapped.task
    for theta, v1 in [(0.7, 1.0), (2.5, -1.0), (math.pi / 4, 0.3)]:
        x = [0.0, 0.0, v1, 0.0]
        phi = theta if v1 > 0 else math.pi - theta  # below the horizontal, toward the wall ahead
        assert action_for_controls(wrapped, task, 1, [theta], x)[0] == pytest.approx(
            4 * phi / math.pi - 1, abs=1e-6)
        assert action_for_controls(paper, task, 1, [theta], x)[0] == pytest.approx(theta, abs=1e-6)
        assert envs.action_from_inputs(wrapped, [theta], x)[0] == pytest.approx(4 * phi / math.pi - 1,
                                                                                abs=1e-6)
    energy_env = gym.make("ParkourBot-Climb-v0", energy_action=True)
    rescaled = gym.wrappers.RescaleAction(energy_env, np.float32(-1), np.float32(1))
    # the energy is the task's schedule (climb: m g h = 0.15), picked out of the full inputs
    action = action_for_controls(rescaled, energy_env.unwrapped.task, 1, [0.7], [0, 0, 1.0, 0])
    assert action.dtype == np.float32 and action.shape == (2,)
    assert action[1] == pytest.approx(0.3, abs=1e-6)  # 0.15 in energy_bounds [-0.5, 0.5]
    assert envs.inputs_from_action(rescaled, action, [0, 0, 1.0, 0]) == pytest.approx([0.7, 0.15],
                                                                                    abs=1e-6)


def test_energy_action_env_gets_the_task_energy():
    env = gym.make("ParkourBot-Climb-v0", energy_action=True)
    episode = run_episode(env, PlannerPolicy(env, "mpc"), seed=0, options=NOMINAL)
    assert episode["energies"] == pytest.approx([0.15] * 6)
    assert [u[1] for u in episode["inputs"]] == pytest.approx([0.15] * 6)
    assert episode["cost"] == pytest.approx(planner_cost(env), rel=1e-6)


@pytest.mark.parametrize("task", ["bounce", "climb"])
@pytest.mark.parametrize("mode", MODES)
def test_planned_energies_become_the_energy_action(task, mode):
    """A ParkourBot env with ``energy_action`` on a task that plans the energy too: the policy's
    two-component action applies the planned angle and energy, to the planner's cost."""
    env_kwargs = {"energy_action": True, "energy_as_control": True}
    env = envs.make_env(task, env_kwargs)
    assert env.action_space.shape == (2,) and env.unwrapped.task.system.controls == ("theta", "E")
    expected = plan(env.unwrapped.task)
    policy = PlannerPolicy(env, mode)
    episode = run_episode(env, policy, seed=0, options=condition_options(task, "nominal"))
    assert episode["failure"] is None and episode["impacts"] == 6
    assert episode["cost"] == pytest.approx(expected.cost, rel=1e-4, abs=1e-10)
    # the energies applied are the planned ones (to the float32 action's precision)
    np.testing.assert_allclose(episode["energies"], expected.x[:, 1], atol=1e-6)
    np.testing.assert_allclose(episode["actions"], expected.x[:, 0], atol=1e-6)
    replayed, _ = resimulate({"task": task, **episode}, env_kwargs)
    assert replayed == pytest.approx(episode["cost"], rel=1e-9, abs=1e-15)
    # under energy noise the env adds the noise to the action's energy, and the record keeps it
    noisy = run_episode(env, policy, seed=2, options=condition_options(task, "energy"))
    assert np.abs(np.array(noisy["energies"]) - expected.x[:len(noisy["energies"]), 1]).max() > 1e-4
    replayed, _ = resimulate({"task": task, **noisy}, env_kwargs)
    assert replayed == pytest.approx(noisy["cost"], rel=1e-9, abs=1e-15)


@pytest.mark.skipif(not OTHER_TASKS, reason="no other system is registered")
@pytest.mark.parametrize("task", OTHER_TASKS)
@pytest.mark.parametrize("mode", MODES)
def test_planner_policies_on_the_other_systems(task, mode):
    """The same policies, unchanged, on another system's task (the juggler's two-component
    action of tilt and paddle speed, the hopper's): the planner's cost on the nominal task."""
    env = envs.make_env(task)
    episode = run_episode(env, PlannerPolicy(env, mode), seed=0, options=condition_options(task, "nominal"))
    assert episode["failure"] is None and episode["impacts"] == env.unwrapped.task.n_impacts
    assert episode["cost"] == pytest.approx(planner_cost(env), rel=1e-4, abs=1e-9)


@pytest.mark.skipif(not JUGGLER_TASKS, reason="the juggler is not registered")
def test_juggler_actions_are_the_planned_tilt_and_speed():
    env = envs.make_env("juggle")
    assert env.action_space.shape == (2,)
    expected = plan(env.unwrapped.task)
    episode = run_episode(env, PlannerPolicy(env, "planner"), seed=0,
                          options=condition_options("juggle", "nominal"))
    system = env.unwrapped.task.system
    columns = [system.input_names.index(c) for c in system.controls]
    np.testing.assert_allclose(np.array(episode["inputs"])[:, columns], expected.x, atol=1e-6)


def test_batch_predict_matches_single_predictions_row_by_row():
    env = envs.make_env("bounce")
    batch = [envs.make_env("bounce") for _ in range(3)]
    obs = np.stack([e.reset(seed=i, options={"start_noise": 0.05})[0] for i, e in enumerate(batch)])
    batched, single = PlannerPolicy(env, "mpc"), [PlannerPolicy(env, "mpc") for _ in batch]
    for _ in range(6):
        actions, state = batched.predict(obs, episode_start=None)
        assert actions.shape == (3, 1) and actions.dtype == np.float32 and state is None
        for row, policy in enumerate(single):
            np.testing.assert_array_equal(actions[row], policy.predict(obs[row])[0])
        obs = np.stack([e.step(a)[0] for e, a in zip(batch, actions, strict=True)])
    assert len(batched.decision_times) == 18
    assert sorted(set(batched.decision_impacts)) == [1, 2, 3, 4, 5, 6]


def test_open_loop_replays_its_plan_and_receding_horizon_replans():
    env = envs.make_env("climb")
    policies = {mode: PlannerPolicy(env, mode) for mode in ("open_loop", "receding_horizon")}
    obs, _ = env.reset(seed=0, options={"start_noise": 0.05})
    first = {mode: policy.predict(obs)[0] for mode, policy in policies.items()}
    assert first["open_loop"] == pytest.approx(first["receding_horizon"], abs=1e-6)
    obs, *_ = env.step(first["open_loop"])
    # a state the open-loop plan did not predict: MPC re-plans, the open loop replays
    obs = obs.copy()
    obs[3] += 0.05
    planned = policies["open_loop"]._memory[0].controls[1]
    replay = envs.action_from_inputs(env, planned, obs[:4])
    assert policies["open_loop"].predict(obs)[0] == pytest.approx(replay, abs=1e-6)
    assert policies["receding_horizon"].predict(obs)[0] != pytest.approx(replay, abs=1e-3)
    summary = policies["open_loop"].timing_summary()
    assert summary["decisions"] == 2 and summary["mean_by_impact_s"][1] > summary["mean_by_impact_s"][2]


def test_episode_start_flag_and_new_episodes_reset_the_memory():
    env = envs.make_env("bounce")
    policy = PlannerPolicy(env, "planner")
    obs, _ = env.reset(seed=0)
    a0, _ = policy.predict(obs)
    obs1, *_ = env.step(a0)
    policy.predict(obs1)
    # an out-of-sequence observation (impact 4 after impact 1) is re-planned, not replayed
    jumped = obs1.copy()
    jumped[4] = 4 / 6
    action, _ = policy.predict(jumped)
    assert np.isfinite(action).all() and policy._memory[0].impact == 4
    # episode_start wins over obs[4]
    policy.predict(obs1, episode_start=np.array([True]))
    assert policy._memory[0].impact == 1


def test_unsolvable_states_fall_back_without_crashing():
    env = envs.make_env("bounce")
    policy = PlannerPolicy(env, "mpc", maxiter=50)
    obs, _ = env.reset(seed=0)
    policy.predict(obs)
    # q1dot = 0: no impact can happen; every solve raises, the previous plan's angle is used
    stuck = obs.copy()
    stuck[2], stuck[4] = 0.0, 1 / 6
    action, _ = policy.predict(stuck)
    assert np.isfinite(action).all() and -1 <= action[0] <= 1
    assert policy.fallbacks.get("previous_plan") == 1 and policy.fallbacks.get("cold_start") == 1
    # the same without any plan: the task's guess from that state (toward the wall ahead)
    fresh = PlannerPolicy(env, "mpc")
    action, _ = fresh.predict(stuck)
    assert np.isfinite(action).all()
    assert fresh.fallbacks == {"cold_start": 1, "default_guess": 1}


def test_bad_mode_is_refused_and_cli_names_are_accepted():
    env = envs.make_env("bounce")
    assert PlannerPolicy(env, "planner").mode == "open_loop"
    assert PlannerPolicy(env, "mpc").mode == "receding_horizon"
    assert PlannerPolicy(env, "robust-mpc").mode == "robust_receding_horizon"
    with pytest.raises(ValueError, match="mode must be one of"):
        PlannerPolicy(env, "closed_loop")


def test_sb3_evaluate_policy_runs_a_planner_policy_on_a_vec_env():
    import functools
    import warnings

    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([functools.partial(envs.make_env, "climb") for _ in range(2)])
    policy = PlannerPolicy(venv, "mpc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # no Monitor wrapper: rewards are the env's
        mean, std = evaluate_policy(policy, venv, n_eval_episodes=4, deterministic=True)
    assert -mean == pytest.approx(planner_cost(venv.envs[0]), rel=1e-6) and std < 1e-12
    assert policy.timing_summary()["decisions"] >= 24


def test_mpc_follows_the_plans_feedback_law_between_resolves():
    """With ``replan_threshold`` mpc applies the last plan's gains while the state stays near its
    prediction: fewer re-solves, every episode flies, and on bounce under energy noise about
    the re-solving mpc's cost (measured: 2% above over 40 episodes)."""
    env = gym.make("ParkourBot-Bounce-v0")
    costs = {}
    for threshold in (0.0, 0.05):
        policy = PlannerPolicy(env, "mpc", replan_threshold=threshold)
        total = 0.0
        for episode in range(4):
            obs, _ = env.reset(seed=500 + episode, options={"energy_noise": 0.02})
            done, start = False, True
            while not done:
                action, _ = policy.predict(obs, episode_start=np.array([start]))
                start = False
                obs, _, terminated, truncated, info = env.step(action)
                assert info["failure"] == 0
                total += info["stage_cost"]
                done = terminated or truncated
        costs[threshold] = total
        assert (policy.feedback_decisions > 4) == (threshold > 0)
    assert costs[0.05] < 1.5 * costs[0.0]
    with pytest.raises(ValueError, match="replan_threshold must be a finite number >= 0"):
        PlannerPolicy(env, "mpc", replan_threshold=-1)


@pytest.mark.parametrize("mode", ["mpc", "robust-mpc"])
def test_re_solves_after_an_impact_keep_the_iteration_budget(monkeypatch, mode):
    """An episode's first plan is solved with the policy's ``maxiter`` (here the planner's
    default), every re-solve after an impact with ``replan_maxiter``; a bad budget is refused."""
    import planners

    env = envs.make_env("climb")
    policy = PlannerPolicy(env, mode, replan_maxiter=3)
    seen = []
    real = planners.plan

    def spy(task, *args, **kwargs):
        seen.append((task.n_impacts, kwargs.get("maxiter")))
        return real(task, *args, **kwargs)

    monkeypatch.setattr(planners, "plan", spy)
    episode = run_episode(env, policy, 34, condition_options("climb", "energy"))
    assert episode["impacts"] >= 2
    first = [maxiter for n, maxiter in seen if n == env.unwrapped.task.n_impacts]
    later = [maxiter for n, maxiter in seen if n < env.unwrapped.task.n_impacts]
    assert first and set(first) == {None} and later and set(later) == {3}
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="replan_maxiter"):
            PlannerPolicy(env, mode, replan_maxiter=bad)


@pytest.mark.parametrize("newton", [True, False])
def test_re_solves_hand_over_to_newton_unless_told_not_to(monkeypatch, newton):
    """With ``replan_newton=False`` every re-solve after an impact gives Levenberg-Marquardt the
    whole budget (``newton_after`` = ``replan_maxiter``); by default it hands over as a plan does
    (no option given), and an episode's first plan always does."""
    import planners

    env = envs.make_env("climb")
    policy = PlannerPolicy(env, "mpc", replan_maxiter=4, replan_newton=newton)
    seen = []
    real = planners.plan

    def spy(task, *args, **kwargs):
        seen.append((task.n_impacts, kwargs.get("options")))
        return real(task, *args, **kwargs)

    monkeypatch.setattr(planners, "plan", spy)
    run_episode(env, policy, 34, condition_options("climb", "energy"))
    N = env.unwrapped.task.n_impacts
    assert {str(options) for n, options in seen if n == N} == {"None"}
    later = {str(options) for n, options in seen if n < N}
    assert later == ({"None"} if newton else {str({"newton_after": 4})})
