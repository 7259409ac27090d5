"""``parkour-train``: train a stable-baselines3 agent on any registered task into one run folder.

The RL Baselines3 Zoo's habits: hyperparameters come from ``agents/hyperparams/<algo>.yml``
(keyed by task, with a ``default`` entry the task's entry updates; a task without an entry
trains with ``default`` alone, :func:`load_hyperparams`), each run writes one folder
(:mod:`agents.runs`), an ``EvalCallback`` evaluates the deterministic policy during training,
and the CLI is a thin layer over :func:`train`.

>>> from agents.train import TrainConfig, train                       # doctest: +SKIP
>>> folder = train(TrainConfig(task="climb", algo="ppo", timesteps=2000, out="runs/demo"))

Special keys of a hyperparameter entry (the rest go to the SB3 constructor):

* ``n_timesteps``: default env steps; ``n_envs``: default number of training envs;
* ``reward_scale``: training rewards are multiplied by it (:class:`agents.runs.ScaleReward`);
  evaluation and the monitor logs keep the unscaled ``-J``;
* ``train_env_kwargs``: ``gym.make`` keywords of the training envs only, under the CLI's
  ``--env-kwargs`` (the shipped files raise the failure ``penalty`` there; the evaluation env
  keeps the default penalty, so evaluations report the task's true ``J``);
* ``policy``: the SB3 policy name (``MlpPolicy``);
* ``policy_kwargs``: a mapping; ``activation_fn`` by name (``tanh``, ``relu``, ``elu``);
* ``noise_type`` (``normal``) and ``noise_std``: Gaussian action noise (TD3, SAC);
* a learning rate ``lin_<value>`` decays linearly from ``<value>`` to 0 (Zoo style).
"""

from __future__ import annotations

import argparse
import copy
import functools
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents import runs

ALGOS = ("ppo", "sac", "td3")
HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"
VEC_ENVS = ("dummy", "subproc")
#: Hyperparameter keys that are not SB3 constructor arguments.
SPECIAL_KEYS = ("n_timesteps", "n_envs", "reward_scale", "train_env_kwargs", "policy", "noise_type",
                "noise_std")
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}


@dataclass
class TrainConfig:
    """Everything one training run needs (the resolved form is the run's ``config.yaml``).

    Attributes:
        task: a registered task id (:data:`agents.runs.TASK_IDS`: the ParkourBot's ``bounce``,
            ``bounce-terminal``, ``climb``, and every other system's).
        algo: ``ppo``, ``sac`` or ``td3``.
        timesteps: env steps to train (default: the hyperparameter file's ``n_timesteps``).
        seed: seed of the model, the training envs (``seed + rank``) and the eval env.
        n_envs: parallel training envs (default: the file's ``n_envs``).
        vec_env: ``dummy`` (one process) or ``subproc`` (one process per env).
        env_kwargs: ``gym.make`` keywords of the training and evaluation envs (see the task's
            environment class); the training envs' start from the file's ``train_env_kwargs``.
        eval_env_kwargs: keywords of the evaluation env (default: ``env_kwargs``).
        hyperparams: overrides of the hyperparameter file's entry.
        eval_freq: evaluate every this many env steps (0: only at the end).
        n_eval_episodes: episodes per evaluation.
        out: the run folder (default ``runs/<task>_<algo>_s<seed>_<time>``).
        force: overwrite an existing run folder.
        tensorboard: write tensorboard logs to ``<out>/tensorboard``.
        progress: show a progress bar (tqdm + rich).
        verbose: SB3 verbosity.
        warm_start: a run folder whose model (same SB3 class, same task, same policy
            architecture) training continues from, e.g. a ``bc`` / ``dagger`` imitation run for
            PPO; this run's hyperparameters replace the saved ones.
    """

    task: str = "climb"
    algo: str = "ppo"
    timesteps: int | None = None
    seed: int = 0
    n_envs: int | None = None
    vec_env: str = "dummy"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    eval_env_kwargs: dict[str, Any] | None = None
    hyperparams: dict[str, Any] = field(default_factory=dict)
    eval_freq: int = 5000
    n_eval_episodes: int = 5
    out: str | None = None
    force: bool = False
    tensorboard: bool = False
    progress: bool = False
    verbose: int = 0
    warm_start: str | None = None


