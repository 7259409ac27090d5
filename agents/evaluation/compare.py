"""``parkour-compare``: the project's main job. Train the default agents on bounce and climb, run
the planners, evaluate everything on the same seeded episodes and write a results folder.

``parkour-compare`` with no arguments trains, on bounce and on climb, :data:`DEFAULT_ALGOS` on the
nominal task and :data:`DEFAULT_NOISE_ALGOS` under the ``both`` condition's noise (the task's
:func:`agents.evaluation.episodes.condition_options`; one run per task, agent and seed, with the
hyperparameter files' settings and env steps), evaluates them
with the open-loop planner (``planner``), the receding-horizon planner (``mpc``) and the
receding-horizon planner that plans under the declared noise (``robust-mpc``) under the
conditions of :data:`agents.evaluation.episodes.CONDITIONS`, and writes ``--out`` (default
``results/compare-<time>``). ``--tasks`` takes any registered task (:data:`agents.common.envs.TASK_IDS`);
on a task whose system declares no impact-noise input the noise is its start noise alone (the
conditions, ``robust-mpc`` and the ``-noise`` agents: :func:`agents.evaluation.episodes.noise_note`,
the one line said before any work)::

    grid.json                     the settings of the grid (a re-run must match them)
    runs/<task>_<label>_s<seed>/  the run folders (agents.common.run_folder); label ppo, ppo-noise, ...
    units/<task>__<policy>__<condition>.json
                                  one evaluation unit's results (agents.evaluation.episodes.evaluate)
    evaluation.json               every episode (re-simulable) and the metrics
    table.md                      the table it prints
    *.png                         trajectories, learning curves, cost distributions
    compare.json                  the settings and wall times of this job

Units and resume
----------------
The grid is a list of units (:func:`grid`): one training run per task, agent and seed, then one
evaluation per task, policy (the planners and the task's runs) and condition. Each unit is kept
in ``--out`` as it finishes (a run folder whose :func:`agents.common.run_folder.run_status` is
``"complete"``; an evaluation's JSON written atomically), so ``parkour-compare`` re-run with the
same ``--out`` and the same settings skips the finished units and does the rest: a run folder
left unfinished (interrupted, or killed) is the project's and is retrained from scratch with its
seed, which gives the same run. The table is assembled from the units in the grid's order, so it
is the uninterrupted run's (apart from the measured wall times and decision times). Other
settings than ``grid.json``'s are refused (``--force`` replaces the folder, only a folder of the
project's).

SIGINT or SIGTERM stops the job with one line and exit 130 or 143 (128 + the signal), in a
training unit (its run is saved interrupted and retrained on resume) or an evaluation unit (the
unit's file is not written; the finished units' are kept); a second signal never interrupts the
exit. The same command resumes. A value given twice to ``--tasks``, ``--algos``,
``--noise-algos``, ``--seeds`` or ``--conditions`` is refused (one line naming it, exit 2) before
any work.

Several workers (``--storage``, ``--study``)
--------------------------------------------
With ``--storage URL --study NAME`` (PostgreSQL, ``postgresql://user@host:port/db``, or
``sqlite:///path``) the units are work items in an Optuna study (Optuna's RDB storage: each unit
a trial, its id the trial's user attribute ``unit``): any number of workers started with the
same command and the same ``--out`` (a folder all of them see: the run folders are read by the
evaluations) claim undone units one at a time (a training unit whenever one waits; an
evaluation once its task's runs are complete), beat a heartbeat while they work on one, and a
unit whose worker died is failed after three missed beats and queued again for another
(Optuna's ``RetryHeartbeatStaleTrialCallback``). Once every unit is complete, every worker
assembles the same table and writes the results files (one at a time, under a lock). Without
``--storage``, one process does the units in order. The crossover and mismatch curves
(``--backend jax``) share their units the same way (:func:`agents.evaluation.crossover.run`;
both through :mod:`agents.evaluation.shared_units`).

Training runs one at a time per worker (one process, ``torch`` on one thread).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from agents.common import envs, run_folder
from agents.common.stopping import Stopped, check_stop, ignore_signals, stop_on_signals
from agents.evaluation.episodes import (
    CONDITIONS,
    DEFAULT_TASKS,
    check_mismatch,
    condition_options,
    evaluate,
    load_policies,
    noise_note,
)
from agents.evaluation.evaluate import add_mismatch_options, mismatch_settings, write_results
from agents.evaluation.planner_policy import POLICY_NAMES
from agents.evaluation.shared_units import open_study, work_shared, write_lock
from agents.evaluation.tables import markdown_table
from agents.training.hyperparameters import ALGOS
from agents.training.train import TrainConfig, TrainingInterrupted, resolve, train
from agents.training.train_cli import add_progress_flags, show_progress
from agents.training.tune import check_folder, make_folder
from parkour_gym.cli import ArgumentParser, fail, task_id, tasks_help
from parkour_gym.files import atomic_write, folder_lock, load_json

#: Algorithms trained on every task by default (chosen by the tuning study in the README).
DEFAULT_ALGOS = ("ppo",)
#: Algorithms also trained under the ``both`` condition's noise (labelled ``<algo>-noise``).
DEFAULT_NOISE_ALGOS = ("ppo",)
#: The condition whose noise the ``-noise`` agents train under (their evaluation during training
#: is nominal); its options are the task's (:func:`training_noise`).
TRAINING_CONDITION = "both"
#: Env steps per default run (``None``: the hyperparameter file's ``n_timesteps``).
DEFAULT_TIMESTEPS: int | None = None
DEFAULT_SEEDS = (0,)
DEFAULT_EPISODES = 100
DEFAULT_PLANNERS = ("planner", "mpc", "robust-mpc")
#: The smoke-sized run of ``--quick``: steps per run, episodes per noisy condition.
QUICK_TIMESTEPS, QUICK_EPISODES = 256, 2
#: The marker kind of a comparison folder, and its settings file.
FOLDER_KIND, GRID_FILE, UNITS_DIR = "comparison", "grid.json", "units"


@dataclass(frozen=True)
class Unit:
    """One unit of the grid.

    Attributes:
        kind: ``train`` (one run folder) or ``evaluate`` (one policy on one task under one
            condition).
        task: the task.
        name: ``train``: the run's name ``<task>_<label>_s<seed>``; ``evaluate``: the policy, a
            planner name or a run's name.
        condition: the evaluation's condition (``evaluate`` only).
        label, algo, seed, noisy: the training run's label, algorithm, seed and whether it trains
            under :func:`training_noise` (``train`` only).
    """

    kind: str
    task: str
    name: str
    condition: str | None = None
    label: str | None = None
    algo: str | None = None
    seed: int | None = None
    noisy: bool = False

    @property
    def id(self) -> str:
        """``train/<name>`` or ``evaluate/<task>/<name>/<condition>``."""
        if self.kind == "train":
            return f"train/{self.name}"
        return f"evaluate/{self.task}/{self.name}/{self.condition}"


def check_settings(tasks, algos=DEFAULT_ALGOS, noise_algos=DEFAULT_NOISE_ALGOS, seeds=DEFAULT_SEEDS,
                   timesteps=DEFAULT_TIMESTEPS, n_episodes=DEFAULT_EPISODES, conditions=None,
                   planners=DEFAULT_PLANNERS, env_version=None, mismatch=None) -> dict:
    """The grid's settings as recorded in ``grid.json``, every one checked (and every training
    run's configuration resolved, so a bad hyperparameter file is named before any work).
    ``env_version`` (recorded only when given): train and evaluate on that version of each
    task's environment id (:func:`evaluation_kwargs`). ``mismatch`` (recorded only when given):
    ``world``, ``model``, ``parameter_noise`` (name -> number) of every evaluation
    (:func:`agents.evaluation.episodes.evaluate`), checked against every task's system.

    Raises:
        ValueError: naming the first bad setting.
    """
    for algo in [*algos, *noise_algos]:
        if algo not in ALGOS:
            raise ValueError(f"unknown algo {algo!r}; choose from {', '.join(ALGOS)}")
    if not tasks:
        raise ValueError("--tasks: name at least one task")
    for task in tasks:
        envs.check_task(task)
    for seed in seeds:
        if seed < 0:
            raise ValueError(f"--seeds must be >= 0, got {seed}")
    conditions = list(CONDITIONS) if conditions is None else list(conditions)
    for option, values in (("--tasks", tasks), ("--algos", algos), ("--noise-algos", noise_algos),
                           ("--seeds", seeds), ("--conditions", conditions)):
        check_unique(option, values)
    if timesteps is not None and timesteps < 1:
        raise ValueError(f"--timesteps must be >= 1, got {timesteps}")
    if n_episodes < 1:
        raise ValueError(f"--n-episodes must be >= 1, got {n_episodes}")
    for condition in conditions:
        if condition not in CONDITIONS:
            raise ValueError(f"unknown condition {condition!r}; choose from {', '.join(CONDITIONS)}")
    for planner in planners:
        if planner not in POLICY_NAMES:
            raise ValueError(f"unknown planner {planner!r}; choose from {', '.join(POLICY_NAMES)}")
    settings = {"tasks": list(tasks), "algos": list(algos), "noise_algos": list(noise_algos),
                "seeds": [int(s) for s in seeds], "timesteps": timesteps, "n_episodes": int(n_episodes),
                "conditions": conditions, "planners": list(planners)}
    if env_version is not None:
        for task in tasks:
            envs.version_env(task, env_version)
        settings["env_version"] = int(env_version)
    if mismatch:
        check_mismatch(tasks, mismatch.get("world"), mismatch.get("model"),
                       mismatch.get("parameter_noise"), planners=planners)
        settings.update(mismatch)
    for unit in grid(settings):
        if unit.kind == "train":
            resolve(train_config(unit, settings, Path("unused")))
    return settings


def check_unique(option: str, values) -> None:
    """``ValueError`` naming the first value ``option`` lists twice (a duplicate would be a
    duplicate row of the table, or a unit done twice)."""
    seen = set()
    for value in values:
        if value in seen:
            what = "a seed" if option == "--seeds" else "a value"
            raise ValueError(f"{option} repeats {what}: {value} (given {' '.join(map(str, values))}); "
                             "name each once")
        seen.add(value)


def grid(settings: dict) -> list[Unit]:
    """The units of a grid, training first, in the order one worker does them and the table
    lists them (task, then policy: planners then runs, then condition)."""
    agents = [(algo, algo, False) for algo in settings["algos"]]
    agents += [(f"{algo}-noise", algo, True) for algo in settings["noise_algos"]]
    training = [Unit("train", task, f"{task}_{label}_s{seed}", label=label, algo=algo, seed=seed, noisy=noisy)
                for task in settings["tasks"] for label, algo, noisy in agents for seed in settings["seeds"]]
    evaluation = [Unit("evaluate", task, name, condition)
                  for task in settings["tasks"]
                  for name in [*settings["planners"], *(u.name for u in training if u.task == task)]
                  for condition in settings["conditions"]]
    return training + evaluation


def train_config(unit: Unit, settings: dict, out: Path) -> TrainConfig:
    """The training configuration of a ``train`` unit, its run folder under ``out/runs``."""
    return TrainConfig(task=unit.task, algo=unit.algo, seed=unit.seed, timesteps=settings["timesteps"],
                       env_kwargs=training_noise(unit.task) if unit.noisy else {},
                       eval_env_kwargs=evaluation_kwargs(settings, unit.task),
                       out=str(out / "runs" / unit.name), env_version=settings.get("env_version"))


def evaluation_kwargs(settings: dict, task: str) -> dict:
    """The keywords of every policy's evaluation env of ``task``: none (the first version, in
    the agents' action mode), or the ``env_version``'s defaults less its reward scale (the
    evaluations report the true ``J``; a ``-v2`` id's penalty applies to every policy)."""
    if settings.get("env_version") is None:
        return {}
    _, version = envs.version_env(task, settings["env_version"])
    return {k: v for k, v in version.items() if k != "reward_scale"}


def unit_done(unit: Unit, out: Path) -> bool:
    """Whether ``unit`` is finished in ``out``: a complete run folder, or its evaluation file."""
    if unit.kind == "train":
        return run_folder.run_status(out / "runs" / unit.name) == "complete"
    return evaluation_file(unit, out).is_file()


def evaluation_file(unit: Unit, out: Path) -> Path:
    return out / UNITS_DIR / f"{unit.task}__{unit.name}__{unit.condition}.json"


def task_specs(settings: dict, task: str, out: Path) -> list[str]:
    """The ``load_policies`` specs of a task's policies: the planners, then its runs."""
    return [*settings["planners"], *(f"{u.label}={out / 'runs' / u.name}" for u in task_runs(settings, task))]


def task_runs(settings: dict, task: str) -> list[Unit]:
    """The ``train`` units of ``task``, in the grid's order."""
    return [u for u in grid(settings) if u.kind == "train" and u.task == task]


def do_unit(unit: Unit, settings: dict, out: Path, progress: bool = False, log=None) -> bool:
    """Do ``unit`` unless it is finished in ``out``; returns whether it was done now.

    A ``train`` unit whose folder is unfinished replaces it (a folder of the project's) and trains
    from scratch with the same seed.
    """
    log = log or (lambda message: None)
    if unit_done(unit, out):
        log(f"kept {unit.id} (finished)")
        return False
    if unit.kind == "train":
        config = train_config(unit, settings, out)
        config.progress, config.force = progress, Path(config.out).exists()
        log(f"training {unit.name} ..." + (" (replacing its unfinished folder)" if config.force else ""))
        folder = train(config)
        summary = json.loads((folder / run_folder.SUMMARY_FILE).read_text())
        log(f"  {unit.name}: {summary['env_steps']} env steps, {summary['wall_time']:.1f} s, "
            f"final evaluation cost {summary['final_eval_cost']:.3g}")
        return True
    names = [*settings["planners"], *(u.name for u in task_runs(settings, unit.task))]
    policy = load_policies(task_specs(settings, unit.task, out))[names.index(unit.name)]
    part = evaluate([policy], [unit.task], [unit.condition], settings["n_episodes"],
                    env_kwargs=evaluation_kwargs(settings, unit.task),
                    progress=lambda message: log("  " + message), world=settings.get("world"),
                    model=settings.get("model"), parameter_noise=settings.get("parameter_noise"))
    path = evaluation_file(unit, out)
    path.parent.mkdir(exist_ok=True)
    check_stop()  # (a stop that compiled code swallowed mid-unit: the unit is not kept)
    atomic_write(path, json.dumps(part) + "\n")
    return True


def read_unit(path: Path) -> dict:
    """An evaluation unit's file, checked: a ``ValueError`` naming the file if it is not one
    (truncated, not JSON, no ``meta`` and ``episodes``)."""
    try:
        part = load_json(path)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path} is not a unit file of parkour-compare ({type(exc).__name__}); "
                         "delete it and re-run to evaluate the unit again") from None
    if not (isinstance(part, dict) and isinstance(part.get("meta"), dict)
            and isinstance(part.get("episodes"), list)):
        raise ValueError(f"{path} is not a unit file of parkour-compare (no meta and episodes); "
                         "delete it and re-run to evaluate the unit again")
    return part


