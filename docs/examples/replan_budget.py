"""mpc's re-solves with the iteration budget (``replan_maxiter``, default 15) against none.

    python docs/examples/replan_budget.py [--episodes 100] [--tasks climb bounce ...]

For each task and noisy condition of the evaluation (``agents.evaluation.episodes.condition_options``), the
same seeded episodes (seeds ``0..episodes-1``) under ``mpc`` with every re-solve after an impact
run to convergence (``replan_maxiter=None``), with the default budget (handing over to Newton
after ``newton_after`` iterations as a plan does), and with the budget all Levenberg-Marquardt's
(``replan_newton=False``): mean and median J, the episodes that crashed, and the mean decision
time.
"""

import argparse

import numpy as np

from agents.common import envs
from agents.evaluation.episodes import condition_options, run_episode
from agents.evaluation.planner_policy import DEFAULT_REPLAN_MAXITER, PlannerPolicy
from planners import REGISTRY

parser = argparse.ArgumentParser()
parser.add_argument("--episodes", type=int, default=100)
parser.add_argument("--tasks", nargs="+", default=["bounce", "climb", "juggle-walk", "juggle-height", "hop"])
parser.add_argument("--conditions", nargs="+", default=["start", "energy", "both"])
args = parser.parse_args()

NEWTON_AFTER = REGISTRY["gauss-newton"].options["newton_after"].default

print("| task | condition | replan_maxiter | mean J | median J | crashed | decision ms |")
print("|---|---|---|---|---|---|---|")
for task in args.tasks:
    env = envs.make_env(task)
    for condition in args.conditions:
        options = condition_options(task, condition)
        for budget, newton in ((None, True), (DEFAULT_REPLAN_MAXITER, True),
                               (DEFAULT_REPLAN_MAXITER, False)):
            policy = PlannerPolicy(env, "mpc", replan_maxiter=budget, replan_newton=newton)
            episodes = [run_episode(env, policy, seed, options) for seed in range(args.episodes)]
            costs = [episode["cost"] for episode in episodes]
            crashed = sum(bool(episode["failure"]) for episode in episodes)
            label = ("none" if budget is None else
                     f"{budget} (default; Newton after {NEWTON_AFTER})" if newton
                     else f"{budget}, Levenberg-Marquardt only")
            print(f"| {task} | {condition} | {label} | {np.mean(costs):.4g} | {np.median(costs):.4g} | "
                  f"{crashed} | {1e3 * np.mean(policy.decision_times):.3g} |", flush=True)
