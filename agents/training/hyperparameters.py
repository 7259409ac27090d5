"""The hyperparameter files: ``agents/hyperparams/<algo>.yml``, in RL Baselines3 Zoo's format,
read and translated into stable-baselines3's constructor arguments (``parkour-train``,
``parkour-imitate``, ``parkour-tune`` and ``parkour-compare`` read them here).

The files (:func:`load_hyperparams`)
------------------------------------
Keyed by environment id, as RL Zoo looks them up: the entry of the task's id
(:data:`agents.common.envs.TASK_ENV_IDS`), else the ``default`` entry, whole (RL Zoo does not merge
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

import ast
import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.common import envs, run_folder, safe_yaml
from parkour_gym.files import not_a_file

ALGOS = ("ppo", "sac", "td3")
HYPERPARAMS_DIR = Path(__file__).parent.parent / "hyperparams"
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


def hyperparams_path(algo: str, conf_file: str | Path | None = None) -> Path:
    """``agents/hyperparams/<algo>.yml``, or ``conf_file`` (an RL Zoo-format file, as RL Zoo's
    ``--conf-file``); ``ValueError`` for an unknown algorithm or a missing file."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    if conf_file is None:
        return HYPERPARAMS_DIR / f"{algo}.yml"
    path = Path(conf_file)
    reason = not_a_file(path)
    if reason is not None:  # a folder or /dev/zero is named as such, and never read
        raise ValueError(f"--conf-file {path}: {reason}")
    return path


def _hyperparams_table(path: Path) -> dict:
    """An RL Zoo hyperparameter file as a mapping (safe YAML; one-line errors)."""
    try:
        table = safe_yaml.load_yaml(path.read_text()) or {}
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
        task: a task id (its env id :data:`agents.common.envs.TASK_ENV_IDS` is the key) or an env id
            (the key itself).
        overrides: keys that replace the entry's (``reward_scale=s``: the ``ScaleReward``
            wrapper's scale, added if the entry has none).
        conf_file: another RL Zoo-format file (``parkour-tune``'s result, say).

    Returns:
        A fresh dict in RL Zoo's keys (:func:`zoo_settings` translates them).

    Raises:
        ValueError: for an unknown algorithm, or an id with neither an entry nor ``default``.
    """
    env_id = envs.TASK_ENV_IDS.get(task, task)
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


#: The largest ``n_steps`` (PPO's rollout per env) and ``buffer_size`` (SAC's and TD3's replay
#: buffer) accepted: SB3 allocates them at once when the model is built (a rollout of ``2**20``
#: steps or a buffer of ``10**7`` transitions is some hundred MB to a GB on the project's
#: tasks), so a larger one is refused before the run folder is made, not by SB3 after it.
MAX_ROLLOUT_STEPS, MAX_BUFFER_SIZE = 2**20, 10**7

#: Ranges of the SB3 constructor arguments :func:`check_sb3_kwargs` checks: ``(kind, low, high,
#: low included, high included)``; ``kind`` ``int`` or ``float``; ``None``: unbounded.
RANGES = {
    "n_steps": ("int", 1, MAX_ROLLOUT_STEPS, True, True),
    "batch_size": ("int", 1, MAX_BUFFER_SIZE, True, True),
    "n_epochs": ("int", 1, 10**4, True, True), "buffer_size": ("int", 1, MAX_BUFFER_SIZE, True, True),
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

    cls = getattr(stable_baselines3, run_folder.ALGO_CLASSES[algo])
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

