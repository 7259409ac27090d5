"""``parkour-eval``: evaluate policies on the same seeded episodes under four conditions.

``parkour-eval planner mpc RUN_FOLDER ... --out FOLDER`` loads the policies
(:func:`agents.evaluation.episodes.load_policies`), runs :func:`agents.evaluation.episodes.evaluate`
(the conditions, the episode cost and the re-simulable records are described in
:mod:`agents.evaluation.episodes`) and
writes ``--out``: ``evaluation.json``, ``table.md`` (:func:`agents.evaluation.tables.markdown_table`, also
printed) and the figures of :mod:`agents.evaluation.figures`.

While it works, ``--out`` is locked (:func:`parkour_gym.files.folder_lock`: a second writer is
refused, naming this process's pid) and each finished (policy, task, condition) batch is kept
in ``--out/partial/``. SIGINT or SIGTERM stops it with one line (exit 130 or 143), the batches
done kept; the same command again resumes: it flies only the batches not done (the episodes
are seeded, so the results are the uninterrupted run's) and removes ``partial/`` when it has
written the results. Other settings onto that folder are refused (``--force`` starts over).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
from pathlib import Path

from agents.common.stopping import Stopped, check_stop, stop_on_signals
from agents.evaluation.episodes import (
    CONDITIONS,
    MAX_EPISODES,
    check_mismatch,
    evaluate,
    evaluation_tasks,
    load_policies,
    noise_note,
)
from agents.evaluation.figures import all_figures
from agents.evaluation.planner_policy import POLICY_NAMES
from agents.evaluation.tables import markdown_table
from agents.training.train_cli import parse_key_values
from parkour_gym.cli import ArgumentParser, fail, parameter_values, task_id
from parkour_gym.files import atomic_write, check_output, folder_lock, load_json, new_folder, read_marker
from parkour_gym.tasks import check_count


def write_results(results: dict, out: Path, figures: bool = True) -> list[Path]:
    """Write ``evaluation.json``, ``table.md`` and (optionally) the figures into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "evaluation.json", json.dumps(results, indent=1) + "\n")
    atomic_write(out / "table.md", markdown_table(results))
    written = [out / "evaluation.json", out / "table.md"]
    if figures:
        written += all_figures(results, out)
    return written