def assemble(settings: dict, out: Path) -> dict:
    """The evaluation results of the whole grid from its units' files, as one
    :func:`agents.evaluation.episodes.evaluate` of every policy would return them."""
    parts = [read_unit(evaluation_file(u, out)) for u in grid(settings) if u.kind == "evaluate"]
    tasks, conditions = settings["tasks"], settings["conditions"]
    by_task = {p["meta"]["tasks"][0]: p["meta"] for p in parts}
    meta = dict(parts[0]["meta"])
    meta.update(
        tasks=list(tasks),
        conditions={c: {t: next(p["meta"]["conditions"][c][t] for p in parts
                                if p["meta"]["tasks"] == [t] and c in p["meta"]["conditions"])
                        for t in tasks} for c in conditions},
        task_env_kwargs={t: by_task[t]["task_env_kwargs"][t] for t in tasks},
        success_thresholds={t: by_task[t]["success_thresholds"][t] for t in tasks},
    )
    policies = {}
    for p in parts:
        for policy in p["policies"]:
            policies.setdefault((policy["name"], policy["source"], policy["task"]), policy)
    return {"meta": meta, "policies": list(policies.values()),
            "metrics": [m for p in parts for m in p["metrics"]],
            "episodes": [e for p in parts for e in p["episodes"]]}


