"""The feasible-action map of the -v2 environments (parkour_gym.feasible) against brute force."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
import shipped
from hypothesis import given, settings
from hypothesis import strategies as st

from parkour_gym import feasible
from parkour_gym.errors import ImpactError
from parkour_gym.tasks import make_task

V2_IDS = [env_id for env_id in shipped.ENV_IDS if env_id.endswith("-v2")]


def _flies(system, k, x, theta) -> bool:
    try:
        system.step(k, list(x), list(system.impact_inputs(k, [theta])))
    except ImpactError:
        return False
    return True


@pytest.mark.parametrize("task", ["climb", "bounce"])
def test_one_control_interval_is_the_brute_force_feasible_run(task):
    """On random states: every angle inside the interval flies; the interval's ends lie within
    the margin (plus the search's resolution) of the feasible run found on 4001 angles."""
    t = make_task(task)
    system, rng = t.system, np.random.default_rng(3)
    checked = 0
    for _ in range(30):
        x = np.array(t.x0) + rng.normal(0.0, [0.3, 0.5, 0.5, 1.0])
        if system.start_failure(x.tolist()):
            continue
        box = system.feasible_controls(x)[0]
        right = x[2] > 0
        grid = np.linspace(0.0, np.pi / 2, 4001)
        thetas = grid if right else np.pi - grid
        ok = np.array([_flies(system, 1, x, th) for th in thetas])
        if np.isnan(box).any():
            assert not ok.any()
            continue
        inside = rng.uniform(box[0], box[1], 50)
        assert all(_flies(system, 1, x, th) for th in inside)
        feasible_thetas = np.sort(thetas[ok])
        near = feasible_thetas[(feasible_thetas >= box[0] - 0.01) & (feasible_thetas <= box[1] + 0.01)]
        tolerance = (feasible.MARGIN + 2e-5) * np.pi / 2 + np.pi / 2 / 4000
        assert near.min() == pytest.approx(box[0], abs=tolerance)
        assert near.max() == pytest.approx(box[1], abs=tolerance)
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("env_id", V2_IDS)
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**16), data=st.data())
def test_every_action_flies_where_a_feasible_value_exists(env_id, seed, data):
    """Random unit actions from random reached states: an impact fails only where the
    observation's intervals said no value flies (NaN, shown as the whole range) or from the
    lookahead's horizon (a later impact), never at an impact whose map had feasible values."""
    env = gym.make(env_id).unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    done = False
    while not done:
        had_values = not np.isnan(env._intervals).any()
        a = data.draw(st.sampled_from([-1.0, 1.0, 0.0])) if rng.random() < 0.3 else None
        shape = env.action_space.shape
        action = np.full(shape, a) if a is not None else rng.uniform(-1, 1, shape)
        _, _, done, _, info = env.step(action.astype(np.float32))
        if had_values:
            assert info["failure"] == 0, (env_id, env.last_failure_message)


@pytest.mark.parametrize("env_id", ["Juggler-Walk-v2", "Hopper-Stones-v2"])
def test_two_controls_map_component_by_component(env_id):
    """Each component's interval given the earlier ones: the action's first component sweeps
    values the second can complete, every sampled pair flies, and the inverse map returns it."""
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1, 1, (40, 2)):
        values = env.inputs_from_action(a, env._state)
        u = list(env._base_inputs[0])
        for i, v in zip(env.layout.inputs, values, strict=True):
            u[i] = v
        env.task.system.step(1, list(env._state), u)  # raises if infeasible
        back = env.action_from_inputs(values, env._state)
        assert back == pytest.approx(a, abs=1e-9)


