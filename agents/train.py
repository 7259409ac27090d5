"""``parkour-train``: train a stable-baselines3 agent on any registered task into one run folder.

The RL Baselines3 Zoo's habits: hyperparameters come from ``agents/hyperparams/<algo>.yml``,
which are RL Zoo files (``python -m rl_zoo3.train --conf-file agents/hyperparams/ppo.yml``
reads them as they are), each run writes one folder (:mod:`agents.runs`), an ``EvalCallback``
evaluates the deterministic policy during training, and the CLI is a thin layer over
:func:`train`.

>>> import tempfile
>>> from pathlib import Path
>>> from agents.train import TrainConfig, train
>>> out = Path(tempfile.mkdtemp()) / "demo"
>>> folder = train(TrainConfig(task="climb", algo="ppo", timesteps=512, out=str(out)))
>>> sorted(p.name for p in folder.iterdir() if p.suffix in (".zip", ".yaml", ".json"))
['.parkour-gym.json', 'config.yaml', 'model.zip', 'summary.json']

The files (:func:`load_hyperparams`)
------------------------------------
Keyed by environment id, as RL Zoo looks them up: the entry of the task's id
(:data:`agents.runs.TASK_ENV_IDS`), else the ``default`` entry, whole (RL Zoo does not merge
``default`` into an id's entry, and neither does this; the files share values through YAML
anchors). ``--hyperparams key=value`` updates the entry (RL Zoo's ``--hyperparams`` too).
``parkour-train`` translates the RL Zoo keys (:func:`zoo_settings`, :func:`sb3_kwargs`):

=======================  ===================================================================
``n_timesteps``          default env steps (``--timesteps`` overrides)
``n_envs``               default number of training envs (``--n-envs`` overrides)
``policy``               the SB3 policy name (``MlpPolicy``; no custom class)
``env_wrapper``          a list of ``{"module.Class": {kwargs}}`` (or names). Two are applied:
                         ``agents.runs.AgentActions: {action_mode: M}`` (the agents' action
                         convention; here the envs are made in mode ``M``, which
                         ``config.yaml``'s ``env_kwargs`` record) and
                         ``agents.runs.ScaleReward: {scale: s}`` (training rewards times
                         ``s``; evaluation and the monitor logs keep the true ``-J``). Any
                         other wrapper is refused: a run folder's evaluation rebuilds its env
                         from ``env_kwargs`` alone
``env_kwargs``           ``gym.make`` keywords of the training envs only (as in RL Zoo, whose
                         evaluation env does not get them), under ``--env-kwargs``: the
                         shipped files raise the failure ``penalty`` there, so evaluations
                         report the task's true ``J``
``normalize``            not supported (``false`` or absent): a run folder has no place for
                         ``VecNormalize`` statistics, which ``parkour-eval`` would need
``frame_stack``,         not supported (refused)
``callback``, ...
``policy_kwargs``        a mapping, or RL Zoo's string ``"dict(net_arch=[64, 64],
                         activation_fn=nn.Tanh)"`` (parsed, never evaluated); here also
                         ``activation_fn`` by name (``tanh``, ``relu``, ``elu``, ``leaky_relu``)
``noise_type``,          ``normal`` or ``ornstein-uhlenbeck`` action noise (TD3, SAC)
``noise_std``
``lin_<value>``          for ``learning_rate``, ``clip_range``, ``clip_range_vf``: a linear
                         decay from ``<value>`` to 0 (RL Zoo's schedule)
``train_freq``           a list becomes a tuple (RL Zoo's rule)
=======================  ===================================================================

Every other key goes to the SB3 constructor. One shorthand only here: the override
``--hyperparams reward_scale=10`` sets the ``ScaleReward`` entry of ``env_wrapper``.
"""

from __future__ import annotations

import argparse
import ast
import copy
import functools
import json
import math
import shutil
import sys
import time
import warnings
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
#: RL Zoo keys of an entry that are not SB3 constructor arguments (:func:`zoo_settings`).
ZOO_KEYS = ("n_timesteps", "n_envs", "policy", "env_wrapper", "env_kwargs", "normalize",
            "frame_stack", "callback", "vec_env_wrapper", "monitor_kwargs", "noise_type", "noise_std")
#: RL Zoo keys ``parkour-train`` refuses (its run folders cannot replay them).
UNSUPPORTED_KEYS = ("frame_stack", "callback", "vec_env_wrapper", "monitor_kwargs")
#: The wrappers of ``env_wrapper`` that ``parkour-train`` applies.
AGENT_ACTIONS, SCALE_REWARD = "agents.runs.AgentActions", "agents.runs.ScaleReward"
#: Keys RL Zoo turns into schedules (``lin_<value>``).
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
NOISE_TYPES = {"normal": "NormalActionNoise", "ornstein-uhlenbeck": "OrnsteinUhlenbeckActionNoise"}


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


