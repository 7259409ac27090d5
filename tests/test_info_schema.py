"""Every registered id, every version: a fixed info schema, float32 action bounds inside the
ranges (the corners of every action space), and the checkers without matplotlib.

A recorder such as Minari's ``DataCollector`` needs the same info keys with the same types and
shapes at every ``reset`` and ``step``, with no ``None`` and no object arrays.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import shipped
from gymnasium.wrappers import RescaleAction

from parkour_gym.envs.impact import ImpactEnv, failure_reason
from parkour_gym.envs.juggler import JugglerEnv
from parkour_gym.envs.parkour import ParkourBotEnv
from parkour_gym.tasks import task_entry

IDS = list(shipped.ENV_IDS)


def single_schema(info: dict) -> dict:
    """Key -> (type, dtype, shape) of one single-env info; the values checked recordable."""
    schema = {}
    for key, value in info.items():
        if isinstance(value, np.ndarray):
            assert value.dtype == np.float64, (key, value.dtype)
            schema[key] = (np.ndarray, value.dtype, value.shape)
        else:
            assert type(value) in (int, float), (key, type(value))  # no None, no numpy scalar
            schema[key] = (type(value), None, None)
    return schema


def vector_schema(info: dict, num_envs: int) -> dict:
    schema = {}
    for key, value in info.items():
        assert isinstance(value, np.ndarray) and value.dtype in (np.float64, np.int64), key
        assert value.shape[0] == num_envs, key
        schema[key] = (value.dtype, value.shape)
    return schema


def actions(space, rng, n):
    """Uniform actions, the corners, and the middle: enough impacts succeed and fail."""
    corners = list(itertools.product(*zip(space.low, space.high, strict=True)))
    middle = (space.low + space.high) / 2
    out = [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(n)]
    out += [np.array(c, np.float32) for c in corners] + [middle.astype(np.float32)] * 6
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_single_env_info_schema_never_changes(env_id):
    env = gym.make(env_id)
    base = env.unwrapped
    rng = np.random.default_rng(0)
    # -v2's actions all fly: failures come from a strong impact noise there
    noisy = {base.noise_keyword: 1.0} if base.feasible_actions else None
    obs, info = env.reset(seed=0, options=noisy)
    schema = single_schema(info)
    keys = ["state", "impact", "impact_time", "flight_time", "pre_impact_state"]
    assert list(info)[:5] == keys and list(info)[-3:] == ["inputs", "stage_cost", "failure"]
    assert schema["impact"][0] is int and schema["failure"][0] is int
    assert schema["stage_cost"][0] is float and schema["impact_time"][0] is float
    n_inputs = len(base.task.system.input_names)
    assert info["inputs"].shape == (n_inputs,) and info["state"].shape == (base.task.system.state_dim,)
    codes = set()
    for a in actions(env.action_space, rng, 60):
        obs, reward, terminated, truncated, info = env.step(a)
        assert single_schema(info) == schema
        assert type(reward) is float
        codes.add(info["failure"])
        if info["failure"]:
            assert failure_reason(base.failure_reasons, info["failure"]) in base.failure_reasons
            assert base.last_failure_message.startswith(f"impact {info['impact'] + 1}: ")
            assert terminated and info["stage_cost"] == 0.0
        if terminated or truncated:
            obs, info = env.reset(options=noisy)
            assert single_schema(info) == schema and base.last_failure_message == ""
    assert 0 in codes and len(codes) > 1  # successes and failures both seen
    assert all(0 <= c <= len(base.failure_reasons) for c in codes)


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_info_schema_never_changes_and_matches_the_single_env(env_id):
    n = 16
    convention = task_entry(shipped.ENV_IDS[env_id]).convention
    # -v2's actions all fly: failures come from a strong impact noise there
    noisy = {convention.noise_keyword: 1.0} if env_id.endswith("-v2") else {}
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **noisy)
    single = gym.make(env_id, **noisy)
    _, single_info = single.reset(seed=0)
    rng = np.random.default_rng(1)
    obs, info = venv.reset(seed=0)
    schema = vector_schema(info, n)
    assert list(info) == list(single_info)  # the same keys, in the same order
    for key, value in single_info.items():
        dtype = np.int64 if type(value) is int else np.float64
        assert schema[key] == (dtype, (n, *np.shape(value))), key
    seen = np.zeros(0, np.int64)
    for _ in range(25):
        a = rng.uniform(venv.single_action_space.low, venv.single_action_space.high,
                        size=venv.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = venv.step(a)
        assert vector_schema(info, n) == schema
        assert reward.dtype == np.float64
        seen = np.concatenate([seen, info["failure"]])
    assert (seen == 0).any() and (seen > 0).any()
    assert seen.max() <= len(venv.failure_reasons)
    assert venv.failure_reasons == single.unwrapped.failure_reasons


@pytest.mark.parametrize(("cls", "task"), [(ParkourBotEnv, "bounce"), (JugglerEnv, "juggle"),
                                           (ImpactEnv, "hop")])
def test_the_manuals_failure_tables_are_the_systems_codes(cls, task):
    reasons = gym.make(task_entry(task).latest_env_id).unwrapped.failure_reasons
    doc = cls.__doc__
    for code, reason in enumerate(reasons, start=1):
        assert f"| {code} | `{reason}` |" in doc or f"{code} ``{reason}``" in doc, (code, reason)
    assert "Version History" in doc and "* v1:" in doc and "* v0:" in doc


# -- float32 bounds: the corners of every action space ---------------------------------------


def test_float32_bounds_lie_inside_every_range():
    for env_id in IDS:
        base = gym.make(env_id).unwrapped
        for mode, low, high in zip(base.layout.modes, base.layout.low, base.layout.high, strict=True):
            assert mode.low <= low <= high <= mode.high
            assert np.float32(low) == low and np.float32(high) == high  # float32 numbers exactly
            if base.feasible_actions:  # -v2: [-1, 1] across the feasible part of the range
                assert (base.action_space.low == -1).all() and (base.action_space.high == 1).all()
            else:
                assert np.array_equal(base.action_space.low, np.array(base.layout.low, np.float32))
                assert np.array_equal(base.action_space.high,
                                      np.array(base.layout.high, np.float32))
            if not np.float32(mode.high) == mode.high:  # rounded: one float32 step inside
                assert np.nextafter(np.float32(high), np.float32(np.inf)) == np.float32(mode.high)


def first_impacts(env, corner_actions, seed=0):
    """Step ``corner_actions`` from the default start; the failure names, None where flown."""
    env.reset(seed=seed)
    out = []
    for a in corner_actions:
        info = env.step(a)[4]
        out.append(failure_reason(env.unwrapped.failure_reasons, info["failure"]))
        if info["failure"]:
            break
    return out, info


#: Per system, which corners are feasible by design, from the default start. The ParkourBot's
#: toward-wall space: the horizontal leg (phi = low) bounces off both walls; at the top (phi just
#: below pi/2) the leg points at the wall (no ``leg_points_away``, which the float32 pi/2 gave)
#: but, vertical, pushes up and not off the wall (``rebound_into_wall``). The paper's space: low
#: (theta = 0) is the right wall's horizontal leg, high (just below pi) the left wall's.
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("rescaled", [False, True], ids=["raw", "RescaleAction"])
def test_corners_of_every_action_space(env_id, rescaled):
    env = gym.make(env_id)
    low, high = env.action_space.low, env.action_space.high
    if rescaled:
        env = RescaleAction(env, np.float32(-1.0), np.float32(1.0))
        low, high = -np.ones_like(low), np.ones_like(high)
    base = env.unwrapped
    name = env_id.rsplit("-v", 1)[0]
    if base.feasible_actions:  # -v2: every corner flies, at the ends of the feasible map
        for corner in itertools.product(*zip(low, high, strict=True)):
            corner = np.array(corner, np.float32)
            env.reset(seed=0)
            expected = base.inputs_from_action(corner, base.task.x0)
            reasons, info = first_impacts(env, [corner])
            assert reasons == [None], corner
            assert [info["inputs"][i] for i in base.layout.inputs] == expected, corner
        return
    if name.startswith("ParkourBot"):
        if base.action_mode == "toward_wall":
            assert first_impacts(env, [low, low])[0] == [None, None]
            reasons, info = first_impacts(env, [high])
            assert reasons == ["rebound_into_wall"]
            assert info["angle"] == float(base.action_space.high[0]) < math.pi / 2
        else:
            assert first_impacts(env, [low, high])[0] == [None, None]  # right wall, left wall
            reasons, info = first_impacts(env, [high])
            assert reasons == ["leg_points_away"]  # the left wall's angle at the right wall
            assert info["angle"] == float(base.action_space.high[0]) < math.pi
    elif name.startswith("Juggler"):
        for corner in itertools.product(*zip(low, high, strict=True)):
            assert first_impacts(env, [np.array(corner, np.float32)])[0] == [None], corner
    else:  # the hopper: the corners with the leg forward (theta = high) land
        for energy in (low[1], high[1]):
            assert first_impacts(env, [np.array([high[0], energy], np.float32)])[0] == [None]
    # Each corner applies the space's float32 bound exactly (RescaleAction's +-1 too: the
    # environment clips to those same numbers).
    for corner in itertools.product(*zip(low, high, strict=True)):
        _, info = first_impacts(env, [np.array(corner, np.float32)])
        bound = np.where(np.array(corner) == high, base.action_space.high, base.action_space.low)
        expected = base.layout.to_inputs([float(v) for v in bound], base.task.x0)
        assert [info["inputs"][i] for i in base.layout.inputs] == expected, corner


# -- without matplotlib ----------------------------------------------------------------------


def test_check_env_passes_and_render_modes_are_honest_without_matplotlib():
    code = """
