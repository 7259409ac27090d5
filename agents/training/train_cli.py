"""``parkour-train``'s command line: a thin layer over :func:`agents.training.train.train` (``python -m
agents.training.train_cli`` runs it; the options: ``parkour-train --help``, docs/agents.md), and the
helpers the other agents' commands share (:func:`parse_key_values`, the progress flags).

Exit status: 0 for a finished run, 2 for an error (one line; a run folder another process
writes is one, naming its pid; a diverging run is one too, saved with status ``diverged``),
130 after SIGINT and 143 after SIGTERM (128 + the signal: the run saved, ``--resume``
continues it).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from typing import Any

import yaml

from agents.common import run_folder
from agents.common.stopping import Stopped
from agents.training.hyperparameters import ALGOS
from agents.training.jax_ppo import is_seeds_folder
from agents.training.train import VEC_ENVS, TrainConfig, TrainingInterrupted, default_run_name, train
from parkour_gym.cli import ArgumentParser, fail, task_id, tasks_help
from parkour_gym.files import DiskFullError


def parse_key_values(items: list[str] | None, what: str) -> dict[str, Any]:
    """``["a=1", "b=[1, 2]"]`` -> ``{"a": 1, "b": [1, 2]}`` (values parsed as YAML).

    Raises:
        ValueError: for an item without ``=``.
    """
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{what} must look like key=value, got {item!r}")
        try:
            out[key] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            reason = str(getattr(exc, "problem", None) or exc).splitlines()[0]
            raise ValueError(f"{what} {key}: cannot read the value {value!r} ({reason})") from None
    return out


def add_progress_flags(parser: argparse.ArgumentParser) -> None:
    """``--progress`` / ``--no-progress``; :func:`show_progress` resolves the default."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--progress", dest="progress", action="store_true", default=None,
                       help="progress bars while training (default: when stdout is a terminal)")
    group.add_argument("--no-progress", dest="progress", action="store_false",
                       help="no progress bar (the log still gets the progress lines)")


def show_progress(flag: bool | None) -> bool:
    """The ``--progress`` flag, or whether stdout is a terminal when it was not given."""
    return sys.stdout.isatty() if flag is None else flag


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="parkour-train",
        description="Train a stable-baselines3 agent on a registered task into one run folder "
                    "(model.zip, config.yaml, evaluations.npz, monitor/, summary.json).",
    )
    parser.add_import_option()
    parser.add_argument("--task", default="climb", type=task_id, metavar="TASK",
                        help=f"{tasks_help()}; default climb")
    parser.add_argument("--algo", default="ppo", help=f"one of {', '.join(ALGOS)} (default ppo)")
    parser.add_argument("--env-version", type=int, default=None, metavar="N",
                        help="train on version N of the task's environment id (2: "
                             "ParkourBot-Climb-v2, actions across the feasible set; its defaults "
                             "join the env keywords, its entry of the file is read); default: -v0 "
                             "in the agents' action mode")
    parser.add_argument("--timesteps", type=int, default=None,
                        help="env steps (default: n_timesteps of the hyperparameter file)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the agent, its envs and its evaluations")
    parser.add_argument("--seeds", nargs="+", default=None, metavar="SEEDS",
                        help="train one agent per seed (a range 0-31, or a list 0 1 2) into "
                             "OUT/seed-<s>; with --backend jax all at once (vmapped)")
    parser.add_argument("--backend", default="sb3", choices=("sb3", "jax"),
                        help="sb3 (stable-baselines3, default) or jax (PPO with the environment "
                             "under one jit, seeds vmapped: agents/training/jax_ppo.py; the jax extra)")
    parser.add_argument("--n-envs", type=int, default=None, help="training envs (default: the file's)")
    parser.add_argument("--vec-env", default="dummy", choices=VEC_ENVS,
                        help="how the training envs run: in this process (dummy) or one process "
                             "each (subproc)")
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE",
                        help="gym.make keywords, e.g. start_noise=0.05 penalty=1")
    parser.add_argument("--eval-env-kwargs", nargs="*", metavar="KEY=VALUE",
                        help="keywords of the evaluation env (default: --env-kwargs)")
    parser.add_argument("--hyperparams", "-params", nargs="*", metavar="KEY=VALUE",
                        help="override hyperparameters, e.g. learning_rate=1e-3 n_steps=64")
    parser.add_argument("--eval-freq", type=int, default=5000, help="env steps between evaluations")
    parser.add_argument("--n-eval-episodes", type=int, default=5, help="episodes per periodic evaluation")
    parser.add_argument("--out", default=None, help="run folder (default runs/<task>_<algo>_s<seed>_<time>)")
    parser.add_force_option("the --out run folder")
    parser.add_argument("--tensorboard", action="store_true", help="log to <out>/tensorboard")
    parser.add_argument("--warm-start", default=None, metavar="RUN_FOLDER",
                        help="continue from this run's model (e.g. a bc/dagger imitation run for ppo)")
    parser.add_argument("--conf-file", default=None, metavar="PATH",
                        help="an RL Zoo-format hyperparameter file instead of agents/hyperparams/<algo>.yml")
    parser.add_argument("--resume", default=None, metavar="RUN_FOLDER",
                        help="continue an interrupted (or checkpointed) run in place to --timesteps; "
                             "every other setting comes from its config.yaml")
    parser.add_argument("--checkpoint-every", type=int, default=5, metavar="N",
                        help="save a resumable checkpoint every N evaluations (0: never; default 5)")
    parser.add_argument("--allow-pickle", action="store_true",
                        help="load --warm-start's model.zip with SB3's load, which EXECUTES code "
                             "pickled inside the file: only for a run you trust")
    add_progress_flags(parser)
    parser.add_argument("--verbose", type=int, default=0, help="SB3's verbosity (0, 1 or 2)")
    return parser


