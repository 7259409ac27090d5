"""The SB3 model of a run folder: :func:`save_run` writes a model into one, :func:`load_run`
rebuilds it from its ``config.yaml`` (:func:`build_model`) and reads only its tensors
(:func:`read_parameters`), never the pickled data; ``--allow-pickle`` is the one way around.
The folder's format is :mod:`agents.common.run_folder`.
"""

from __future__ import annotations

import importlib
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.common.envs import make_env
from agents.common.run_folder import (
    ALGO_CLASSES,
    CONFIG_FILE,
    EVALUATIONS_FILE,
    MODEL_FILE,
    REPLAY_BUFFER_FILE,
    SUMMARY_FILE,
    SUMMARY_KEYS,
    RunFolderError,
    load_evaluations,
    plain,
    read_config,
    read_summary,
    save_replay_buffer,
)
from parkour_gym.files import atomic_path, atomic_write
from parkour_gym.threads import set_torch_threads

#: Where the classes a ``policy_kwargs`` may name are looked up when a model is rebuilt (never
#: imported from a name a file gives).
CLASS_HOMES = ("torch.nn", "torch.optim", "stable_baselines3.common.torch_layers")


def save_run(
    folder: str | Path,
    model,
    config: dict[str, Any],
    summary: dict[str, Any],
    evaluations: dict[str, np.ndarray] | None = None,
    replay_buffer: bool = False,
) -> Path:
    """Write ``model.zip``, ``config.yaml`` (with its ``model`` section), ``summary.json`` (and
    ``evaluations.npz``, ``replay_buffer.npz``), each atomically.

    The folder must come from :func:`new_run_folder` (training writes ``monitor/`` and
    ``evaluations.npz`` there while it runs).

    Args:
        folder: the run folder.
        model: an SB3 model (``.save``).
        config: the resolved configuration (see the module docstring); plain YAML types. Its
            ``model`` key is set here (:func:`model_section`): what :func:`load_run` rebuilds the
            model from.
        summary: at least :data:`SUMMARY_KEYS`; ``status`` defaults to ``"complete"``.
        evaluations: an evaluation history ``{"timesteps", "results", "ep_lengths"}`` to write.
        replay_buffer: also write the model's replay buffer (:func:`save_replay_buffer`).

    Raises:
        ValueError: if ``summary`` lacks a key of :data:`SUMMARY_KEYS`.
    """
    folder = Path(folder)
    missing = [key for key in SUMMARY_KEYS if key not in summary]
    if missing:
        raise ValueError(f"summary lacks {missing}")
    summary = {**summary, "status": summary.get("status", "complete")}
    with atomic_path(folder / MODEL_FILE) as tmp:
        model.save(tmp)
    if replay_buffer and getattr(model, "replay_buffer", None) is not None:
        save_replay_buffer(model.replay_buffer, folder / REPLAY_BUFFER_FILE)
    if evaluations is not None:
        with atomic_path(folder / EVALUATIONS_FILE) as tmp:
            np.savez(tmp, **{k: np.asarray(v) for k, v in evaluations.items()})
    atomic_write(folder / CONFIG_FILE,
                 yaml.safe_dump(plain({**config, "model": model_section(model)}), sort_keys=False))
    atomic_write(folder / SUMMARY_FILE, json.dumps(plain(summary), indent=2) + "\n")
    return folder


def model_section(model) -> dict[str, Any]:
    """The ``model`` section of ``config.yaml``: what rebuilds ``model``'s network without
    unpickling anything.

    Returns:
        ``{"class": "PPO", "policy": "MlpPolicy", "policy_kwargs": {...}}``, the classes in
        ``policy_kwargs`` (``activation_fn``, ...) written as ``"torch.nn.Tanh"`` (a name in
        :data:`CLASS_HOMES`); ``rebuildable: false`` if one is not (a custom class: only
        ``--allow-pickle`` loads such a run).
    """
    aliases = {cls: name for name, cls in model.policy_aliases.items()}
    policy = aliases.get(type(model.policy))
    try:
        kwargs, rebuildable = _plain_classes(model.policy_kwargs), policy is not None
    except TypeError:
        kwargs, rebuildable = {}, False
    return {"class": type(model).__name__, "policy": policy, "policy_kwargs": kwargs,
            "rebuildable": rebuildable}