def compare(
    out: Path,
    tasks: list[str],
    algos: list[str] = DEFAULT_ALGOS,
    noise_algos: list[str] = DEFAULT_NOISE_ALGOS,
    seeds: list[int] = DEFAULT_SEEDS,
    timesteps: int | None = DEFAULT_TIMESTEPS,
    n_episodes: int = DEFAULT_EPISODES,
    conditions: list[str] | None = None,
    planners: list[str] = DEFAULT_PLANNERS,
    progress: bool = False,
    force: bool = False,
    log=None,
    storage: str | None = None,
    study: str | None = None,
    heartbeat: int = 10,
    env_version: int | None = None,
    mismatch: dict | None = None,
) -> dict:
    """Train, evaluate and write the results folder ``out`` (new, or resumed: the module
    docstring); returns the evaluation results.

    Args:
        out: the results folder (new; the same settings' folder to resume; replaced with
            ``force``).
        tasks: the tasks.
        algos: algorithms trained on every task (nominal training env).
        noise_algos: algorithms also trained with :func:`training_noise` (``<algo>-noise``).
        seeds: training seeds (one run per task, algorithm and seed).
        timesteps: env steps per run (``None``: the hyperparameter files').
        n_episodes: evaluation episodes per noisy condition.
        conditions: evaluation conditions (default all).
        planners: planner policies to evaluate (``planner``, ``mpc``, ``robust-mpc``).
        progress: progress bars during training.
        force: replace ``out`` (only a folder the project made).
        log: ``log(message)`` for progress lines.
        storage: the shared storage's URL (``postgresql://...``): the units are claimed from the
            study ``study`` there, with other workers.
        study: the study's name (with ``storage``).
        heartbeat: seconds between a claimed unit's heartbeats (with ``storage``).
        env_version: train and evaluate on this version of each task's id (2: the ``-v2``
            ids); default: the first version in the agents' action mode, as before ``-v2``.
        mismatch: ``world``, ``model``, ``parameter_noise`` of every evaluation (the world
            flown, the model the planners are given, each episode's parameter draw).

    Without ``storage``, ``out`` is locked while the job runs
    (:func:`parkour_gym.files.folder_lock`): a second ``parkour-compare`` on it is refused,
    naming this one's pid, rather than replacing the unit this one trains.

    Raises:
        ValueError: for a bad setting, a folder of other settings or an unreachable storage.
        parkour_gym.files.FolderLockedError: another process writes ``out``.
    """
    log = log or (lambda message: None)
    settings = check_settings(tasks, algos, noise_algos, seeds, timesteps, n_episodes, conditions, planners,
                              env_version, mismatch)
    for task in settings["tasks"]:
        note = noise_note(task, settings["conditions"], settings["planners"],
                          [f"{algo}-noise" for algo in settings["noise_algos"]])
        if note is not None:
            log(note)
    out = Path(out)
    resumed = check_folder(out, FOLDER_KIND, GRID_FILE, settings, force)
    shared = None if storage is None else open_study(storage, study, heartbeat, settings,
                                                    grid(settings))
    with contextlib.ExitStack() as held:
        if shared is None:  # workers of a shared study write one folder together, unit by unit
            held.enter_context(folder_lock(out, "parkour-compare"))
        return _compare(out, settings, resumed, shared, storage, study, heartbeat, progress, force, log)