import sys, warnings
sys.modules["matplotlib"] = None  # as if the plot extra were not installed
import gymnasium as gym
from gymnasium.error import DependencyNotInstalled
from gymnasium.utils.env_checker import check_env
import parkour_gym
for env_id in ("ParkourBot-Climb-v1", "Juggler-v0", "Hopper-Stones-v1"):
    env = gym.make(env_id)
    assert env.unwrapped.metadata["render_modes"] == [], env.unwrapped.metadata
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
        try:
            gym.make(env_id, render_mode="rgb_array")
        except DependencyNotInstalled as err:
            assert "parkour-gym[plot]" in str(err)
        else:
            raise AssertionError("render_mode without matplotlib")
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_render_modes_with_matplotlib():
    pytest.importorskip("matplotlib")
    env = gym.make("ParkourBot-Climb-v1").unwrapped
    assert env.metadata["render_modes"] == ["human", "rgb_array"] == ParkourBotEnv.metadata["render_modes"]


# -- v1's penalty ----------------------------------------------------------------------------


@pytest.mark.parametrize("task", list(shipped.TASK_IDS))
def test_v1_penalty_exceeds_every_sampled_feasible_stage_cost(task):
    """The manuals' figures (bound or search) hold on 4000 random episodes of each task."""
    n, rng = 4000, np.random.default_rng(5)
    venv = gym.make_vec(shipped.version_id(task, 1), num_envs=n,
                        vectorization_mode="vector_entry_point")
    space = venv.single_action_space
    venv.reset(seed=0)
    alive, worst = np.ones(n, bool), 0.0
    for _ in range(venv.task.n_impacts):
        info = venv.step(rng.uniform(space.low, space.high, size=(n, *space.shape)))[4]
        alive &= info["failure"] == 0
        worst = max(worst, info["stage_cost"][alive].max(initial=0.0))
    assert 0 < worst < venv.penalty / 1.5 and venv.penalty > 1.0
