"""Figures of an evaluation (the output of :func:`agents.evaluation.episodes.evaluate`).

* ``trajectories-<task>.png``: the nominal episode of every policy next to the open-loop
  planner's, as configurations (vertical vs horizontal position, impacts numbered, targets as
  crosses) in the style of the paper's Figs. 3 and 4, drawn by
  :func:`parkour_gym.plotting.draw_configuration` from the recorded episode re-simulated on its
  task's system (:func:`agents.evaluation.episodes.resimulate`) and its recorded inputs;
* ``learning-<task>.png``: evaluation cost vs training env steps of the learned runs (their
  ``evaluations.npz``), per algorithm the mean over seeds and the min..max band, with the
  planners' nominal costs, twice the open-loop planner's and the success threshold as
  horizontal lines;
* ``costs-<task>.png``: the episode costs of every policy per condition (box and points).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.common import envs, run_folder
from agents.evaluation.episodes import resimulate
from parkour_gym.plotting import draw_configuration, require_matplotlib, save_figure

#: Cost floor of the log-scale axes (a bounce optimum is ~1e-11).
COST_FLOOR = 1e-12

#: The line styles of the planners' nominal costs, one each (the learning curves are solid, the
#: "2 x planner" line dash-dot): dashed, dotted, dash-dot-dot, loosely dotted.
PLANNER_LINES = ("--", ":", (0, (6, 2, 1, 2, 1, 2)), (0, (1, 4)))


def _episodes(results: dict, task: str, condition: str | None = None) -> list[dict]:
    return [e for e in results["episodes"]
            if e["task"] == task and (condition is None or e["condition"] == condition)]


def _policy_names(results: dict, task: str) -> list[str]:
    return list(dict.fromkeys(e["policy"] for e in _episodes(results, task)))


def trajectories(results: dict, task: str, path: Path) -> Path | None:
    """The nominal episode of every policy vs the open-loop planner's (configurations)."""
    plt = require_matplotlib()
    nominal = {e["policy"]: e for e in _episodes(results, task, "nominal")}
    if not nominal:
        return None
    reference = nominal.get("planner")
    names = [n for n in nominal if n != "planner"] or ["planner"]
    env_kwargs = results["meta"]["env_kwargs"]
    env = envs.make_env(task, env_kwargs)
    system, targets = env.unwrapped.task.system, env.unwrapped.task.targets
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 4.2), sharey=True,
                             squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        drawn = [(reference, "0.6", "planner")] if reference is not None and name != "planner" else []
        for episode, color, label in drawn + [(nominal[name], "C0", name)]:
            _, traj = resimulate(episode, env_kwargs)
            inputs = np.asarray(episode["inputs"][:traj.n_impacts], dtype=float)
            draw_configuration(ax, system, traj.x0, traj.tau0, traj.taus, traj.x_minus, traj.x_plus,
                               inputs.reshape(traj.n_impacts, len(system.input_names)),
                               color=color, label=label,
                               number_impacts=color == "C0", show_impacts=color == "C0")
        ax.plot(targets[:, 0], targets[:, 1], "x", color="k", ms=6, label="targets")
        episode = nominal[name]
        status = f"failed: {episode['failure']}" if episode["failure"] else f"J = {episode['cost']:.3g}"
        ax.set_title(f"{name}\n{status}", fontsize=9)
        ax.legend(fontsize=7, loc="lower center")
        if ax is not axes[0][0]:
            ax.set_ylabel("")
    fig.suptitle(f"{task}: nominal episode" + (" (grey: open-loop planner)" if reference else ""),
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
    env.close()
    return path


def learning_curves(results: dict, task: str, path: Path) -> Path | None:
    """Evaluation cost vs env steps of the learned runs, mean and min..max over seeds."""
    plt = require_matplotlib()
    groups: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for policy in results["policies"]:
        if policy["kind"] != "learned" or policy["task"] != task:
            continue
        history = run_folder.load_evaluations(policy["source"])
        if history is None or not len(history["timesteps"]):
            continue
        groups.setdefault(policy["group"], []).append(
            (history["timesteps"], -history["results"].mean(axis=1)))
    if not groups:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (group, curves) in enumerate(groups.items()):
        length = min(len(t) for t, _ in curves)
        steps = curves[0][0][:length]
        costs = np.maximum(np.array([c[:length] for _, c in curves]), COST_FLOOR)
        label = f"{group} ({len(curves)} seed{'s' if len(curves) > 1 else ''})"
        ax.plot(steps, costs.mean(axis=0), "-o", ms=3, color=f"C{i}", label=label)
        if len(curves) > 1:
            ax.fill_between(steps, costs.min(axis=0), costs.max(axis=0), color=f"C{i}", alpha=0.2)
    for j, m in enumerate(m for m in results["metrics"]
                          if m["task"] == task and m["kind"] == "planner" and m["condition"] == "nominal"):
        ax.axhline(max(m["mean"], COST_FLOOR), color="k", ls=PLANNER_LINES[j % len(PLANNER_LINES)],
                   label=f"{m['policy']} (nominal)")
        if m["policy"] == "planner":
            ax.axhline(max(2 * m["mean"], COST_FLOOR), color="0.5", lw=0.8, ls="-.",
                       label="2 x planner")
    threshold = results["meta"]["success_thresholds"][task]
    ax.axhline(threshold, color="C3", lw=0.8, label=f"success threshold {threshold:g}")
    ax.set_yscale("log")
    ax.set_xlabel("training env steps")
    ax.set_ylabel("evaluation cost J (nominal)")
    ax.set_title(f"{task}: learning curves")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def cost_distributions(results: dict, task: str, path: Path) -> Path | None:
    """Box plots (and points) of the episode costs of every policy, one panel per condition."""
    plt = require_matplotlib()
    conditions = list(results["meta"]["conditions"])
    names = _policy_names(results, task)
    if not names:
        return None
    fig, axes = plt.subplots(1, len(conditions), figsize=(3.4 * len(conditions), 4), sharey=True,
                             squeeze=False)
    rng = np.random.default_rng(0)
    for ax, condition in zip(axes[0], conditions, strict=True):
        data = [np.maximum([e["cost"] for e in _episodes(results, task, condition)
                            if e["policy"] == name], COST_FLOOR) for name in names]
        ax.boxplot(data, showfliers=False)
        for i, costs in enumerate(data, start=1):
            ax.plot(i + rng.uniform(-0.15, 0.15, len(costs)), costs, ".", color="C0", ms=3, alpha=0.6)
        ax.axhline(results["meta"]["success_thresholds"][task], color="C3", lw=0.8)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=45, fontsize=8)
        ax.set_yscale("log")
        ax.set_title(condition, fontsize=9)
    axes[0][0].set_ylabel("episode cost J")
    fig.suptitle(f"{task}: episode costs per condition (red: success threshold; "
                 "failed episodes carry the penalty)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def all_figures(results: dict, out: Path) -> list[Path]:
    """Every figure of every task of ``results`` into ``out``; returns the files written."""
    written = []
    for task in results["meta"]["tasks"]:
        for draw, stem in ((trajectories, "trajectories"), (learning_curves, "learning"),
                           (cost_distributions, "costs")):
            path = draw(results, task, Path(out) / f"{stem}-{task}.png")
            if path is not None:
                written.append(path)
    return written
