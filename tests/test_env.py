"""The single ParkourBot environment: the Gymnasium contract, and that it is the planner's system."""

from __future__ import annotations

import importlib
import json
import math
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
import shipped
from gymnasium.envs.registration import EnvSpec
from hypothesis import given
from hypothesis import strategies as st

import parkour_gym
from parkour_gym import errors
from parkour_gym.envs.parkour import ParkourBotEnv
from parkour_gym.systems.parkourbot import SPEC, V2
from parkour_gym.tasks import make_task, task_entry

#: The ParkourBot's environment ids, every version (other systems' are tested with them).
ALL_IDS = [env_id for env_id, task in shipped.ENV_IDS.items() if task_entry(task).spec is SPEC]
#: The paper's ids (-v0), which the detailed tests below step with the paper's angles; the -v1
#: ids differ only in their defaults (test_registration..., test_info_schema.py, and the
#: contract over every id in test_systems_envs.py).
IDS = [env_id for env_id in ALL_IDS if env_id.endswith("-v0")]
RIGHT, LEFT = math.pi / 4, 3 * math.pi / 4
#: Option sets every id is checked under.
CONFIGS = [
    {},
    {"action_mode": "toward_wall"},
    {"energy_action": True, "start_noise": 0.01, "energy_noise": 0.01},
]


def rollout(env, actions, seed=0, options=None):
    """Reset with ``seed`` and step ``actions`` until the episode ends; every output."""
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        out.append(env.step(np.asarray(a, dtype=np.float64)))
        if out[-1][2] or out[-1][3]:
            break
    return out


def assert_same(a, b):
    """Two rollouts are identical: observations, rewards, flags and every info value."""
    assert len(a) == len(b)
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(a, b, strict=True):
        assert o1.dtype == o2.dtype and np.array_equal(o1, o2)
        assert r1 == r2 and te1 == te2 and tr1 == tr2
        assert i1.keys() == i2.keys()
        for key in i1:
            assert np.array_equal(i1[key], i2[key], equal_nan=True), key


def paper_angles(n=6):
    return [RIGHT if k % 2 == 0 else LEFT for k in range(n)]


# -- registration ---------------------------------------------------------------------------


def test_registration_is_idempotent_and_complete():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(parkour_gym)  # registering again must neither raise nor warn
    for env_id in ALL_IDS:
        task = shipped.ENV_IDS[env_id]
        spec = gym.spec(env_id)
        assert spec.entry_point == "parkour_gym.envs.parkour:ParkourBotEnv"
        assert spec.vector_entry_point == "parkour_gym.envs.parkour:ParkourBotVectorEnv"
        scale, penalty = V2[task]
        version = {"-v0": {}, "-v1": {"action_mode": "toward_wall", "penalty": 100.0},
                   "-v2": {"action_mode": "toward_wall", "feasible_actions": True,
                           "reward_scale": scale, "penalty": penalty}}[env_id[-3:]]
        assert spec.kwargs == {"task": task, **version}
        env = gym.make(env_id).unwrapped
        assert env.task.name == task
        assert (env.action_mode, env.penalty) == (("paper", 1.0) if env_id.endswith("-v0")
                                                  else ("toward_wall", version["penalty"]))
    assert set(ALL_IDS) == {f"ParkourBot-{name}-v{n}" for name in ("Bounce", "BounceTerminal", "Climb")
                            for n in (0, 1, 2)}


def test_v1_defaults_are_data_and_keywords_still_override_them():
    entry = task_entry("climb")
    assert entry.env_ids == {"ParkourBot-Climb-v0": {}, "ParkourBot-Climb-v1":
                             {"action_mode": "toward_wall", "penalty": 100.0},
                             "ParkourBot-Climb-v2": {"action_mode": "toward_wall",
                                                     "feasible_actions": True,
                                                     "reward_scale": 0.1, "penalty": 30.0}}
    assert entry.latest_env_id == "ParkourBot-Climb-v2"
    env = gym.make("ParkourBot-Climb-v1", action_mode="paper", penalty=2.0).unwrapped
    assert (env.action_mode, env.penalty) == ("paper", 2.0)
    assert json.loads(gym.make("ParkourBot-Climb-v1").spec.to_json())["kwargs"] == {
        "task": "climb", "action_mode": "toward_wall", "penalty": 100.0}