def _compare(out: Path, settings: dict, resumed: bool, shared, storage, study, heartbeat: int,
             progress: bool, force: bool, log) -> dict:
    """:func:`compare`'s work, in ``out`` (locked by this process unless ``shared``)."""
    if not resumed:
        out = make_folder(out, FOLDER_KIND, GRID_FILE, settings, force)
    if resumed:
        log(f"resuming {out}: finished units are kept")
    started = time.perf_counter()
    units = grid(settings)
    if shared is None:
        done_now = sum(do_unit(unit, settings, out, progress, log) for unit in units)
    else:
        done_now = work_shared(
            shared, units, heartbeat, lambda unit: do_unit(unit, settings, out, progress, log),
            lambda unit, complete: unit.kind != "evaluate"
            or all(u.id in complete for u in task_runs(settings, unit.task)))
    results = assemble(settings, out)
    summary = run_folder.SUMMARY_FILE
    train_seconds = {u.name: json.loads((out / "runs" / u.name / summary).read_text())["wall_time"]
                     for u in units if u.kind == "train"}
    with write_lock(out):
        written = write_results(results, out)
        job = {
            "command": " ".join(sys.argv) if sys.argv else None,
            **settings,
            "training_noise": {task: training_noise(task) for task in settings["tasks"]},
            "train_wall_time": sum(train_seconds.values()), "train_wall_time_per_run": train_seconds,
            "total_wall_time": time.perf_counter() - started,
            "units": len(units), "units_done_by_this_run": done_now,
            "storage": None if storage is None else {"study": study},
            "files": [str(p.relative_to(out)) for p in written],
        }
        atomic_write(out / "compare.json", json.dumps(job, indent=2) + "\n")
    log(f"wrote {out} in {job['total_wall_time']:.0f} s ({done_now} of {len(units)} units done by this run)")
    return results


