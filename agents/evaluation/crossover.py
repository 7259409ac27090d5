"""The crossover curve: mean ``J`` against the noise level, with 95% bands over seeds.

``parkour-compare --backend jax --seeds 0-31 --noise-levels 0,0.01,0.02,0.03,0.04,0.05`` trains
one PPO agent per seed on each task at once (:mod:`agents.training.jax_ppo`, nominal training, the tuned
hyperparameter entry), then flies the planner policies (``planner``, ``mpc``, ``robust-mpc``)
and every seed's policy on the same seeded episodes at each level: episode ``i`` has seed
``--seed + i`` at every level and for every policy, and the level is the std of the impact
noise (the ParkourBot's ``energy_noise``), with the start noise ``--start-noise`` at every level.

The bands: a learned policy's point is the mean over seeds of each seed's mean ``J`` over the
episodes, and its band the 2.5 and 97.5 percentiles of that mean over seeds resampled with
replacement (the bootstrap, :data:`BOOTSTRAP` resamples): how much the verdict moves from seed
to seed. A planner has no seeds; its band is the bootstrap over episodes of its mean. A
learned policy *beats* a planner at a level where its band lies wholly below the planner's,
*loses* where wholly above, and the two are *not told apart* where the bands overlap;
``crossings`` lists, for each pair, the verdict at each level and the first level of each
verdict. Written: ``crossover-<task>.png`` (log ``J`` against the level, the bands shaded),
``crossover.md`` (the table behind the figure and the verdicts) and ``evaluation.json`` (every
episode's cost, the bands, the settings).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

#: The most ``--noise-levels`` (each level flies every policy's episodes again).
MAX_NOISE_LEVELS = 100
#: Bootstrap resamples per band.
BOOTSTRAP = 2000
#: The band's coverage.
COVERAGE = 0.95


def parse_levels(text: str) -> list[float]:
    """``"0,0.01,0.02"`` -> distinct finite levels >= 0, ascending, at most
    :data:`MAX_NOISE_LEVELS`; ``ValueError`` naming the bad entry."""
    parts = str(text).split(",")
    if len(parts) > MAX_NOISE_LEVELS:
        raise ValueError(f"--noise-levels: at most {MAX_NOISE_LEVELS} levels, got {len(parts)}")
    levels = []
    for part in parts:
        try:
            value = float(part)
        except ValueError:
            raise ValueError(f"--noise-levels: {part.strip()!r} is not a number") from None
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"--noise-levels: {part.strip()!r} must be a finite std >= 0")
        levels.append(value)
    if len(set(levels)) < 2:
        raise ValueError("--noise-levels: give at least two distinct levels, e.g. 0,0.01,0.02")
    return sorted(set(levels))


def bootstrap_band(values: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean of ``values`` and its :data:`COVERAGE` percentile band
    over :data:`BOOTSTRAP` resamples with replacement."""
    values = np.asarray(values, dtype=float)
    if len(values) == 1:
        return float(values[0]), float(values[0]), float(values[0])
    means = rng.choice(values, size=(BOOTSTRAP, len(values)), replace=True).mean(axis=1)
    tail = 100 * (1 - COVERAGE) / 2
    return float(values.mean()), float(np.percentile(means, tail)), float(np.percentile(means, 100 - tail))


