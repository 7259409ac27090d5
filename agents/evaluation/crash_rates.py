"""How often an episode crashes, by environment version: a uniform random policy and the planners.

    python -m agents.evaluation.crash_rates [--tasks climb bounce juggle-walk] [--random-episodes 1000]

For each task, each of its environment versions (``-v1``: the action mode's whole range;
``-v2``: ``[-1, 1]`` across the feasible set of the coming impact, :mod:`parkour_gym.feasible`)
gets ``--random-episodes`` episodes of uniformly random actions (its native vector env, seeds
``0..``), and the ``-v2`` env the planner policies (``planner``: the optimal plan, open loop;
``mpc``) under the evaluation's conditions (``nominal``, and ``--episodes`` each of ``energy``
and ``both``, :func:`agents.evaluation.episodes.condition_options`). Printed as a markdown table: the
share of episodes that crash, by failure reason, and the random episodes' median and largest
``J`` among those that did not crash (the figures the ``-v2`` reward scale and penalty come
from: :func:`parkour_gym.tasks.feasible_version`).

A ``-v2`` episode can still crash where no action keeps the coming impact feasible (the
intervals are empty), beyond the search's one-impact lookahead, or from impact noise drawn
after the action.
"""

from __future__ import annotations

import argparse
from collections import Counter

import gymnasium as gym
import numpy as np

from agents.common import envs
from agents.evaluation.episodes import evaluate, load_policies
from parkour_gym.envs.impact import failure_reason
from parkour_gym.tasks import task_entry

#: The tasks of the issue's aims (the main job's and the juggler's).
DEFAULT_TASKS = ("climb", "bounce", "juggle-walk")


def random_episodes(env_id: str, episodes: int, seed: int = 0, batch: int = 1000) -> dict:
    """``episodes`` uniform random episodes of ``env_id``: crash share, reasons, J of the rest."""
    costs, reasons, crashed = [], Counter(), 0
    rng = np.random.default_rng(seed)
    done_total = 0
    while done_total < episodes:
        n = min(batch, episodes - done_total)
        with envs.older_versions_quiet():
            venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
        base, space = venv, venv.single_action_space
        scale = base.reward_scale
        venv.reset(seed=seed + done_total)
        total, alive = np.zeros(n), np.ones(n, bool)
        for _ in range(base.task.n_impacts):
            _, reward, _, _, info = venv.step(rng.uniform(space.low, space.high, (n, *space.shape)))
            total += np.where(alive, reward, 0.0)
            failed = alive & (info["failure"] > 0)
            for code in info["failure"][failed]:
                reasons[failure_reason(venv.failure_reasons, code)] += 1
            alive &= ~failed
        crashed += int((~alive).sum())
        costs += (-total[alive] / scale).tolist()
        venv.close()
        done_total += n
    return {"episodes": episodes, "crash": crashed / episodes, "reasons": dict(reasons),
            "median_J": float(np.median(costs)) if costs else float("nan"),
            "worst_J": float(np.max(costs)) if costs else float("nan")}


def planner_crashes(task: str, env_kwargs: dict, episodes: int) -> list[dict]:
    """The planner policies' crash shares in the env of ``env_kwargs``, per condition."""
    results = evaluate(load_policies(["planner", "mpc"]), [task], ["nominal", "energy", "both"],
                       n_episodes=episodes, env_kwargs=env_kwargs)
    rows = []
    for row in results["metrics"]:
        count = 1 if row["condition"] == "nominal" else episodes
        failed = sum(row["failures"].values())
        rows.append({"policy": row["policy"], "condition": row["condition"], "episodes": count,
                     "crash": failed / count, "reasons": row["failures"], "mean_J": row["mean"]})
    return rows


def _reasons(reasons: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "-"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.evaluation.crash_rates",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS))
    parser.add_argument("--random-episodes", type=int, default=1000)
    parser.add_argument("--episodes", type=int, default=50, help="planner episodes per noisy condition")
    args = parser.parse_args(argv)
    print("| env id | policy | condition | episodes | crash | reasons | median J (no crash) | "
          "largest J (no crash) |")
    print("|---|---|---|---|---|---|---|---|")
    for task in args.tasks:
        ids = list(task_entry(task).env_ids)
        for env_id in ids[1:]:
            r = random_episodes(env_id, args.random_episodes)
            print(f"| {env_id} | uniform random | nominal | {r['episodes']} | {100 * r['crash']:.1f}% | "
                  f"{_reasons(r['reasons'])} | {r['median_J']:.3g} | {r['worst_J']:.3g} |", flush=True)
        _, version = envs.version_env(task, len(ids) - 1)
        kwargs = {k: v for k, v in version.items() if k != "reward_scale"}
        for row in planner_crashes(task, kwargs, args.episodes):
            print(f"| {ids[-1]} | {row['policy']} | {row['condition']} | {row['episodes']} | "
                  f"{100 * row['crash']:.1f}% | {_reasons(row['reasons'])} | mean {row['mean_J']:.3g} | |",
                  flush=True)


if __name__ == "__main__":
    main()