def test_planner_policy_reading_the_float32_observation_flies_the_plan():
    """The planner policy reads its state from the float32 observation and inverts the map at
    that rounded state: the map is continuous in the state, so its nominal episode costs the
    plan's J up to float32 actions. (With the juggler's paddle height kept to rounding, an
    interval's end jumped with the state's last digits and this episode cost 6.5e-4.)"""
    from agents.evaluation.planner_policy import action_for_controls
    from planners import plan

    env = gym.make("Juggler-Walk-v2")
    base = env.unwrapped
    result = plan(base.task, "gauss-newton")
    obs, _ = env.reset(seed=0)
    n = base.task.system.state_dim
    cost = 0.0
    for k in range(1, base.task.n_impacts + 1):
        action = action_for_controls(env, base.task, k, result.x[k - 1], obs[:n])
        obs, _, terminated, _, info = env.step(action)
        assert info["failure"] == 0
        cost += info["stage_cost"]
    assert cost < 1e-12  # the float32 floor, 3.8e-16


def _check_continuous_at(env, rng, where):
    x, k = np.array(env._state), env._k
    box = env.feasible_intervals(x, k)
    for _ in range(3):
        moved = env.feasible_intervals(x + rng.normal(0.0, 1e-9, x.shape), k)
        np.testing.assert_allclose(moved, box, atol=5e-5, err_msg=where)


@pytest.mark.parametrize("env_id", V2_IDS)
def test_the_map_is_continuous_in_the_state(env_id):
    """At every impact of the planner's optimum and of ten uniform random episodes, moving the
    state by 1e-9 moves no interval end by more than the search's resolution: a policy at
    nearly the same state gets nearly the same inputs. (With the juggler's paddle height kept
    to rounding, ends moved by up to the whole range at 38% of the random states.)"""
    from planners import plan

    env = gym.make(env_id).unwrapped
    result = plan(env.task)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for k, controls in enumerate(result.x, start=1):
        _check_continuous_at(env, rng, f"{env_id}, the plan's impact {k}")
        u = env.task.system.impact_inputs(k, controls)
        env.step(env.action_from_inputs([u[i] for i in env.layout.inputs], env._state))
    for episode in range(10):
        env.reset(seed=episode)
        done = False
        while not done:
            _check_continuous_at(env, rng, f"{env_id}, episode {episode}, impact {env._k + 1}")
            action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            done = env.step(action)[2]


def _reference_search(env, x, k):
    """The documented search in numpy over ``step_batch``, each sectioning round's points tried
    in order from the feasible side (as the kernel did before it bisected over them): the
    grid's longest feasible run (the first of equal ones), each end not on the range's edge
    moved by its rounds of sectioning in its grid cell, then the margin; each component
    at its interval's middle for the next.
    Returns the intervals ``(m, 2)``, per moved end ``(j, last feasible, first infeasible)``
    (fractions) and the test ``completes(chosen, j, t)`` (whether each value ``t`` of component
    ``j`` has a feasible completion)."""
    f, system = env.feasible, env.task.system
    lin, low, high, mirror, side, grid, complete, probe, sections, rounds, margin = f._constants
    N = env._n_impacts
    look = k + 1 < N
    base, nxt = np.array(env._base_inputs[k]), np.array(env._base_inputs[min(k + 1, N - 1)])

    def inputs(states, row, F):
        u = np.tile(row, (len(F), 1))
        a = low + F * (high - low)
        flipped = ~np.isnan(mirror) & ~(states[:, side] > 0)
        u[:, lin] = np.where(flipped, mirror - a, a)
        return u

    def flies(F):
        X = np.tile(x, (len(F), 1))
        _, _, xp, code = system.step_batch(X, inputs(X, base, F))
        ok = code == 0
        if look:
            saved = np.zeros(len(F), dtype=bool)
            for q in probe:
                saved |= system.step_batch(xp, inputs(xp, nxt, np.tile(q, (len(F), 1))))[3] == 0
            ok &= saved
        return ok

    def completes(chosen, j, t):
        tails = list(itertools.product(complete, repeat=f.m - 1 - j))
        F = np.array([[*chosen, v, *tail] for v in t for tail in tails])
        return flies(F).reshape(len(t), len(tails)).any(axis=1)

    box, chosen, brackets, cell = np.full((f.m, 2), np.nan), [], [], 1.0 / (len(grid) - 1)
    for j in range(f.m):
        ok = completes(chosen, j, grid) if not np.isnan(box[:j]).any() else np.zeros(len(grid))
        best, best_start, start = 0, -1, 0
        for g, flown in enumerate(ok):
            if not flown:
                start = g + 1
            elif g - start + 1 > best:
                best, best_start = g - start + 1, start
        if best == 0:
            chosen.append(0.5)
            box[j:] = np.nan
            break
        ends = [grid[best_start], grid[best_start + best - 1]]
        for s, at_edge in ((0, best_start == 0), (1, best_start + best == len(grid))):
            if at_edge:
                continue
            good = ends[s]
            bad = good - cell if s == 0 else good + cell
            for _ in range(rounds):
                step = (bad - good) / (sections + 1)
                t = good + step * np.arange(1, sections + 1)
                run = int(np.argmin(np.append(completes(chosen, j, t), False)))
                good, bad = good + step * run, bad if run == sections else good + step * (run + 1)
            brackets.append((j, good, bad))
            ends[s] = good + margin if s == 0 else good - margin
        if ends[0] > ends[1]:
            ends = [0.5 * (ends[0] + ends[1])] * 2
        box[j] = ends
        chosen.append(ends[0] + 0.5 * (ends[1] - ends[0]))
    return box, brackets, completes


