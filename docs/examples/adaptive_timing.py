"""adaptive-mpc's decision time against an ``env.step`` of the same run (docs/adaptive-mpc.md).

The climb in the world ``m = 1.3``: per policy one warm-up episode, then the medians over 5
nominal episodes of the records' ``decision_times`` and ``step_times`` (seconds per impact).
"""

from __future__ import annotations

import numpy as np

from agents.common import envs
from agents.evaluation.episodes import run_episode
from agents.evaluation.planner_policy import PlannerPolicy

EPISODES = 5

env = envs.make_env("climb", {"world": {"m": 1.3}})
for name, kwargs in (("mpc", {}), ("adaptive-mpc", {}), ("adaptive-mpc", {"parameter_spread": {"m": 0.3}})):
    policy = PlannerPolicy(env, mode=name, **kwargs)
    run_episode(env, policy, 0, {})
    decisions, steps = [], []
    for _ in range(EPISODES):
        record = run_episode(env, policy, 0, {})
        decisions += record["decision_times"]
        steps += record["step_times"]
    decision, step = np.median(decisions), np.median(steps)
    print(f"{name} {kwargs}: J {record['cost']:.5f}, decision median {decision * 1e3:.2f} ms, "
          f"env.step median {step * 1e3:.3f} ms, ratio {decision / step:.0f}x")