def _plain_classes(value):
    """``value`` with each class replaced by its name in :data:`CLASS_HOMES`; ``TypeError`` for a
    class found in none."""
    if isinstance(value, dict):
        return {str(k): _plain_classes(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain_classes(v) for v in value]
    if isinstance(value, type):
        for home in CLASS_HOMES:
            if getattr(importlib.import_module(home), value.__name__, None) is value:
                return f"{home}.{value.__name__}"
        raise TypeError(f"{value} is not a class of {', '.join(CLASS_HOMES)}")
    return plain(value)


def _class_names(value, where: str):
    """The inverse of :func:`_plain_classes` for the keys that name classes (``*_fn``,
    ``*_class``): a name is looked up in :data:`CLASS_HOMES` only."""
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if (key.endswith("_fn") or key.endswith("_class")) and isinstance(item, str):
                home, _, name = item.rpartition(".")
                found = getattr(importlib.import_module(home), name, None) if home in CLASS_HOMES else None
                if not isinstance(found, type):
                    raise RunFolderError(f"{where}: policy_kwargs.{key} = {item!r} is not a class of "
                                         f"{', '.join(CLASS_HOMES)}")
                out[key] = found
            else:
                out[key] = _class_names(item, where)
        return out
    if isinstance(value, list):
        return [_class_names(v, where) for v in value]
    return value


#: The ``.pth`` entries of an SB3 ``model.zip`` that each class saves (its
#: ``_get_torch_save_params`` state dicts) and may be read; every other entry (another
#: ``*.pth``, the pickled ``data``) is never read.
MODEL_ENTRIES = {
    "PPO": ("policy", "policy.optimizer"),
    "SAC": ("policy", "actor.optimizer", "critic.optimizer", "ent_coef_optimizer"),
    "TD3": ("policy", "actor.optimizer", "critic.optimizer"),
}
#: SB3's entry of extra tensors (SAC's ``log_ent_coef``).
VARIABLES_ENTRY = "pytorch_variables"
#: The largest uncompressed size of one ``model.zip`` entry read when no model gives a bound
#: (:func:`entry_limit`), checked from the zip's directory before reading: the project's
#: networks are a few MB.
MAX_MODEL_ENTRY_BYTES = 256 * 2**20


def entry_limit(model) -> int:
    """The largest ``model.zip`` entry ``model`` may load: 3x its tensors' bytes (an Adam
    optimizer's state is 2x the parameters it steps) + 1 MiB of framing."""
    import torch

    tensors = [*model.policy.state_dict().values()]
    size = sum(t.numel() * t.element_size() for t in tensors if isinstance(t, torch.Tensor))
    return 3 * size + 2**20


def read_parameters(folder: str | Path, device: str = "cpu", model_file: str = MODEL_FILE,
                    names=None, max_bytes: int | None = None) -> tuple[dict, dict]:
    """The tensors of a run's ``model.zip`` without unpickling code: only the ``.pth`` entries
    named (``names``, default every entry of :data:`MODEL_ENTRIES`, and
    :data:`VARIABLES_ENTRY`), each read with ``torch.load(weights_only=True)`` after its size in
    the zip's directory is checked against ``max_bytes`` (default
    :data:`MAX_MODEL_ENTRY_BYTES`; :func:`entry_limit` of the rebuilt model). The pickled
    ``data`` entry and any other entry are never read.

    Returns:
        ``(params, pytorch_variables)``: state dicts by name (``"policy"``,
        ``"policy.optimizer"``, ...) and extra tensors (SAC's ``log_ent_coef``).

    Raises:
        RunFolderError: if ``model.zip`` is missing, not a zip, has an entry larger than the
            bound, or lacks the policy's weights.
    """
    import io

    import torch

    path = Path(folder) / model_file
    if not path.is_file():
        raise RunFolderError(f"{Path(folder)} has no {model_file}")
    if names is None:
        names = {name for entries in MODEL_ENTRIES.values() for name in entries} | {VARIABLES_ENTRY}
    limit = MAX_MODEL_ENTRY_BYTES if max_bytes is None else int(max_bytes)
    params, variables = {}, {}
    try:
        with zipfile.ZipFile(path) as archive:
            directory = {info.filename: info for info in archive.infolist()}
            for name in sorted(set(names)):
                info = directory.get(f"{name}.pth")
                if info is None:
                    continue
                if info.file_size > limit:
                    raise RunFolderError(f"{path}: its entry {info.filename} holds {info.file_size} "
                                         f"bytes, more than the {limit} bytes the run's network "
                                         "needs; refused")
                with archive.open(info) as handle:
                    loaded = torch.load(io.BytesIO(handle.read(limit + 1)), map_location=device,
                                        weights_only=True)
                if name == VARIABLES_ENTRY:
                    variables = loaded if isinstance(loaded, dict) else {}
                else:
                    params[name] = loaded
    except RunFolderError:
        raise
    except Exception as exc:  # zip, torch and pickle each raise their own kinds on a corrupt file
        raise RunFolderError(f"{path}: not a readable SB3 model ({type(exc).__name__}: "
                             f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''})") from None
    if not isinstance(params.get("policy"), dict):
        raise RunFolderError(f"{path}: has no policy weights (policy.pth)")
    return params, variables


