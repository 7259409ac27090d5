"""mpc re-solving at every impact against mpc following its plan's feedback law between re-solves.

    python docs/examples/mpc_feedback.py [--episodes 40]

On bounce and climb (the main job's tasks, their -v0 ids) under the evaluation's energy noise
(std 0.02), for each ``replan_threshold`` (0: re-solve at every impact, the default): the mean
and median J over the same seeded episodes, the episodes that crashed, the mean decision time,
the share of decisions made by the feedback law, and that time over one ``env.step`` measured
in the same run (issue 20's aim: at most 20x); and the same for ``robust-mpc`` with its defaults
(aim: at most 100x).
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import parkour_gym  # noqa: F401  (registers the ids)
from agents import older_versions_quiet
from agents.evaluation.planner_policy import PlannerPolicy

parser = argparse.ArgumentParser()
parser.add_argument("--episodes", type=int, default=40)
parser.add_argument("--thresholds", default="0,0.01,0.05")
args = parser.parse_args()


def step_seconds(env, steps: int = 3000) -> float:
    """The mean time of one ``env.step`` over ``steps`` steps of a fixed action, each timed
    alone (the resets between episodes are not counted)."""
    env.reset(seed=0)
    action = env.action_space.sample()
    total, done = 0.0, False
    for _ in range(steps):
        if done:
            env.reset()
        begin = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        total += time.perf_counter() - begin
        done = terminated or truncated
    return total / steps


print("| task | policy | replan_threshold | mean J | median J | crashed | decision ms | feedback "
      "decisions | decision / env.step |")
print("|---|---|---|---|---|---|---|---|---|")
for task, env_id in (("bounce", "ParkourBot-Bounce-v0"), ("climb", "ParkourBot-Climb-v0")):
    with older_versions_quiet():
        env = gym.make(env_id)
    runs = [("mpc", float(v)) for v in args.thresholds.split(",")] + [("robust-mpc", None)]
    for name, threshold in runs:
        policy = (PlannerPolicy(env, "mpc", replan_threshold=threshold) if name == "mpc"
                  else PlannerPolicy(env, "robust-mpc"))
        costs, crashed = [], 0
        for episode in range(args.episodes):
            obs, _ = env.reset(seed=1000 + episode, options={"energy_noise": 0.02})
            cost, done, start = 0.0, False, True
            while not done:
                action, _ = policy.predict(obs, episode_start=np.array([start]))
                start = False
                obs, _, terminated, truncated, info = env.step(action)
                cost += info["stage_cost"]
                crashed += info["failure"] > 0
                done = terminated or truncated
            costs.append(cost)
        decision = float(np.mean(policy.decision_times))
        share = policy.feedback_decisions / len(policy.decision_times)
        print(f"| {task} | {name} | {'-' if threshold is None else f'{threshold:g}'} | "
              f"{np.mean(costs):.3g} | {np.median(costs):.3g} | {crashed} | {1e3 * decision:.3g} | "
              f"{100 * share:.0f}% | {decision / step_seconds(env):.0f}x |", flush=True)
