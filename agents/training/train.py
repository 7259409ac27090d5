"""``parkour-train``: train a stable-baselines3 agent on any registered task into one run folder.

The RL Baselines3 Zoo's habits: hyperparameters come from ``agents/hyperparams/<algo>.yml``,
which are RL Zoo files (``python -m rl_zoo3.train --conf-file agents/hyperparams/ppo.yml``
reads them as they are), each run writes one folder (:mod:`agents.common.run_folder`), an ``EvalCallback``
evaluates the deterministic policy during training, and the CLI (:mod:`agents.training.train_cli`) is a
thin layer over :func:`train`. The hyperparameter files' format and their translation into SB3's
arguments: :mod:`agents.training.hyperparameters` (its names are importable from here too).

>>> import tempfile
>>> from pathlib import Path
>>> from agents.training.train import TrainConfig, train
>>> out = Path(tempfile.mkdtemp()) / "demo"
>>> folder = train(TrainConfig(task="climb", algo="ppo", timesteps=512, out=str(out)))
>>> sorted(p.name for p in folder.iterdir() if p.suffix in (".zip", ".yaml", ".json"))
['.parkour-gym.json', 'config.yaml', 'model.zip', 'summary.json']
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from agents.common import envs, models, run_folder

# The hyperparameter files (agents.training.hyperparameters), importable from here as before.
from agents.training.hyperparameters import (  # noqa: F401
    ACTIVATIONS,
    AGENT_ACTIONS,
    ALGOS,
    HYPERPARAMS_DIR,
    NOISE_TYPES,
    RANGES,
    SCALE_REWARD,
    SCHEDULE_KEYS,
    UNSUPPORTED_KEYS,
    ZOO_KEYS,
    check_sb3_kwargs,
    entry_key,
    hyperparams_path,
    load_hyperparams,
    parse_policy_kwargs,
    reward_scale,
    sb3_kwargs,
    zoo_settings,
)
from parkour_gym.cli import PROGRESS_LOG, progress_line
from parkour_gym.files import DiskFullError, atomic_path, check_output, folder_lock, is_disk_full
from parkour_gym.threads import set_torch_threads

VEC_ENVS = ("dummy", "subproc")


@dataclass
class TrainConfig:
    """Everything one training run needs (the resolved form is the run's ``config.yaml``).

    Attributes:
        task: a registered task id (:data:`agents.common.envs.TASK_IDS`: the ParkourBot's ``bounce``,
            ``bounce-terminal``, ``climb``, and every other system's).
        algo: ``ppo``, ``sac`` or ``td3``.
        timesteps: env steps to train (default: the hyperparameter file's ``n_timesteps``).
        seed: seed of the model, the training envs (``seed + rank``) and the eval env.
        n_envs: parallel training envs (default: the file's ``n_envs``).
        vec_env: ``dummy`` (one process) or ``subproc`` (one process per env).
        env_kwargs: ``gym.make`` keywords of the training and evaluation envs (see the task's
            environment class); the training envs' start from the file's ``env_kwargs``.
        eval_env_kwargs: keywords of the evaluation env (default: ``env_kwargs``).
        hyperparams: overrides of the hyperparameter file's entry (RL Zoo keys, and the
            shorthand ``reward_scale``).
        eval_freq: evaluate every this many env steps (0: only at the end).
        n_eval_episodes: episodes per evaluation.
        out: the run folder (default ``runs/<task>_<algo>_s<seed>_<time>``).
        force: overwrite an existing run folder.
        tensorboard: write tensorboard logs to ``<out>/tensorboard``.
        progress: show a progress bar (tqdm + rich).
        verbose: SB3 verbosity.
        warm_start: a run folder whose model (same SB3 class, same task, same policy
            architecture) training continues from, e.g. a ``bc`` / ``dagger`` imitation run for
            PPO; this run's hyperparameters replace the saved ones. Its network is rebuilt from
            its ``config.yaml`` and its weights read without unpickling
            (:func:`agents.common.models.load_run`).
        conf_file: an RL Zoo-format hyperparameter file to read instead of
            ``agents/hyperparams/<algo>.yml`` (RL Zoo's ``--conf-file``).
        checkpoint_every: save a checkpoint (model, replay buffer, summary with status
            ``"checkpoint"``) every this many evaluations (0: never), so that a killed run
            resumes from its last checkpoint.
        resume: continue this run folder (interrupted, a checkpoint, or complete with fewer env
            steps than ``timesteps``) in place, from its saved model, optimizer states and replay
            buffer, to ``timesteps`` env steps in all; every other setting comes from its
            ``config.yaml``.
        allow_pickle: load ``warm_start``'s ``model.zip`` with SB3's ``load``, which unpickles,
            and so runs, code inside the file (for a policy with a custom class only).
        env_version: train on this version of the task's environment id (``2``:
            ``ParkourBot-Climb-v2``): its default keywords join the training and evaluation
            envs' (below the file's and ``env_kwargs``), and the hyperparameter entry is that
            id's. ``None`` (default): the first version (``-v0``) in the agents' action mode.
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
    conf_file: str | None = None
    checkpoint_every: int = 5
    resume: str | None = None
    allow_pickle: bool = False
    env_version: int | None = None



# -- one run ---------------------------------------------------------------------------------


def default_run_name(task: str, algo: str, seed: int) -> str:
    """``<task>_<algo>_s<seed>_<YYYYmmdd-HHMMSS>`` (CleanRL style)."""
    return f"{task}_{algo}_s{seed}_{datetime.now().strftime('%Y%m%d-%H%M%S')}"


#: Seeds: the training envs get ``seed + rank``, the evaluation env ``seed + 10000``.
MAX_SEED = 2**31 - 1 - 10_000 - 1024


def _integer(name: str, value, low: int, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]``, else ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        upper = "" if high is None else f" and <= {high}"
        raise ValueError(f"{name} must be >= {low}{upper}, got {value}")
    return int(value)


def resolve(config: TrainConfig) -> dict[str, Any]:
    """The resolved configuration written to ``config.yaml`` (validates ``config``, before any
    work: the task, every count and seed, the hyperparameters against the algorithm's
    constructor, the env keywords by building the envs, the warm-start folder).

    Raises:
        ValueError: naming the setting that is wrong.
    """
    envs.check_task(config.task)
    if config.vec_env not in VEC_ENVS:
        raise ValueError(f"unknown vec_env {config.vec_env!r}; choose one of {', '.join(VEC_ENVS)}")
    seed = _integer("seed", config.seed, 0, MAX_SEED)
    env_id, version = envs.version_env(config.task, config.env_version)
    hyperparams = load_hyperparams(config.algo, env_id, config.hyperparams, config.conf_file)
    settings = zoo_settings(hyperparams)
    policy = hyperparams.get("policy", "MlpPolicy")
    if not isinstance(policy, str) or "." in policy:
        raise ValueError(f"policy: parkour-train takes an SB3 policy name such as MlpPolicy, got {policy!r}")
    timesteps = _integer("timesteps", config.timesteps if config.timesteps is not None
                         else hyperparams.get("n_timesteps"), 1)
    n_envs = _integer("n_envs", config.n_envs if config.n_envs is not None
                      else hyperparams.get("n_envs", 1), 1, run_folder.MAX_N_ENVS)
    _integer("n_eval_episodes", config.n_eval_episodes, 1)
    _integer("eval_freq", config.eval_freq, 0)
    _integer("checkpoint_every", config.checkpoint_every, 0)
    for what, kwargs in (("--env-kwargs", config.env_kwargs), ("--eval-env-kwargs", config.eval_env_kwargs)):
        if kwargs is not None and not isinstance(kwargs, dict):
            raise ValueError(f"{what} must be a mapping, got {kwargs!r}")
    # The file's AgentActions mode in place of the convention's; --env-kwargs above both.
    mode = {} if settings["action_mode"] is None else {"action_mode": settings["action_mode"]}
    env_kwargs = envs.resolve_env_kwargs(config.task, {**version, **mode, **settings["env_kwargs"],
                                                       **config.env_kwargs})
    # The evaluations report the true J: a version's reward scale (-v2) is 1 there.
    unscaled = {"reward_scale": 1.0} if "reward_scale" in version else {}
    eval_env_kwargs = envs.resolve_env_kwargs(
        config.task, {**version, **unscaled, **mode, **(config.env_kwargs if config.eval_env_kwargs
                                                        is None else config.eval_env_kwargs)})
    if config.warm_start is not None:
        source = run_folder.read_config(config.warm_start)
        if run_folder.ALGO_CLASSES[source["algo"]] != run_folder.ALGO_CLASSES[config.algo]:
            raise ValueError(f"--warm-start {config.warm_start} holds a {source['algo']} model; "
                             f"{config.algo} cannot continue from it")
        if source["task"] != config.task:
            raise ValueError(f"--warm-start {config.warm_start} was trained on {source['task']}, "
                             f"not {config.task}")
        if not config.allow_pickle:
            models.read_parameters(config.warm_start)
    path = hyperparams_path(config.algo, config.conf_file)
    return {
        "task": config.task,
        "algo": config.algo,
        "seed": seed,
        "warm_start": None if config.warm_start is None else str(config.warm_start),
        "timesteps": timesteps,
        "n_envs": n_envs,
        "vec_env": config.vec_env,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "eval_env_kwargs": eval_env_kwargs,
        "reward_scale": settings["reward_scale"],
        "hyperparams_file": _shown_path(path),
        "hyperparams_entry": entry_key(config.algo, env_id, config.conf_file),
        "hyperparameters": hyperparams,
        "eval_freq": int(config.eval_freq),
        "n_eval_episodes": int(config.n_eval_episodes),
        "checkpoint_every": int(config.checkpoint_every),
    }


def _shown_path(path: Path) -> str:
    """``path`` relative to the project (``agents/hyperparams/ppo.yml``), else absolute."""
    try:
        return str(path.resolve().relative_to(Path(__file__).resolve().parents[2]))
    except ValueError:
        return str(path.resolve())


def make_vec_env(resolved: dict[str, Any], monitor_dir: Path | None, append: bool = False):
    """The training vector env: ``n_envs`` copies of :func:`agents.common.envs.make_env`'s chain (the
    monitor logs appended to with ``append``, as a resumed run does)."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    return sb3_make_vec_env(
        # a module-level function, picklable into a fresh subprocess
        functools.partial(envs.make_raw_env, resolved["env_id"]),
        n_envs=resolved["n_envs"],
        seed=resolved["seed"],
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        wrapper_class=functools.partial(envs.wrap_env, reward_scale=resolved["reward_scale"]),
        env_kwargs=resolved["env_kwargs"],
        monitor_kwargs={"override_existing": not append},
        vec_env_cls=SubprocVecEnv if resolved["vec_env"] == "subproc" else DummyVecEnv,
    )


class TrainingDiverged(ValueError):
    """Training made the model's parameters non-finite (e.g. ``learning_rate=1e5``); the run was
    saved as it stood (status ``"diverged"``, which ``--resume`` refuses) in ``folder``.

    Attributes:
        folder: the run folder.
        env_steps: env steps done.
    """

    def __init__(self, folder: Path, env_steps: int):
        super().__init__(f"training diverged at {env_steps} env steps (non-finite parameters or "
                         f"losses): saved the run as it stood in {folder} (status diverged); lower "
                         "the learning rate and train again")
        self.folder, self.env_steps = folder, env_steps


def _finite(model) -> bool:
    """Whether every parameter (and the last logged losses) of ``model`` is finite."""
    import torch

    with torch.no_grad():
        if not all(bool(torch.isfinite(p).all()) for p in model.policy.parameters()):
            return False
    values = getattr(getattr(model, "logger", None), "name_to_value", {}) or {}
    return all(np.isfinite(v) for k, v in values.items()
               if "loss" in k and isinstance(v, (int, float, np.floating)))


def _logger(config: TrainConfig, folder: Path, algo: str):
    """The model's SB3 logger: SB3's own where ``--tensorboard`` logs (into the run folder), else
    one that writes no file (SB3's default makes an empty ``$TMPDIR/SB3-<time>`` folder)."""
    from stable_baselines3.common.logger import HumanOutputFormat, Logger
    from stable_baselines3.common.utils import configure_logger

    if config.tensorboard:
        return configure_logger(config.verbose, str(folder / run_folder.TENSORBOARD_DIR), algo,
                                reset_num_timesteps=config.resume is None)
    return Logger(None, [HumanOutputFormat(sys.stdout)] if config.verbose >= 1 else [])


class TrainingInterrupted(Exception):
    """Training stopped by SIGINT or SIGTERM; the run was saved (status ``"interrupted"``) in
    ``folder`` and ``parkour-train --resume folder`` continues it.

    Attributes:
        folder: the run folder.
        signal_name: ``"SIGINT"`` or ``"SIGTERM"``.
        env_steps: env steps done.
    """

    def __init__(self, folder: Path, signal_name: str, env_steps: int,
                 saved: str = "the model, its config and the evaluations so far"):
        super().__init__(f"{signal_name}: training stopped at {env_steps} env steps; saved {saved} "
                         f"in {folder}; continue with parkour-train --resume {folder}")
        self.folder, self.signal_name, self.env_steps = folder, signal_name, env_steps


class _StopEvaluation(BaseException):  # (not an Exception: nothing on the way may swallow it)
    """A signal during the final evaluation (raised by the handler; the run is saved interrupted)."""


@contextlib.contextmanager
def _signals_stop_training():
    """While the block runs, SIGINT and SIGTERM set ``state["signal"]`` instead of killing:
    training stops at its next env step and saves.

    The handler never interrupts a save: a second (third, ...) signal only says, on stderr,
    that the run is being saved (SIGKILL stops without saving). During the final evaluation
    (``state["phase"] == "evaluate"``) it raises :class:`_StopEvaluation`, so that the run is
    saved as interrupted at once rather than after the evaluation."""
    state: dict[str, str | None] = {"signal": None, "phase": "train"}

    def handler(signum, frame):
        name = signal.Signals(signum).name
        if state["signal"] is None:
            state["signal"] = name
        elif state["phase"] != "evaluate":
            # os.write, not print: a print inside a print raises RuntimeError (reentrant call)
            os.write(2, f"parkour-train: {name} again: already stopping, the run is being saved "
                        "(SIGKILL stops without saving)\n".encode())
        if state["phase"] == "evaluate":
            state["phase"] = "stopping"
            raise _StopEvaluation

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    try:
        yield state
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _history(callback) -> dict[str, np.ndarray]:
    """The evaluation history an ``EvalCallback`` holds, in ``evaluations.npz``'s keys."""
    n = callback.n_eval_episodes
    return {
        "timesteps": np.asarray(callback.evaluations_timesteps, dtype=np.int64).reshape(-1),
        "results": np.asarray(callback.evaluations_results, dtype=float).reshape(-1, n),
        "ep_lengths": np.asarray(callback.evaluations_length, dtype=np.int64).reshape(-1, n),
    }


def _write_history(folder: Path, history: dict[str, np.ndarray]) -> None:
    with atomic_path(folder / run_folder.EVALUATIONS_FILE) as tmp:
        np.savez(tmp, **history)


def _training_callbacks(folder: Path, resolved: dict, state: dict, save, echo: bool):
    """The callbacks of one run: after each evaluation a line in ``progress.log`` (and stderr
    when there is no progress bar), the history written atomically, and a checkpoint every
    ``checkpoint_every`` evaluations; on every env step, stop if a signal came."""
    from stable_baselines3.common.callbacks import BaseCallback

    total, every = resolved["timesteps"], resolved["checkpoint_every"]

    class AfterEvaluation(BaseCallback):
        def _on_step(self) -> bool:
            cost = -float(self.parent.last_mean_reward)
            line = (f"{folder.name}: {min(self.num_timesteps, total)}/{total} env steps, "
                    f"evaluation J = {cost:.4g}")
            progress_line(line, folder / PROGRESS_LOG, echo)
            _write_history(folder, _history(self.parent))
            if every and len(self.parent.evaluations_timesteps) % every == 0:
                save("checkpoint")
            return True

    class StopOnSignal(BaseCallback):
        def _on_step(self) -> bool:
            return state["signal"] is None

    return AfterEvaluation(), StopOnSignal()


def _progress_bar(total: int):
    """SB3's rich progress bar, held at the requested total: on-policy algorithms collect whole
    rollouts and so step past it (200192 of 200000), which the bar would show as overrun."""
    from stable_baselines3.common.callbacks import ProgressBarCallback

    class ProgressBar(ProgressBarCallback):
        def _on_training_start(self) -> None:
            super()._on_training_start()
            self.pbar.total = total

        def _on_step(self) -> bool:
            self.pbar.n = min(self.num_timesteps, total)
            self.pbar.refresh()
            return True

    return ProgressBar()


def _resume_settings(config: TrainConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(resolved, summary)`` of the run ``config.resume`` continues, with the requested
    ``timesteps``.

    Raises:
        ValueError: for a folder that is not a resumable run, or ``timesteps`` not above its
            env steps.
    """
    folder = Path(config.resume)
    status = run_folder.run_status(folder)
    if status in (None, "incomplete"):
        raise run_folder.RunFolderError(f"--resume {folder}: not a saved run of parkour-train "
                                  "(no model, config and summary yet)")
    if status == "diverged":
        raise run_folder.RunFolderError(f"--resume {folder}: the run diverged (non-finite parameters); "
                                  "there is nothing to continue: train it again")
    resolved, summary = run_folder.read_config(folder), run_folder.read_summary(folder)
    if resolved.get("backend") == "jax":
        raise run_folder.RunFolderError(
            f"--resume {folder}: it was trained by the JAX backend (config.yaml: backend jax) "
            f"together with the other seeds of {folder.parent}; continue them with parkour-train "
            f"--resume {folder.parent}")
    missing = [k for k in ("timesteps", "n_envs", "env_id", "env_kwargs", "eval_env_kwargs",
                           "hyperparameters", "seed", "n_eval_episodes", "eval_freq") if k not in resolved]
    if missing or resolved["algo"] not in ALGOS:
        raise run_folder.RunFolderError(f"--resume {folder}: its config.yaml is not a parkour-train run's "
                                  f"(missing {', '.join(missing) or 'a trained algo'})")
    timesteps = (resolved["timesteps"] if config.timesteps is None
                 else _integer("timesteps", config.timesteps, 1))
    done = int(summary.get("env_steps", 0))
    # A run stopped in its final evaluation (or killed after its last env step) has its env
    # steps: resumed with its own timesteps, it does only the final evaluation.
    finishing = status != "complete" and config.timesteps in (None, resolved["timesteps"])
    if timesteps <= done and not finishing:
        raise ValueError(f"--resume {folder}: it has {done} env steps already ({status}); ask for more "
                         f"with --timesteps")
    return {**resolved, "timesteps": timesteps, "checkpoint_every": resolved.get("checkpoint_every", 5),
            "vec_env": resolved.get("vec_env", "dummy")}, summary


def train(config: TrainConfig) -> Path:
    """Train one agent and write its run folder; returns the folder.

    SIGINT or SIGTERM stops training at the next env step: the model, its config, the
    evaluations and the summary (status ``"interrupted"``) are saved, then
    :class:`TrainingInterrupted` is raised. ``config.resume`` continues such a run in place.

    Signals (the hostile cases of issue 18):

    - a second signal never interrupts the save (it is noted on stderr): two Ctrl-C 50 ms apart
      save the run as one does;
    - a signal during a checkpoint lets the checkpoint finish, then stops as above;
    - a signal during the final evaluation stops it: the trained model is saved with status
      ``"interrupted"`` and ``--resume`` with the same timesteps does only the final evaluation;
    - a signal during the final save lets it finish: the run is complete;
    - after a SIGKILL, ``--resume`` continues from the last checkpoint, and the evaluations
      recorded after it (which the resumed run does again) are dropped, so no evaluation
      timestep appears twice.

    The run folder is locked while training (:func:`parkour_gym.files.folder_lock`, a new run
    and ``--resume`` alike): a second writer of it is refused, naming this process's pid.

    Raises:
        ValueError: for a bad setting; :class:`parkour_gym.files.RunExistsError` if the folder exists;
            :class:`parkour_gym.files.FolderLockedError` if another process writes it;
            :class:`TrainingInterrupted` after a signal; :class:`TrainingDiverged` (a
            ``ValueError``) when training made the parameters non-finite: the run is saved
            with status ``"diverged"``, which ``--resume`` refuses.
    """
    with contextlib.ExitStack() as held:
        return _train(config, held)


def _train(config: TrainConfig, held: contextlib.ExitStack) -> Path:
    """:func:`train`'s work; the folder's lock is entered into ``held``."""
    import stable_baselines3
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    set_torch_threads()
    if config.resume is not None:
        if Path(config.resume).is_dir():  # (else _resume_settings says what is wrong)
            held.enter_context(folder_lock(config.resume, "parkour-train", create=False))
        resolved, previous = _resume_settings(config)
        out = Path(config.resume)
    else:
        resolved, previous = resolve(config), {}
        out = (Path(config.out) if config.out is not None  # "" (an unset $OUT) is refused
               else Path("runs") / default_run_name(config.task, config.algo, config.seed))
        check_output(out, config.force, inputs=[p for p in (config.warm_start, config.conf_file) if p])
    algo, task = resolved["algo"], resolved["task"]
    if config.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError as exc:
            raise ValueError("--tensorboard needs the tensorboard package: pip install tensorboard") from exc
    # Build everything that can fail on a bad keyword before creating the folder.
    check_env = envs.make_env(task, resolved["env_kwargs"])
    try:
        kwargs = sb3_kwargs(algo, resolved["hyperparameters"], check_env.action_space.shape)
        # The buffer and the network are estimated before the training envs and the model exist.
        models.check_memory(algo, {**kwargs, "policy_kwargs": _network(config, resolved, kwargs)},
                            check_env.observation_space, check_env.action_space, resolved["n_envs"])
    finally:
        check_env.close()
    envs.make_env(task, resolved["eval_env_kwargs"]).close()
    if config.resume is None:
        held.enter_context(folder_lock(out, "parkour-train"))
    folder = out if config.resume is not None else run_folder.new_run_folder(out, force=config.force)
    held.enter_context(_disk_full_said(folder))
    done = int(previous.get("env_steps", 0))
    # A resumed run draws new episodes: its seeds move on by the env steps already done.
    seed = (resolved["seed"] + done) % (MAX_SEED + 1)
    # No Monitor on the eval env: SB3's Monitor rounds episode returns to 6 decimals, and
    # evaluate_policy would report those (a bounce optimum is ~1e-11).
    eval_env = DummyVecEnv([functools.partial(
        envs.make_env, task, resolved["eval_env_kwargs"], resolved["seed"] + 10_000)])
    common = dict(seed=seed, verbose=config.verbose, device="cpu",
                  tensorboard_log=str(folder / run_folder.TENSORBOARD_DIR) if config.tensorboard else None)
    train_env = None
    try:
        train_env = make_vec_env({**resolved, "seed": seed}, folder / run_folder.MONITOR_DIR,
                                 append=config.resume is not None)
        model = _model(config, resolved, folder, train_env, common, kwargs)
    except BaseException as exc:  # no model (a bad hyperparameter, no memory, Ctrl-C): no half-made run
        if train_env is not None:
            train_env.close()
        eval_env.close()
        if config.resume is None:
            shutil.rmtree(folder)
        if isinstance(exc, run_folder.RunFolderError) or not isinstance(exc, TypeError | ValueError):
            raise
        raise ValueError(f"bad hyperparameters for {algo}: {exc}") from exc
    model.num_timesteps = done
    n_eval, eval_freq = resolved["n_eval_episodes"], resolved["eval_freq"]
    history = (run_folder.load_evaluations(folder) if config.resume is not None else None) or {
        "timesteps": np.zeros(0, int), "results": np.zeros((0, n_eval)),
        "ep_lengths": np.zeros((0, n_eval), int)}
    # Evaluations after the resumed checkpoint (a run killed between checkpoints) are done again.
    later = np.asarray(history["timesteps"]) > done
    if later.any():
        history = {key: np.asarray(value)[~later] for key, value in history.items()}
    resumed = [*previous.get("resumed", []), {"from_env_steps": done}] if config.resume else []
    start, wall_before = time.perf_counter(), float(previous.get("wall_time", 0.0))
    off_policy = hasattr(model, "replay_buffer")

    def summary(status: str, final_cost: float) -> dict[str, Any]:
        return {"task": task, "algo": algo, "seed": int(resolved["seed"]),
                "env_steps": int(model.num_timesteps),
                "wall_time": wall_before + time.perf_counter() - start,
                "final_eval_cost": final_cost, "n_envs": resolved["n_envs"],
                "sb3_version": stable_baselines3.__version__, "status": status,
                **({"resumed": resumed} if resumed else {})}

    def save(status: str) -> None:
        last = callback.evaluations_results[-1] if callback.evaluations_results else [float("nan")]
        models.save_run(folder, model, resolved, summary(status, float(-np.mean(last))),
                      replay_buffer=off_policy)

    with _signals_stop_training() as state:
        after_eval, stop = _training_callbacks(folder, resolved, state, save, echo=not config.progress)
        callback = EvalCallback(
            eval_env, n_eval_episodes=n_eval, log_path=str(folder / ".sb3-eval"),
            eval_freq=max(eval_freq // resolved["n_envs"], 1) if eval_freq else 10**12,
            deterministic=True, verbose=0, warn=False, callback_after_eval=after_eval,
        )
        callback.evaluations_timesteps = list(history["timesteps"])
        callback.evaluations_results = [list(r) for r in history["results"]]
        callback.evaluations_length = [list(r) for r in history["ep_lengths"]]
        callbacks = [callback, stop] + ([_progress_bar(resolved["timesteps"])] if config.progress else [])
        model.set_logger(_logger(config, folder, algo))
        try:
            if resolved["timesteps"] > done:
                diverged = False
                try:
                    _learn(model, resolved["timesteps"] - done, callbacks, algo, config.resume is None)
                except (ValueError, RuntimeError, FloatingPointError) as exc:
                    # torch's distributions refuse a policy whose outputs went non-finite (or a
                    # std of exp(-1e5) = 0) with "Expected parameter ... invalid values".
                    diverged = _finite(model) is False or "invalid values" in str(exc)
                    if not diverged:
                        raise
                if diverged or not _finite(model):  # (TD3 flies on with NaN weights)
                    state["phase"] = "save"
                    save("diverged")
                    raise TrainingDiverged(folder, int(model.num_timesteps))
            # Evaluate the model as saved. The callback's last evaluation may predate the last
            # gradient steps (off-policy algorithms train after the callback of their last env
            # step): an evaluation at the final step count is replaced, any other kept.
            history = _history(callback)
            try:
                state["phase"] = "evaluate"
                if state["signal"] is not None:
                    raise _StopEvaluation
                returns, lengths = evaluate_policy(model, eval_env, n_eval, deterministic=True,
                                                   return_episode_rewards=True, warn=False)
                state["phase"] = "save"
            except _StopEvaluation:
                state["phase"] = "save"
                save("interrupted")
                raise TrainingInterrupted(folder, state["signal"], int(model.num_timesteps)) from None
            keep = len(history["timesteps"]) - (len(history["timesteps"]) > 0
                                                and history["timesteps"][-1] == model.num_timesteps)
            _write_history(folder, {
                "timesteps": np.append(history["timesteps"][:keep], model.num_timesteps),
                "results": np.vstack([history["results"][:keep], [returns]]),
                "ep_lengths": np.vstack([history["ep_lengths"][:keep], [lengths]]),
            })
            models.save_run(folder, model, resolved, summary("complete", float(-np.mean(returns))),
                          replay_buffer=off_policy)
        finally:
            shutil.rmtree(folder / ".sb3-eval", ignore_errors=True)
            train_env.close()
            eval_env.close()
    return folder


def _network(config: TrainConfig, resolved: dict, kwargs: dict) -> dict:
    """The ``policy_kwargs`` of the network the run trains: a resumed run's own and a warm
    start's saved one (their ``config.yaml``'s model section, where it has one), else the
    hyperparameters'."""
    source = (resolved if config.resume is not None
              else run_folder.read_config(config.warm_start)
              if config.warm_start is not None and not config.allow_pickle else None)
    section = (source or {}).get("model")
    if isinstance(section, dict) and isinstance(section.get("policy_kwargs"), dict):
        return section["policy_kwargs"]
    return kwargs.get("policy_kwargs") or {}


@contextlib.contextmanager
def _disk_full_said(folder: Path):
    """A full disk in the block becomes :class:`parkour_gym.files.DiskFullError`, one line saying
    what the run folder keeps (its last checkpoint, resumable, or nothing to resume)."""
    try:
        yield
    except OSError as exc:
        if not is_disk_full(exc):
            raise
        status = run_folder.run_status(folder)
        if status in ("checkpoint", "interrupted"):
            steps = run_folder.read_summary(folder).get("env_steps")
            kept = (f"it keeps its last checkpoint (status {status}, {steps} env steps): free "
                    f"space, then parkour-train --resume {folder}")
        else:
            kept = (f"nothing resumable was saved (status {status or 'none'}, no checkpoint yet): "
                    "free space and train again with --force")
        raise DiskFullError(f"no space left on device while writing {folder}: the run is not "
                            f"saved whole; {kept}") from None


def _learn(model, timesteps: int, callbacks: list, algo: str, fresh: bool) -> None:
    """``model.learn`` for ``timesteps`` more env steps."""
    with warnings.catch_warnings():
        # With --vec-env subproc the evaluation env is a DummyVecEnv on purpose (one env, no
        # processes); SB3 warns that the types differ, which nobody can act on.
        warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
        model.learn(timesteps, callback=callbacks, tb_log_name=f"{algo}", reset_num_timesteps=fresh)


def _model(config: TrainConfig, resolved: dict, folder: Path, train_env, common: dict, kwargs: dict):
    """The model a run trains: fresh, warm-started from another run (its network and weights,
    this run's hyperparameters), or resumed (its own weights, optimizer states and replay
    buffer). Nothing is unpickled unless ``config.allow_pickle`` (warm start only)."""
    import stable_baselines3

    cls = getattr(stable_baselines3, run_folder.ALGO_CLASSES[resolved["algo"]])
    if config.resume is not None:
        model = models.build_model(resolved, train_env, folder=folder, **common,
                                 **{k: v for k, v in kwargs.items() if k != "policy_kwargs"})
        params, variables = models.read_parameters(folder)
        models.set_weights(model, params, variables, folder, exact=True)
        if hasattr(model, "replay_buffer"):  # every saved off-policy run has one: missing, refused
            run_folder.load_replay_buffer(model.replay_buffer, folder / run_folder.REPLAY_BUFFER_FILE)
        return model
    if config.warm_start is None:
        return cls(resolved["hyperparameters"].get("policy", "MlpPolicy"), train_env, **common, **kwargs)
    kwargs = {k: v for k, v in kwargs.items() if k != "policy_kwargs"}  # the saved network's
    if config.allow_pickle:
        model = cls.load(Path(config.warm_start) / run_folder.MODEL_FILE, env=train_env, **common, **kwargs)
    else:
        source = run_folder.read_config(config.warm_start)
        model = models.build_model(source, train_env, folder=config.warm_start, **common, **kwargs)
        params, variables = models.read_parameters(config.warm_start)
        models.set_weights(model, params, variables, config.warm_start, exact=True)
    model.set_random_seed(common["seed"])
    return model


if __name__ == "__main__":  # the command line lives apart (agents.training.train_cli), with no import back
    sys.exit("agents.training.train is the training loop; its command line is parkour-train "
             "(python -m agents.training.train_cli)")