def build_model(config: dict[str, Any], env, device: str = "cpu", folder: str | Path = "", **kwargs):
    """A fresh SB3 model of a run's class and policy network (its ``config.yaml``'s ``model``
    section) on ``env``, with the constructor's ``kwargs`` (the run's hyperparameters, when
    training continues).

    Raises:
        RunFolderError: if the config has no usable ``model`` section.
    """
    import stable_baselines3

    where = f"{Path(folder) / CONFIG_FILE}"
    section = config.get("model")
    if not isinstance(section, dict) or not section.get("policy"):
        raise RunFolderError(f"{where}: has no model section (written by an older parkour-gym?); "
                             "re-run it, or load its model.zip with --allow-pickle, which executes "
                             "code inside the file")
    if not section.get("rebuildable", True):
        raise RunFolderError(f"{where}: its policy uses a custom class; only --allow-pickle loads it, "
                             "which executes code inside model.zip")
    name = ALGO_CLASSES[config["algo"]]
    if section.get("class") != name:
        raise RunFolderError(f"{where}: model class {section.get('class')!r} does not match algo "
                             f"{config['algo']!r} ({name})")
    policy_kwargs = _class_names(section.get("policy_kwargs") or {}, where)
    cls = getattr(stable_baselines3, name)
    if section["policy"] not in cls.policy_aliases:
        raise RunFolderError(f"{where}: unknown policy {section['policy']!r} for {name}")
    return cls(section["policy"], env, device=device, **{**kwargs, "policy_kwargs": policy_kwargs})


#: SB3's default networks of an ``MlpPolicy`` (``net_arch`` unset): PPO's ``dict(pi=[64, 64],
#: vf=[64, 64])``, SAC's ``[256, 256]``, TD3's ``[400, 300]``.
DEFAULT_NET_ARCH = {"PPO": [64, 64], "SAC": [256, 256], "TD3": [400, 300]}

#: Bytes of one network parameter while it trains: float32 weights, their gradients and Adam's
#: two moments.
TRAINED_PARAMETER_BYTES = 4 * 4


