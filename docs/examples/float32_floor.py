"""The cost of the planner's own optimum sent as float32 actions, the dtype every policy emits.

    python docs/examples/float32_floor.py

A policy's action is a float32 array (the `-v2` action space's dtype), so it can apply the
optimal controls only to float32's resolution (about 6e-8 of the action range): this is the
lowest `J` a learned policy can reach on each id, next to the planner's own `J`. The last figure
is the same episode with every action component one float32 step off the optimum's nearest
float32 (up or down at random, the median over 20 draws): how exact a policy must be to come
near that floor.
"""

import gymnasium as gym
import numpy as np

import parkour_gym  # noqa: F401  (registers the ids)
from planners import plan


def episode_cost(env, result, rng=None) -> float:
    """`J` of the plan's controls sent as float32 actions (one float32 step off with `rng`)."""
    env.reset(seed=0)
    cost = 0.0
    for k, controls in enumerate(result.x, start=1):
        u = env.task.system.impact_inputs(k, controls)
        action = env.action_from_inputs([u[i] for i in env.layout.inputs], env._state)
        action = action.astype(np.float32)
        if rng is not None:
            action = np.nextafter(action, np.where(rng.random(action.shape) < 0.5, -2, 2).astype(np.float32))
        cost += env.step(action)[4]["stage_cost"]
    return cost


for env_id in ("ParkourBot-Climb-v2", "ParkourBot-Bounce-v2", "Juggler-Walk-v2"):
    env = gym.make(env_id).unwrapped
    result = plan(env.task)
    rng = np.random.default_rng(0)
    off = np.median([episode_cost(env, result, rng) for _ in range(20)])
    print(f"{env_id}: planner J = {result.cost:.3g}; its optimum as float32 actions: "
          f"J = {episode_cost(env, result):.3g}; each action one float32 step off: J = {off:.3g}")