def load_hyperparams(algo: str, task: str, overrides: dict | None = None) -> dict[str, Any]:
    """The ``default`` entry of ``hyperparams/<algo>.yml`` updated by the task's and ``overrides``.

    A task without an entry of its own (another system's task) trains with ``default`` alone.

    Raises:
        ValueError: for an unknown algorithm, or a task with neither an entry nor a ``default``.
    """
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    path = HYPERPARAMS_DIR / f"{algo}.yml"
    table = yaml.safe_load(path.read_text()) or {}
    if task not in table and "default" not in table:
        raise ValueError(f"{path} has no entry for task {task!r} and no 'default' entry")
    params = copy.deepcopy(table.get("default") or {})
    params.update(copy.deepcopy(table.get(task) or {}))
    params.update(overrides or {})
    return params


def _learning_rate(value):
    if isinstance(value, str) and value.startswith("lin_"):
        initial = float(value[4:])
        return lambda progress_remaining: progress_remaining * initial
    return float(value)


def sb3_kwargs(algo: str, hyperparams: dict[str, Any],
               action_shape: tuple[int, ...] = (1,)) -> dict[str, Any]:
    """The SB3 constructor keywords for a resolved hyperparameter entry.

    Args:
        algo: the algorithm.
        hyperparams: the resolved entry (:func:`load_hyperparams`).
        action_shape: the env's action shape (the shape of the action noise, TD3 and SAC).
    """
    import torch

    kwargs = {k: v for k, v in hyperparams.items() if k not in SPECIAL_KEYS}
    if "learning_rate" in kwargs:
        kwargs["learning_rate"] = _learning_rate(kwargs["learning_rate"])
    policy_kwargs = dict(kwargs.pop("policy_kwargs", None) or {})
    if "activation_fn" in policy_kwargs:
        name = policy_kwargs["activation_fn"]
        if name not in ACTIVATIONS:
            raise ValueError(f"unknown activation_fn {name!r}; choose one of {', '.join(ACTIVATIONS)}")
        policy_kwargs["activation_fn"] = getattr(torch.nn, ACTIVATIONS[name])
    if policy_kwargs:
        kwargs["policy_kwargs"] = policy_kwargs
    noise_type = hyperparams.get("noise_type")
    if noise_type is not None:
        if noise_type != "normal":
            raise ValueError(f"unknown noise_type {noise_type!r}; only 'normal' is supported")
        from stable_baselines3.common.noise import NormalActionNoise

        kwargs["action_noise"] = NormalActionNoise(np.zeros(action_shape),
                                                   float(hyperparams["noise_std"]) * np.ones(action_shape))
    return kwargs


def default_run_name(task: str, algo: str, seed: int) -> str:
    """``<task>_<algo>_s<seed>_<YYYYmmdd-HHMMSS>`` (CleanRL style)."""
    return f"{task}_{algo}_s{seed}_{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def resolve(config: TrainConfig) -> dict[str, Any]:
    """The resolved configuration written to ``config.yaml`` (validates ``config``).

    Raises:
        ValueError: naming the setting that is wrong.
    """
    runs.check_task(config.task)
    if config.vec_env not in VEC_ENVS:
        raise ValueError(f"unknown vec_env {config.vec_env!r}; choose one of {', '.join(VEC_ENVS)}")
    hyperparams = load_hyperparams(config.algo, config.task, config.hyperparams)
    timesteps = int(config.timesteps if config.timesteps is not None else hyperparams["n_timesteps"])
    n_envs = int(config.n_envs if config.n_envs is not None else hyperparams.get("n_envs", 1))
    for name, value in (("timesteps", timesteps), ("n_envs", n_envs),
                        ("n_eval_episodes", config.n_eval_episodes)):
        if value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    if config.eval_freq < 0:
        raise ValueError(f"eval_freq must be >= 0, got {config.eval_freq}")
    reward_scale = float(hyperparams.get("reward_scale", 1.0))
    if not (math.isfinite(reward_scale) and reward_scale > 0):
        raise ValueError(f"reward_scale must be a finite number > 0, got {reward_scale}")
    env_kwargs = runs.resolve_env_kwargs(
        config.task, {**(hyperparams.get("train_env_kwargs") or {}), **config.env_kwargs})
    eval_env_kwargs = runs.resolve_env_kwargs(
        config.task, config.env_kwargs if config.eval_env_kwargs is None else config.eval_env_kwargs
    )
    if config.warm_start is not None:
        if not runs.is_run_folder(config.warm_start):
            raise ValueError(f"--warm-start {config.warm_start} is not a run folder")
        source = yaml.safe_load((Path(config.warm_start) / runs.CONFIG_FILE).read_text())
        if runs.ALGO_CLASSES.get(source.get("algo")) != runs.ALGO_CLASSES[config.algo]:
            raise ValueError(f"--warm-start {config.warm_start} holds a {source.get('algo')} model; "
                             f"{config.algo} cannot continue from it")
        if source.get("task") != config.task:
            raise ValueError(f"--warm-start {config.warm_start} was trained on {source.get('task')}, "
                             f"not {config.task}")
    return {
        "task": config.task,
        "algo": config.algo,
        "seed": int(config.seed),
        "warm_start": None if config.warm_start is None else str(config.warm_start),
        "timesteps": timesteps,
        "n_envs": n_envs,
        "vec_env": config.vec_env,
        "env_id": runs.TASK_ENV_IDS[config.task],
        "env_kwargs": env_kwargs,
        "eval_env_kwargs": eval_env_kwargs,
        "reward_scale": reward_scale,
        "hyperparameters": hyperparams,
        "eval_freq": int(config.eval_freq),
        "n_eval_episodes": int(config.n_eval_episodes),
    }