#: The columns of :func:`agents.evaluation.tables.markdown_table` that are measured times, not results.
TIMING_COLUMNS = ("decision ms/impact", "train wall s")


def result_rows(table: str) -> list[list[str]]:
    """The cells of a printed table (``table.md``), row by row, with the :data:`TIMING_COLUMNS`
    blanked: what two runs of the same grid (resumed or not, one worker or several) share."""
    rows, drop = [], set()
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if "policy" in cells and "condition" in cells:
            drop = {i for i, c in enumerate(cells) if c in TIMING_COLUMNS}
        elif not line.startswith("|"):
            drop = set()
        rows.append([("" if i in drop else c) for i, c in enumerate(cells)])
    return rows


def training_noise(task: str) -> dict[str, float]:
    """The env keywords of the ``-noise`` agents of ``task``: the options of
    :data:`TRAINING_CONDITION` (for the ParkourBot ``start_noise`` 0.05, ``energy_noise`` 0.02;
    for a system without an impact-noise input its start noise alone)."""
    return condition_options(task, TRAINING_CONDITION)


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="parkour-compare",
        description="The main job: train the default agents on the tasks (default bounce and climb), "
                    "run the planners, "
                    "evaluate everything and write a results folder (table, evaluation JSON, figures).",
    )
    parser.add_argument("--out", default=None,
                        help="results folder (default results/compare-<time>); an existing --out of the "
                             "same settings is resumed")
    parser.add_import_option()
    parser.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS), type=task_id, metavar="TASK",
                        help=f"{tasks_help()}; default {' '.join(DEFAULT_TASKS)}")
    parser.add_argument("--algos", nargs="*", default=list(DEFAULT_ALGOS),
                        help=f"algorithms trained on every task (default {' '.join(DEFAULT_ALGOS)})")
    parser.add_argument("--noise-algos", nargs="*", default=list(DEFAULT_NOISE_ALGOS),
                        help="algorithms also trained under the 'both' condition's noise, labelled "
                             f"<algo>-noise (default {' '.join(DEFAULT_NOISE_ALGOS)})")
    parser.add_argument("--seeds", nargs="+", default=[str(s) for s in DEFAULT_SEEDS],
                        help="training seeds: one agent per task, algorithm and seed (a list, or "
                             "ranges such as 0-31)")
    parser.add_argument("--backend", default="sb3", choices=("sb3", "jax"),
                        help="jax: the crossover curve (agents/evaluation/crossover.py): PPO seeds "
                             "trained at once in JAX, every policy at every --noise-levels, bands over seeds")
    parser.add_argument("--noise-levels", default=None, metavar="L0,L1,...",
                        help="with --backend jax: the impact-noise stds (energy_noise), e.g. "
                             "0,0.01,0.02,0.03,0.04,0.05")
    parser.add_argument("--mismatch", default=None, metavar="NAME:L0,L1,...",
                        help="with --backend jax, instead of --noise-levels: the mismatch curve over "
                             "a world parameter of every task's system, e.g. m:0,0.05,0.1,0.2,0.3 (the "
                             "relative std of each episode's world around the model; for a parameter "
                             "whose model value is 0, such as drag, the world's value)")
    parser.add_argument("--start-noise", type=float, default=0.0,
                        help="with --backend jax: the start-state noise std at every level")
    parser.add_argument("--timesteps", type=int, default=None,
                        help="env steps per run (default: the hyperparameter files' n_timesteps)")
    parser.add_argument("--n-episodes", type=int, default=None,
                        help=f"evaluation episodes per noisy condition (default {DEFAULT_EPISODES})")
    parser.add_argument("--conditions", nargs="+", default=None, choices=list(CONDITIONS),
                        help="evaluation conditions (default: all)")
    parser.add_argument("--env-version", type=int, default=None, metavar="N",
                        help="train and evaluate on version N of each task's environment id (2: "
                             "the -v2 ids, actions across the feasible set, the hyperparameter "
                             "files' -v2 entries); default: -v0 in the agents' action mode")
    parser.add_argument("--quick", action="store_true",
                        help=f"smoke-sized run: {QUICK_TIMESTEPS} requested env steps per run "
                             "(PPO rounds up to whole rollouts: 512 with the shipped files), "
                             f"{QUICK_EPISODES} episodes per condition")
    parser.add_force_option()
    parser.add_argument("--storage", default=None,
                        help="shared storage of the grid's units (postgresql://user@host:port/db): "
                             "several workers with the same --out and --study share the grid (the "
                             "main job's, or --backend jax's curve)")
    parser.add_argument("--study", default=None, help="the grid's study name in --storage")
    parser.add_argument("--heartbeat", type=int, default=10,
                        help="seconds between a claimed unit's heartbeats with --storage (default 10)")
    add_mismatch_options(parser)
    add_progress_flags(parser)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    out = Path(args.out or Path("results") / f"compare-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
    timesteps = args.timesteps if args.timesteps is not None else (QUICK_TIMESTEPS if args.quick else None)
    n_episodes = args.n_episodes if args.n_episodes is not None else (
        QUICK_EPISODES if args.quick else DEFAULT_EPISODES)
    if (args.storage is None) != (args.study is None):
        fail("parkour-compare", "--storage and --study go together (the grid's study in a shared storage)")
    if args.force and args.storage is not None:
        fail("parkour-compare", "--force with --storage would replace the folder other workers share; "
                                "start over with a new --study and --out instead")
    if args.heartbeat < 1:
        fail("parkour-compare", f"--heartbeat must be >= 1, got {args.heartbeat}")
    try:
        seeds = expand_seeds(args.seeds)
    except ValueError as exc:
        fail("parkour-compare", str(exc))
    if args.backend == "jax" or args.noise_levels is not None or args.mismatch is not None:
        _crossover(args, out, seeds, timesteps, n_episodes)
        return
    try:
        with stop_on_signals():
            results = compare(
                out, args.tasks, args.algos, args.noise_algos, seeds, timesteps, n_episodes, args.conditions,
                progress=show_progress(args.progress),
                force=args.force, log=lambda message: print(message, file=sys.stderr, flush=True),
                storage=args.storage, study=args.study, heartbeat=args.heartbeat,
                env_version=args.env_version, mismatch=mismatch_settings(args),
            )
    except (ValueError, FileExistsError) as exc:
        fail("parkour-compare", str(exc))
    except (KeyboardInterrupt, TrainingInterrupted, Stopped) as exc:
        ignore_signals()  # (the exit is never interrupted)
        # 128 + the signal: 130 for SIGINT, 143 for SIGTERM (in a training or an evaluation unit)
        if isinstance(exc, TrainingInterrupted):
            signum = signal.Signals[exc.signal_name].value
        else:
            signum = exc.signum if isinstance(exc, Stopped) else signal.SIGINT.value
        print(f"parkour-compare: {signal.Signals(signum).name}: interrupted; the finished units are kept in "
              f"{out}: re-run the same command to resume", file=sys.stderr)
        raise SystemExit(128 + signum) from None
    print(markdown_table(results), end="")


def expand_seeds(values: list[str]) -> list[int]:
    """``--seeds``: integers and ranges ``a-b``, in the order given (a repeat is refused later,
    by :func:`check_settings`)."""
    out = []
    for value in values:
        text = str(value)
        if "-" in text.lstrip("-"):
            from agents.training.jax_ppo import parse_seeds

            out += parse_seeds([text])
            continue
        try:
            out.append(int(text))
        except ValueError:
            raise ValueError(f"--seeds: {text!r} is not a seed or a range such as 0-31") from None
    return out


def _crossover(args, out: Path, seeds: list[int], timesteps, n_episodes: int) -> None:
    """``--backend jax``: the crossover curve (:mod:`agents.evaluation.crossover`)."""
    from agents.evaluation import crossover

    curve = "--mismatch" if args.mismatch is not None else "--noise-levels"
    if args.backend != "jax":
        fail("parkour-compare", f"{curve} needs --backend jax (the crossover curve)")
    if args.mismatch is not None and args.noise_levels is not None:
        fail("parkour-compare", "give --noise-levels or --mismatch, not both (one curve's axis)")
    if args.noise_levels is None and args.mismatch is None:
        fail("parkour-compare", "--backend jax needs --noise-levels, e.g. 0,0.01,0.02,0.03,0.04,0.05 "
                                "(or --mismatch, e.g. m:0,0.05,0.1,0.2,0.3)")
    for option, given in (("--conditions", args.conditions),
                          ("--env-version", args.env_version), ("--world", args.world),
                          ("--model", args.model), ("--parameter-noise", args.parameter_noise)):
        if given is not None:
            fail("parkour-compare", f"--backend jax does not take {option}")
    try:
        mismatch = None if args.mismatch is None else crossover.Mismatch.parse(args.mismatch)
        levels = list(mismatch.levels) if mismatch else crossover.parse_levels(args.noise_levels)
        if len(set(seeds)) != len(seeds) or min(seeds) < 0:
            raise ValueError("--seeds: give distinct seeds >= 0")
        crossover.run(out, args.tasks, sorted(seeds), levels, timesteps, n_episodes,
                      args.start_noise, force=args.force,
                      log=lambda message: print(message, file=sys.stderr, flush=True), mismatch=mismatch,
                      storage=args.storage, study=args.study, heartbeat=args.heartbeat)
    except (ValueError, FileExistsError) as exc:
        fail("parkour-compare", str(exc))
    print((out / "crossover.md").read_text(), end="")


if __name__ == "__main__":
    main()