# -- the hyperparameter files ----------------------------------------------------------------


def hyperparams_path(algo: str) -> Path:
    """``agents/hyperparams/<algo>.yml``; ``ValueError`` for an unknown algorithm."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    return HYPERPARAMS_DIR / f"{algo}.yml"


def entry_key(algo: str, env_id: str) -> str:
    """The key of the entry RL Zoo (and :func:`load_hyperparams`) reads for ``env_id``: the id
    itself, else ``default``.

    Raises:
        ValueError: if the file has neither.
    """
    path = hyperparams_path(algo)
    table = yaml.safe_load(path.read_text()) or {}
    if env_id in table:
        return env_id
    if "default" in table:
        return "default"
    raise ValueError(f"{path} has no entry for {env_id!r} and no 'default' entry")


def load_hyperparams(algo: str, task: str, overrides: dict | None = None) -> dict[str, Any]:
    """The entry of ``hyperparams/<algo>.yml`` for a task, as RL Zoo reads it, updated by
    ``overrides``.

    Args:
        algo: ``ppo``, ``sac`` or ``td3``.
        task: a task id (its env id :data:`agents.runs.TASK_ENV_IDS` is the key) or an env id
            (the key itself).
        overrides: keys that replace the entry's (``reward_scale=s``: the ``ScaleReward``
            wrapper's scale, added if the entry has none).

    Returns:
        A fresh dict in RL Zoo's keys (:func:`zoo_settings` translates them).

    Raises:
        ValueError: for an unknown algorithm, or an id with neither an entry nor ``default``.
    """
    env_id = runs.TASK_ENV_IDS.get(task, task)
    table = yaml.safe_load(hyperparams_path(algo).read_text()) or {}
    params = copy.deepcopy(table[entry_key(algo, env_id)] or {})
    overrides = copy.deepcopy(dict(overrides or {}))
    scale = overrides.pop("reward_scale", None)
    params.update(overrides)
    if scale is not None:
        wrappers = [w for w in _wrapper_list(params.get("env_wrapper")) if _wrapper_name(w) != SCALE_REWARD]
        params["env_wrapper"] = [*wrappers, {SCALE_REWARD: {"scale": float(scale)}}]
    return params


def _wrapper_list(value) -> list:
    """RL Zoo's ``env_wrapper`` value as a list (``None``, one name or mapping, or a list)."""
    if value is None:
        return []
    return list(value) if isinstance(value, list) else [value]


def _wrapper_name(item) -> str:
    if isinstance(item, dict):
        if len(item) != 1:
            raise ValueError(f"env_wrapper: each item maps one wrapper to its kwargs, got {item!r}")
        return str(next(iter(item)))
    if not isinstance(item, str):
        raise ValueError(f"env_wrapper: expected a wrapper name or {{name: kwargs}}, got {item!r}")
    return item