@pytest.mark.parametrize("task", ["bounce", "bounce-terminal", "climb"])
def test_v1_constant_actions_in_the_middle_of_the_space_never_fail(task):
    env_id = shipped.version_id(task, 1)
    phis = np.linspace(0.13, 0.84, 72)
    venv = gym.make_vec(env_id, num_envs=len(phis), vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    for _ in range(6):
        obs, reward, terminated, truncated, info = venv.step(phis[:, None])
        assert (info["failure"] == 0).all()
    assert terminated.all()
    # The paper's mode: every constant angle fails by the second impact.
    thetas = np.linspace(0.0, math.pi, 73)
    venv = gym.make_vec(task_entry(task).env_id, num_envs=len(thetas),
                        vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    failed = np.zeros(len(thetas), bool)
    for _ in range(2):
        failed |= venv.step(thetas[:, None])[4]["failure"] != 0
    assert failed.all()


def test_v1_penalty_exceeds_every_feasible_stage_cost_found():
    """The bound of the manual (energy and floor) holds on 20000 random toward-wall episodes."""
    rng = np.random.default_rng(0)
    for task, bound in (("bounce", 63.2), ("climb", 52.6)):
        venv = gym.make_vec(shipped.version_id(task, 1), num_envs=20000,
                            vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        worst = 0.0
        alive = np.ones(20000, bool)
        for _ in range(6):
            info = venv.step(rng.uniform(0, math.pi / 2, size=(20000, 1)))[4]
            alive &= info["failure"] == 0
            worst = max(worst, info["stage_cost"][alive].max())
        assert 40 < worst < bound < venv.penalty


def test_module_prefixed_id_works_in_a_fresh_process():
    code = ("import gymnasium as gym; env = gym.make('parkour_gym:ParkourBot-Climb-v0'); "
            "obs, info = env.reset(seed=0); print(env.unwrapped.task.name, obs.shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["climb", "(9,)"]


def test_every_model_and_task_parameter_is_a_make_keyword():
    env = gym.make("ParkourBot-Climb-v0", n_impacts=3, x0=[-1.0, -0.4, 1.1, 0.9], h=0.1,
                   m=2.0, g=0.9, l=0.25, d=1.2, floor=-5.0, max_flight_time=9.0,
                   energy_bounds=[-0.3, 0.4], penalty=2.5, start_noise=0.0, energy_noise=0.0,
                   time_weight=0.1).unwrapped
    p = env.params
    assert (p.m, p.g, p.l, p.d, p.floor, p.max_flight_time, p.energy_bounds) == (
        2.0, 0.9, 0.25, 1.2, -5.0, 9.0, (-0.3, 0.4))
    assert env.task.n_impacts == 3 and env.penalty == 2.5
    assert env.task.x0.tolist() == [-1.0, -0.4, 1.1, 0.9]
    assert env.task.system.schedule == {"E": pytest.approx(2.0 * 0.9 * 0.1)}  # climb: E = m g h
    assert env.task.time_weights.tolist() == [0.1] * 3


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"action_mode": "degrees"}, "action_mode"),
    ({"penalty": -1.0}, "penalty"),
    ({"start_noise": math.nan}, "start_noise"),
    ({"energy_noise": -0.1}, "energy_noise"),
    ({"render_mode": "ansi"}, "render_mode"),
    ({"n_impacts": 0}, "n_impacts"),
    ({"m": -1.0}, "'m'"),
])
@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")
def test_bad_keywords_are_rejected_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("ParkourBot-Bounce-v0", **kwargs)


def test_spec_round_trips_through_json():
    kwargs = dict(n_impacts=4, x0=[-1.0, -0.5, 1.0, 1.0], h=0.12, m=1.5, energy_bounds=[-0.2, 0.2],
                  penalty=3.0, start_noise=0.02, energy_noise=0.01, action_mode="toward_wall",
                  energy_action=True)
    env = gym.make("ParkourBot-Climb-v0", **kwargs)
    text = env.spec.to_json()
    spec = EnvSpec.from_json(text)
    assert spec == env.spec and json.loads(text)["kwargs"] == {"task": "climb", **kwargs}
    actions = [[0.7, 0.1], [0.6, 0.0], [0.6, -0.1], [0.65, 0.2]]
    assert_same(rollout(env, actions, seed=4), rollout(gym.make(spec), actions, seed=4))


# -- checkers -------------------------------------------------------------------------------

