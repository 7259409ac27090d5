"""``parkour-eval``: evaluate policies on the same seeded episodes under four conditions.

``parkour-eval planner mpc RUN_FOLDER ... --out FOLDER`` loads the policies
(:func:`agents.episodes.load_policies`), runs :func:`agents.episodes.evaluate` (the conditions,
the episode cost and the re-simulable records are described in :mod:`agents.episodes`) and
writes ``--out``: ``evaluation.json``, ``table.md`` (:func:`agents.tables.markdown_table`, also
printed) and the figures of :mod:`agents.figures`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agents import runs
from agents.episodes import CONDITIONS, evaluate, load_policies
from agents.figures import all_figures
from agents.planner_policy import POLICY_NAMES
from agents.tables import markdown_table
from agents.train_cli import parse_key_values
from parkour_gym.cli import ArgumentParser, fail, task_id
from parkour_gym.files import atomic_write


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
    parser.add_argument("--conditions", nargs="+", default=None, choices=list(CONDITIONS))
    parser.add_argument("--n-episodes", type=int, default=20, help="episodes per noisy condition")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed SEED + i")
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE", help="gym.make keywords")
    parser.add_argument("--out", required=True,
                        help="new folder for evaluation.json, table.md, figures")
    parser.add_argument("--force", action="store_true",
                        help="replace the contents of an existing --out")
    parser.add_argument("--allow-pickle", action="store_true",
                        help="load each run's model.zip with SB3's load, which EXECUTES code pickled "
                             "inside the file: only for runs you trust whose policy config.yaml "
                             "cannot describe")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    out = Path(args.out)
    try:
        if args.n_episodes < 1:
            raise ValueError(f"--n-episodes must be >= 1, got {args.n_episodes}")
        if args.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {args.seed}")
        # before any work: refused here, not after it (never onto a run it evaluates)
        runs.check_output(out, args.force, inputs=[p for p in args.policies if Path(p).exists()])
        policies = load_policies(args.policies, allow_pickle=args.allow_pickle)
        results = evaluate(policies, args.tasks, args.conditions, args.n_episodes, args.seed,
                           parse_key_values(args.env_kwargs, "--env-kwargs"), progress=log)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        fail("parkour-eval", str(exc))
    write_results(results, runs.new_folder(out, force=args.force, kind="evaluation"),
                  figures=not args.no_figures)
    print(markdown_table(results), end="")


if __name__ == "__main__":
    main()

