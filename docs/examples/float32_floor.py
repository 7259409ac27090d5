"""The cost of the planner's own optimum sent as float32 actions, the dtype every policy emits.

    python docs/examples/float32_floor.py

A policy's action is a float32 array (the `-v2` action space's dtype), so it can apply the
optimal controls only to float32's resolution (about 6e-8 of the action range): this is the
lowest `J` a learned policy can reach on each id, next to the planner's own `J`.
"""

import gymnasium as gym
import numpy as np

import parkour_gym  # noqa: F401  (registers the ids)
from planners import plan

for env_id in ("ParkourBot-Climb-v2", "ParkourBot-Bounce-v2", "Juggler-Walk-v2"):
    env = gym.make(env_id).unwrapped
    result = plan(env.task)
    env.reset(seed=0)
    cost = 0.0
    for k, controls in enumerate(result.x, start=1):
        u = env.task.system.impact_inputs(k, controls)
        action = env.action_from_inputs([u[i] for i in env.layout.inputs], env._state)
        cost += env.step(action.astype(np.float32))[4]["stage_cost"]
    print(f"{env_id}: planner J = {result.cost:.3g}; its optimum as float32 actions: J = {cost:.3g}")
