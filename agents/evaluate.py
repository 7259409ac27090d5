"""``parkour-eval``: evaluate policies on the same seeded episodes under four conditions.

A policy is a run folder (PPO, SAC, TD3, BC, DAgger: :func:`agents.runs.load_run`), ``planner``
(the open-loop planner, :class:`agents.planner_policy.PlannerPolicy`) or ``mpc`` (the
receding-horizon planner). Every policy acts in the env of :func:`agents.runs.make_env` (no
reward scaling) and answers ``predict(obs, deterministic=True)``.

Conditions (the env's reset options; the noise is Gaussian, drawn from the env's seeded
``np_random``, so every policy meets the same start states and, impact for impact, the same
energy draws):

=========  =====================================================================
nominal    the paper's start ``x0 = [-1, -0.5, 1, 1]``, no noise (deterministic: one episode)
start      start state + ``N(0, 0.05^2)`` on each of ``q1, q2, q1dot, q2dot``
energy     each impact's energy input + ``N(0, 0.02^2)`` (climb's ``E = 0.15``)
both       both of the above
=========  =====================================================================

Episode ``i`` of every condition uses seed ``seed + i``. The episode cost is ``J = -return``:
the sum of the task's stage costs over the impacts flown, plus, for an episode that ends at an
infeasible impact ``k``, the env's penalty ``penalty * (N - k + 1)`` (recorded separately as
``penalty`` with the ``failure`` reason). Success: no failure and ``J`` under the task's
:data:`parkour_gym.tasks.SUCCESS_THRESHOLDS`.

Re-simulating a recorded episode
--------------------------------
Each episode of the JSON records the start state ``x0`` after the start noise, the paper-
convention leg angle ``actions[k]`` (radians, clockwise from +q1) and the energy input
``energies[k]`` (noise included) actually applied at every impact. :func:`resimulate` rolls
them through ``parkour_gym.rollout.rollout`` on the task's ParkourBot with those energies and
sums ``Task.stage_cost`` (the targets are the nominal task's: the start noise moves the start,
not the targets), adding the penalty for a failed episode; it reproduces ``cost`` to rounding.
(Equivalently: ``env.reset(seed=seed, options=condition)`` and step the same angles.)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents import runs
from parkour_gym.errors import ImpactError
from parkour_gym.parkourbot import ParkourBot
from parkour_gym.rollout import Trajectory, rollout

#: Condition name -> reset options.
CONDITIONS = {
    "nominal": {"start_noise": 0.0, "energy_noise": 0.0},
    "start": {"start_noise": 0.05, "energy_noise": 0.0},
    "energy": {"start_noise": 0.0, "energy_noise": 0.02},
    "both": {"start_noise": 0.05, "energy_noise": 0.02},
}
PLANNER_NAMES = {"planner": "open_loop", "mpc": "receding_horizon"}
DEFAULT_TASKS = ("bounce", "climb")


@dataclass
class Policy:
    """One policy under evaluation.

    Attributes:
        name: its label in the tables (``planner``, ``mpc``, ``ppo``, ``ppo-s1``, ...).
        kind: ``planner`` or ``learned``.
        source: ``planner``/``mpc`` or the run folder.
        task: the task it was trained on (``None``: any task).
        group: what several seeds of it share (the algo), for the seed-aggregated table.
        model: the SB3 model (learned policies).
        summary: the run's ``summary.json`` (learned policies).
        config: the run's ``config.yaml`` (learned policies loaded from a run folder).
    """

    name: str
    kind: str
    source: str
    task: str | None = None
    group: str | None = None
    model: Any = None
    summary: dict = field(default_factory=dict)
    config: dict | None = None

    def actor(self, env: gym.Env):
        """An object with an SB3-style ``predict`` acting in ``env``."""
        if self.kind == "learned":
            return self.model
        from agents.planner_policy import PlannerPolicy

        return PlannerPolicy(env, mode=PLANNER_NAMES[self.source])


def load_policies(specs: list[str]) -> list[Policy]:
    """``planner``, ``mpc``, run folders or ``LABEL=FOLDER`` -> :class:`Policy` objects.

    A run folder is labelled by its algo (``ppo``, ``bc``, ...), or ``LABEL``; labels that
    repeat on a task get ``-s<seed>`` appended (several seeds of one algo).

    Raises:
        ValueError: for a spec that is neither a planner name nor a run folder.
    """
    policies = []
    for spec in specs:
        if spec in PLANNER_NAMES:
            policies.append(Policy(name=spec, kind="planner", source=spec, group=spec))
            continue
        label, sep, path = spec.partition("=")
        if not sep:
            label, path = None, spec
        if not runs.is_run_folder(path):
            raise ValueError(f"{spec!r} is neither 'planner', 'mpc' nor a run folder "
                             f"(with {runs.MODEL_FILE} and {runs.CONFIG_FILE})")
        model, config, summary = runs.load_run(path)
        label = label or config["algo"]
        policies.append(Policy(name=label, kind="learned", source=str(path), task=config["task"],
                               group=label, model=model, summary={**summary, "seed": config.get("seed")},
                               config=config))
    names = Counter((p.task, p.name) for p in policies)
    for p in policies:
        if names[(p.task, p.name)] > 1:
            p.name = f"{p.name}-s{p.summary.get('seed')}"
    names = Counter((p.task, p.name) for p in policies)
    for i, p in enumerate(policies):
        if names[(p.task, p.name)] > 1:
            p.name = f"{p.name}-{i}"
    return policies


# -- the one episode loop ------------------------------------------------------------------------


def run_episode(env: gym.Env, policy, seed: int | None = None, options: dict | None = None) -> dict[str, Any]:
    """Roll one episode of ``policy`` in ``env``: the project's one evaluation loop.

    Args:
        env: the environment (without reward scaling: its return is ``-J``).
        policy: anything with an SB3 ``predict(obs, state, episode_start, deterministic)``;
            called with ``episode_start=[True]`` at the first impact and deterministic actions.
        seed: ``env.reset`` seed.
        options: ``env.reset`` options (``x0``, ``start_noise``, ``energy_noise``).

    Returns:
        ``x0`` (start state after the noise), ``actions`` (paper-convention angles applied),
        ``energies`` (applied, noise included), ``stage_costs``, ``cost`` (``-return``),
        ``stage_cost``, ``penalty``, ``impacts`` (made), ``failure`` (reason or ``None``),
        ``failure_impact``, ``decision_times`` (seconds of ``predict`` per impact).
    """
    obs, info = env.reset(seed=seed, options=options)
    x0 = info["state"].tolist()
    angles, energies, stage_costs, decision_times = [], [], [], []
    total_reward, failure, failure_impact, penalty = 0.0, None, None, 0.0
    done, first = False, True
    while not done:
        start = time.perf_counter()
        action, _ = policy.predict(obs, episode_start=np.array([first]), deterministic=True)
        decision_times.append(time.perf_counter() - start)
        first = False
        obs, reward, terminated, truncated, info = env.step(action)
        total_reward += float(reward)
        angles.append(float(info["angle"]))
        energies.append(float(info["energy"]))
        stage_costs.append(float(info["stage_cost"]))
        if info["failure"] is not None:
            failure, failure_impact = info["failure"], len(angles)
            penalty = -float(reward)
        done = terminated or truncated
    return {
        "x0": x0, "actions": angles, "energies": energies, "stage_costs": stage_costs,
        "cost": -total_reward, "stage_cost": float(sum(stage_costs)), "penalty": penalty,
        "impacts": len(angles) - (failure is not None), "failure": failure,
        "failure_impact": failure_impact, "decision_times": decision_times,
    }


def evaluate(
    policies: list[Policy],
    tasks: list[str] | None = None,
    conditions: list[str] | None = None,
    n_episodes: int = 20,
    seed: int = 0,
    env_kwargs: dict | None = None,
    progress=None,
) -> dict[str, Any]:
    """Evaluate every policy on every task it applies to, under every condition.

    Args:
        policies: from :func:`load_policies`.
        tasks: tasks for the planners (default: the learned policies' tasks, else bounce and
            climb); a learned policy is evaluated on its own task only.
        conditions: names of :data:`CONDITIONS` (default all).
        n_episodes: episodes per noisy condition (``nominal`` has one: it is deterministic).
        seed: episode ``i`` uses seed ``seed + i``.
        env_kwargs: extra ``gym.make`` keywords of the evaluation env (same for all policies).
        progress: ``progress(message)`` called after each (policy, task, condition).

    Returns:
        ``{"meta", "policies", "metrics", "episodes"}`` (the evaluation JSON).
    """
    conditions = list(CONDITIONS) if conditions is None else list(conditions)
    for name in conditions:
        if name not in CONDITIONS:
            raise ValueError(f"unknown condition {name!r}; choose from {', '.join(CONDITIONS)}")
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if tasks is None:
        tasks = sorted({p.task for p in policies if p.task}) or list(DEFAULT_TASKS)
    env_kwargs = dict(env_kwargs or {})
    for policy in policies:
        check_compatible(policy, tasks, env_kwargs)
    episodes, metrics = [], []
    for task in tasks:
        env = runs.make_env(task, env_kwargs)
        for policy in policies:
            if policy.task not in (None, task):
                continue
            actor = policy.actor(env)
            for condition in conditions:
                count = 1 if condition == "nominal" else n_episodes
                start = time.perf_counter()
                batch = []
                for i in range(count):
                    record = run_episode(env, actor, seed + i, CONDITIONS[condition])
                    batch.append({"policy": policy.name, "task": task, "condition": condition,
                                  "seed": seed + i, **record})
                episodes += batch
                row = summarize(batch, env.unwrapped.task.success_threshold)
                row.update(policy=policy.name, group=policy.group, kind=policy.kind, task=task,
                           condition=condition,
                           train_env_steps=policy.summary.get("env_steps"),
                           train_wall_time=policy.summary.get("wall_time"))
                metrics.append(row)
                if progress is not None:
                    progress(f"{task:7s} {policy.name:10s} {condition:8s} {count:3d} episodes "
                             f"mean J {row['mean']:.3g}  ({time.perf_counter() - start:.1f} s)")
        env.close()
    return {
        "meta": {
            "tasks": list(tasks), "conditions": {c: CONDITIONS[c] for c in conditions},
            "n_episodes": n_episodes, "seed": seed,
            "env_kwargs": runs.resolve_env_kwargs(env_kwargs),
            "success_thresholds": {t: runs.make_env(t, env_kwargs).unwrapped.task.success_threshold
                                   for t in tasks},
        },
        "policies": [{"name": p.name, "kind": p.kind, "source": p.source, "task": p.task,
                      "group": p.group, "summary": p.summary} for p in policies],
        "metrics": metrics,
        "episodes": episodes,
    }


#: Env keywords a policy may have been trained with that do not change what it observes or does.
TRAINING_ONLY_KWARGS = frozenset({"penalty", "start_noise", "energy_noise"})


def check_compatible(policy: Policy, tasks: list[str], env_kwargs: dict) -> None:
    """Raise ``ValueError`` if a learned policy cannot act in the evaluation env.

    Its task must be one of ``tasks``, and its training env keywords must agree with the
    evaluation's except for :data:`TRAINING_ONLY_KWARGS` (a run trained with another
    ``n_impacts``, ``action_mode`` or ``energy_action`` would see other observations or act in
    another space).
    """
    if policy.kind != "learned" or policy.config is None:
        return
    if policy.task not in tasks:
        raise ValueError(f"{policy.source} was trained on {policy.task}, which is not among the "
                         f"tasks evaluated ({', '.join(tasks)})")
    trained = runs.resolve_env_kwargs(policy.config.get("env_kwargs"))
    evaluated = runs.resolve_env_kwargs(env_kwargs)
    for key in (set(trained) | set(evaluated)) - TRAINING_ONLY_KWARGS:
        if trained.get(key) != evaluated.get(key):
            raise ValueError(f"{policy.source} was trained with {key}={trained.get(key)!r}, the "
                             f"evaluation env has {key}={evaluated.get(key)!r}; pass --env-kwargs")


def summarize(episodes: list[dict], threshold: float) -> dict[str, Any]:
    """Mean, median, quartiles of ``J``, success rate, failures by reason, decision time."""
    costs = np.array([e["cost"] for e in episodes])
    q25, median, q75 = np.percentile(costs, [25, 50, 75])
    successes = [e["failure"] is None and e["cost"] < threshold for e in episodes]
    times = [t for e in episodes for t in e["decision_times"]]
    return {
        "n": len(episodes), "mean": float(costs.mean()), "median": float(median),
        "q25": float(q25), "q75": float(q75), "iqr": float(q75 - q25),
        "success_rate": float(np.mean(successes)),
        "failures": dict(Counter(e["failure"] for e in episodes if e["failure"] is not None)),
        "decision_ms": 1e3 * float(np.mean(times)), "decision_ms_max": 1e3 * float(np.max(times)),
    }


# -- re-simulation ---------------------------------------------------------------------------


def resimulate(episode: dict, env_kwargs: dict | None = None) -> tuple[float, Trajectory]:
    """Re-roll a recorded episode through the model: ``(J, trajectory of the impacts flown)``.

    Uses only ``task``, ``x0``, ``actions`` (paper angles), ``energies`` and ``failure`` of the
    record and the task of ``gym.make(..., **env_kwargs)`` (the evaluation's ``meta.env_kwargs``).

    Raises:
        AssertionError: if a recorded failure does not happen at the recorded impact with the
            recorded reason.
    """
    env = gym.make(runs.TASK_ENV_IDS[episode["task"]], **runs.resolve_env_kwargs(env_kwargs))
    base = env.unwrapped
    task, penalty = base.task, base.penalty
    system = ParkourBot(task.system.params, tuple(episode["energies"]), False)
    angles = np.asarray(episode["actions"], dtype=float)
    flown = len(angles) - (episode["failure"] is not None)
    trajectory = rollout(system, episode["x0"], angles[:flown], task.tau0)
    cost = task.trajectory_cost(trajectory) if flown else 0.0
    if episode["failure"] is not None:
        try:
            rollout(system, episode["x0"], angles, task.tau0)
        except ImpactError as err:
            assert err.reason == episode["failure"], (err.reason, episode["failure"])
        else:
            raise AssertionError(f"recorded failure {episode['failure']} does not happen")
        cost += penalty * (task.n_impacts - len(angles) + 1)
    env.close()
    return cost, trajectory


# -- outputs -----------------------------------------------------------------------------


def _g(value, digits: int = 3) -> str:
    return "" if value is None else f"{value:.{digits}g}"


def markdown_table(results: dict) -> str:
    """One row per (task, policy, condition); a seed-aggregated table if a group has seeds."""
    thresholds = results["meta"]["success_thresholds"]
    lines = [
        "| task | policy | condition | episodes | mean J | median J | IQR J | success | failures "
        "| decision ms/impact | train env steps | train wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in results["metrics"]:
        failures = ", ".join(f"{k} {v}" for k, v in sorted(m["failures"].items())) or "0"
        lines.append(
            f"| {m['task']} | {m['policy']} | {m['condition']} | {m['n']} | {_g(m['mean'])} "
            f"| {_g(m['median'])} | {_g(m['q25'])}..{_g(m['q75'])} | {m['success_rate']:.0%} "
            f"| {failures} | {m['decision_ms']:.2g} | {_g(m['train_env_steps'], 6)} "
            f"| {_g(m['train_wall_time'])} |"
        )
    text = "\n".join(lines) + "\n"
    text += "\nSuccess: no failure and J < " + ", ".join(
        f"{t} {v:g}" for t, v in thresholds.items()) + ".\n"
    for extra in (versus_table(results), seed_table(results)):
        if extra:
            text += "\n" + extra
    return text


def versus_table(results: dict) -> str:
    """Every learned policy against each planner on the same episodes, with a verdict in words.

    For ``planner`` (open loop) and ``mpc`` (receding horizon): the ratios of the mean and of
    the median costs (policy / planner), and ``wins``, the share of episodes (same seed) where
    the policy's ``J`` is lower. The verdict says "beats" only when the mean is lower and the
    policy wins most episodes, "worse" when neither, "mixed" otherwise.
    """
    by_key = {(m["task"], m["policy"], m["condition"]): m for m in results["metrics"]}
    costs: dict[tuple, dict[int, float]] = {}
    for e in results["episodes"]:
        costs.setdefault((e["task"], e["policy"], e["condition"]), {})[e["seed"]] = e["cost"]
    lines = ["| task | condition | policy | mean J | median J | x planner mean / median | wins vs planner "
             "| x mpc mean / median | wins vs mpc | verdict |", "|---|---|---|---|---|---|---|---|---|---|"]
    for m in results["metrics"]:
        if m["kind"] != "learned":
            continue
        own = costs[(m["task"], m["policy"], m["condition"])]
        cells, verdicts = [], []
        for planner in PLANNER_NAMES:
            other = by_key.get((m["task"], planner, m["condition"]))
            if other is None:
                cells += ["", ""]
                continue
            theirs = costs[(m["task"], planner, m["condition"])]
            wins = float(np.mean([own[s] < theirs[s] for s in own]))
            ratio = m["mean"] / other["mean"] if other["mean"] > 0 else math.inf
            median = m["median"] / other["median"] if other["median"] > 0 else math.inf
            cells += [f"{ratio:.3g} / {median:.3g}", f"{wins:.0%}"]
            word = ("beats" if ratio < 1 and wins > 0.5 else
                    "worse than" if ratio >= 1 and wins <= 0.5 else "mixed vs")
            verdicts.append(f"{word} {planner}")
        head = f"| {m['task']} | {m['condition']} | {m['policy']} | {_g(m['mean'])} | {_g(m['median'])} | "
        lines.append(head + " | ".join(cells) + f" | {'; '.join(verdicts)} |")
    return "\n".join(lines) + "\n" if len(lines) > 2 and any(
        m["kind"] == "planner" for m in results["metrics"]) else ""


def seed_table(results: dict) -> str:
    """Learned groups with several seeds: per-seed means' mean and range, pooled success."""
    groups: dict[tuple, list[dict]] = {}
    for m in results["metrics"]:
        if m["kind"] == "learned":
            groups.setdefault((m["task"], m["group"], m["condition"]), []).append(m)
    if not any(len(rows) > 1 for rows in groups.values()):
        return ""
    lines = ["| task | algo | condition | seeds | mean J (mean over seeds) | min..max over seeds "
             "| best seed | success | train env steps |", "|---|---|---|---|---|---|---|---|---|"]
    for (task, group, condition), rows in groups.items():
        means = [r["mean"] for r in rows]
        success = sum(r["success_rate"] * r["n"] for r in rows) / sum(r["n"] for r in rows)
        lines.append(f"| {task} | {group} | {condition} | {len(rows)} | {_g(np.mean(means))} "
                     f"| {_g(min(means))}..{_g(max(means))} | {_g(min(means))} | {success:.0%} "
                     f"| {_g(rows[0]['train_env_steps'], 6)} |")
    return "\n".join(lines) + "\n"


def write_results(results: dict, out: Path, figures: bool = True) -> list[Path]:
    """Write ``evaluation.json``, ``table.md`` and (optionally) the figures into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "table.md").write_text(markdown_table(results))
    written = [out / "evaluation.json", out / "table.md"]
    if figures:
        from agents import figures as figs

        written += figs.all_figures(results, out)
    return written


# -- command line -------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="parkour-eval",
        description="Evaluate policies (run folders, 'planner', 'mpc') on the same seeded "
                    "episodes under the conditions nominal, start, energy, both.",
    )
    parser.add_argument("policies", nargs="+",
                        help="run folders (optionally LABEL=FOLDER), 'planner' or 'mpc'")
    parser.add_argument("--tasks", nargs="+", default=None,
                        help="tasks for the planners (default: the run folders' tasks, else bounce climb)")
    parser.add_argument("--conditions", nargs="+", default=None, choices=list(CONDITIONS))
    parser.add_argument("--n-episodes", type=int, default=20, help="episodes per noisy condition")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed SEED + i")
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE", help="gym.make keywords")
    parser.add_argument("--out", required=True,
                        help="new folder for evaluation.json, table.md, figures")
    parser.add_argument("--force", action="store_true",
                        help="replace the contents of an existing --out")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def main(argv: list[str] | None = None) -> None:
    from agents.train import fail, parse_key_values

    args = build_parser().parse_args(argv)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    out = Path(args.out)
    try:
        if out.exists() and (not out.is_dir() or any(out.iterdir())) and not args.force:
            raise runs.RunExistsError(f"{out} already exists; choose a new --out or pass --force")
        policies = load_policies(args.policies)
        results = evaluate(policies, args.tasks, args.conditions, args.n_episodes, args.seed,
                           parse_key_values(args.env_kwargs, "--env-kwargs"), progress=log)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        fail("parkour-eval", str(exc))
    write_results(results, runs.new_folder(out, force=args.force), figures=not args.no_figures)
    print(markdown_table(results), end="")


if __name__ == "__main__":
    main()

