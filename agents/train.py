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
import contextlib
import copy
import functools
import json
import math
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
import yaml

from agents import runs
from parkour_gym.cli import ArgumentParser, fail
from parkour_gym.files import atomic_path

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
            PPO; this run's hyperparameters replace the saved ones. Its network is rebuilt from
            its ``config.yaml`` and its weights read without unpickling (:func:`agents.runs.load_run`).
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


# -- the hyperparameter files ----------------------------------------------------------------


def hyperparams_path(algo: str, conf_file: str | Path | None = None) -> Path:
    """``agents/hyperparams/<algo>.yml``, or ``conf_file`` (an RL Zoo-format file, as RL Zoo's
    ``--conf-file``); ``ValueError`` for an unknown algorithm or a missing file."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    if conf_file is None:
        return HYPERPARAMS_DIR / f"{algo}.yml"
    path = Path(conf_file)
    if not path.is_file():
        raise ValueError(f"--conf-file {path}: no such file")
    return path


def _hyperparams_table(path: Path) -> dict:
    """An RL Zoo hyperparameter file as a mapping (safe YAML; one-line errors)."""
    try:
        table = yaml.safe_load(path.read_text()) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(table, dict):
        raise ValueError(f"{path}: expected a mapping of env ids to entries, got {type(table).__name__}")
    return table


def entry_key(algo: str, env_id: str, conf_file: str | Path | None = None) -> str:
    """The key of the entry RL Zoo (and :func:`load_hyperparams`) reads for ``env_id``: the id
    itself, else ``default``.

    Raises:
        ValueError: if the file has neither.
    """
    path = hyperparams_path(algo, conf_file)
    table = _hyperparams_table(path)
    if env_id in table:
        return env_id
    if "default" in table:
        return "default"
    raise ValueError(f"{path} has no entry for {env_id!r} and no 'default' entry")


def load_hyperparams(algo: str, task: str, overrides: dict | None = None,
                     conf_file: str | Path | None = None) -> dict[str, Any]:
    """The entry of ``hyperparams/<algo>.yml`` (or ``conf_file``) for a task, as RL Zoo reads
    it, updated by ``overrides``.

    Args:
        algo: ``ppo``, ``sac`` or ``td3``.
        task: a task id (its env id :data:`agents.runs.TASK_ENV_IDS` is the key) or an env id
            (the key itself).
        overrides: keys that replace the entry's (``reward_scale=s``: the ``ScaleReward``
            wrapper's scale, added if the entry has none).
        conf_file: another RL Zoo-format file (``parkour-tune``'s result, say).

    Returns:
        A fresh dict in RL Zoo's keys (:func:`zoo_settings` translates them).

    Raises:
        ValueError: for an unknown algorithm, or an id with neither an entry nor ``default``.
    """
    env_id = runs.TASK_ENV_IDS.get(task, task)
    table = _hyperparams_table(hyperparams_path(algo, conf_file))
    params = table[entry_key(algo, env_id, conf_file)] or {}
    if not isinstance(params, dict):
        raise ValueError(f"{hyperparams_path(algo, conf_file)}: the entry of {env_id} is not a mapping")
    params = copy.deepcopy(params)
    overrides = copy.deepcopy(dict(overrides or {}))
    scale = overrides.pop("reward_scale", None)
    params.update(overrides)
    if scale is not None:
        wrappers = [w for w in _wrapper_list(params.get("env_wrapper")) if _wrapper_name(w) != SCALE_REWARD]
        params["env_wrapper"] = [*wrappers, {SCALE_REWARD: {"scale": _number("reward_scale", scale)}}]
    return params


def _number(key: str, value) -> float:
    """``value`` as a finite float, else ``ValueError`` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{key} must be finite, got {value!r}")
    return float(value)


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
        try:
            initial = float(initial)
        except ValueError:
            raise ValueError(f"{key}: expected a number or lin_<value>, got {value!r}") from None
        return lambda progress_remaining: progress_remaining * initial
    return _number(key, value)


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

        if "noise_std" not in hyperparams:
            raise ValueError(f"noise_type {noise_type} needs noise_std (the noise's standard deviation)")
        std = _number("noise_std", hyperparams["noise_std"])
        if std < 0:
            raise ValueError(f"noise_std must be >= 0, got {std}")
        kwargs["action_noise"] = getattr(noise, NOISE_TYPES[noise_type])(
            np.zeros(action_shape), std * np.ones(action_shape))
    check_sb3_kwargs(algo, kwargs)
    return kwargs


#: Ranges of the SB3 constructor arguments :func:`check_sb3_kwargs` checks: ``(kind, low, high,
#: low included, high included)``; ``kind`` ``int`` or ``float``; ``None``: unbounded.
RANGES = {
    "n_steps": ("int", 1, None, True, True), "batch_size": ("int", 1, None, True, True),
    "n_epochs": ("int", 1, None, True, True), "buffer_size": ("int", 1, None, True, True),
    "learning_starts": ("int", 0, None, True, True), "policy_delay": ("int", 1, None, True, True),
    "stats_window_size": ("int", 1, None, True, True),
    "gamma": ("float", 0, 1, False, True), "gae_lambda": ("float", 0, 1, True, True),
    "tau": ("float", 0, 1, False, True), "vf_coef": ("float", 0, None, True, True),
    "max_grad_norm": ("float", 0, None, False, True), "target_kl": ("float", 0, None, False, True),
    "target_policy_noise": ("float", 0, None, True, True),
    "target_noise_clip": ("float", 0, None, True, True),
    "learning_rate": ("float", 0, None, False, True), "clip_range": ("float", 0, None, False, True),
    "clip_range_vf": ("float", 0, None, False, True), "ent_coef": ("float", 0, None, True, True),
}


def check_sb3_kwargs(algo: str, kwargs: dict[str, Any]) -> None:
    """Check SB3 constructor keywords before any work: each a parameter of the algorithm's
    constructor, and each value of :data:`RANGES` of its kind and in its range (a schedule
    ``lin_<value>`` by its initial value; SAC's ``ent_coef`` may be ``auto`` / ``auto_<value>``;
    ``gradient_steps`` an integer >= 1 or -1; ``train_freq`` an integer >= 1 or ``[n, unit]``).

    Raises:
        ValueError: naming the key, the value and what is allowed.
    """
    import inspect

    import stable_baselines3

    cls = getattr(stable_baselines3, runs.ALGO_CLASSES[algo])
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", "env"}
    for key in kwargs:
        if key not in allowed:
            raise ValueError(f"unknown hyperparameter {key!r} for {cls.__name__}; its constructor takes "
                             f"{', '.join(sorted(allowed))}")
    for key, value in kwargs.items():
        if value is None and key in ("clip_range_vf", "target_kl"):
            continue
        if key == "ent_coef" and isinstance(value, str) and value.startswith("auto"):
            continue
        if callable(value) and key in SCHEDULE_KEYS:
            value = value(1.0)
        if key == "gradient_steps":
            if isinstance(value, bool) or not isinstance(value, int) or not (value >= 1 or value == -1):
                raise ValueError(f"gradient_steps must be an integer >= 1 or -1, got {value!r}")
        elif key == "train_freq":
            n = value[0] if isinstance(value, tuple) and len(value) == 2 else value
            unit_ok = not isinstance(value, tuple) or value[1] in ("step", "episode")
            if isinstance(n, bool) or not isinstance(n, int) or n < 1 or not unit_ok:
                raise ValueError(f"train_freq must be an integer >= 1 or [n, 'step' | 'episode'], "
                                 f"got {value!r}")
        elif key in RANGES:
            kind, low, high, low_in, high_in = RANGES[key]
            if kind == "int" and (isinstance(value, bool) or not isinstance(value, int)):
                raise ValueError(f"{key} must be an integer, got {value!r}")
            number = _number(key, value)
            if (low is not None and (number < low or (number == low and not low_in))) or \
                    (high is not None and (number > high or (number == high and not high_in))):
                interval = f"{'[' if low_in else '('}{low}, {'inf' if high is None else high}" \
                           f"{']' if high_in else ')'}"
                raise ValueError(f"{key} must be in {interval}, got {value!r}")
    if algo == "ppo" and kwargs.get("batch_size", 64) < 2:
        raise ValueError(f"batch_size must be > 1 for PPO (it normalizes advantages), "
                         f"got {kwargs['batch_size']}")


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
    runs.check_task(config.task)
    if config.vec_env not in VEC_ENVS:
        raise ValueError(f"unknown vec_env {config.vec_env!r}; choose one of {', '.join(VEC_ENVS)}")
    seed = _integer("seed", config.seed, 0, MAX_SEED)
    env_id = runs.TASK_ENV_IDS[config.task]
    hyperparams = load_hyperparams(config.algo, config.task, config.hyperparams, config.conf_file)
    settings = zoo_settings(hyperparams)
    policy = hyperparams.get("policy", "MlpPolicy")
    if not isinstance(policy, str) or "." in policy:
        raise ValueError(f"policy: parkour-train takes an SB3 policy name such as MlpPolicy, got {policy!r}")
    timesteps = _integer("timesteps", config.timesteps if config.timesteps is not None
                         else hyperparams.get("n_timesteps"), 1)
    n_envs = _integer("n_envs", config.n_envs if config.n_envs is not None
                      else hyperparams.get("n_envs", 1), 1, 1024)
    _integer("n_eval_episodes", config.n_eval_episodes, 1)
    _integer("eval_freq", config.eval_freq, 0)
    _integer("checkpoint_every", config.checkpoint_every, 0)
    for what, kwargs in (("--env-kwargs", config.env_kwargs), ("--eval-env-kwargs", config.eval_env_kwargs)):
        if kwargs is not None and not isinstance(kwargs, dict):
            raise ValueError(f"{what} must be a mapping, got {kwargs!r}")
    # The file's AgentActions mode in place of the convention's; --env-kwargs above both.
    mode = {} if settings["action_mode"] is None else {"action_mode": settings["action_mode"]}
    env_kwargs = runs.resolve_env_kwargs(config.task, {**mode, **settings["env_kwargs"], **config.env_kwargs})
    eval_env_kwargs = runs.resolve_env_kwargs(
        config.task, {**mode, **(config.env_kwargs if config.eval_env_kwargs is None
                                 else config.eval_env_kwargs)})
    if config.warm_start is not None:
        source = runs.read_config(config.warm_start)
        if runs.ALGO_CLASSES[source["algo"]] != runs.ALGO_CLASSES[config.algo]:
            raise ValueError(f"--warm-start {config.warm_start} holds a {source['algo']} model; "
                             f"{config.algo} cannot continue from it")
        if source["task"] != config.task:
            raise ValueError(f"--warm-start {config.warm_start} was trained on {source['task']}, "
                             f"not {config.task}")
        if not config.allow_pickle:
            runs.read_parameters(config.warm_start)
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
        return str(path.resolve().relative_to(Path(__file__).resolve().parent.parent))
    except ValueError:
        return str(path.resolve())


def make_vec_env(resolved: dict[str, Any], monitor_dir: Path | None, append: bool = False):
    """The training vector env: ``n_envs`` copies of :func:`agents.runs.make_env`'s chain (the
    monitor logs appended to with ``append``, as a resumed run does)."""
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
        monitor_kwargs={"override_existing": not append},
        vec_env_cls=SubprocVecEnv if resolved["vec_env"] == "subproc" else DummyVecEnv,
    )