#: Warnings the checkers give, all explained in the README: the action is an angle in radians
#: (the agents rescale it with RescaleAction), and states are unbounded (velocities, heights).
GYM_WARNINGS = {
    "For Box action spaces, we recommend using a symmetric and normalized space",
    "A Box observation space minimum value is -infinity",
    "A Box observation space maximum value is infinity",
}
SB3_WARNINGS = {"We recommend you to use a symmetric and normalized Box action space"}


def warning_messages(record, known):
    """Map each recorded warning to the known prefix it contains (or to itself)."""
    found = set()
    for w in record:
        text = str(w.message)
        found.add(next((k for k in known if k in text), text))
    return found


def gymnasium_check_env(env):
    from gymnasium.utils.env_checker import check_env

    check_env(env)


def sb3_check_env(env):
    from stable_baselines3.common.env_checker import check_env

    check_env(env)


@pytest.mark.parametrize(("check_env", "expected"), [(gymnasium_check_env, GYM_WARNINGS),
                                                     (sb3_check_env, SB3_WARNINGS)],
                         ids=["gymnasium", "stable-baselines3"])
@pytest.mark.parametrize("kwargs", CONFIGS)
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env_warns_only_the_explained_warnings(env_id, kwargs, check_env, expected):
    if not env_id.endswith("-v2"):  # Gymnasium's note on an id with a newer version (gym.make)
        expected = expected | {"is out of date. You should consider upgrading to version `v2`"}
    else:  # -v2's action space is Box(-1, 1): the checkers' recommendation, so no warning
        expected = {w for w in expected if "symmetric and normalized" not in w}
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(gym.make(env_id, **kwargs).unwrapped)
    assert warning_messages(record, expected) == expected


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_passive_checker_through_make_is_silent(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if not env_id.endswith("-v2"):  # Gymnasium's note on every id with a newer version
            warnings.filterwarnings("ignore", "(?s).*is out of date.*upgrading to version `v2`",
                                    DeprecationWarning)
        env = gym.make(env_id)
        assert any(isinstance(w, gym.wrappers.PassiveEnvChecker) for w in _wrappers(env))
        rollout(env, paper_angles())
        rollout(env, [[LEFT]])  # a failed impact too


def _wrappers(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


# -- seeding, pickling ----------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_actions_give_identical_trajectories(env_id):
    kwargs = dict(start_noise=0.02, energy_noise=0.02)
    actions = [[0.7], [2.4], [0.6], [2.5], [0.7], [2.4]]
    first = rollout(gym.make(env_id, **kwargs), actions, seed=11)
    assert_same(first, rollout(gym.make(env_id, **kwargs), actions, seed=11))
    other = rollout(gym.make(env_id, **kwargs), actions, seed=12)
    assert not np.array_equal(first[0][0], other[0][0])  # the noise is really drawn


def test_noise_is_drawn_from_np_random_only():
    env = gym.make("ParkourBot-Bounce-v0", start_noise=0.1, energy_noise=0.1).unwrapped
    env.reset(seed=3)
    np.random.seed(0)  # noqa: NPY002 - the legacy global generator must not matter
    start = env.reset(seed=5)[1]["state"]
    step = env.step(np.array([RIGHT]))[1]
    np.random.seed(1)  # noqa: NPY002
    assert np.array_equal(env.reset(seed=5)[1]["state"], start)
    assert env.step(np.array([RIGHT]))[1] == step


def test_pickled_env_continues_identically():
    env = gym.make("ParkourBot-Climb-v0", energy_noise=0.05)
    env.reset(seed=2)
    env.step(np.array([0.7]))
    clone = pickle.loads(pickle.dumps(env))
    for a in ([2.5], [0.6]):
        s1, s2 = env.step(np.array(a)), clone.step(np.array(a))
        assert np.array_equal(s1[0], s2[0]) and s1[1] == s2[1]
        assert np.array_equal(s1[4]["state"], s2[4]["state"])


# -- dynamics, actions, observation, info ---------------------------------------------------


def test_one_step_is_one_flight_and_one_impact_of_the_model():
    task = make_task("climb")
    traj = task.rollout(paper_angles())
    env = gym.make("ParkourBot-Climb-v0")
    steps = rollout(env, paper_angles())[1:]
    assert len(steps) == 6
    for k, (obs, reward, terminated, truncated, info) in enumerate(steps, start=1):
        assert info["state"].dtype == np.float64
        assert np.array_equal(info["state"], traj.x_plus[k - 1])
        assert np.array_equal(info["pre_impact_state"], traj.x_minus[k - 1])
        assert info["impact_time"] == traj.taus[k - 1] and info["impact"] == k
        assert info["flight_time"] == pytest.approx(traj.taus[k - 1] - (traj.taus[k - 2] if k > 1
                                                                          else 0.0))
        assert info["wall"] == (1 if k % 2 == 1 else -1)
        assert info["angle"] == paper_angles()[k - 1] and info["failure"] == 0
        assert info["energy"] == task.system.scheduled_value("E", k) == pytest.approx(0.15)
        assert info["inputs"].dtype == np.float64
        assert info["inputs"].tolist() == [info["angle"], info["energy"]]
        assert info["stage_cost"] == task.stage_cost(k, traj.x_plus[k - 1], traj.taus[k - 1])
        assert reward == -info["stage_cost"]
        assert obs.dtype == np.float32 and obs in env.observation_space
        assert np.array_equal(obs[:4], traj.x_plus[k - 1].astype(np.float32))
        assert obs[4] == np.float32(k / 6)
        assert np.array_equal(obs[5:], task.targets[min(k, 5)].astype(np.float32))
        assert terminated == (k == 6) and not truncated


def test_reset_observation_and_info():
    env = gym.make("ParkourBot-Bounce-v0")
    obs, info = env.reset(seed=0)
    assert np.array_equal(obs, np.array([-1, -0.5, 1, 1, 0, 1, -0.5, -1, 1], np.float32))
    assert info["state"].tolist() == [-1, -0.5, 1, 1] and info["impact"] == 0
    assert info["flight_time"] == 0.0 and info["wall"] == 0 and info["failure"] == 0
    assert math.isnan(info["angle"]) and math.isnan(info["energy"])
    assert info["inputs"].shape == (2,) and np.isnan(info["inputs"]).all()


@pytest.mark.parametrize("env_id", IDS)
def test_planner_optimum_rolled_through_the_env_returns_minus_its_cost(env_id):
    from planners import plan

    task_name = shipped.ENV_IDS[env_id]
    result = plan(make_task(task_name))
    steps = rollout(gym.make(env_id), result.x[:, 0])[1:]
    assert len(steps) == 6 and steps[-1][2]
    assert sum(s[1] for s in steps) == pytest.approx(-result.cost, rel=1e-12, abs=1e-15)
    if task_name == "bounce-terminal":
        assert all(s[1] == 0.0 for s in steps[:-1])


@given(offsets=st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6))
def test_return_is_minus_J_of_the_angles_taken(offsets):
    angles = [a + o for a, o in zip(paper_angles(), offsets, strict=True)]
    task = make_task("bounce")
    try:
        cost = task.cost(angles)
    except errors.ImpactError:
        cost = None
    steps = rollout(gym.make("ParkourBot-Bounce-v0"), angles)[1:]
    if cost is None:
        assert steps[-1][4]["failure"] != 0
    else:
        assert len(steps) == 6 and sum(s[1] for s in steps) == pytest.approx(-cost, rel=1e-12)


def test_toward_wall_mode_is_the_paper_angle_mirrored_at_the_left_wall():
    env = gym.make("ParkourBot-Climb-v0", action_mode="toward_wall").unwrapped
    phis = [0.7, math.pi - 2.5, 0.6, math.pi - 2.6, 0.55, math.pi - 2.5]
    thetas = [0.7, 2.5, 0.6, 2.6, 0.55, 2.5]
    steps = rollout(env, phis)[1:]
    assert [s[4]["angle"] for s in steps] == pytest.approx(thetas, abs=1e-15)
    paper = rollout(gym.make("ParkourBot-Climb-v0"), thetas)[1:]
    for s, p in zip(steps, paper, strict=True):
        np.testing.assert_allclose(s[4]["state"], p[4]["state"], rtol=1e-13, atol=1e-13)
    # The top is the largest float32 below pi/2 (float32(pi/2) lies above it; test_info_schema.py
    # steps every id's corners).
    top = env.action_space.high[0]
    assert env.action_space.low.tolist() == [0.0] and float(top) < math.pi / 2
    assert np.nextafter(top, np.float32(np.inf)) == np.float32(math.pi / 2)
    assert env.layout.high == (float(top),)
    for theta, v1 in ((0.7, 1.0), (2.5, -1.0)):
        assert env.angle_from_action(env.action_from_angle(theta, v1), v1) == pytest.approx(theta)
    assert env.action_from_angle(2.5, -1.0) == pytest.approx(math.pi - 2.5)


def test_energy_action_replaces_the_task_energy():
    energies = [0.1, -0.05, 0.2, 0.0, 0.15, -0.1]
    env = gym.make("ParkourBot-Bounce-v0", energy_action=True)
    assert env.action_space.shape == (2,)
    assert env.action_space.low[1] == np.float32(-0.5) and env.action_space.high[1] == np.float32(0.5)
    steps = rollout(env, list(zip(paper_angles(), energies, strict=True)))[1:]
    cost = make_task("bounce", energy=energies).cost(paper_angles())
    assert sum(s[1] for s in steps) == pytest.approx(-cost, rel=1e-12)
    assert [s[4]["energy"] for s in steps] == energies
    assert [s[4]["inputs"].tolist() for s in steps] == [[a, e] for a, e in
                                                        zip(paper_angles(), energies, strict=True)]


def test_actions_outside_the_space_are_clipped():
    env = gym.make("ParkourBot-Bounce-v0", energy_action=True).unwrapped
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.4, 7.0]))
    assert info["energy"] == 0.5  # clipped to energy_bounds
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.array([-1.0, 0.0]))  # clipped to theta = 0
    assert info["angle"] == 0.0