# -- command line -------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="parkour-eval",
        description=f"Evaluate policies (run folders, {', '.join(POLICY_NAMES)}) on the same "
                    "seeded episodes under the conditions nominal, start, energy, both.",
    )
    parser.add_import_option()
    parser.add_argument("policies", nargs="+",
                        help=f"run folders (optionally LABEL=FOLDER) or {', '.join(POLICY_NAMES)}")
    parser.add_argument("--tasks", nargs="+", default=None, type=task_id, metavar="TASK",
                        help="tasks for the planners (default: the run folders' tasks, else bounce climb)")
    parser.add_argument("--conditions", nargs="+", default=None, choices=list(CONDITIONS),
                        help="conditions to evaluate (default: all)")
    parser.add_argument("--n-episodes", type=int, default=20,
                        help="episodes per noisy condition, 1 to 10**6 (default 20); the nominal "
                             "condition is one episode (deterministic)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed SEED + i")
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE", help="gym.make keywords")
    add_mismatch_options(parser)
    parser.add_argument("--parameter-spread", type=parameter_values, default=None,
                        metavar="NAME=STD,...",
                        help="the uncertain parameters robust-mpc and adaptive-mpc are given, relative "
                             "std each (robust-mpc's parameter scenarios, adaptive-mpc's prior; "
                             "default the --parameter-noise; NAME=0: none)")
    parser.add_argument("--out", required=True,
                        help="new folder for evaluation.json, table.md, figures")
    parser.add_force_option()
    parser.add_argument("--allow-pickle", action="store_true",
                        help="load each run's model.zip with SB3's load, which EXECUTES code pickled "
                             "inside the file: only for runs you trust whose policy config.yaml "
                             "cannot describe")
    parser.add_argument("--no-figures", action="store_true",
                        help="write no figures (the tables and JSON only)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def add_mismatch_options(parser: argparse.ArgumentParser) -> None:
    """``--world``, ``--model``, ``--parameter-noise`` (``NAME=VALUE,...``,
    :func:`parkour_gym.cli.parameter_values`): the world flown, the model the planners are
    given, each episode's parameter draw; ``parkour-eval`` and ``parkour-compare`` share them."""
    parser.add_argument("--world", type=parameter_values, default=None, metavar="NAME=VALUE,...",
                        help="the parameter values the episodes fly (gym.make world=), e.g. m=1.3; "
                             "default the task's model")
    parser.add_argument("--model", type=parameter_values, default=None, metavar="NAME=VALUE,...",
                        help="the parameter values the planners are given (default the task's "
                             "nominal model; equal to --world: the planner that knows the world)")
    parser.add_argument("--parameter-noise", type=parameter_values, default=None,
                        metavar="NAME=STD,...",
                        help="relative std of each named parameter, drawn for every episode's "
                             "world (gym.make parameter_noise=)")


def mismatch_settings(args: argparse.Namespace) -> dict:
    """The given ones of ``--world``, ``--model``, ``--parameter-noise`` as settings (keys
    ``world``, ``model``, ``parameter_noise``; none given: an older run's settings)."""
    return {key: value for key in ("world", "model", "parameter_noise")
            if (value := getattr(args, key)) is not None}


#: The folder of ``--out`` that keeps an unfinished evaluation's batches.
PARTIAL_DIR = "partial"
#: The settings of those batches (a resumed evaluation must have the same).
PARTIAL_SETTINGS = "settings.json"


def _partial(out: Path, settings: dict) -> dict[str, list[dict]] | None:
    """The batches an interrupted evaluation of ``settings`` kept in ``out``, else ``None``."""
    folder = out / PARTIAL_DIR
    try:
        marker = read_marker(out) if out.is_dir() else None  # (a name too long: check_output says so)
        if marker is None or marker.get("kind") != "evaluation" or load_json(
                folder / PARTIAL_SETTINGS) != settings:
            return None
    except (OSError, ValueError):
        return None
    done = {}
    for path in sorted(folder.glob("batch-*.json")):
        try:
            part = load_json(path)
            done[part["key"]] = part["episodes"]
        except (OSError, ValueError, KeyError, TypeError):
            continue  # (written atomically: only a foreign file is unreadable)
    return done


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    out = Path(args.out)
    settings = {"policies": args.policies, "tasks": args.tasks, "conditions": args.conditions,
                "n_episodes": args.n_episodes, "seed": args.seed, "env_kwargs": args.env_kwargs}
    settings.update(mismatch_settings(args))
    if args.parameter_spread is not None:
        settings["parameter_spread"] = args.parameter_spread
    try:
        with stop_on_signals(), contextlib.ExitStack() as held:
            _evaluate(args, out, settings, log, held)
    except Stopped as stopped:  # (after a stop the signals stay ignored until the exit)
        kept = len(list((out / PARTIAL_DIR).glob("batch-*.json"))) if out.is_dir() else 0
        print(f"parkour-eval: {stopped}: stopped; {kept} finished (policy, task, condition) batches "
              f"kept in {out / PARTIAL_DIR}: re-run the same command to resume", file=sys.stderr)
        raise SystemExit(128 + stopped.signum) from None


def _evaluate(args, out: Path, settings: dict, log, held: contextlib.ExitStack) -> None:
    """``main``'s work (``--out`` locked into ``held``)."""
    inputs = [p for p in args.policies if Path(p).exists()]
    try:
        if args.n_episodes < 1:
            raise ValueError(f"--n-episodes must be >= 1, got {args.n_episodes}")
        if args.n_episodes > MAX_EPISODES:
            raise ValueError(f"--n-episodes must be at most {MAX_EPISODES} (10**6), got {args.n_episodes}")
        if args.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {args.seed}")
        check_mismatch(args.tasks or [], args.world, args.model, args.parameter_noise,
                       args.parameter_spread, planners=args.policies)
        done = None if args.force else _partial(out, settings)
        # before any work: refused here, not after it (never onto a run it evaluates)
        check_output(out, args.force or done is not None, inputs=inputs)
        held.enter_context(folder_lock(out, "parkour-eval"))
        if done is None:  # re-read under the lock
            done = None if args.force else _partial(out, settings)
        env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
        if env_kwargs.get("n_impacts") is not None:  # the cap is the reason, not the run's value
            try:
                check_count(env_kwargs["n_impacts"])
            except ValueError as exc:
                raise ValueError(f"--env-kwargs {exc}") from None
        policies = load_policies(args.policies, allow_pickle=args.allow_pickle)
        notes = [noise_note(task, args.conditions or list(CONDITIONS), [p.name for p in policies])
                 for task in evaluation_tasks(policies, args.tasks)]
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        fail("parkour-eval", str(exc))
    for note in notes:
        if note is not None and log is not None:
            log(note)
    if done:
        if log is not None:
            log(f"resuming {out}: {len(done)} batches kept")
    state = {"made": done is not None}

    def saved(key: str, episodes: list[dict]) -> None:
        check_stop()  # (a stop that compiled code swallowed mid-batch: the batch is not kept)
        if not state["made"]:
            new_folder(out, force=args.force, kind="evaluation", inputs=inputs)
            (out / PARTIAL_DIR).mkdir()
            atomic_write(out / PARTIAL_DIR / PARTIAL_SETTINGS, json.dumps(settings) + "\n")
            state["made"] = True
        number = len(list((out / PARTIAL_DIR).glob("batch-*.json")))
        atomic_write(out / PARTIAL_DIR / f"batch-{number:05d}.json",
                     json.dumps({"key": key, "episodes": episodes}) + "\n")

    try:
        results = evaluate(policies, args.tasks, args.conditions, args.n_episodes, args.seed,
                           env_kwargs, progress=log, done=done, saved=saved, world=args.world,
                           model=args.model, parameter_noise=args.parameter_noise,
                           parameter_spread=args.parameter_spread)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        fail("parkour-eval", str(exc))
    check_stop()
    if not state["made"]:
        new_folder(out, force=args.force, kind="evaluation", inputs=inputs)
    write_results(results, out, figures=not args.no_figures)
    shutil.rmtree(out / PARTIAL_DIR, ignore_errors=True)
    print(markdown_table(results), end="")


if __name__ == "__main__":
    main()