def make_vec_env(resolved: dict[str, Any], monitor_dir: Path | None):
    """The training vector env: ``n_envs`` copies of :func:`agents.runs.make_env`'s chain."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    return sb3_make_vec_env(
        f"parkour_gym:{resolved['env_id']}",  # importable from a fresh subprocess
        n_envs=resolved["n_envs"],
        seed=resolved["seed"],
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        wrapper_class=functools.partial(runs.wrap_env, reward_scale=resolved["reward_scale"]),
        env_kwargs=resolved["env_kwargs"],
        vec_env_cls=SubprocVecEnv if resolved["vec_env"] == "subproc" else DummyVecEnv,
    )


def train(config: TrainConfig) -> Path:
    """Train one agent and write its run folder; returns the folder.

    Raises:
        ValueError: for a bad setting; :class:`agents.runs.RunExistsError` if the folder exists.
    """
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    resolved = resolve(config)
    out = Path(config.out or Path("runs") / default_run_name(config.task, config.algo, config.seed))
    if config.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError as exc:
            raise ValueError("--tensorboard needs the tensorboard package: pip install tensorboard") from exc
    # Build everything that can fail on a bad keyword before creating the folder.
    check_env = runs.make_env(config.task, resolved["env_kwargs"])
    kwargs = sb3_kwargs(config.algo, resolved["hyperparameters"], check_env.action_space.shape)
    check_env.close()
    runs.make_env(config.task, resolved["eval_env_kwargs"]).close()
    folder = runs.new_run_folder(out, force=config.force)

    train_env = make_vec_env(resolved, folder / runs.MONITOR_DIR)
    # No Monitor on the eval env: SB3's Monitor rounds episode returns to 6 decimals, and
    # evaluate_policy would report those (a bounce optimum is ~1e-11).
    eval_env = DummyVecEnv([functools.partial(
        runs.make_env, config.task, resolved["eval_env_kwargs"], resolved["seed"] + 10_000)])
    cls = getattr(stable_baselines3, runs.ALGO_CLASSES[config.algo])
    common = dict(seed=config.seed, verbose=config.verbose, device="cpu",
                  tensorboard_log=str(folder / runs.TENSORBOARD_DIR) if config.tensorboard else None)
    try:
        if config.warm_start is None:
            model = cls(resolved["hyperparameters"].get("policy", "MlpPolicy"), train_env, **common,
                        **kwargs)
        else:  # the saved network, this run's hyperparameters (SB3's load(**kwargs) semantics)
            kwargs.pop("policy_kwargs", None)
            model = cls.load(Path(config.warm_start) / runs.MODEL_FILE, env=train_env, **common,
                             **kwargs)
            model.set_random_seed(config.seed)
    except (TypeError, ValueError) as exc:  # a bad hyperparameter: leave no half-made run
        train_env.close()
        eval_env.close()
        shutil.rmtree(folder)
        raise ValueError(f"bad hyperparameters for {config.algo}: {exc}") from exc
    eval_freq = resolved["eval_freq"]
    callback = EvalCallback(
        eval_env, n_eval_episodes=resolved["n_eval_episodes"], log_path=str(folder),
        eval_freq=max(eval_freq // resolved["n_envs"], 1) if eval_freq else 10**12,
        deterministic=True, verbose=0, warn=False,
    )
    start = time.perf_counter()
    model.learn(resolved["timesteps"], callback=callback, progress_bar=config.progress,
                tb_log_name=f"{config.algo}")
    wall_time = time.perf_counter() - start

    n_eval = resolved["n_eval_episodes"]
    history = runs.load_evaluations(folder) or {
        "timesteps": np.zeros(0, int), "results": np.zeros((0, n_eval)),
        "ep_lengths": np.zeros((0, n_eval), int),
    }
    # Evaluate the model as saved. The callback's last evaluation may predate the last
    # gradient steps (off-policy algorithms train after the callback of their last env step):
    # an evaluation at the final step count is replaced, any other kept.
    returns, lengths = evaluate_policy(model, eval_env, n_eval, deterministic=True,
                                       return_episode_rewards=True, warn=False)
    keep = len(history["timesteps"]) - (len(history["timesteps"]) > 0
                                        and history["timesteps"][-1] == model.num_timesteps)
    history = {
        "timesteps": np.append(history["timesteps"][:keep], model.num_timesteps),
        "results": np.vstack([history["results"][:keep], [returns]]),
        "ep_lengths": np.vstack([history["ep_lengths"][:keep], [lengths]]),
    }
    summary = {
        "task": config.task,
        "algo": config.algo,
        "seed": int(config.seed),
        "env_steps": int(model.num_timesteps),
        "wall_time": wall_time,
        "final_eval_cost": float(-np.mean(history["results"][-1])),
        "n_envs": resolved["n_envs"],
        "sb3_version": stable_baselines3.__version__,
    }
    runs.save_run(folder, model, resolved, summary, evaluations=history)
    train_env.close()
    eval_env.close()
    return folder


# -- command line ----------------------------------------------------------------------------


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
        out[key] = yaml.safe_load(value)
    return out


def add_progress_flags(parser: argparse.ArgumentParser) -> None:
    """``--progress`` / ``--no-progress``; :func:`show_progress` resolves the default."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--progress", dest="progress", action="store_true", default=None,
                       help="progress bars while training (default: when stdout is a terminal)")
    group.add_argument("--no-progress", dest="progress", action="store_false")


