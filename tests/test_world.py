"""A world of its own (issue 35): the env flies ``world=`` / ``parameter_noise=`` parameter values
while the task (targets, costs, energy schedule, the -v2 map) keeps the nominal model."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import parkour_gym  # noqa: F401  (registers the ids)
from parkour_gym.envs.impact import failure_reason
from parkour_gym.errors import ENV_FAILURE_REASON
from parkour_gym.rollout import rollout
from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.systems.parkourbot import DRAG_SPEC, SPEC
from parkour_gym.tasks import make_task
from parkour_gym.world import MAX_REDRAWS, draw_world

IDS = ["ParkourBot-Climb-v1", "Juggler-v1", "Hopper-Stones-v1", "ParkourBot-Bounce-v2"]


def make(env_id, **kwargs):
    return gym.make(env_id, disable_env_checker=True, **kwargs)


def make_vec(env_id, n, **kwargs):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def episode(env, actions, seed, options=None):
    """obs, rewards and infos of one episode (ends early at a failure)."""
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, info)]
    for a in actions:
        obs, reward, terminated, _, info = env.step(a)
        out.append((obs, reward, info))
        if terminated:
            break
    return out


def same(a, b, skip=("world",)):
    assert len(a) == len(b)
    for (o1, r1, i1), (o2, r2, i2) in zip(a, b, strict=True):
        assert np.array_equal(o1, o2) and r1 == r2
        assert set(i1) - set(skip) == set(i2) - set(skip)
        for key in set(i1) - set(skip):
            assert np.array_equal(i1[key], i2[key], equal_nan=True), key


def random_actions(env, n, seed):
    rng = np.random.default_rng(seed)
    space = env.action_space
    return [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(n)]


# -- the world equals the model by default -------------------------------------------------

@pytest.mark.parametrize("env_id", IDS)
def test_the_default_world_is_the_model_bit_for_bit(env_id):
    plain = make(env_id, start_noise=0.01)
    base = plain.unwrapped
    assert base.world_system is base.task.system and base.world == base.task.system.world_values()
    nominal = base.task.system.world_values()
    first = next(iter(nominal))
    others = [make(env_id, start_noise=0.01, world={}),
              make(env_id, start_noise=0.01, world={first: nominal[first]}),
              make(env_id, start_noise=0.01, parameter_noise={first: 0.0})]
    for seed in range(3):
        actions = random_actions(plain, 8, seed)
        expected = episode(plain, actions, seed)
        assert "world" not in expected[0][2]  # the default schema is unchanged
        for env in others:
            got = episode(env, actions, seed)
            same(got, expected)
            assert all(info["world"] == nominal for _, _, info in got)


# -- a world with other values ----------------------------------------------------------------

def test_a_heavier_world_flies_differently_and_is_rewarded_by_the_task():
    env = make("ParkourBot-Climb-v1", world={"m": 1.3})
    base = env.unwrapped
    task = base.task
    assert task.system.params.m == 1.0 and base.world_system.params.m == 1.3
    assert task.system.schedule == base.world_system.schedule  # the energy stays m g h, nominal
    angles = np.full(6, math.pi / 4)
    steps = episode(env, [np.array([a]) for a in angles], seed=0)
    assert all(info["world"]["m"] == 1.3 for _, _, info in steps)
    # Re-simulate on a system built from scratch with m = 1.3 (not with_params) and the
    # task's own energy schedule: the env's states are its states, its rewards the task's
    # stage costs of them.
    flown = SymbolicSystem(SPEC, controls=("theta",), schedule=task.system.schedule, m=1.3)
    thetas = [info["angle"] for _, _, info in steps[1:]]
    traj = rollout(flown, task.x0, np.array(thetas)[:, None], task.tau0)
    assert np.array_equal(np.array([info["state"] for _, _, info in steps[1:]]), traj.x_plus)
    rewards = [r for _, r, _ in steps[1:]]
    assert -sum(rewards) == pytest.approx(task.trajectory_cost(traj), rel=1e-12, abs=1e-15)
    assert -sum(rewards) != pytest.approx(task.cost(np.array(thetas)), rel=1e-3)  # not the model


def test_a_leg_length_world_keeps_the_walls_and_the_model_keeps_its_own():
    base = make("ParkourBot-Bounce-v1", world={"l": 0.35}).unwrapped
    assert base.world_system.params.l == 0.35
    assert base.world_system.params.d == base.task.system.params.d  # d is not re-derived
    assert base.task.system.params.l == 0.3


# -- parameter noise ----------------------------------------------------------------------------

def worlds(env, seeds):
    return [env.reset(seed=s)[1]["world"] for s in seeds] + [env.reset()[1]["world"]]


def test_a_world_system_searches_its_own_feasible_controls():
    """with_params shares the model's kernels, not the searches it made with its values: the
    world's feasible interval after the model's is the one a fresh world system finds."""
    task = make_task("climb")
    model_first = task.system.feasible_controls(task.x0, 1)
    world = task.system.with_params(g=3.0)
    fresh = make_task("climb").system.with_params(g=3.0)
    np.testing.assert_array_equal(world.feasible_controls(task.x0, 1),
                                  fresh.feasible_controls(task.x0, 1))
    assert not np.array_equal(world.feasible_controls(task.x0, 1), model_first)
    np.testing.assert_array_equal(task.system.feasible_controls(task.x0, 1), model_first)


def test_parameter_noise_draws_a_seeded_world_per_episode():
    noise = {"m": 0.1, "g": 0.05}
    env = make("ParkourBot-Climb-v1", parameter_noise=noise)
    first = worlds(env, [0, 1, 2])
    again = worlds(make("ParkourBot-Climb-v1", parameter_noise=noise), [0, 1, 2])
    assert first == again  # same seeds, same worlds
    assert len({w["m"] for w in first}) == 4 and len({w["g"] for w in first}) == 4
    for w in first:
        assert w["l"] == 0.3 and w["drag"] == 0.0  # not named: the model's
    # the reported world is the one flown
    env.reset(seed=5)
    base = env.unwrapped
    flown = base.world_system.params
    assert (flown.m, flown.g) == (base.episode_world["m"], base.episode_world["g"])
    assert base.task.system.params.m == 1.0
    # around the world= value, not the model's
    heavy = make("ParkourBot-Climb-v1", world={"m": 2.0}, parameter_noise={"m": 0.01})
    ms = [w["m"] for w in worlds(heavy, range(20))]
    assert all(abs(m - 2.0) < 0.1 for m in ms) and len(set(ms)) == 21


def test_a_large_std_stays_in_the_domain_by_redrawing():
    env = make("ParkourBot-Bounce-v1", parameter_noise={"m": 5.0, "g": 3.0, "floor": 2.0})
    drawn = [env.reset(seed=s)[1]["world"] for s in range(300)]
    m = np.array([w["m"] for w in drawn])
    g = np.array([w["g"] for w in drawn])
    floor = np.array([w["floor"] for w in drawn])
    assert (m > 0).all() and (g >= 0).all()
    assert m.min() < 0.2 and g.min() < 0.2  # truncated, not clipped: no mass at a bound
    assert len(set(m.tolist())) == 300
    assert (floor > 0).any() and (floor < -10).any()  # no domain: no truncation


def test_the_draw_is_bounded():
    from parkour_gym.definition import Parameter

    calls = []

    def never(_calls=calls):  # every draw out of the domain
        _calls.append(1)
        return -1e9

    out = draw_world({"m": Parameter("m", 1.0, check="positive")}, {"m": 1.0}, {"m": 1.0}, never)
    assert out == {"m": 1.0} and len(calls) == MAX_REDRAWS


def test_a_reset_option_sets_one_episodes_world():
    env = make("ParkourBot-Climb-v1", world={"g": 1.1}, parameter_noise={"m": 0.1})
    _, info = env.reset(seed=0, options={"world": {"m": 1.3}})
    assert info["world"]["m"] == 1.3 and info["world"]["g"] == 1.1
    assert env.unwrapped.world_system.params.m == 1.3
    info = env.step(np.array([0.7]))[4]
    assert info["world"]["m"] == 1.3
    _, info = env.reset()
    assert info["world"]["m"] != 1.3 and info["world"]["g"] == 1.1  # drawn again
    # the option's world flies as the keyword's does
    option = episode(make("ParkourBot-Climb-v1"), [np.array([0.7])] * 6, 0,
                     options={"world": {"m": 1.3}})
    keyword = episode(make("ParkourBot-Climb-v1", world={"m": 1.3}), [np.array([0.7])] * 6, 0)
    same(option, keyword)
    # the schema is the env's: no "world" key without the keywords, the episode's world an
    # attribute
    assert "world" not in option[-1][2] and keyword[-1][2]["world"]["m"] == 1.3


# -- single and vector ----------------------------------------------------------------------------

def assert_vector_equals_singles(env_id, kwargs, n=4, steps=16, seed=3, options=None,
                                 fused=True):
    venv = make_vec(env_id, n, **kwargs)
    if not fused:
        venv._fused = None
    singles = [make(env_id, **kwargs) for _ in range(n)]
    rng = np.random.default_rng(seed)
    space = venv.single_action_space
    obs, info = venv.reset(seed=seed, options=options)
    firsts = [env.reset(seed=seed + i, options=options) for i, env in enumerate(singles)]
    expected = [(o, 0.0, False, i) for o, i in firsts]
    done = np.zeros(n, dtype=bool)
    for _ in range(steps + 1):
        for i, (o, _, _, inf) in enumerate(expected):
            assert np.array_equal(obs[i], o), i
            for key, value in inf.items():
                if key == "world":
                    assert {k: float(v[i]) for k, v in info["world"].items()} == value
                else:
                    assert np.array_equal(info[key][i], value, equal_nan=True), (key, i)
        actions = rng.uniform(space.low, space.high, size=(n, *space.shape)).astype(np.float32)
        obs, reward, terminated, _, info = venv.step(actions)
        expected = []
        for i, env in enumerate(singles):
            if done[i]:
                o, inf = env.reset()
                expected.append((o, 0.0, False, inf))
            else:
                o, r, t, _, inf = env.step(actions[i])
                expected.append((o, r, t, inf))
        assert [e[1] for e in expected] == reward.tolist()
        assert [e[2] for e in expected] == terminated.tolist()
        done = terminated
    return venv


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("kwargs", [
    {"world": {"m": 1.3, "l": 0.32}},
    {"parameter_noise": {"m": 0.1, "g": 0.05}, "start_noise": 0.01, "energy_noise": 0.02},
    {"world": {"g": 1.1}, "parameter_noise": {"l": 0.2}},
])
def test_vector_env_equals_single_envs_with_worlds(kwargs, fused):
    venv = assert_vector_equals_singles("ParkourBot-Climb-v1", kwargs, fused=fused)
    assert venv.world == venv._template.world


@pytest.mark.parametrize("env_id", ["Juggler-v2", "Hopper-Stones-v1", "ParkourBot-Bounce-v2"])
def test_vector_env_equals_single_envs_with_noise_on_other_systems(env_id):
    first = next(iter(make(env_id).unwrapped.world))
    assert_vector_equals_singles(env_id, {"parameter_noise": {first: 0.05}}, n=3, steps=10)


def test_vector_reset_option_world_applies_until_each_autoreset():
    venv = assert_vector_equals_singles("ParkourBot-Climb-v1", {"parameter_noise": {"m": 0.1}},
                                        options={"world": {"m": 1.3}})
    assert venv._off_base.all()  # every row flies a drawn world now
    venv.reset(seed=0, options={"world": {"g": 1.2}})
    info = venv.step(np.full((4, 1), 0.7))[4]
    assert info["world"]["g"].tolist() == [1.2] * 4 and info["world"]["m"].tolist() == [1.0] * 4
    assert not info["world"]["g"].flags.writeable


# -- the -v2 map --------------------------------------------------------------------------------

def test_the_feasible_map_is_the_models():
    """The -v2 map and its observed intervals come from the model (what the agent is given),
    not from the world: the same observation at the same state whatever the world."""
    from parkour_gym.feasible import FeasibleActions

    nominal = make("ParkourBot-Bounce-v2")
    world = make("ParkourBot-Bounce-v2", world={"l": 0.45, "d": 1.1})
    o1, _ = nominal.reset(seed=0)
    o2, _ = world.reset(seed=0)
    assert np.array_equal(o1, o2)
    base = world.unwrapped
    assert base.feasible is not None
    theirs = FeasibleActions(base.world_system, base.layout).intervals(
        *base._feasible_args(base._state, 0))
    assert not np.allclose(theirs, base._intervals)  # the world's own map would differ


# -- bad inputs -------------------------------------------------------------------------------------

BAD = [
    ({"world": {"mass": 1.3}}, "world names 'mass', which is not a physical parameter of "
     "parkourbot; known: m, g, l, d, floor, max_flight_time, drag"),
    ({"world": {"energy_bounds": [0, 1]}}, "world names 'energy_bounds', a pair"),
    ({"world": {"m": 0.0}}, "world parameter 'm' must be > 0, got 0.0"),
    ({"world": {"g": -1}}, "world parameter 'g' must be >= 0, got -1"),
    ({"world": {"m": math.inf}}, "world parameter 'm' must be a finite number, got inf"),
    ({"world": {"m": "1"}}, "world parameter 'm' must be a finite number, got '1'"),
    ({"world": {"drag": -0.1}}, "world parameter 'drag' must be >= 0, got -0.1"),
    ({"world": [1.3]}, "world must be a dict of parameter names to numbers"),
    ({"parameter_noise": {"m": -0.1}}, "parameter_noise['m'] must be a finite number >= 0"),
    ({"parameter_noise": {"m": math.nan}}, "parameter_noise['m'] must be a finite number >= 0"),
    ({"parameter_noise": {"x": 0.1}}, "parameter_noise names 'x', which is not"),
    ({"parameter_noise": {"m": 1e300}}, "parameter_noise['m'] = 1e+300 is too large"),
]


@pytest.mark.parametrize(("kwargs", "message"), BAD)
def test_bad_worlds_are_one_line_errors_at_make(kwargs, message):
    for build in (lambda: make("ParkourBot-Climb-v1", **kwargs),
                  lambda: make_vec("ParkourBot-Climb-v1", 2, **kwargs)):
        with pytest.raises(ValueError) as err:
            build()
        assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(("kwargs", "message"), BAD[:8])
def test_bad_world_options_are_one_line_errors_at_reset(kwargs, message):
    env = make("ParkourBot-Climb-v1")
    env.reset(seed=0)
    state = env.unwrapped._state
    venv = make_vec("ParkourBot-Climb-v1", 2)
    venv.reset(seed=0)
    for target in (env, venv):
        with pytest.raises(ValueError) as err:
            target.reset(seed=1, options={"world": kwargs["world"]})
        assert message.replace("world", "reset option world", 1) in str(err.value)
        assert "\n" not in str(err.value)
    assert env.unwrapped._state == state and env.unwrapped.world_system is env.unwrapped.task.system


#: A world of valid values that flies the state past float32's range, the observation's: the
#: climb's energy over a mass of 1e-300 kg takes off at ~1e150 m/s.
FAR = {"world": {"m": 1e-300}}


@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v1", "ParkourBot-Climb-v2"])
def test_a_world_that_flies_past_float32_fails_the_impact_by_name(env_id):
    env = make(env_id, **FAR)
    base = env.unwrapped
    obs0, _ = env.reset(seed=0)
    x0 = list(base._state)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert terminated and not truncated
    assert failure_reason(base.failure_reasons, info["failure"]) == "state_out_of_range"
    assert base.failure_reasons[-1] == ENV_FAILURE_REASON == "state_out_of_range"
    assert base.failure_reasons[:-1] == base.task.system.failure_reasons
    message = base.last_failure_message
    assert message.startswith("impact 1: state_out_of_range: ") and "float32's range" in message
    assert "\n" not in message and "e+149" in message  # the state that flew, named
    n = len(x0)  # the last feasible state (-v2: the intervals then the whole range)
    assert np.isfinite(obs).all() and np.array_equal(obs[:n], obs0[:n])
    assert info["state"].tolist() == x0 and info["flight_time"] == 0.0 and info["impact"] == 0
    assert reward == -base.reward_scale * base.penalty * base.task.n_impacts


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v1", "ParkourBot-Climb-v2"])
def test_vector_env_fails_a_flight_past_float32_as_the_single_env(env_id, fused):
    venv = assert_vector_equals_singles(env_id, FAR, n=3, steps=4, fused=fused)
    venv.reset(seed=0)
    obs, reward, terminated, _, info = venv.step(np.zeros((3, *venv.single_action_space.shape)))
    code = 1 + venv.failure_reasons.index("state_out_of_range")
    assert info["failure"].tolist() == [code] * 3 and terminated.all()
    assert np.isfinite(obs).all() and np.isfinite(info["state"]).all()


def test_one_row_flying_past_float32_fails_alone():
    """Rows in different worlds (the numpy path, grouped by world): only the far one fails."""
    venv = make_vec("ParkourBot-Climb-v1", 2)
    venv.reset(seed=0)
    venv._start_worlds(np.array([1]), FAR["world"])  # row 1's episode in the far world
    assert venv._flying_world() is None
    obs, _, terminated, _, info = venv.step(np.full((2, 1), 0.7))
    assert info["failure"].tolist() == [0, 1 + venv.failure_reasons.index("state_out_of_range")]
    assert terminated.tolist() == [False, True] and np.isfinite(obs).all()


def test_a_hand_written_system_flies_only_its_model():
    from parkour_gym.world import check_world

    class Bare:
        world_parameters: dict = {}

    with pytest.raises(ValueError, match="known: none"):
        check_world(Bare(), {"m": 1.0})


# -- drag: the unmodeled effect ------------------------------------------------------------------

def test_a_drag_world_flies_drag_against_the_drag_free_model():
    from planners import plan

    task = make_task("climb")
    result = plan(task, "gauss-newton")
    assert result.success, result.message
    env = make("ParkourBot-Climb-v0", world={"drag": 0.05})
    base = env.unwrapped
    assert base.task.system.spec is SPEC and base.world_system.spec is DRAG_SPEC
    assert base.world_system.params.drag == 0.05
    _, info = env.reset(seed=0)
    assert info["world"]["drag"] == 0.05
    rewards = [env.step(np.array([a]))[1] for a in result.angles]
    flown = -sum(rewards)
    assert flown > result.cost + 1e-3  # the nominal plan costs more in the drag world
    # the flown cost is the task's cost of the drag trajectory
    drag = make_task("climb", drag=0.05)  # the same energy m g h: m and g are the model's
    assert flown == pytest.approx(drag.cost(result.x), rel=1e-9)
    # the vector env flies the same
    venv = make_vec("ParkourBot-Climb-v0", 2, world={"drag": 0.05})
    venv.reset(seed=0)
    total = np.zeros(2)
    for a in result.angles:
        total -= venv.step(np.full((2, 1), a))[1]
    assert total.tolist() == [flown, flown]
