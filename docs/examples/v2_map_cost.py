"""What the ``-v2`` feasible-action map costs per state, and the floor of any exact map.

    python docs/examples/v2_map_cost.py [--env-id ParkourBot-Climb-v2] [--states 1024]

At ``--states`` states drawn around the id's start (normal, 0.05 per component, seed 0; the
first impact, a next one to look at): the impacts of the system's own step the map flies per
state (its search run as Python over ``step_batch``, counted), of them the grid's (one per
grid fraction, and the lookahead's where the fraction flies: what any procedure with the same
intervals must know), and the compiled map's CPU time per state (best of 5 calls over all the
states). The ``-v1`` vector env's step is one impact per row.
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import parkour_gym  # noqa: F401  (registers the ids)
from parkour_gym import feasible

parser = argparse.ArgumentParser()
parser.add_argument("--env-id", default="ParkourBot-Climb-v2")
parser.add_argument("--states", type=int, default=1024)
args = parser.parse_args()

env = gym.make(args.env_id).unwrapped
env.reset(seed=0)
search = env.feasible
X, base, nxt, look = env._feasible_args(env._state, env._k)
B = args.states
rng = np.random.default_rng(0)
states = np.tile(X, (B, 1)) + rng.normal(0.0, 0.05, (B, X.shape[1]))
bases, nexts, looks = np.tile(base, (B, 1)), np.tile(nxt, (B, 1)), np.ones(B, dtype=bool)

system = env.task.system
flown = [0]
step_batch = system.step_batch


def counted(x, u):
    flown[0] += len(x)
    return step_batch(x, u)


system.step_batch = counted
python = feasible._python_kernel(system)
m = search.m
chosen, box = np.empty((B, m)), np.empty((B, m, 2))
python(states, bases, nexts, looks, np.zeros((B, m)), *search._constants, search._params, chosen,
       box)
per_state = flown[0] / B

# The grid alone: each fraction flown, and its lookahead where it flies (the first probe that
# flies ends it), as the search does.
flown[0] = 0
grid_only = search._constants[:9] + (0, search._constants[10])  # no sectioning rounds
python(states, bases, nexts, looks, np.zeros((B, m)), *grid_only, search._params, chosen, box)
grid_per_state = flown[0] / B
system.step_batch = step_batch

search._run(states, bases, nexts, looks, None)  # compiled and loaded
best = np.inf
for _ in range(5):
    start = time.process_time()
    search._run(states, bases, nexts, looks, None)
    best = min(best, time.process_time() - start)
print(f"{args.env_id}: {per_state:.1f} impacts per state, {grid_per_state:.1f} of them the grid's "
      f"(with its lookahead); the compiled map {best / B * 1e6:.2f} us CPU per state "
      f"({best / B / per_state * 1e9:.0f} ns per impact), {B} states")
