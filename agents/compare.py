"""``parkour-compare``: the project's main job. Train the default agents on bounce and climb, run
the planners, evaluate everything on the same seeded episodes and write a results folder.

``parkour-compare`` with no arguments trains, on bounce and on climb, :data:`DEFAULT_ALGOS` on the
nominal task and :data:`DEFAULT_NOISE_ALGOS` under the ``both`` condition's noise (the task's
:func:`agents.episodes.condition_options`; one run per task, agent and seed, with the
hyperparameter files' settings and env steps), evaluates them
with the open-loop planner (``planner``) and the receding-horizon planner (``mpc``) under the
conditions of :data:`agents.episodes.CONDITIONS`, and writes ``--out`` (default
``results/compare-<time>``). ``--tasks`` takes any registered task (:data:`agents.runs.TASK_IDS`)::

    runs/<task>_<label>_s<seed>/  the run folders (agents.runs); label ppo, ppo-noise, ...
    evaluation.json               every episode (re-simulable) and the metrics
    table.md                      the table it prints
    *.png                         trajectories, learning curves, cost distributions
    compare.json                  the settings and wall times of this job

Training runs one at a time (one process, ``torch`` on one thread).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime
from pathlib import Path

from agents import runs
from agents.episodes import CONDITIONS, DEFAULT_TASKS, condition_options, evaluate, load_policies
from agents.evaluate import write_results
from agents.tables import markdown_table
from agents.train import ALGOS, TrainConfig, add_progress_flags, fail, show_progress, train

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
#: The smoke-sized run of ``--quick``: steps per run, episodes per noisy condition.
QUICK_TIMESTEPS, QUICK_EPISODES = 256, 2


def compare(
    out: Path,
    tasks: list[str],
    algos: list[str] = DEFAULT_ALGOS,
    noise_algos: list[str] = DEFAULT_NOISE_ALGOS,
    seeds: list[int] = DEFAULT_SEEDS,
    timesteps: int | None = DEFAULT_TIMESTEPS,
    n_episodes: int = DEFAULT_EPISODES,
    conditions: list[str] | None = None,
    planners: list[str] = ("planner", "mpc"),
    progress: bool = False,
    force: bool = False,
    log=None,
) -> dict:
    """Train, evaluate and write the results folder ``out``; returns the evaluation results.

    Args:
        out: the results folder (new, or emptied with ``force``).
        tasks: the tasks.
        algos: algorithms trained on every task (nominal training env).
        noise_algos: algorithms also trained with :data:`TRAINING_NOISE` (``<algo>-noise``).
        seeds: training seeds (one run per task, algorithm and seed).
        timesteps: env steps per run (``None``: the hyperparameter files').
        n_episodes: evaluation episodes per noisy condition.
        conditions: evaluation conditions (default all).
        planners: planner policies to evaluate (``planner``, ``mpc``).
        progress: progress bars during training.
        force: overwrite ``out``.
        log: ``log(message)`` for progress lines.
    """
    log = log or (lambda message: None)
    agents = [(algo, algo, False) for algo in algos]
    agents += [(f"{algo}-noise", algo, True) for algo in noise_algos]
    for _, algo, _ in agents:
        if algo not in ALGOS:
            raise ValueError(f"unknown algo {algo!r}; choose from {', '.join(ALGOS)}")
    for task in tasks:
        runs.check_task(task)
    out = runs.new_folder(out, force=force, kind="comparison")
    started = time.perf_counter()
    specs, train_seconds = list(planners), {}
    for task in tasks:
        for label, algo, noisy in agents:
            env_kwargs = training_noise(task) if noisy else {}
            for seed in seeds:
                name = f"{task}_{label}_s{seed}"
                log(f"training {name} ...")
                folder = train(TrainConfig(task=task, algo=algo, seed=seed, timesteps=timesteps,
                                           env_kwargs=env_kwargs, eval_env_kwargs={},
                                           out=str(out / "runs" / name), progress=progress))
                summary = json.loads((folder / runs.SUMMARY_FILE).read_text())
                train_seconds[name] = summary["wall_time"]
                log(f"  {name}: {summary['env_steps']} env steps, {summary['wall_time']:.1f} s, "
                    f"final evaluation cost {summary['final_eval_cost']:.3g}")
                specs.append(f"{label}={folder}")
    train_wall = time.perf_counter() - started
    log("evaluating ...")
    results = evaluate(load_policies(specs), tasks, conditions, n_episodes,
                       progress=lambda message: log("  " + message))
    written = write_results(results, out)
    job = {
        "command": " ".join(sys.argv) if sys.argv else None,
        "tasks": tasks, "algos": list(algos), "noise_algos": list(noise_algos),
        "training_noise": {task: training_noise(task) for task in tasks},
        "seeds": list(seeds), "timesteps": timesteps, "n_episodes": n_episodes,
        "conditions": conditions or list(CONDITIONS), "planners": list(planners),
        "train_wall_time": train_wall, "train_wall_time_per_run": train_seconds,
        "total_wall_time": time.perf_counter() - started,
        "files": [str(p.relative_to(out)) for p in written],
    }
    (out / "compare.json").write_text(json.dumps(job, indent=2) + "\n")
    log(f"wrote {out} in {job['total_wall_time']:.0f} s")
    return results


def training_noise(task: str) -> dict[str, float]:
    """The env keywords of the ``-noise`` agents of ``task``: the options of
    :data:`TRAINING_CONDITION` (for the ParkourBot ``start_noise`` 0.05, ``energy_noise`` 0.02)."""
    return condition_options(task, TRAINING_CONDITION)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="parkour-compare",
        description="The main job: train the default agents on the tasks (default bounce and climb), "
                    "run the planners, "
                    "evaluate everything and write a results folder (table, evaluation JSON, figures).",
    )
    parser.add_argument("--out", default=None, help="results folder (default results/compare-<time>)")
    parser.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS), choices=runs.TASK_IDS)
    parser.add_argument("--algos", nargs="*", default=list(DEFAULT_ALGOS),
                        help=f"algorithms trained on every task (default {' '.join(DEFAULT_ALGOS)})")
    parser.add_argument("--noise-algos", nargs="*", default=list(DEFAULT_NOISE_ALGOS),
                        help="algorithms also trained under the 'both' condition's noise, labelled "
                             f"<algo>-noise (default {' '.join(DEFAULT_NOISE_ALGOS)})")
    parser.add_argument("--seeds", nargs="+", type=int, default=list(DEFAULT_SEEDS))
    parser.add_argument("--timesteps", type=int, default=None,
                        help="env steps per run (default: the hyperparameter files' n_timesteps)")
    parser.add_argument("--n-episodes", type=int, default=None,
                        help=f"evaluation episodes per noisy condition (default {DEFAULT_EPISODES})")
    parser.add_argument("--conditions", nargs="+", default=None, choices=list(CONDITIONS))
    parser.add_argument("--quick", action="store_true",
                        help=f"smoke-sized run: {QUICK_TIMESTEPS} requested env steps per run "
                             "(PPO rounds up to whole rollouts: 512 with the shipped files), "
                             f"{QUICK_EPISODES} episodes per condition")
    parser.add_argument("--force", action="store_true", help="overwrite --out")
    add_progress_flags(parser)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    out = Path(args.out or Path("results") / f"compare-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
    timesteps = args.timesteps if args.timesteps is not None else (QUICK_TIMESTEPS if args.quick else None)
    n_episodes = args.n_episodes or (QUICK_EPISODES if args.quick else DEFAULT_EPISODES)
    try:
        results = compare(
            out, args.tasks, args.algos, args.noise_algos, args.seeds, timesteps, n_episodes, args.conditions,
            progress=show_progress(args.progress),
            force=args.force, log=lambda message: print(message, file=sys.stderr, flush=True),
        )
    except (ValueError, FileExistsError) as exc:
        fail("parkour-compare", str(exc))
    print(markdown_table(results), end="")


if __name__ == "__main__":
    main()