#: The options ``--resume`` takes beside the run folder (the rest come from its config.yaml).
RESUME_OPTIONS = ("resume", "timesteps", "progress", "verbose", "imports")


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.resume is not None:
        given = [f"--{k.replace('_', '-')}" for k, v in vars(args).items()
                 if k not in RESUME_OPTIONS and v != parser.get_default(k)]
        if given:
            fail("parkour-train", f"--resume takes its settings from the run's config.yaml; drop "
                                  f"{', '.join(given)} (only --timesteps, --progress, --verbose, "
                                  "--import go with it)")
    try:
        config = TrainConfig(
            task=args.task, algo=args.algo, timesteps=args.timesteps, seed=args.seed,
            n_envs=args.n_envs, vec_env=args.vec_env,
            env_kwargs=parse_key_values(args.env_kwargs, "--env-kwargs"),
            eval_env_kwargs=(None if args.eval_env_kwargs is None
                             else parse_key_values(args.eval_env_kwargs, "--eval-env-kwargs")),
            hyperparams=parse_key_values(args.hyperparams, "--hyperparams"),
            eval_freq=args.eval_freq, n_eval_episodes=args.n_eval_episodes, out=args.out,
            force=args.force, tensorboard=args.tensorboard,
            progress=show_progress(args.progress),
            verbose=args.verbose, warm_start=args.warm_start, conf_file=args.conf_file,
            checkpoint_every=args.checkpoint_every, resume=args.resume,
            allow_pickle=args.allow_pickle, env_version=args.env_version,
        )
        if args.seeds is not None or args.backend == "jax" or (
                config.resume is not None and is_seeds_folder(config.resume)):
            folders = _train_seeds(config, args)
            for folder in folders:
                _report(folder)
            return
        folder = train(config)
    except TrainingInterrupted as exc:
        for sig in (signal.SIGINT, signal.SIGTERM):  # the run is saved: nothing to interrupt
            signal.signal(sig, signal.SIG_IGN)
        print(f"parkour-train: {exc}", file=sys.stderr)
        raise SystemExit(128 + signal.Signals[exc.signal_name].value) from None
    except (KeyboardInterrupt, Stopped) as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"parkour-train: {signal.Signals(signum).name} before training started; nothing was "
              "trained", file=sys.stderr)
        raise SystemExit(128 + signum) from None
    except (ValueError, FileExistsError, DiskFullError) as exc:
        fail("parkour-train", str(exc))
    _report(folder)


def _train_seeds(config: TrainConfig, args) -> list:
    """``--seeds`` (and ``--backend jax``): one run folder per seed under ``--out``."""
    import dataclasses
    from pathlib import Path

    from agents.training.jax_ppo import parse_seeds, train_seeds
    from parkour_gym.files import check_output, folder_lock, new_folder

    if config.resume is not None:  # a --seeds folder: its JAX seeds go on together
        return train_seeds(config, None)
    if args.seeds is not None and args.seed != 0:
        raise ValueError("give --seed or --seeds, not both")
    seeds = parse_seeds(args.seeds if args.seeds is not None else [str(args.seed)])
    if args.backend == "jax":
        return train_seeds(config, seeds)
    out = Path(config.out) if config.out is not None else Path("runs") / default_run_name(
        config.task, config.algo, seeds[0])
    check_output(out, config.force)
    with folder_lock(out, "parkour-train"):
        new_folder(out, config.force, kind="seeds")
        return [train(dataclasses.replace(config, seed=seed, out=str(out / f"seed-{seed}")))
                for seed in seeds]


def _report(folder) -> None:
    summary = json.loads((folder / run_folder.SUMMARY_FILE).read_text())
    resumed = f" (resumed {len(summary['resumed'])}x)" if summary.get("resumed") else ""
    print(f"{folder}: {summary['task']} {summary['algo']} seed {summary['seed']}: "
          f"{summary['env_steps']} env steps in {summary['wall_time']:.1f} s{resumed}, "
          f"final evaluation cost {summary['final_eval_cost']:.4g}")


if __name__ == "__main__":
    main()