def memory_estimate(algo: str, kwargs: dict[str, Any], observation_space, action_space,
                    n_envs: int) -> dict[str, int]:
    """Bytes an SB3 model of ``algo`` built with the constructor keywords ``kwargs`` (their
    defaults where unset) on ``n_envs`` envs of these spaces allocates, by part: ``buffer`` (PPO's
    rollout buffer: ``n_steps x n_envs`` observations, actions and SB3's 6 float32 scalars per
    step; SAC's and TD3's replay buffer: ``buffer_size`` transitions of 2 observations (one with
    ``optimize_memory_usage``), an action and 3 float32 scalars), ``network`` (the parameters of
    every network the policy builds from ``policy_kwargs``' ``net_arch``, the observation and
    action sizes, :data:`TRAINED_PARAMETER_BYTES` each, a target network's 4 bytes each) and
    ``activations`` (one minibatch of ``batch_size`` through every layer, forward and backward,
    float32). An estimate: SB3's own, torch's and Python's overheads come on top."""
    import inspect

    import stable_baselines3

    name = ALGO_CLASSES[algo]
    defaults = inspect.signature(getattr(stable_baselines3, name).__init__).parameters

    def setting(key):
        value = kwargs.get(key, defaults[key].default)
        return value if isinstance(value, int) and not isinstance(value, bool) else defaults[key].default

    obs = int(np.prod(observation_space.shape))
    act = int(np.prod(action_space.shape))
    obs_bytes, act_bytes = observation_space.dtype.itemsize, action_space.dtype.itemsize
    policy_kwargs = kwargs.get("policy_kwargs") or {}
    arch = policy_kwargs.get("net_arch", DEFAULT_NET_ARCH[name])
    first, second = ("pi", "vf") if name == "PPO" else ("pi", "qf")
    if isinstance(arch, dict):
        pi, other = _widths(arch.get(first, [])), _widths(arch.get(second, []))
    else:
        pi = other = _widths(arch)
    if name == "PPO":
        buffer = setting("n_steps") * n_envs * (obs * obs_bytes + act * act_bytes + 6 * 4)
        trained = _mlp(obs, pi, act) + act + _mlp(obs, other, 1)  # + log_std
        target, layers = 0, [*pi, act, *other, 1]
    else:
        transitions = max(setting("buffer_size") // n_envs, 1) * n_envs
        observations = 1 if kwargs.get("optimize_memory_usage") else 2
        buffer = transitions * (observations * obs * obs_bytes + act * act_bytes + 3 * 4)
        n_critics = policy_kwargs.get("n_critics", 2)
        n_critics = n_critics if isinstance(n_critics, int) and n_critics > 0 else 2
        critics = n_critics * _mlp(obs + act, other, 1)
        actor = _mlp(obs, pi, 2 * act if name == "SAC" else act)  # SAC: mean and log std
        trained = actor + critics
        target = critics + (actor if name == "TD3" else 0)
        layers = [*pi, act] + 2 * n_critics * [*other, 1]
    return {"buffer": int(buffer),
            "network": int(TRAINED_PARAMETER_BYTES * trained + 4 * target),
            "activations": int(2 * 4 * setting("batch_size") * sum(layers))}


def _widths(value) -> list[int]:
    """A ``net_arch`` list's layer widths (what is not a list of integers >= 0 counts none: SB3
    refuses it when the model is built)."""
    if isinstance(value, list | tuple) and all(isinstance(v, int) and not isinstance(v, bool)
                                               and v >= 0 for v in value):
        return list(value)
    return []


def _mlp(inputs: int, hidden: list[int], outputs: int) -> int:
    """Parameters (weights and biases) of an MLP ``inputs -> hidden... -> outputs``."""
    sizes = [inputs, *hidden, outputs]
    return sum((a + 1) * b for a, b in zip(sizes, sizes[1:], strict=False))


def check_memory(algo: str, kwargs: dict[str, Any], observation_space, action_space,
                 n_envs: int, copies: int = 1) -> None:
    """Refuse, before anything is allocated, a model whose :func:`memory_estimate` (``copies``
    times: the JAX backend's SB3 model and each seed's rollout and network beside it) exceeds
    the memory available (:func:`planners.available_memory`, as the planners check theirs;
    estimates under :data:`planners.UNCHECKED_BYTES` are not checked).

    Raises:
        ValueError: one line with the estimate, its parts and the memory available.
    """
    from planners import UNCHECKED_BYTES, available_memory

    parts = {k: copies * v for k, v in
             memory_estimate(algo, kwargs, observation_space, action_space, n_envs).items()}
    need = sum(parts.values())
    if need < UNCHECKED_BYTES:
        return
    have = available_memory()
    if have is not None and need > have:
        what = {"buffer": "the rollout buffer" if ALGO_CLASSES[algo] == "PPO" else "the replay buffer",
                "network": "the network", "activations": "a minibatch's activations"}
        shown = ", ".join(f"{what[k]} {v / 2**30:.3g} GiB" for k, v in parts.items())
        times = f" ({copies} copies)" if copies > 1 else ""
        raise ValueError(
            f"{ALGO_CLASSES[algo]}{times} needs about {need / 2**30:.3g} GiB ({shown}), more than the "
            f"{have / 2**30:.3g} GiB of memory available; use a smaller n_steps x n_envs, "
            "buffer_size, net_arch or batch_size")


def set_weights(model, params: dict, variables: dict, folder: str | Path = "",
                exact: bool = False) -> None:
    """Load :func:`read_parameters`' tensors into ``model``: the policy (and, with ``exact``,
    every optimizer state and variable the model has, as SB3's ``load`` does).

    Raises:
        RunFolderError: if the weights do not fit the model's network.
    """
    from stable_baselines3.common.save_util import recursive_setattr

    names, variable_names = model._get_torch_save_params()
    chosen = {k: v for k, v in params.items() if k in names} if exact else {"policy": params["policy"]}
    try:
        model.set_parameters(chosen, exact_match=exact, device=model.device)
        if exact:
            for name in variable_names:
                if name in variables:
                    recursive_setattr(model, f"{name}.data", variables[name].data)
    except (RuntimeError, ValueError, KeyError) as exc:
        raise RunFolderError(f"{Path(folder) / MODEL_FILE}: its weights do not fit the network its "
                             f"config.yaml describes ({str(exc).splitlines()[0]})") from None


def load_run(folder: str | Path, device: str = "cpu", allow_pickle: bool = False):
    """Load a run folder: ``(model, config, summary)``, without executing anything in it.

    The model is rebuilt from ``config.yaml`` (:func:`build_model`, on the task's agent env)
    and its weights read from ``model.zip``'s tensor entries (:func:`read_parameters`);
    ``model.zip``'s pickled entries are never read. With ``allow_pickle``, ``model.zip`` is
    loaded with SB3's ``load`` instead, which unpickles, and so runs, code inside the file: only
    for a run you trust whose policy the config cannot describe (a custom class).

    Raises:
        RunFolderError: naming the missing or corrupt piece (config, summary, model).
    """
    folder = Path(folder)
    config = read_config(folder)
    summary = read_summary(folder)
    set_torch_threads()  # an evaluation worker: one intra-op thread (parkour_gym.threads)
    load_evaluations(folder)  # a corrupt history is named now, not when a figure needs it
    if allow_pickle:
        import stable_baselines3

        if not (folder / MODEL_FILE).is_file():
            raise RunFolderError(f"{folder} has no {MODEL_FILE}")
        cls = getattr(stable_baselines3, ALGO_CLASSES[config["algo"]])
        model = cls.load(folder / MODEL_FILE, device=device)
        return model, config, summary
    if not (folder / MODEL_FILE).is_file():
        raise RunFolderError(f"{folder} has no {MODEL_FILE}")
    try:
        env = make_env(config["task"], config.get("eval_env_kwargs") or config.get("env_kwargs"))
    except ValueError as exc:
        raise RunFolderError(f"{folder / CONFIG_FILE}: {exc}") from None
    extra = {"buffer_size": 1} if ALGO_CLASSES[config["algo"]] in ("SAC", "TD3") else {}
    try:
        model = build_model(config, env, device, folder, **extra)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, RunFolderError):
            raise
        raise RunFolderError(f"{folder / CONFIG_FILE}: its model section does not build "
                             f"({str(exc).splitlines()[0]})") from None
    params, variables = read_parameters(folder, device, names=("policy", VARIABLES_ENTRY),
                                        max_bytes=entry_limit(model))
    set_weights(model, params, variables, folder)
    return model, config, summary