@pytest.mark.parametrize("bad", [[math.nan], [math.inf], [-math.inf]])
def test_non_finite_actions_raise(bad):
    env = gym.make("ParkourBot-Bounce-v0", energy_action=True).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"must be finite.*entry \[0\]"):
        env.step(np.array(bad + [0.0]))
    with pytest.raises(ValueError, match=r"must be finite.*entry \[1\]"):
        env.step(np.array([RIGHT] + bad))
    env.step(np.array([RIGHT, 0.0]))  # the env is still usable


def test_action_shapes():
    env = gym.make("ParkourBot-Bounce-v0").unwrapped
    env.reset(seed=0)
    assert env.step(RIGHT)[4]["angle"] == RIGHT  # a number or a list is accepted for shape (1,)
    assert env.step([LEFT])[4]["angle"] == LEFT
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([RIGHT, 0.0]))


def test_step_outside_an_episode_raises():
    env = ParkourBotEnv(n_impacts=1)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([RIGHT]))
    env.reset(seed=0)
    assert env.step(np.array([RIGHT]))[2]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([LEFT]))


def test_reset_options():
    env = gym.make("ParkourBot-Bounce-v0").unwrapped
    obs, info = env.reset(seed=0, options={"x0": [-1.0, 0.0, 1.0, 0.5]})
    assert info["state"].tolist() == [-1.0, 0.0, 1.0, 0.5] and obs[1] == 0.0
    assert env.reset()[1]["state"].tolist() == [-1, -0.5, 1, 1]  # the override lasts one episode
    noisy = env.reset(seed=1, options={"start_noise": 0.1, "energy_noise": 0.1})
    assert not np.array_equal(noisy[1]["state"], [-1, -0.5, 1, 1])
    assert env.step(np.array([RIGHT]))[4]["energy"] != 0.0
    for options, match in (({"x0": [1.0, 2.0]}, "x0"), ({"x0": [0, 0, math.nan, 0]}, "x0"),
                           ({"start_noise": -1.0}, "start_noise"), ({"seed": 1}, "unknown")):
        with pytest.raises(ValueError, match=match):
            env.reset(options=options)