class TrainingInterrupted(Exception):
    """Training stopped by SIGINT or SIGTERM; the run was saved (status ``"interrupted"``) in
    ``folder`` and ``parkour-train --resume folder`` continues it.

    Attributes:
        folder: the run folder.
        signal_name: ``"SIGINT"`` or ``"SIGTERM"``.
        env_steps: env steps done.
    """

    def __init__(self, folder: Path, signal_name: str, env_steps: int):
        super().__init__(f"{signal_name}: training stopped at {env_steps} env steps; saved the model, "
                         f"its config and the evaluations so far in {folder}; continue with "
                         f"parkour-train --resume {folder}")
        self.folder, self.signal_name, self.env_steps = folder, signal_name, env_steps


@contextlib.contextmanager
def _signals_stop_training():
    """While the block runs, SIGINT and SIGTERM set ``state["signal"]`` (training stops at its
    next env step and saves) instead of killing; a second one interrupts at once."""
    state: dict[str, str | None] = {"signal": None}

    def handler(signum, frame):
        if state["signal"] is not None:
            raise KeyboardInterrupt
        state["signal"] = signal.Signals(signum).name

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
    with atomic_path(folder / runs.EVALUATIONS_FILE) as tmp:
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
            with open(folder / "progress.log", "a") as log:
                log.write(line + "\n")
            if echo:
                print(line, file=sys.stderr, flush=True)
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
    status = runs.run_status(folder)
    if status in (None, "incomplete"):
        raise runs.RunFolderError(f"--resume {folder}: not a saved run of parkour-train "
                                  "(no model, config and summary yet)")
    resolved, summary = runs.read_config(folder), runs.read_summary(folder)
    missing = [k for k in ("timesteps", "n_envs", "env_id", "env_kwargs", "eval_env_kwargs",
                           "hyperparameters", "seed", "n_eval_episodes", "eval_freq") if k not in resolved]
    if missing or resolved["algo"] not in ALGOS:
        raise runs.RunFolderError(f"--resume {folder}: its config.yaml is not a parkour-train run's "
                                  f"(missing {', '.join(missing) or 'a trained algo'})")
    timesteps = (resolved["timesteps"] if config.timesteps is None
                 else _integer("timesteps", config.timesteps, 1))
    done = int(summary.get("env_steps", 0))
    if timesteps <= done:
        raise ValueError(f"--resume {folder}: it has {done} env steps already ({status}); ask for more "
                         f"with --timesteps")
    return {**resolved, "timesteps": timesteps, "checkpoint_every": resolved.get("checkpoint_every", 5),
            "vec_env": resolved.get("vec_env", "dummy")}, summary


