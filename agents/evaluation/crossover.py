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

The mismatch curve: ``parkour-compare --backend jax --seeds 0-31 --mismatch m:0,0.05,0.1,0.2,0.3``
puts the model error on the axis instead (:class:`Mismatch`). At level ``L`` every episode's
world draws the named parameter with relative std ``L`` around the model's value (the env's
``parameter_noise={name: L}``, no impact noise); for a parameter whose model value is 0 (the
ParkourBot's ``drag``), around which a relative std draws nothing, ``L`` is the world's value
itself (``world={name: L}``). The planners plan on the model; ``robust-mpc`` is given the spread
``parameter_spread={name: L}`` (none at level 0), ``adaptive-mpc`` the same spread as its prior
(at level 0 the curve's smallest nonzero level); for a zero-model parameter neither is given a
spread (a relative spread around 0 is refused), so they fly their defaults. The learned
policies: ``ppo`` (the nominal seeds), ``ppo-dr`` (domain randomization: trained under the
curve's largest level, ``parameter_noise={name: max L}``, or the world of the largest level for a
zero-model parameter) and ``ppo-dr-h4`` (the same, with ``history=4`` in its observation), all
trained in JAX (:func:`agents.training.jax_ppo.train_seeds`). Both curves report, per learned
group, the seeds that crash on their nominal episode (:func:`nominal_crashes`).

Either curve's job is units (:class:`CurveUnit`, :func:`curve_units`), each kept in ``--out`` as
it finishes: the same command resumes, and ``--storage URL --study NAME`` shares them between
workers as the main job's grid (:func:`run`, docs/sweeps.md).
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: The most ``--noise-levels`` (each level flies every policy's episodes again).
MAX_NOISE_LEVELS = 100
#: Bootstrap resamples per band.
BOOTSTRAP = 2000
#: The band's coverage.
COVERAGE = 0.95


def parse_levels(text: str, option: str = "--noise-levels", what: str = "std") -> list[float]:
    """``"0,0.01,0.02"`` -> distinct finite levels >= 0, ascending, at most
    :data:`MAX_NOISE_LEVELS`; ``ValueError`` naming ``option`` and the bad entry (a level is a
    ``what``: the noise curve's a std, the mismatch curve's a level, a std or a world value)."""
    parts = str(text).split(",")
    if len(parts) > MAX_NOISE_LEVELS:
        raise ValueError(f"{option}: at most {MAX_NOISE_LEVELS} levels, got {len(parts)}")
    levels = []
    for part in parts:
        try:
            value = float(part)
        except ValueError:
            raise ValueError(f"{option}: {part.strip()!r} is not a number") from None
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{option}: {part.strip()!r} must be a finite {what} >= 0")
        levels.append(value)
    if len(set(levels)) < 2:
        raise ValueError(f"{option}: give at least two distinct levels, e.g. 0,0.01,0.02")
    return sorted(set(levels))


#: The history the ``ppo-dr-h4`` group sees (``history=4``: its last 4 states and actions).
MISMATCH_HISTORY = 4


@dataclass(frozen=True)
class Mismatch:
    """The mismatch curve's axis: the world parameter ``name`` of every task's system, and its
    levels (relative stds; the world's value for a parameter whose model value is 0)."""

    name: str
    levels: tuple[float, ...]

    @classmethod
    def parse(cls, text: str) -> Mismatch:
        """``"m:0,0.1,0.3"`` -> ``Mismatch("m", (0.0, 0.1, 0.3))``; ``ValueError`` in one line
        for another form or a bad level list (:func:`parse_levels`)."""
        name, sep, levels = (part.strip() for part in str(text).partition(":"))
        if not sep or not name or not levels:
            raise ValueError(f"--mismatch: {text!r} is not NAME:L0,L1,... (give e.g. m:0,0.05,0.1,0.2,0.3)")
        return cls(name, tuple(parse_levels(levels, "--mismatch", "level")))

    def absolute(self, system) -> bool:
        """Whether the levels are ``system``'s world values of the parameter (its model value is
        0) rather than relative stds around the model's value."""
        return system.world_values()[self.name] == 0

    def check(self, tasks: list[str]) -> None:
        """One line before any work if the parameter is not a world parameter of every task's
        system or a level is outside its domain (:func:`parkour_gym.world.check_world`,
        :func:`~parkour_gym.world.check_parameter_noise`)."""
        from parkour_gym.tasks import make_task
        from parkour_gym.world import check_parameter_noise, check_world

        for task in tasks:
            system = make_task(task).system
            if self.name not in system.world_parameters:
                known = ", ".join(system.world_parameters) or "none"
                raise ValueError(f"--mismatch: {self.name!r} is not a world parameter of {task}'s "
                                 f"system (its parameters: {known})")
            for level in self.levels:
                if self.absolute(system):
                    check_world(system, {self.name: level}, "--mismatch")
                else:
                    check_parameter_noise(system, {self.name: level}, "--mismatch")

    def env_kwargs(self, system, level: float) -> dict:
        """The ``gym.make`` keywords of the world at ``level`` (none at level 0)."""
        if level == 0:
            return {}
        return ({"world": {self.name: level}} if self.absolute(system)
                else {"parameter_noise": {self.name: level}})

    def spreads(self, system, level: float) -> dict[str, dict | None]:
        """Planner policy name -> the ``parameter_spread`` it is given at ``level`` (``None``:
        its default)."""
        if self.absolute(system):
            return {}
        smallest = min(v for v in self.levels if v > 0)
        return {"robust-mpc": {self.name: level} if level > 0 else None,
                "adaptive-mpc": {self.name: level if level > 0 else smallest}}

    def xlabel(self, system) -> str:
        """The figure's axis label."""
        return (f"world's {self.name}" if self.absolute(system)
                else f"relative std of {self.name} around the model's value")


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
                    n_episodes: int, seed: int, start_noise: float, log=None,
                    mismatch: Mismatch | None = None) -> dict[str, Any]:
    """Every policy's episode costs at every level: ``{"costs": {policy: [[level's costs]]}}``.

    Args:
        task: the task.
        planners: planner policy names.
        learned: :class:`agents.evaluation.episodes.Policy` objects (one per seed; ``group`` their
            label); each flies an env with its training's ``history``.
        levels: impact-noise stds, or with ``mismatch`` its levels.
        n_episodes: episodes per level.
        seed: episode ``i`` has seed ``seed + i``.
        start_noise: the start-state noise std at every level.
        log: ``log(message)`` after each policy and level.
        mismatch: the mismatch curve's axis (``None``: the noise curve): the level sets the world
            (:meth:`Mismatch.env_kwargs`), the impact noise is 0, and the planners are given
            :meth:`Mismatch.spreads`.

    Returns:
        ``costs``, ``groups`` and ``kinds`` (policy name -> its group, its kind), ``keyword``
        (the impact noise's), and with ``mismatch`` ``worlds``: per level, each episode's world
        flown (``info["world"]``, the same for every policy: the seed draws it).
    """
    from agents.evaluation.episodes import Policy, run_episode
    from parkour_gym.tasks import make_task, task_entry

    keyword = task_entry(task).convention.noise_keyword
    system = make_task(task).system
    policies = [Policy(name=p, kind="planner", source=p, group=p) for p in planners] + learned
    costs: dict[str, list[list[float]]] = {p.name: [] for p in policies}
    worlds: list[list[dict]] = []
    for level in levels:
        noise = 0.0 if mismatch is not None else float(level)
        world = {} if mismatch is None else mismatch.env_kwargs(system, level)
        spreads = {} if mismatch is None else mismatch.spreads(system, level)
        options = {"start_noise": float(start_noise), keyword: noise}
        start = time.perf_counter()
        with _Envs(task, world) as made:
            for policy in policies:
                env = made.env(policy)
                actor = policy.actor(env, parameter_spread=spreads.get(policy.name))
                records = [run_episode(env, actor, seed + i, options) for i in range(n_episodes)]
                costs[policy.name].append([r["cost"] for r in records])
                if mismatch is not None and len(worlds) < len(costs[policy.name]):
                    worlds.append([r.get("world", {}) for r in records])
                if log is not None and (policy.kind == "planner" or policy is learned[-1]):
                    done = f"{len(learned)} seeds" if policy.kind != "planner" else policy.name
                    log(f"{task} level {level:g}: {done}, {n_episodes} episodes "
                        f"({time.perf_counter() - start:.1f} s)")
                    start = time.perf_counter()
    return {"costs": costs, "groups": {p.name: p.group for p in policies},
            "kinds": {p.name: p.kind for p in policies}, "keyword": keyword,
            **({"worlds": worlds} if mismatch is not None else {})}


class _Envs:
    """The envs of one level, one per history a policy observes
    (:func:`agents.common.envs.make_env` with ``env_kwargs`` and the policy's training
    ``history``), closed on exit."""

    def __init__(self, task: str, env_kwargs: dict):
        self.task, self.env_kwargs, self.made = task, env_kwargs, {}

    def env(self, policy):
        """The env ``policy`` acts in."""
        from agents.common import envs

        history = int(((policy.config or {}).get("env_kwargs") or {}).get("history", 0))
        if history not in self.made:
            self.made[history] = envs.make_env(self.task, {**self.env_kwargs,
                                                           **({"history": history} if history else {})})
        return self.made[history]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for env in self.made.values():
            env.close()


def nominal_crashes(task: str, learned: list) -> dict[str, dict]:
    """Per learned group: ``crashed`` (how many of its seeds fail on the task's nominal episode:
    the start ``x0``, no noise, the model's world), ``seeds`` and ``names`` of the crashed ones."""
    from agents.evaluation.episodes import condition_options, run_episode

    options = condition_options(task, "nominal")
    out: dict[str, dict] = {}
    with _Envs(task, {}) as made:
        for policy in learned:
            row = out.setdefault(policy.group, {"crashed": 0, "seeds": 0, "names": []})
            row["seeds"] += 1
            if run_episode(made.env(policy), policy.model, 0, options)["failure"] is not None:
                row["crashed"] += 1
                row["names"].append(policy.name)
    return out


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


def table(task: str, band: dict[str, list[dict]], cross: list[dict], crashes: dict | None = None) -> str:
    """The markdown table behind one task's figure, the verdicts, and the learned groups'
    nominal crashes (:func:`nominal_crashes`)."""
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
    lines += [""] + [f"{group}: {row['crashed']} of {row['seeds']} seeds crash on the nominal episode"
                     + (f" ({', '.join(row['names'])})" if row["names"] else "")
                     for group, row in (crashes or {}).items()]
    return "\n".join(lines) + "\n"


def figure(task: str, band: dict[str, list[dict]], path: Path, xlabel: str) -> Path:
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
    ax.set_xlabel(xlabel)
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

    title = "The mismatch crossover curve" if "mismatch" in settings else "The crossover curve"
    parts = [f"# {title}", "", f"`parkour-compare --backend jax` with {json.dumps(settings)}", ""]
    for task, res in results.items():
        parts.append(table(task, res["bands"], res["crossings"], res.get("crashes")))
        if figures:
            xlabel = (res["mismatch"]["xlabel"] if "mismatch" in res
                      else f"{res['keyword']} (std per impact)")
            figure(task, res["bands"], out / f"crossover-{task}.png", xlabel)
            parts.append(f"![{task}](crossover-{task}.png)\n")
    atomic_write(out / "crossover.md", "\n".join(parts))
    atomic_write(out / "evaluation.json", json.dumps({"settings": settings, "tasks": results},
                                                       indent=1) + "\n")


PLANNERS = ("planner", "mpc", "robust-mpc")
#: The mismatch curve's planners: :data:`PLANNERS` and the one that adapts its model.
MISMATCH_PLANNERS = (*PLANNERS, "adaptive-mpc")
SETTINGS_FILE = "crossover-settings.json"


def learned_groups(task: str, mismatch: Mismatch | None) -> dict[str, dict]:
    """Learned group -> its training env keywords: ``ppo`` (nominal), and with ``mismatch``
    ``ppo-dr`` (the world of the largest level, :meth:`Mismatch.env_kwargs`) and ``ppo-dr-h4``
    (the same with ``history=``:data:`MISMATCH_HISTORY`)."""
    from parkour_gym.tasks import make_task

    groups: dict[str, dict] = {"ppo": {}}
    if mismatch is not None:
        randomized = mismatch.env_kwargs(make_task(task).system, max(mismatch.levels))
        groups["ppo-dr"] = randomized
        groups[f"ppo-dr-h{MISMATCH_HISTORY}"] = {**randomized, "history": MISMATCH_HISTORY}
    return groups


@dataclass(frozen=True)
class CurveUnit:
    """One unit of a curve's job: ``train`` every seed of a learned group of a task at once
    (:func:`agents.training.jax_ppo.train_seeds`; the run folders
    ``<out>/<task>/<group>-jax/seed-<s>``), or ``evaluate`` one group (a planner, or every seed
    of a learned group) at one level of a task (the file :func:`unit_file`)."""

    kind: str
    task: str
    group: str
    level: float | None = None

    @property
    def id(self) -> str:
        """``train/<task>/<group>`` or ``evaluate/<task>/<group>/<level>``."""
        if self.kind == "train":
            return f"train/{self.task}/{self.group}"
        return f"evaluate/{self.task}/{self.group}/{self.level!r}"


def curve_units(tasks: list[str], levels: list[float], mismatch: Mismatch | None) -> list[CurveUnit]:
    """The units of a curve, every training first (JAX's runtime once waited forever for a
    training that followed the planner policies' evaluation in the same process), then per task
    and level the planners and the learned groups, in the table's order."""
    planners = PLANNERS if mismatch is None else MISMATCH_PLANNERS
    groups = {task: list(learned_groups(task, mismatch)) for task in tasks}
    return ([CurveUnit("train", task, group) for task in tasks for group in groups[task]]
            + [CurveUnit("evaluate", task, group, level) for task in tasks for level in levels
               for group in (*planners, *groups[task])])


def unit_file(out: Path, unit: CurveUnit) -> Path:
    """An ``evaluate`` unit's results: ``<out>/units/<task>__<group>__<level>.json``."""
    return out / "units" / f"{unit.task}__{unit.group}__{unit.level!r}.json"


def group_policies(out: Path, task: str, group: str, seeds: list[int]) -> list:
    """The :class:`agents.evaluation.episodes.Policy` objects of a learned group's seeds."""
    from agents.evaluation.episodes import load_policies

    return load_policies([f"{group}={out / task / f'{group}-jax' / f'seed-{s}'}" for s in seeds])


def do_unit(unit: CurveUnit, settings: dict, out: Path, mismatch: Mismatch | None, log=None) -> bool:
    """Do ``unit`` unless it is finished in ``out`` (a group whose every seed's run folder is
    complete; an evaluation's file); returns whether it was done now. A group left unfinished
    is trained again from scratch (the same seeds give the same runs)."""
    from agents.common.run_folder import run_status
    from agents.training.jax_ppo import train_seeds
    from agents.training.train import TrainConfig
    from parkour_gym.files import atomic_write

    seeds = settings["seeds"]
    if unit.kind == "train":
        folder = out / unit.task / f"{unit.group}-jax"
        if all(run_status(folder / f"seed-{s}") == "complete" for s in seeds):
            return False
        train_seeds(TrainConfig(task=unit.task, algo="ppo", timesteps=settings["timesteps"],
                                out=str(folder), force=folder.exists(), eval_freq=0,
                                env_kwargs=learned_groups(unit.task, mismatch)[unit.group]),
                    seeds, log=None)
        return True
    path = unit_file(out, unit)
    if path.is_file():
        return False
    planner = unit.group in MISMATCH_PLANNERS
    learned = [] if planner else group_policies(out, unit.task, unit.group, seeds)
    flown = evaluate_levels(unit.task, [unit.group] if planner else [], learned, [unit.level],
                            settings["n_episodes"], 0, settings["start_noise"], log, mismatch)
    path.parent.mkdir(exist_ok=True)
    atomic_write(path, json.dumps({**flown, "costs": {k: v[0] for k, v in flown["costs"].items()},
                                   "worlds": flown.get("worlds", [None])[0]}) + "\n")
    return True


def assemble(settings: dict, out: Path, mismatch: Mismatch | None, log=None) -> dict:
    """Every task's results from the units' files (as one :func:`evaluate_levels` of every
    policy would give them), the bands, verdicts and nominal crashes; written (:func:`write`)."""
    from parkour_gym.files import load_json
    from parkour_gym.tasks import make_task

    levels = settings["noise_levels" if mismatch is None else "mismatch_levels"]
    units = [u for u in curve_units(settings["tasks"], levels, mismatch) if u.kind == "evaluate"]
    results = {}
    for task in settings["tasks"]:
        flown: dict[str, Any] = {"costs": {}, "groups": {}, "kinds": {}, "worlds": []}
        for i, level in enumerate(levels):
            for unit in (u for u in units if u.task == task and u.level == level):
                part = load_json(unit_file(out, unit))
                for name, costs in part["costs"].items():
                    flown["costs"].setdefault(name, []).append(costs)
                flown["groups"].update(part["groups"])
                flown["kinds"].update(part["kinds"])
                flown["keyword"] = part["keyword"]
                if len(flown["worlds"]) == i:
                    flown["worlds"].append(part["worlds"])
        learned = [p for group in learned_groups(task, mismatch)
                   for p in group_policies(out, task, group, settings["seeds"])]
        band = bands(flown, levels)
        kinds = {flown["groups"][name]: kind for name, kind in flown["kinds"].items()}
        crashes = nominal_crashes(task, learned)
        if log is not None:
            for group, row in crashes.items():
                log(f"{task} {group}: {row['crashed']} of {row['seeds']} seeds crash on the "
                    "nominal episode")
        results[task] = {"bands": band, "crossings": crossings(band, kinds),
                         "keyword": flown["keyword"], "costs": flown["costs"], "crashes": crashes}
        if mismatch is not None:
            system = make_task(task).system
            results[task].update(worlds=flown["worlds"], mismatch={
                "name": mismatch.name, "absolute": mismatch.absolute(system),
                "xlabel": mismatch.xlabel(system)})
    write(out, settings, results)
    return results


def run(out: Path, tasks: list[str], seeds: list[int], levels: list[float], timesteps: int | None,
        n_episodes: int, start_noise: float, force: bool = False, log=None,
        mismatch: Mismatch | None = None, storage: str | None = None, study: str | None = None,
        heartbeat: int = 10) -> dict:
    """The whole job: its units (:func:`curve_units`: train each learned group's seeds of each
    task, fly every group at every level), then the results (:func:`assemble`). Each unit is kept
    in ``out`` as it finishes, so an ``out`` of the same settings is resumed: the finished units
    are kept, the rest done. An ``out`` of other settings is refused, naming each (``force``
    replaces it). With ``mismatch`` the curve is over its levels (``levels`` unused), with the
    groups of :func:`learned_groups` and :data:`MISMATCH_PLANNERS`.

    Alone, ``out`` is locked while the job runs (:func:`parkour_gym.files.folder_lock`). With
    ``storage`` and ``study`` (PostgreSQL or ``sqlite:///path``) the units are the trials of a
    shared study, as the main job's (:func:`agents.evaluation.shared_units.work_shared`): workers on
    the same ``out`` (a folder all of them see) claim them one at a time, an evaluation once every
    training unit is complete, and once all are complete each writes the same curve in turn."""
    from agents.evaluation.episodes import has_impact_noise
    from agents.evaluation.shared_units import open_study, work_shared, write_lock
    from agents.training.tune import check_folder, make_folder
    from parkour_gym.files import folder_lock

    if n_episodes < 2:
        raise ValueError("--n-episodes must be >= 2 for the planners' bands")
    if not (math.isfinite(start_noise) and start_noise >= 0):
        raise ValueError(f"--start-noise must be a finite std >= 0, got {start_noise}")
    if mismatch is None:
        for task in tasks:
            if not has_impact_noise(task):
                raise ValueError(f"--noise-levels: the system of task {task!r} declares no "
                                 "impact-noise input, so its noise curve has no axis; give "
                                 "--mismatch NAME:L0,L1,... (the mismatch curve) instead")
        settings = {"tasks": list(tasks), "seeds": list(seeds), "noise_levels": list(levels),
                    "timesteps": timesteps, "n_episodes": n_episodes, "start_noise": start_noise}
    else:
        mismatch.check(tasks)
        levels = list(mismatch.levels)
        settings = {"tasks": list(tasks), "seeds": list(seeds), "mismatch": mismatch.name,
                    "mismatch_levels": levels, "timesteps": timesteps, "n_episodes": n_episodes,
                    "start_noise": start_noise}
    units = curve_units(list(tasks), levels, mismatch)
    resumed = check_folder(out, "crossover", SETTINGS_FILE, settings, force)
    shared = None if storage is None else open_study(storage, study, heartbeat,
                                                    {"crossover": settings}, units)
    with contextlib.ExitStack() as held:
        if shared is None:
            held.enter_context(folder_lock(out, "parkour-compare"))
        if not resumed:
            make_folder(out, "crossover", SETTINGS_FILE, settings, force)
        if shared is None:
            for unit in units:
                do_unit(unit, settings, out, mismatch, log)
        else:
            work_shared(shared, units, heartbeat, lambda unit: do_unit(unit, settings, out, mismatch, log),
                        lambda unit, complete: unit.kind == "train"
                        or all(u.id in complete for u in units if u.kind == "train"))
        with write_lock(out):
            return assemble(settings, out, mismatch, log)