def evaluate_levels(task: str, planners: list[str], learned: list, levels: list[float],
                    n_episodes: int, seed: int, start_noise: float, log=None) -> dict[str, Any]:
    """Every policy's episode costs at every level: ``{"costs": {policy: [[level's costs]]}}``.

    Args:
        task: the task.
        planners: planner policy names.
        learned: :class:`agents.evaluation.episodes.Policy` objects (one per seed; ``group`` their label).
        levels: impact-noise stds.
        n_episodes: episodes per level.
        seed: episode ``i`` has seed ``seed + i``.
        start_noise: the start-state noise std at every level.
        log: ``log(message)`` after each policy and level.
    """
    from agents.common import envs
    from agents.evaluation.episodes import Policy, run_episode
    from parkour_gym.tasks import task_entry

    keyword = task_entry(task).convention.noise_keyword
    env = envs.make_env(task)
    policies = [Policy(name=p, kind="planner", source=p, group=p) for p in planners] + learned
    costs: dict[str, list[list[float]]] = {p.name: [] for p in policies}
    for level in levels:
        options = {"start_noise": float(start_noise), keyword: float(level)}
        start = time.perf_counter()
        for policy in policies:
            actor = policy.actor(env)
            costs[policy.name].append([run_episode(env, actor, seed + i, options)["cost"]
                                       for i in range(n_episodes)])
            if log is not None and (policy.kind == "planner" or policy is learned[-1]):
                done = f"{len(learned)} seeds" if policy.kind != "planner" else policy.name
                log(f"{task} level {level:g}: {done}, {n_episodes} episodes "
                    f"({time.perf_counter() - start:.1f} s)")
                start = time.perf_counter()
    env.close()
    return {"costs": costs, "groups": {p.name: p.group for p in policies},
            "kinds": {p.name: p.kind for p in policies}, "keyword": keyword}


def bands(flown: dict, levels: list[float], seed: int = 0) -> dict[str, list[dict]]:
    """Per group (a planner, or a learned label over its seeds), per level: ``mean``, ``low``,
    ``high`` and ``n`` (seeds, or episodes for a planner)."""
    rng = np.random.default_rng(seed)
    out: dict[str, list[dict]] = {}
    groups: dict[str, list[str]] = {}
    for name, group in flown["groups"].items():
        groups.setdefault(group, []).append(name)
    for group, names in groups.items():
        rows = []
        for i, level in enumerate(levels):
            if flown["kinds"][names[0]] == "planner":
                values = np.asarray(flown["costs"][names[0]][i])
            else:
                values = np.array([np.mean(flown["costs"][n][i]) for n in names])
            mean, low, high = bootstrap_band(values, rng)
            rows.append({"level": level, "mean": mean, "low": low, "high": high, "n": len(values)})
        out[group] = rows
    return out


def crossings(band: dict[str, list[dict]], kinds: dict[str, str]) -> list[dict]:
    """For each learned group and planner: the verdict at each level (``beats``, ``loses``,
    ``not told apart``) and the first level of each verdict (``None``: never)."""
    out = []
    learned = [g for g in band if kinds[g] != "planner"]
    planners = [g for g in band if kinds[g] == "planner"]
    for g in learned:
        for p in planners:
            verdicts = []
            for a, b in zip(band[g], band[p], strict=True):
                verdicts.append("beats" if a["high"] < b["low"] else
                                "loses" if a["low"] > b["high"] else "not told apart")
            levels = [r["level"] for r in band[g]]
            first = {v: next((lv for lv, w in zip(levels, verdicts, strict=True) if w == v), None)
                     for v in ("beats", "loses", "not told apart")}
            out.append({"learned": g, "planner": p, "verdicts": verdicts, "first": first})
    return out


def table(task: str, band: dict[str, list[dict]], cross: list[dict]) -> str:
    """The markdown table behind one task's figure, and the verdicts."""
    groups = list(band)
    lines = [f"### {task}", "", "| level | " + " | ".join(groups) + " |",
             "|---|" + "---|" * len(groups)]
    for i, row in enumerate(band[groups[0]]):
        cells = [f"{band[g][i]['mean']:.3g} [{band[g][i]['low']:.3g}, {band[g][i]['high']:.3g}]"
                 for g in groups]
        lines.append(f"| {row['level']:g} | " + " | ".join(cells) + " |")
    lines += ["", "| learned | planner | " + " | ".join(f"{r['level']:g}" for r in band[groups[0]])
              + " | first beats | first loses |",
              "|---|---|" + "---|" * (len(band[groups[0]]) + 2)]
    for c in cross:
        first = c["first"]
        lines.append(f"| {c['learned']} | {c['planner']} | " + " | ".join(c["verdicts"]) + " | "
                     + " | ".join("never" if first[v] is None else f"{first[v]:g}"
                                  for v in ("beats", "loses")) + " |")
    return "\n".join(lines) + "\n"