# -- failures -------------------------------------------------------------------------------

#: One way to reach each failure of the model through the env: (make kwargs, reset x0, action);
#: ``None``: a condition of the state alone, whose start ``reset`` refuses (:data:`REFUSED`).
FAILURES = {
    "non_finite_input": ({"energy": 1e308}, None, RIGHT),  # rdot^2 + 2E/m overflows
    "no_horizontal_velocity": None,
    "leg_points_away": ({}, None, LEFT),
    "foot_cannot_reach": ({}, [1.1, 0.0, 1.0, 1.0], RIGHT),
    "flight_too_long": ({}, [-1.0, -0.5, 1e-3, 1.0], RIGHT),
    "below_floor": ({}, [-1.0, -9.9, 0.2, 0.0], RIGHT),
    "leg_not_compressed": ({}, [-1.0, 0.0, 1.0, 5.0], 1.5),
    "insufficient_energy": ({"energy": -2.0}, None, RIGHT),
    "rebound_into_wall": ({"energy": -0.24}, [-1.0, -0.5, 1.0, 2.0], RIGHT),
}


def test_the_failure_table_covers_every_failure_of_the_model():
    assert set(FAILURES) == set(errors.FAILURE_REASONS)


#: A start of each failure that depends on the state alone: ``reset`` refuses it.
REFUSED = {"no_horizontal_velocity": [0.0, 0.0, 0.0, 1.0]}


