"""adaptive-mpc's decision time against an ``env.step`` of the same run (docs/adaptive-mpc.md).

The climb in the world ``m = 1.3``: per policy its setup (the construction: the nominal plan
and the kernels' first calls), the medians of the records' ``decision_times`` and
``step_times`` (seconds per impact) in its first episode (what a one-episode ``parkour-eval``
measures), then over 5 more nominal episodes (warm).
"""

from __future__ import annotations

import time

import numpy as np

from agents.common import envs
from agents.evaluation.episodes import run_episode
from agents.evaluation.planner_policy import PlannerPolicy

EPISODES = 5


def ratio(records) -> str:
    """The medians of the records' decision and ``env.step`` times, and their ratio."""
    decision = np.median([t for r in records for t in r["decision_times"]])
    step = np.median([t for r in records for t in r["step_times"]])
    return (f"decision median {decision * 1e3:.2f} ms, env.step median {step * 1e3:.3f} ms, "
            f"ratio {decision / step:.0f}x")


env = envs.make_env("climb", {"world": {"m": 1.3}})
for name, kwargs in (("mpc", {}), ("adaptive-mpc", {}), ("adaptive-mpc", {"parameter_spread": {"m": 0.3}})):
    start = time.perf_counter()
    policy = PlannerPolicy(env, mode=name, **kwargs)
    setup = time.perf_counter() - start
    first = run_episode(env, policy, 0, {})
    warm = [run_episode(env, policy, 0, {}) for _ in range(EPISODES)]
    print(f"{name} {kwargs}: J {warm[-1]['cost']:.5f}, setup {setup:.2f} s; first episode: "
          f"{ratio([first])}; warm: {ratio(warm)}")