@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v2", "ParkourBot-Bounce-v2",
                                    "Juggler-Walk-v2", "Hopper-Stones-v2"])
def test_the_bisected_sectioning_finds_the_in_order_search_s_intervals_bit_for_bit(env_id):
    """At random reached (and slightly moved) states, the compiled map's intervals are those of
    the sectioning that tries each round's points in order, bit for bit (with one crossing per
    round's bracket, both stop at the same point of the 2**-17 lattice), and each moved end
    brackets the boundary: its last feasible fraction flies and the next lattice point outward
    does not."""
    env = gym.make(env_id).unwrapped
    rng = np.random.default_rng(5)
    m = env.feasible.m
    episodes, compared, moved = (12, 0, 0) if m == 1 else (2, 0, 0)
    resolution = 1.0 / (feasible.GRID - 1) / (feasible.SECTIONS + 1) ** feasible.ROUNDS
    for episode in range(episodes):
        env.reset(seed=episode)
        done = False
        while not done:
            x = np.array(env._state)
            if episode % 2:
                x = x + rng.normal(0.0, 0.01, x.shape)
            want, brackets, completes = _reference_search(env, x, env._k)
            got = env.feasible_intervals(x, env._k)[0]
            np.testing.assert_array_equal(got, want)
            for j, good, bad in brackets:
                assert abs(bad - good) == resolution
                chosen = [lo + 0.5 * (hi - lo) for lo, hi in got[:j]]
                assert completes(chosen, j, [good]).all() and not completes(chosen, j, [bad]).any()
                moved += 1
            compared += 1
            action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            done = env.step(action)[2]
    assert compared >= (50 if m == 1 else 6) and moved >= compared // 2


@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v2", "Juggler-Walk-v2"])
def test_the_search_run_as_python_is_the_compiled_one(env_id):
    """Without a compiled kernel (a hand-written system, or no numba) the same source runs as
    Python over the system's ``step_batch``: the same intervals and mapped actions, bit for bit,
    at random reached states and actions."""
    env = gym.make(env_id).unwrapped
    f = env.feasible
    python = feasible._python_kernel(env.task.system)
    rng = np.random.default_rng(2)
    compared = 0
    for episode in range(3 if f.m == 1 else 1):
        env.reset(seed=episode)
        done = False
        while not done:
            X, base, nxt, look = env._feasible_args(env._state, env._k)
            A = rng.uniform(-1.0, 1.0, (1, f.m))
            chosen, box = f._run(X, base, nxt, look, A)
            got_chosen, got_box = np.empty((1, f.m)), np.empty((1, f.m, 2))
            python(X, base, nxt, look, A, *f._constants, f._params, got_chosen, got_box)
            np.testing.assert_array_equal(got_box, box)
            np.testing.assert_array_equal(got_chosen, chosen)
            compared += 1
            done = env.step(A[0].astype(np.float32))[2]
    assert compared >= (10 if f.m == 1 else 3)
