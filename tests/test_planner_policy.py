"""The planner policies: the planner's cost on the nominal tasks in every action convention,
SB3-style ``predict`` (single and batch), episode detection, timing records, and fallbacks that
never crash."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import parkour_gym  # noqa: F401  (registers the environments)
from agents import runs
from agents.episodes import CONDITIONS, run_episode
from agents.planner_policy import PlannerPolicy, paper_angle_to_action
from planners import plan

MODES = ("open_loop", "receding_horizon")


def planner_cost(env) -> float:
    return plan(env.unwrapped.task).cost


@pytest.mark.parametrize("task", ["bounce", "climb"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("env_kind", ["paper", "toward_wall", "make_env"])
def test_planner_policies_reach_the_planner_cost_on_the_nominal_tasks(task, mode, env_kind):
    env = (runs.make_env(task) if env_kind == "make_env"
           else gym.make(runs.TASK_ENV_IDS[task], action_mode=env_kind))
    episode = run_episode(env, PlannerPolicy(env, mode), seed=0, options=CONDITIONS["nominal"])
    assert episode["failure"] is None and episode["impacts"] == 6
    # float32 actions and observations move J by far less than the planner's own tolerance
    assert episode["cost"] == pytest.approx(planner_cost(env), rel=1e-6, abs=1e-10)


def test_actions_follow_the_wrapped_env_convention():
    wrapped, paper = runs.make_env("climb"), gym.make("ParkourBot-Climb-v0")
    for theta, v1 in [(0.7, 1.0), (2.5, -1.0), (math.pi / 4, 0.3)]:
        assert paper_angle_to_action(wrapped, theta, v1)[0] == pytest.approx(
            runs.action_from_theta(theta, v1), abs=1e-6)
        assert paper_angle_to_action(paper, theta, v1)[0] == pytest.approx(theta, abs=1e-6)
    energy_env = gym.make("ParkourBot-Climb-v0", energy_action=True)
    rescaled = gym.wrappers.RescaleAction(energy_env, np.float32(-1), np.float32(1))
    action = paper_angle_to_action(rescaled, 0.7, 1.0, 0.15)
    assert action.dtype == np.float32 and action.shape == (2,)
    assert action[1] == pytest.approx(0.3, abs=1e-6)  # 0.15 in energy_bounds [-0.5, 0.5]


def test_energy_action_env_gets_the_task_energy():
    env = gym.make("ParkourBot-Climb-v0", energy_action=True)
    episode = run_episode(env, PlannerPolicy(env, "mpc"), seed=0, options=CONDITIONS["nominal"])
    assert episode["energies"] == pytest.approx([0.15] * 6)
    assert episode["cost"] == pytest.approx(planner_cost(env), rel=1e-6)


def test_batch_predict_matches_single_predictions_row_by_row():
    env = runs.make_env("bounce")
    envs = [runs.make_env("bounce") for _ in range(3)]
    obs = np.stack([e.reset(seed=i, options={"start_noise": 0.05})[0] for i, e in enumerate(envs)])
    batched, single = PlannerPolicy(env, "mpc"), [PlannerPolicy(env, "mpc") for _ in envs]
    for _ in range(6):
        actions, state = batched.predict(obs, episode_start=None)
        assert actions.shape == (3, 1) and actions.dtype == np.float32 and state is None
        for row, policy in enumerate(single):
            np.testing.assert_array_equal(actions[row], policy.predict(obs[row])[0])
        obs = np.stack([e.step(a)[0] for e, a in zip(envs, actions, strict=True)])
    assert len(batched.decision_times) == 18
    assert sorted(set(batched.decision_impacts)) == [1, 2, 3, 4, 5, 6]


def test_open_loop_replays_its_plan_and_receding_horizon_replans():
    env = runs.make_env("climb")
    policies = {mode: PlannerPolicy(env, mode) for mode in MODES}
    obs, _ = env.reset(seed=0, options={"start_noise": 0.05})
    first = {mode: policy.predict(obs)[0] for mode, policy in policies.items()}
    assert first["open_loop"] == pytest.approx(first["receding_horizon"], abs=1e-6)
    obs, *_ = env.step(first["open_loop"])
    # a state the open-loop plan did not predict: MPC re-plans, the open loop replays
    obs = obs.copy()
    obs[3] += 0.05
    planned = policies["open_loop"]._memory[0].controls[1, 0]
    assert policies["open_loop"].predict(obs)[0] == pytest.approx(runs.action_from_theta(planned, obs[2]),
                                                                  abs=1e-6)
    assert policies["receding_horizon"].predict(obs)[0] != pytest.approx(
        runs.action_from_theta(planned, obs[2]), abs=1e-3)
    summary = policies["open_loop"].timing_summary()
    assert summary["decisions"] == 2 and summary["mean_by_impact_s"][1] > summary["mean_by_impact_s"][2]


def test_episode_start_flag_and_new_episodes_reset_the_memory():
    env = runs.make_env("bounce")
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
    env = runs.make_env("bounce")
    policy = PlannerPolicy(env, "mpc", maxiter=50)
    obs, _ = env.reset(seed=0)
    policy.predict(obs)
    # q1dot = 0: no impact can happen; every solve raises, the previous plan's angle is used
    stuck = obs.copy()
    stuck[2], stuck[4] = 0.0, 1 / 6
    action, _ = policy.predict(stuck)
    assert np.isfinite(action).all() and -1 <= action[0] <= 1
    assert policy.fallbacks.get("previous_plan") == 1 and policy.fallbacks.get("cold_start") == 1
    # the same without any plan: the default angle toward the wall ahead
    fresh = PlannerPolicy(env, "mpc")
    action, _ = fresh.predict(stuck)
    assert np.isfinite(action).all()
    assert fresh.fallbacks == {"cold_start": 1, "default_angle": 1}


def test_bad_mode_is_refused_and_cli_names_are_accepted():
    env = runs.make_env("bounce")
    assert PlannerPolicy(env, "planner").mode == "open_loop"
    assert PlannerPolicy(env, "mpc").mode == "receding_horizon"
    with pytest.raises(ValueError, match="mode must be one of"):
        PlannerPolicy(env, "closed_loop")


def test_sb3_evaluate_policy_runs_a_planner_policy_on_a_vec_env():
    import functools
    import warnings

    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([functools.partial(runs.make_env, "climb") for _ in range(2)])
    policy = PlannerPolicy(venv, "mpc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # no Monitor wrapper: rewards are the env's
        mean, std = evaluate_policy(policy, venv, n_eval_episodes=4, deterministic=True)
    assert -mean == pytest.approx(planner_cost(venv.envs[0]), rel=1e-6) and std < 1e-12
    assert policy.timing_summary()["decisions"] >= 24