def show_progress(flag: bool | None) -> bool:
    """The ``--progress`` flag, or whether stdout is a terminal when it was not given."""
    return sys.stdout.isatty() if flag is None else flag


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="parkour-train",
        description="Train a stable-baselines3 agent on a registered task into one run folder "
                    "(model.zip, config.yaml, evaluations.npz, monitor/, summary.json).",
    )
    parser.add_argument("--task", default="climb",
                        help=f"one of {', '.join(runs.TASK_IDS)} (default climb)")
    parser.add_argument("--algo", default="ppo", help=f"one of {', '.join(ALGOS)} (default ppo)")
    parser.add_argument("--timesteps", type=int, default=None,
                        help="env steps (default: n_timesteps of the hyperparameter file)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=None, help="training envs (default: the file's)")
    parser.add_argument("--vec-env", default="dummy", choices=VEC_ENVS)
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE",
                        help="gym.make keywords, e.g. start_noise=0.05 penalty=1")
    parser.add_argument("--eval-env-kwargs", nargs="*", metavar="KEY=VALUE",
                        help="keywords of the evaluation env (default: --env-kwargs)")
    parser.add_argument("--hyperparams", "-params", nargs="*", metavar="KEY=VALUE",
                        help="override hyperparameters, e.g. learning_rate=1e-3 n_steps=64")
    parser.add_argument("--eval-freq", type=int, default=5000, help="env steps between evaluations")
    parser.add_argument("--n-eval-episodes", type=int, default=5)
    parser.add_argument("--out", default=None, help="run folder (default runs/<task>_<algo>_s<seed>_<time>)")
    parser.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    parser.add_argument("--tensorboard", action="store_true", help="log to <out>/tensorboard")
    parser.add_argument("--warm-start", default=None, metavar="RUN_FOLDER",
                        help="continue from this run's model (e.g. a bc/dagger imitation run for ppo)")
    add_progress_flags(parser)
    parser.add_argument("--verbose", type=int, default=0)
    return parser


def fail(prog: str, message: str) -> None:
    """Print ``prog: error: message`` on stderr and exit with status 2."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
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
            verbose=args.verbose, warm_start=args.warm_start,
        )
        folder = train(config)
    except (ValueError, FileExistsError) as exc:
        fail("parkour-train", str(exc))
    summary = json.loads((folder / runs.SUMMARY_FILE).read_text())
    print(f"{folder}: {summary['task']} {summary['algo']} seed {summary['seed']}: "
          f"{summary['env_steps']} env steps in {summary['wall_time']:.1f} s, "
          f"final evaluation cost {summary['final_eval_cost']:.4g}")


if __name__ == "__main__":
    main()