def train(config: TrainConfig) -> Path:
    """Train one agent and write its run folder; returns the folder.

    SIGINT or SIGTERM stops training at the next env step: the model, its config, the
    evaluations and the summary (status ``"interrupted"``) are saved, then
    :class:`TrainingInterrupted` is raised. ``config.resume`` continues such a run in place.

    Raises:
        ValueError: for a bad setting; :class:`agents.runs.RunExistsError` if the folder exists;
            :class:`TrainingInterrupted` after a signal.
    """
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    if config.resume is not None:
        resolved, previous = _resume_settings(config)
        out = Path(config.resume)
    else:
        resolved, previous = resolve(config), {}
        out = (Path(config.out) if config.out is not None  # "" (an unset $OUT) is refused
               else Path("runs") / default_run_name(config.task, config.algo, config.seed))
        runs.check_output(out, config.force)
    algo, task = resolved["algo"], resolved["task"]
    if config.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError as exc:
            raise ValueError("--tensorboard needs the tensorboard package: pip install tensorboard") from exc
    # Build everything that can fail on a bad keyword before creating the folder.
    check_env = runs.make_env(task, resolved["env_kwargs"])
    kwargs = sb3_kwargs(algo, resolved["hyperparameters"], check_env.action_space.shape)
    check_env.close()
    runs.make_env(task, resolved["eval_env_kwargs"]).close()
    folder = out if config.resume is not None else runs.new_run_folder(out, force=config.force)
    done = int(previous.get("env_steps", 0))
    # A resumed run draws new episodes: its seeds move on by the env steps already done.
    seed = (resolved["seed"] + done) % (MAX_SEED + 1)
    train_env = make_vec_env({**resolved, "seed": seed}, folder / runs.MONITOR_DIR,
                             append=config.resume is not None)
    # No Monitor on the eval env: SB3's Monitor rounds episode returns to 6 decimals, and
    # evaluate_policy would report those (a bounce optimum is ~1e-11).
    eval_env = DummyVecEnv([functools.partial(
        runs.make_env, task, resolved["eval_env_kwargs"], resolved["seed"] + 10_000)])
    common = dict(seed=seed, verbose=config.verbose, device="cpu",
                  tensorboard_log=str(folder / runs.TENSORBOARD_DIR) if config.tensorboard else None)
    try:
        model = _model(config, resolved, folder, train_env, common, kwargs)
    except (TypeError, ValueError) as exc:  # a bad hyperparameter: leave no half-made run
        train_env.close()
        eval_env.close()
        if config.resume is None:
            shutil.rmtree(folder)
        if isinstance(exc, runs.RunFolderError):
            raise
        raise ValueError(f"bad hyperparameters for {algo}: {exc}") from exc
    model.num_timesteps = done
    n_eval, eval_freq = resolved["n_eval_episodes"], resolved["eval_freq"]
    history = (runs.load_evaluations(folder) if config.resume is not None else None) or {
        "timesteps": np.zeros(0, int), "results": np.zeros((0, n_eval)),
        "ep_lengths": np.zeros((0, n_eval), int)}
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
        runs.save_run(folder, model, resolved, summary(status, float(-np.mean(last))),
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
        try:
            with warnings.catch_warnings():
                # With --vec-env subproc the evaluation env is a DummyVecEnv on purpose (one env,
                # no processes); SB3 warns that the types differ, which nobody can act on.
                warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
                model.learn(resolved["timesteps"] - done, callback=callbacks, tb_log_name=f"{algo}",
                            reset_num_timesteps=config.resume is None)
            if state["signal"] is not None:
                save("interrupted")
                raise TrainingInterrupted(folder, state["signal"], int(model.num_timesteps))
            # Evaluate the model as saved. The callback's last evaluation may predate the last
            # gradient steps (off-policy algorithms train after the callback of their last env
            # step): an evaluation at the final step count is replaced, any other kept.
            history = _history(callback)
            returns, lengths = evaluate_policy(model, eval_env, n_eval, deterministic=True,
                                               return_episode_rewards=True, warn=False)
            keep = len(history["timesteps"]) - (len(history["timesteps"]) > 0
                                                and history["timesteps"][-1] == model.num_timesteps)
            _write_history(folder, {
                "timesteps": np.append(history["timesteps"][:keep], model.num_timesteps),
                "results": np.vstack([history["results"][:keep], [returns]]),
                "ep_lengths": np.vstack([history["ep_lengths"][:keep], [lengths]]),
            })
            runs.save_run(folder, model, resolved, summary("complete", float(-np.mean(returns))),
                          replay_buffer=off_policy)
        finally:
            shutil.rmtree(folder / ".sb3-eval", ignore_errors=True)
            train_env.close()
            eval_env.close()
    return folder


def _model(config: TrainConfig, resolved: dict, folder: Path, train_env, common: dict, kwargs: dict):
    """The model a run trains: fresh, warm-started from another run (its network and weights,
    this run's hyperparameters), or resumed (its own weights, optimizer states and replay
    buffer). Nothing is unpickled unless ``config.allow_pickle`` (warm start only)."""
    import stable_baselines3

    cls = getattr(stable_baselines3, runs.ALGO_CLASSES[resolved["algo"]])
    if config.resume is not None:
        model = runs.build_model(resolved, train_env, folder=folder, **common,
                                 **{k: v for k, v in kwargs.items() if k != "policy_kwargs"})
        params, variables = runs.read_parameters(folder)
        runs.set_weights(model, params, variables, folder, exact=True)
        if hasattr(model, "replay_buffer") and (folder / runs.REPLAY_BUFFER_FILE).is_file():
            runs.load_replay_buffer(model.replay_buffer, folder / runs.REPLAY_BUFFER_FILE)
        return model
    if config.warm_start is None:
        return cls(resolved["hyperparameters"].get("policy", "MlpPolicy"), train_env, **common, **kwargs)
    kwargs = {k: v for k, v in kwargs.items() if k != "policy_kwargs"}  # the saved network's
    if config.allow_pickle:
        model = cls.load(Path(config.warm_start) / runs.MODEL_FILE, env=train_env, **common, **kwargs)
    else:
        source = runs.read_config(config.warm_start)
        model = runs.build_model(source, train_env, folder=config.warm_start, **common, **kwargs)
        params, variables = runs.read_parameters(config.warm_start)
        runs.set_weights(model, params, variables, config.warm_start, exact=True)
    model.set_random_seed(common["seed"])
    return model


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
    group.add_argument("--no-progress", dest="progress", action="store_false")


def show_progress(flag: bool | None) -> bool:
    """The ``--progress`` flag, or whether stdout is a terminal when it was not given."""
    return sys.stdout.isatty() if flag is None else flag


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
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
    parser.add_argument("--verbose", type=int, default=0)
    return parser


#: The options ``--resume`` takes beside the run folder (the rest come from its config.yaml).
RESUME_OPTIONS = ("resume", "timesteps", "progress", "verbose")


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.resume is not None:
        given = [f"--{k.replace('_', '-')}" for k, v in vars(args).items()
                 if k not in RESUME_OPTIONS and v != parser.get_default(k)]
        if given:
            fail("parkour-train", f"--resume takes its settings from the run's config.yaml; drop "
                                  f"{', '.join(given)} (only --timesteps, --progress, --verbose go with it)")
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
            allow_pickle=args.allow_pickle,
        )
        folder = train(config)
    except TrainingInterrupted as exc:
        print(f"parkour-train: {exc}", file=sys.stderr)
        raise SystemExit(130) from None
    except (ValueError, FileExistsError) as exc:
        fail("parkour-train", str(exc))
    summary = json.loads((folder / runs.SUMMARY_FILE).read_text())
    resumed = f" (resumed {len(summary['resumed'])}x)" if summary.get("resumed") else ""
    print(f"{folder}: {summary['task']} {summary['algo']} seed {summary['seed']}: "
          f"{summary['env_steps']} env steps in {summary['wall_time']:.1f} s{resumed}, "
          f"final evaluation cost {summary['final_eval_cost']:.4g}")


if __name__ == "__main__":
    main()