def zoo_settings(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """What ``parkour-train`` takes from an entry's RL Zoo keys besides the SB3 arguments.

    Returns:
        ``{"action_mode": str | None, "reward_scale": float, "env_kwargs": dict}``: the
        ``AgentActions`` wrapper's mode (``None``: not named, or the convention's agents' mode),
        the ``ScaleReward`` wrapper's scale (1 without one), the training envs' keywords.

    Raises:
        ValueError: for a wrapper or key ``parkour-train`` does not support, naming it.
    """
    for key in UNSUPPORTED_KEYS:
        if hyperparams.get(key) is not None:
            raise ValueError(f"{key}: parkour-train does not support this RL Zoo key; train with "
                             "python -m rl_zoo3.train for it")
    if hyperparams.get("normalize"):
        raise ValueError("normalize: parkour-train does not support VecNormalize (a run folder "
                         "keeps no normalization statistics); set normalize: false or use rl_zoo3")
    action_mode, reward_scale = None, 1.0
    for item in _wrapper_list(hyperparams.get("env_wrapper")):
        name = _wrapper_name(item)
        kwargs = dict(item[name] or {}) if isinstance(item, dict) else {}
        if name == AGENT_ACTIONS and set(kwargs) <= {"action_mode"}:
            action_mode = kwargs.get("action_mode")
        elif name == SCALE_REWARD and set(kwargs) == {"scale"}:
            reward_scale = float(kwargs["scale"])
            if not (math.isfinite(reward_scale) and reward_scale > 0):
                raise ValueError(f"{SCALE_REWARD}: scale must be a finite number > 0, got {reward_scale}")
        else:
            raise ValueError(
                f"env_wrapper {item!r}: parkour-train applies only {AGENT_ACTIONS}: {{action_mode: "
                f"...}} and {SCALE_REWARD}: {{scale: ...}} (a run folder's evaluation rebuilds its env "
                "from env_kwargs); train with python -m rl_zoo3.train for other wrappers")
    env_kwargs = hyperparams.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs must be a mapping, got {env_kwargs!r}")
    return {"action_mode": action_mode, "reward_scale": reward_scale, "env_kwargs": dict(env_kwargs)}


def reward_scale(hyperparams: dict[str, Any]) -> float:
    """The training reward scale an entry names (its ``ScaleReward`` wrapper; 1 without)."""
    return zoo_settings(hyperparams)["reward_scale"]


def _schedule(key: str, value):
    """RL Zoo's schedules: ``lin_<value>`` decays linearly to 0 over training; a number stays."""
    if isinstance(value, str):
        kind, _, initial = value.partition("_")
        if kind != "lin":
            raise ValueError(f"{key}: expected a number or lin_<value>, got {value!r}")
        initial = float(initial)
        return lambda progress_remaining: progress_remaining * initial
    return float(value)


def _activation(value):
    import torch

    if isinstance(value, str):
        if value not in ACTIVATIONS:
            raise ValueError(f"unknown activation_fn {value!r}; choose one of {', '.join(ACTIVATIONS)}")
        return getattr(torch.nn, ACTIVATIONS[value])
    return value


def parse_policy_kwargs(text: str) -> dict[str, Any]:
    """RL Zoo's string form of ``policy_kwargs`` without evaluating it: ``dict(k=v, ...)`` or
    ``{"k": v}`` whose values are literals or ``nn.<Name>`` / ``th.nn.<Name>`` (a torch.nn class).

    Raises:
        ValueError: for anything else.
    """
    import torch

    def value(node):
        if isinstance(node, ast.Attribute):
            parts = []
            while isinstance(node, ast.Attribute):
                parts.append(node.attr)
                node = node.value
            if isinstance(node, ast.Name):
                path = [node.id, *reversed(parts)]
                if path[:-1] in (["nn"], ["th", "nn"], ["torch", "nn"]) and hasattr(torch.nn, path[-1]):
                    return getattr(torch.nn, path[-1])
            raise ValueError(f"policy_kwargs: only nn.<Name> names are allowed, got {ast.unparse(node)}")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" \
                and not node.args:
            return {kw.arg: value(kw.value) for kw in node.keywords}
        if isinstance(node, ast.Dict):
            return {ast.literal_eval(k): value(v) for k, v in zip(node.keys, node.values, strict=True)}
        if isinstance(node, ast.List | ast.Tuple):
            items = [value(v) for v in node.elts]
            return items if isinstance(node, ast.List) else tuple(items)
        return ast.literal_eval(node)

    try:
        parsed = value(ast.parse(text, mode="eval").body)
    except (SyntaxError, ValueError, TypeError) as exc:
        raise ValueError(f"policy_kwargs {text!r}: {exc}") from exc
    if not isinstance(parsed, dict):
        raise ValueError(f"policy_kwargs {text!r} is not a dict")
    return parsed


def sb3_kwargs(algo: str, hyperparams: dict[str, Any],
               action_shape: tuple[int, ...] = (1,)) -> dict[str, Any]:
    """The SB3 constructor keywords of an entry, as RL Zoo passes them (the module docstring).

    Args:
        algo: the algorithm.
        hyperparams: the entry (:func:`load_hyperparams`).
        action_shape: the env's action shape (the shape of the action noise, TD3 and SAC).

    Raises:
        ValueError: for a schedule, activation, noise type or ``policy_kwargs`` it cannot read.
    """
    hyperparams_path(algo)
    kwargs = {k: copy.deepcopy(v) for k, v in hyperparams.items() if k not in ZOO_KEYS}
    for key in SCHEDULE_KEYS:
        if key in kwargs:
            kwargs[key] = _schedule(key, kwargs[key])
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    policy_kwargs = kwargs.pop("policy_kwargs", None) or {}
    if isinstance(policy_kwargs, str):
        policy_kwargs = parse_policy_kwargs(policy_kwargs)
    policy_kwargs = dict(policy_kwargs)
    if "activation_fn" in policy_kwargs:
        policy_kwargs["activation_fn"] = _activation(policy_kwargs["activation_fn"])
    if policy_kwargs:
        kwargs["policy_kwargs"] = policy_kwargs
    noise_type = hyperparams.get("noise_type")
    if noise_type is not None:
        noise_type = str(noise_type).strip()
        if noise_type not in NOISE_TYPES:
            raise ValueError(f"unknown noise_type {noise_type!r}; choose one of {', '.join(NOISE_TYPES)}")
        from stable_baselines3.common import noise

        std = float(hyperparams["noise_std"]) * np.ones(action_shape)
        kwargs["action_noise"] = getattr(noise, NOISE_TYPES[noise_type])(np.zeros(action_shape), std)
    return kwargs


# -- one run ---------------------------------------------------------------------------------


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
    env_id = runs.TASK_ENV_IDS[config.task]
    hyperparams = load_hyperparams(config.algo, config.task, config.hyperparams)
    settings = zoo_settings(hyperparams)
    policy = hyperparams.get("policy", "MlpPolicy")
    if not isinstance(policy, str) or "." in policy:
        raise ValueError(f"policy: parkour-train takes an SB3 policy name such as MlpPolicy, got {policy!r}")
    timesteps = int(config.timesteps if config.timesteps is not None else hyperparams["n_timesteps"])
    n_envs = int(config.n_envs if config.n_envs is not None else hyperparams.get("n_envs", 1))
    for name, value in (("timesteps", timesteps), ("n_envs", n_envs),
                        ("n_eval_episodes", config.n_eval_episodes)):
        if value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    if config.eval_freq < 0:
        raise ValueError(f"eval_freq must be >= 0, got {config.eval_freq}")
    # The file's AgentActions mode in place of the convention's; --env-kwargs above both.
    mode = {} if settings["action_mode"] is None else {"action_mode": settings["action_mode"]}
    env_kwargs = runs.resolve_env_kwargs(config.task, {**mode, **settings["env_kwargs"], **config.env_kwargs})
    eval_env_kwargs = runs.resolve_env_kwargs(
        config.task, {**mode, **(config.env_kwargs if config.eval_env_kwargs is None
                                 else config.eval_env_kwargs)})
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
    path = hyperparams_path(config.algo)
    return {
        "task": config.task,
        "algo": config.algo,
        "seed": int(config.seed),
        "warm_start": None if config.warm_start is None else str(config.warm_start),
        "timesteps": timesteps,
        "n_envs": n_envs,
        "vec_env": config.vec_env,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "eval_env_kwargs": eval_env_kwargs,
        "reward_scale": settings["reward_scale"],
        "hyperparams_file": _shown_path(path),
        "hyperparams_entry": entry_key(config.algo, env_id),
        "hyperparameters": hyperparams,
        "eval_freq": int(config.eval_freq),
        "n_eval_episodes": int(config.n_eval_episodes),
    }


def _shown_path(path: Path) -> str:
    """``path`` relative to the project (``agents/hyperparams/ppo.yml``), else absolute."""
    try:
        return str(path.resolve().relative_to(Path(__file__).resolve().parent.parent))
    except ValueError:
        return str(path.resolve())


def make_vec_env(resolved: dict[str, Any], monitor_dir: Path | None):
    """The training vector env: ``n_envs`` copies of :func:`agents.runs.make_env`'s chain."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    return sb3_make_vec_env(
        # a module-level function, picklable into a fresh subprocess
        functools.partial(runs.make_raw_env, resolved["env_id"]),
        n_envs=resolved["n_envs"],
        seed=resolved["seed"],
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        wrapper_class=functools.partial(runs.wrap_env, reward_scale=resolved["reward_scale"]),
        env_kwargs=resolved["env_kwargs"],
        vec_env_cls=SubprocVecEnv if resolved["vec_env"] == "subproc" else DummyVecEnv,
    )


def _evaluation_lines(folder: Path, total: int, echo: bool):
    """A callback writing one line per evaluation to ``folder/progress.log`` (and to stderr when
    there is no progress bar): env steps so far of the requested total, the evaluation's mean J."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EvaluationLines(BaseCallback):
        def _on_step(self) -> bool:
            cost = -float(self.parent.last_mean_reward)
            line = (f"{folder.name}: {min(self.num_timesteps, total)}/{total} env steps, "
                    f"evaluation J = {cost:.4g}")
            with open(folder / "progress.log", "a") as log:
                log.write(line + "\n")
            if echo:
                print(line, file=sys.stderr, flush=True)
            return True

    return EvaluationLines()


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
    lines = _evaluation_lines(folder, resolved["timesteps"], echo=not config.progress)
    callback = EvalCallback(
        eval_env, n_eval_episodes=resolved["n_eval_episodes"], log_path=str(folder),
        eval_freq=max(eval_freq // resolved["n_envs"], 1) if eval_freq else 10**12,
        deterministic=True, verbose=0, warn=False, callback_after_eval=lines,
    )
    callbacks = [callback] + ([_progress_bar(resolved["timesteps"])] if config.progress else [])
    start = time.perf_counter()
    with warnings.catch_warnings():
        # With --vec-env subproc the evaluation env is a DummyVecEnv on purpose (one env, no
        # processes); SB3 warns that the types differ, which nobody can act on.
        warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
        model.learn(resolved["timesteps"], callback=callbacks, tb_log_name=f"{config.algo}")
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