def test_a_start_that_fails_whatever_the_action_is_refused():
    assert {r for r, case in FAILURES.items() if case is None} == set(REFUSED)
    env = gym.make("ParkourBot-Bounce-v0").unwrapped
    for reason, x0 in REFUSED.items():
        with pytest.raises(ValueError, match=f"reset option x0 .* cannot start .*{reason}"):
            env.reset(options={"x0": x0})
        code = env.task.system.step_batch(np.array([x0]), np.array([[RIGHT, 0.0]]))[3][0]
        assert env.failure_reasons[code - 1] == reason  # the model fails it at any action


@pytest.mark.parametrize("reason", sorted(r for r, case in FAILURES.items() if case is not None))
def test_every_failure_is_a_clean_termination(reason):
    kwargs, x0, angle = FAILURES[reason]
    env = gym.make("ParkourBot-Bounce-v0", penalty=2.0, **kwargs)
    obs0, _ = env.reset(seed=0, options=None if x0 is None else {"x0": x0})
    obs, reward, terminated, truncated, info = env.step(np.array([angle]))
    assert info["failure"] == 1 + errors.FAILURE_REASONS.index(reason)
    assert env.unwrapped.failure_reasons[info["failure"] - 1] == reason
    assert "message" not in info and reason in env.unwrapped.last_failure_message
    assert terminated and not truncated
    assert reward == -2.0 * 6  # penalty per impact not flown
    assert np.isfinite(obs).all() and np.array_equal(obs, obs0)
    assert info["impact"] == 0 and info["stage_cost"] == 0.0 and info["flight_time"] == 0.0


def test_a_failure_later_in_the_episode_is_penalized_for_the_impacts_left():
    env = gym.make("ParkourBot-Bounce-v0")
    steps = rollout(env, [RIGHT, LEFT, LEFT])[1:]
    code = 1 + env.unwrapped.failure_reasons.index("leg_points_away")
    assert [s[4]["failure"] for s in steps] == [0, 0, code]
    assert env.unwrapped.last_failure_message.startswith("impact 3: leg_points_away")
    env.reset()
    assert env.unwrapped.last_failure_message == ""
    assert steps[-1][1] == -1.0 * 4 and steps[-1][4]["impact"] == 2


finite_float = st.floats(allow_nan=False, allow_infinity=False)


@given(
    env_id=st.sampled_from(IDS),
    kwargs=st.sampled_from(CONFIGS + [{"g": 0.0}, {"n_impacts": 12, "m": 0.5}]),
    x0=st.one_of(st.none(), st.lists(st.floats(-3, 3), min_size=4, max_size=4)),
    actions=st.lists(st.lists(finite_float, min_size=2, max_size=2), min_size=1, max_size=12),
    seed=st.integers(0, 2**16),
)
def test_fuzz_no_finite_action_gives_a_non_finite_observation_or_reward(env_id, kwargs, x0, actions,
                                                                        seed):
    env = gym.make(env_id, **kwargs).unwrapped
    if x0 is not None and x0[2] == 0.0:  # q1dot = 0 never reaches a wall: refused
        with pytest.raises(ValueError, match="no_horizontal_velocity"):
            env.reset(seed=seed, options={"x0": x0})
        x0 = None
    obs, _ = env.reset(seed=seed, options=None if x0 is None else {"x0": x0})
    dim = env.action_space.shape[0]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(np.array(a[:dim]))
        assert np.isfinite(obs).all() and math.isfinite(reward)
        assert np.isfinite(info["state"]).all()
        assert 0 <= info["failure"] <= len(errors.FAILURE_REASONS)
        if terminated:
            break


def test_sb3_subproc_vec_env_from_module_prefixed_ids():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env("parkour_gym:ParkourBot-Climb-v0", n_envs=2, seed=0,
                        vec_env_cls=SubprocVecEnv, vec_env_kwargs={"start_method": "forkserver"},
                        env_kwargs={"action_mode": "toward_wall"})
    try:
        obs = venv.reset()
        assert obs.shape == (2, 9)
        obs, rewards, dones, infos = venv.step(np.array([[0.7], [0.7]], dtype=np.float32))
        assert np.isfinite(obs).all() and rewards.shape == (2,)
        assert all(info["failure"] == 0 and info["impact"] == 1 for info in infos)
    finally:
        venv.close()