def figure(task: str, band: dict[str, list[dict]], path: Path, keyword: str) -> Path:
    """Mean ``J`` against the level, log scale, each group's band shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from parkour_gym.files import atomic_path

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for group, rows in band.items():
        x = [r["level"] for r in rows]
        line, = ax.plot(x, [r["mean"] for r in rows], marker="o", label=f"{group} (n={rows[0]['n']})")
        ax.fill_between(x, [r["low"] for r in rows], [r["high"] for r in rows],
                        color=line.get_color(), alpha=0.2)
    ax.set_yscale("log")
    ax.set_xlabel(f"{keyword} (std per impact)")
    ax.set_ylabel("mean J, 95% band")
    ax.set_title(f"{task}: bands over seeds (learned), over episodes (planners)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def write(out: Path, settings: dict, results: dict[str, dict], figures: bool = True) -> None:
    """``crossover.md``, ``evaluation.json`` and one figure per task in ``out``."""
    from parkour_gym.files import atomic_write

    parts = ["# The crossover curve", "",
             f"`parkour-compare --backend jax` with {json.dumps(settings)}", ""]
    for task, res in results.items():
        parts.append(table(task, res["bands"], res["crossings"]))
        if figures:
            figure(task, res["bands"], out / f"crossover-{task}.png", res["keyword"])
            parts.append(f"![{task}](crossover-{task}.png)\n")
    atomic_write(out / "crossover.md", "\n".join(parts))
    atomic_write(out / "evaluation.json", json.dumps({"settings": settings, "tasks": results},
                                                       indent=1) + "\n")


PLANNERS = ("planner", "mpc", "robust-mpc")
SETTINGS_FILE = "crossover-settings.json"


def run(out: Path, tasks: list[str], seeds: list[int], levels: list[float], timesteps: int | None,
        n_episodes: int, start_noise: float, force: bool = False, log=None) -> dict:
    """The whole job: train (or reuse) the seeds of each task, fly every policy at every level,
    write the results (:func:`write`). An ``out`` of the same settings is continued: a task whose
    every seed has a complete run folder is not trained again, and the evaluation is flown anew.
    An ``out`` of other settings is refused, naming each (``force`` replaces it). ``out`` is
    locked while the job runs (:func:`parkour_gym.files.folder_lock`)."""
    from agents.common.run_folder import run_status
    from agents.evaluation.episodes import load_policies
    from agents.training.jax_ppo import train_seeds
    from agents.training.train import TrainConfig
    from agents.training.tune import check_folder, make_folder
    from parkour_gym.files import folder_lock

    if n_episodes < 2:
        raise ValueError("--n-episodes must be >= 2 for the planners' bands")
    if not (math.isfinite(start_noise) and start_noise >= 0):
        raise ValueError(f"--start-noise must be a finite std >= 0, got {start_noise}")
    settings = {"tasks": list(tasks), "seeds": list(seeds), "noise_levels": list(levels),
                "timesteps": timesteps, "n_episodes": n_episodes, "start_noise": start_noise}
    resumed = check_folder(out, "crossover", SETTINGS_FILE, settings, force)
    with folder_lock(out, "parkour-compare"):
        if not resumed:
            make_folder(out, "crossover", SETTINGS_FILE, settings, force)
        # Every task's training first, then every evaluation: JAX's runtime once waited forever for a
        # training that followed the planner policies' evaluation in the same process.
        for task in tasks:
            folder = out / task / "ppo-jax"
            complete = all(run_status(folder / f"seed-{s}") == "complete" for s in seeds)
            if not complete:
                train_seeds(TrainConfig(task=task, algo="ppo", timesteps=timesteps, out=str(folder),
                                        force=folder.exists(), eval_freq=0), seeds, log=None)
        results = {}
        for task in tasks:
            folder = out / task / "ppo-jax"
            learned = load_policies([f"ppo={folder / f'seed-{s}'}" for s in seeds])
            flown = evaluate_levels(task, list(PLANNERS), learned, levels, n_episodes, 0, start_noise, log)
            band = bands(flown, levels)
            kinds = {flown["groups"][name]: kind for name, kind in flown["kinds"].items()}
            results[task] = {"bands": band, "crossings": crossings(band, kinds),
                             "keyword": flown["keyword"], "costs": flown["costs"]}
            write(out, settings, results)
        return results
