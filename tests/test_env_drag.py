"""The environments' drag option: the ParkourBot's integrated flight (DRAG_SPEC)."""

import gymnasium as gym
import numpy as np
import pytest

import parkour_gym  # noqa: F401  (registers the ids)
from parkour_gym.systems.parkourbot import DRAG_SPEC
from parkour_gym.tasks import make_task
from planners import plan

DRAG = 0.05


@pytest.fixture(scope="module")
def drag_optimum():
    task = make_task("climb", drag=DRAG)
    assert task.system.spec is DRAG_SPEC
    # L-BFGS-B needs the fewest integrated flights here (about 1 s; Gauss-Newton about 10 s).
    result = plan(task, "l-bfgs-b")
    assert result.success, result.message
    return task, result


def test_single_env_return_is_minus_the_drag_cost(drag_optimum):
    task, result = drag_optimum
    env = gym.make("ParkourBot-Climb-v0", drag=DRAG)
    assert env.unwrapped.task.system.spec is DRAG_SPEC
    env.reset(seed=0)
    rewards = [env.step(np.array([a]))[1] for a in result.angles]
    assert -sum(rewards) == pytest.approx(result.cost, rel=1e-12, abs=1e-15)
    # Drag changes the dynamics: the same angles cost something else without it.
    assert make_task("climb").cost(result.x) != pytest.approx(result.cost, rel=1e-3)


def test_vector_env_with_drag_equals_single_env(drag_optimum):
    _, result = drag_optimum
    angles = np.stack([result.angles, result.angles + 0.02, np.full(6, 0.7)], axis=1)
    vec = gym.make_vec("ParkourBot-Climb-v0", num_envs=3, vectorization_mode="vector_entry_point",
                       drag=DRAG)
    vec.reset(seed=3)
    singles = [gym.make("ParkourBot-Climb-v0", drag=DRAG) for _ in range(3)]
    for i, env in enumerate(singles):
        env.reset(seed=3 + i)
    done = np.zeros(3, dtype=bool)
    reasons = [None] * 3
    for k in range(6):
        obs, reward, terminated, _, info = vec.step(angles[k][:, None])
        for i, env in enumerate(singles):
            if done[i]:
                continue
            o, r, t, _, inf = env.step(np.array([angles[k, i]]))
            np.testing.assert_array_equal(obs[i], o)
            assert reward[i] == r and terminated[i] == t and info["failure"][i] == inf["failure"]
            if inf["failure"]:
                reasons[i] = env.unwrapped.failure_reasons[inf["failure"] - 1]
            done[i] = t
    # 0.7 rad points the leg at the right wall: the second impact (left wall) fails.
    assert reasons == [None, None, "leg_points_away"]
