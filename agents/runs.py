"""Run folders and the environment every agent sees: the contract between training, imitation
and evaluation.

The wrapped environment
-----------------------
:func:`make_env` builds the one environment convention all policies act in (learned agents,
the planner policies, imitation), for any registered task of any system:

1. ``gym.make(TASK_ENV_IDS[task], **resolve_env_kwargs(task, env_kwargs))``: the task's raw
   environment (:class:`~parkour_gym.envs.impact.ImpactEnv`) in the action mode its system's
   convention names for agents (:func:`base_env_kwargs`: ``convention.agents_mode``, e.g. the
   ParkourBot's ``"toward_wall"``, the angle below the horizontal toward the wall ahead; another
   system's default mode). ``env_kwargs`` may override ``action_mode``;
2. optionally :class:`stable_baselines3.common.monitor.Monitor` (episode returns and lengths
   to a csv, when ``monitor_file`` is given; SB3 rounds the returns to 6 decimals there);
3. :class:`AgentActions`: the action rescaled to ``[-1, 1]`` (SB3's recommendation for
   continuous actions), component by component from the raw action box
   ``[layout.low, layout.high]`` (a :class:`gymnasium.wrappers.RescaleAction`);
4. only in training and only when ``reward_scale != 1``: :class:`ScaleReward`, multiplying
   every reward by ``reward_scale``. Evaluation never scales: it reports the true ``J``.

Steps 3 and 4 are :func:`wrap_env`. The hyperparameter files (``agents/hyperparams/<algo>.yml``,
in RL Baselines3 Zoo's format) name the same two wrappers under ``env_wrapper``
(``agents.runs.AgentActions: {action_mode: ...}``, ``agents.runs.ScaleReward: {scale: ...}``),
so that ``python -m rl_zoo3.train`` builds this chain too: there the env is made in its id's
default action mode and :class:`AgentActions` converts from the agents' mode
(:class:`ActionModeWrapper`) before rescaling.

So a policy's action is ``a in [-1, 1]^A``. The one home of the map between an action and the
system's inputs is the env's :class:`~parkour_gym.actions.ActionLayout`
(``env.unwrapped.layout``: which inputs the components set, their ranges, the mirroring of an
action mode); the only extra step here is step 3's affine map. :func:`inputs_from_action` and
:func:`action_from_inputs` compose the two: for the ParkourBot's wrapped env the first
component ``a`` applies the paper's ``theta = phi`` moving right and ``pi - phi`` moving left,
``phi = (a + 1) pi / 4``; with ``energy_action=True`` the second component is the energy input
rescaled from ``energy_bounds``.

The run folder
--------------
One run (training or imitation) writes one folder, never overwritten (:func:`new_run_folder`
raises :class:`RunExistsError` unless ``force``, and ``force`` replaces only a folder that
carries the project's marker :data:`MARKER_FILE`, ``.parkour-gym.json``, which every output
folder of the project gets):

=====================  ======================================================================
``model.zip``          the SB3 model (``model.save``); imitation runs save a PPO model.
                       :func:`load_run` reads only its tensors (never its pickled data)
``config.yaml``        the resolved configuration, with the ``model`` section that rebuilds
                       the network (:func:`model_section`): ``task, algo, seed, env_kwargs,
                       hyperparameters, timesteps, n_envs`` (+ ``vec_env``, ``env_id``,
                       ``reward_scale``, ``eval_freq``, ``n_eval_episodes``,
                       ``eval_env_kwargs``, ...); training runs also name the RL Zoo file
                       and entry read (``hyperparams_file``, ``hyperparams_entry``), and
                       ``hyperparameters`` is that entry in RL Zoo's keys, overrides applied
``evaluations.npz``    the evaluation history in SB3 ``EvalCallback`` format: ``timesteps (E,)``
                       env steps, ``results (E, n_eval)`` episode returns ``-J`` (true, never
                       scaled; float32 per step), ``ep_lengths (E, n_eval)``
``monitor/``           Monitor csv logs of the training envs (``<rank>.monitor.csv``: returns
                       of the training env, its penalty, unscaled, rounded to 6 decimals)
``summary.json``       ``task, algo, seed, env_steps, wall_time, final_eval_cost, status``
                       (+ extras; :data:`STATUSES`)
``replay_buffer.npz``  SAC and TD3: the replay buffer's filled rows (``--resume`` reads it)
``tensorboard/``       optional
=====================  ======================================================================

``algo`` is ``"ppo"``, ``"sac"``, ``"td3"``, or ``"bc"`` / ``"dagger"`` for imitation (a
PPO model). :func:`load_run` returns ``(model, config, summary)`` for any of them.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import math
import warnings
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import parkour_gym  # noqa: F401  (registers the systems, their tasks and environments)
from parkour_gym.actions import ActionLayout
from parkour_gym.files import (  # noqa: F401  (RunExistsError, check_output: re-exported)
    MARKER_FILE,
    RunExistsError,
    atomic_path,
    atomic_write,
    check_output,
    new_folder,
    read_marker,
)
from parkour_gym.plugins import IMPORT_HINT
from parkour_gym.tasks import task_entry, task_ids
from parkour_gym.threads import set_torch_threads


def task_env_ids() -> dict[str, str]:
    """Task id -> environment id (its first version's, ``...-v0``), every registered task, read
    now (also as ``TASK_ENV_IDS``; ``TASK_IDS`` is :func:`parkour_gym.tasks.task_ids`)."""
    return {task: task_entry(task).env_id for task in task_ids()}


def version_env(task: str, version: int | None) -> tuple[str, dict]:
    """The environment id of ``task``'s version ``version`` and that version's default keywords
    (``None``: the first version, ``...-v0``, the agents' default); ``ValueError`` naming the
    task's versions."""
    entry = task_entry(check_task(task))
    ids = list(entry.env_ids)
    if version is None:
        return entry.env_id, {}
    if isinstance(version, bool) or not isinstance(version, int) or not 0 <= version < len(ids):
        raise ValueError(f"env version {version!r}: {task} has versions 0-{len(ids) - 1} "
                         f"({', '.join(ids)})")
    return ids[version], dict(entry.env_ids[ids[version]])


def __getattr__(name: str):
    """``TASK_ENV_IDS`` (:func:`task_env_ids`) and ``TASK_IDS`` (the registered task ids), read
    from the registry when asked: import order does not decide which tasks they hold."""
    if name == "TASK_ENV_IDS":
        return task_env_ids()
    if name == "TASK_IDS":
        return task_ids()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

#: ``algo`` name -> the SB3 class its ``model.zip`` loads with.
ALGO_CLASSES = {"ppo": "PPO", "sac": "SAC", "td3": "TD3", "bc": "PPO", "dagger": "PPO"}

#: Files of a run folder.
MODEL_FILE, CONFIG_FILE, SUMMARY_FILE = "model.zip", "config.yaml", "summary.json"
EVALUATIONS_FILE, MONITOR_DIR, TENSORBOARD_DIR = "evaluations.npz", "monitor", "tensorboard"

#: Keys every ``summary.json`` has.
SUMMARY_KEYS = ("task", "algo", "seed", "env_steps", "wall_time", "final_eval_cost")


class ScaleReward(gym.RewardWrapper):
    """Multiply every reward by ``scale`` (training only; the evaluation reports the true J).

    Args:
        env: the env (in :func:`make_env`'s chain, outside the ``Monitor``, so that the monitor
            logs the true returns).
        scale: the factor, a finite number > 0.
    """

    def __init__(self, env: gym.Env, scale: float):
        super().__init__(env)
        scale = float(scale)
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"ScaleReward: scale must be a finite number > 0, got {scale}")
        self.scale = scale

    def reward(self, reward):
        return self.scale * reward


class ActionModeWrapper(gym.ActionWrapper):
    """Act in another action mode of the env's system than the one the env was made with.

    An action of mode ``action_mode`` (e.g. the ParkourBot's ``"toward_wall"``) is turned into
    the input values it sets at the current state (its :class:`~parkour_gym.actions.ActionLayout`,
    clipped to its range), then into the env's own action for those values (the env's layout),
    so ``gym.make("ParkourBot-Climb-v0")`` (the paper's mode) behaves as if made with
    ``action_mode="toward_wall"``. The state comes from ``info["state"]`` of the last ``reset``
    or ``step`` (the mirrored modes read their side from it).

    Args:
        env: an :class:`~parkour_gym.envs.impact.ImpactEnv` (possibly wrapped, e.g. monitored).
        action_mode: a mode of the env's system convention.

    Raises:
        ValueError: for a mode the system does not have.
    """

    def __init__(self, env: gym.Env, action_mode: str):
        super().__init__(env)
        base = env.unwrapped
        self.action_mode = action_mode
        self.layout = ActionLayout(base.convention, base.task.system, action_mode,
                                   base.optional_actions)
        self.action_space = gym.spaces.Box(np.array(self.layout.low, np.float32),
                                           np.array(self.layout.high, np.float32), dtype=np.float32)
        self._state = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._state = [float(v) for v in info["state"]]
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self._state = [float(v) for v in info["state"]]
        return obs, reward, terminated, truncated, info

    def action(self, action):
        if self._state is None:
            raise RuntimeError("step() called before reset(); call reset()")
        values = self.layout.to_inputs([float(a) for a in np.ravel(action)], self._state)
        # float64, not the env's float32: a float32 angle may round past the range's end
        return np.asarray(self.env.unwrapped.layout.from_inputs(values, self._state), dtype=float)


class AgentActions(gym.wrappers.RescaleAction):
    """The agents' action convention on a made env: the action mode ``action_mode``, rescaled to
    ``[-1, 1]`` component by component (:func:`make_env`'s step 3).

    Where the env was made in that mode (as :func:`make_env` makes it) this is exactly
    ``RescaleAction(env, float32(-1), float32(1))``; otherwise :class:`ActionModeWrapper`
    converts first (what an RL Zoo run on an id whose default mode differs gets).

    Args:
        env: an :class:`~parkour_gym.envs.impact.ImpactEnv`, possibly wrapped.
        action_mode: the agents' mode (default: the system convention's ``agents_mode``, the
            ParkourBot's ``"toward_wall"``).
    """

    def __init__(self, env: gym.Env, action_mode: str | None = None):
        base = env.unwrapped
        mode = base.convention.agents_mode if action_mode is None else action_mode
        self.action_mode = mode
        inner = env if mode == base.action_mode else ActionModeWrapper(env, mode)
        super().__init__(inner, np.float32(-1.0), np.float32(1.0))


# -- the wrapped environment -----------------------------------------------------------------


def check_task(task: str) -> str:
    """``task`` if it is registered, else ``ValueError`` naming the registered tasks and how to
    load another (``--import``)."""
    return task_entry(task).name


def base_env_kwargs(task: str) -> dict:
    """The keywords every agent's env of ``task`` starts from: the action mode its system's
    convention names for agents (``{"action_mode": convention.agents_mode}``).

    Raises:
        ValueError: for an unknown task.
    """
    return {"action_mode": task_entry(check_task(task)).convention.agents_mode}


def resolve_env_kwargs(task: str, env_kwargs: dict | None = None) -> dict:
    """:func:`base_env_kwargs` of ``task`` updated with ``env_kwargs`` (idempotent)."""
    return {**base_env_kwargs(task), **(env_kwargs or {})}


def registered_env_id(env_id, source: str = "") -> str:
    """``env_id`` if it is one of the project's registered ids (the built-in systems' and the
    ``--import``ed ones'), else ``ValueError`` naming ``source`` (the file it was read from).

    An id read from a file is looked up, never imported: Gymnasium's ``module:Env`` syntax would
    import ``module`` from a string someone else wrote (a run's ``config.yaml``, a Minari
    dataset's env spec, an RL Zoo folder's name).
    """
    from parkour_gym.tasks import env_ids

    where = f"{source}: " if source else ""
    if not isinstance(env_id, str) or ":" in env_id:
        raise ValueError(f"{where}environment id {env_id!r} names a module to import; only the "
                         "registered ids are used (load your own system's module with --import)")
    if env_id not in env_ids():
        raise ValueError(f"{where}unknown environment id {env_id!r}; known: "
                         f"{', '.join(env_ids())} (load your own system's module with --import)")
    return env_id


def make_raw_env(env_id: str, **kwargs) -> gym.Env:
    """``gym.make(env_id, **kwargs)`` of a registered id (:func:`registered_env_id`), without
    Gymnasium's "out of date, upgrade to v1" warning for the ``-v0`` ids the agents use on
    purpose (the paper's convention, so that results reproduce; a user of the CLIs cannot act
    on that warning)."""
    registered_env_id(env_id)
    with older_versions_quiet():
        return gym.make(env_id, **kwargs)


@contextlib.contextmanager
def older_versions_quiet():
    """Inside: no Gymnasium "is out of date, consider upgrading" warning (the agents make the
    older versions on purpose: the paper's convention, or a version compared with the newest)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*is out of date\. You should consider",
                                category=DeprecationWarning)
        yield


def make_env(
    task: str,
    env_kwargs: dict | None = None,
    seed: int | None = None,
    monitor_file: str | Path | None = None,
    reward_scale: float = 1.0,
) -> gym.Env:
    """The environment every agent and planner policy acts in (see the module docstring).

    Args:
        task: a registered task id (:func:`parkour_gym.tasks.task_ids`).
        env_kwargs: keywords of ``gym.make`` (``start_noise``, the impact noise keyword,
            ``penalty``, ``n_impacts``, ...), on top of :func:`base_env_kwargs`.
        seed: if given, the env is reset once with it and its action space seeded.
        monitor_file: if given, a ``Monitor`` writes the true returns there.
        reward_scale: training-only reward multiplier (1 = none).

    Raises:
        ValueError: for an unknown task, or a keyword the env refuses (named with its message).
    """
    env_id = task_entry(check_task(task)).env_id
    try:
        env = make_raw_env(env_id, **resolve_env_kwargs(task, env_kwargs))
    except (TypeError, ValueError) as exc:  # an unknown keyword, or a bad value
        raise ValueError(f"bad environment keyword for {env_id}: {exc}") from exc
    if monitor_file is not None:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env, str(monitor_file))
    env = wrap_env(env, reward_scale)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def wrap_env(env: gym.Env, reward_scale: float = 1.0) -> gym.Env:
    """Steps 3 and 4 of :func:`make_env` on an already made (and monitored) env: the
    :class:`AgentActions` of the env's own action mode, then :class:`ScaleReward` unless
    ``reward_scale`` is 1."""
    env = AgentActions(env, env.unwrapped.action_mode)
    if reward_scale != 1.0:
        env = ScaleReward(env, reward_scale)
    return env


def _action_boxes(env: gym.Env) -> tuple[np.ndarray, ...]:
    """``(inner low, inner high, outer low, outer high, rescaled)``: the unwrapped env's action
    box, ``env``'s, and the components an affine map joins (both boxes bounded)."""
    inner, outer = env.unwrapped.action_space, env.action_space
    low, high = inner.low.astype(float), inner.high.astype(float)
    out_low, out_high = outer.low.astype(float), outer.high.astype(float)
    rescaled = np.isfinite(low) & np.isfinite(high) & np.isfinite(out_low) & np.isfinite(out_high)
    return low, high, out_low, out_high, rescaled


def action_from_inputs(env: gym.Env, values, x) -> np.ndarray:
    """The action of ``env`` (possibly wrapped) that applies the input ``values`` at state ``x``.

    Args:
        env: an :class:`~parkour_gym.envs.impact.ImpactEnv`, possibly wrapped by affine
            action rescalings (:func:`make_env`'s :class:`AgentActions`, in the env's own mode).
        values: one value per action component, in the units of the inputs the layout's
            components set (``env.unwrapped.layout.inputs``: the ParkourBot's paper angle
            ``theta``, radians clockwise from ``+q1``, then its energy with ``energy_action``).
        x: the state before the flight, ``n`` numbers (a mirrored mode reads its side from it).

    Returns:
        float32, shape ``env.action_space.shape``: the raw env's action
        (``env.unwrapped.action_from_inputs``: ``layout.from_inputs``, and for a ``-v2`` env the
        inverse of its feasible map at its coming impact), then the affine map from the raw
        env's action box to ``env``'s (the identity where a box is unbounded), clipped to
        ``env.action_space``. A value outside the range maps outside ``[-1, 1]`` first and is
        clipped, as the env would clip it.
    """
    action = np.asarray(env.unwrapped.action_from_inputs(values, x), dtype=float)
    if env.action_space is env.unwrapped.action_space:  # no rescaling wrapper: clip only
        box = env.action_space
        return np.minimum(np.maximum(action, box.low), box.high).astype(np.float32)  # clip
    low, high, out_low, out_high, rescaled = _action_boxes(env)
    with np.errstate(all="ignore"):
        mapped = np.clip(out_low + (action - low) * (out_high - out_low) / (high - low),
                         out_low, out_high)
    return np.where(rescaled, mapped, action).astype(np.float32)


def inputs_from_action(env: gym.Env, action, x) -> list[float]:
    """The input values (the layout's inputs) that ``env``'s action applies at state ``x``.

    The inverse of :func:`action_from_inputs`: the affine map back to the raw env's action box,
    then ``env.unwrapped.inputs_from_action`` (which clips to the raw box, as the env does).
    """
    a = np.asarray(action, dtype=float).reshape(-1)
    low, high, out_low, out_high, rescaled = _action_boxes(env)
    with np.errstate(all="ignore"):
        mapped = low + (a - out_low) * (high - low) / (out_high - out_low)
    raw = np.where(rescaled, mapped, a)
    return env.unwrapped.inputs_from_action(raw.tolist(), [float(v) for v in x])


# -- run folders -----------------------------------------------------------------------------


def new_run_folder(folder: str | Path, force: bool = False) -> Path:
    """Create ``folder`` (and its ``monitor/``) for a new run, as :func:`new_folder`.

    Raises:
        RunExistsError: if ``folder`` exists and is not empty, unless ``force``.
    """
    folder = new_folder(folder, force, kind="run")
    (folder / MONITOR_DIR).mkdir()
    return folder


#: ``summary.json``'s ``status``: a finished run, one stopped by SIGINT/SIGTERM (resumable), a
#: periodic checkpoint of a run still going or killed (resumable), one whose training made its
#: parameters non-finite (saved as it stood; not resumable).
STATUSES = ("complete", "interrupted", "checkpoint", "diverged")
#: Off-policy runs' replay buffer (``--resume`` continues with it): plain arrays.
REPLAY_BUFFER_FILE = "replay_buffer.npz"
#: The arrays of an SB3 ``ReplayBuffer`` that :func:`save_replay_buffer` keeps.
REPLAY_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
#: Where the classes a ``policy_kwargs`` may name are looked up when a model is rebuilt (never
#: imported from a name a file gives).
CLASS_HOMES = ("torch.nn", "torch.optim", "stable_baselines3.common.torch_layers")


class RunFolderError(ValueError):
    """A run folder with a missing or corrupt piece (the message names the file and what is wrong)."""


# -- the one YAML loader of files someone else wrote -----------------------------------------

#: The most YAML nodes the aliases (``*name``, and ``<<: *name`` merges) of one document may add
#: by repeating what they name: a file whose aliases would expand past it (a "billion laughs"
#: alias bomb, or an alias inside the very node it names) is refused before anything is built
#: from it. The project's own files use a handful of aliases (``yaml.safe_dump`` writes one
#: where two keys share an object).
MAX_YAML_ALIAS_NODES = 10_000


class YAMLAliasBomb(yaml.YAMLError):
    """A YAML document whose aliases expand past :data:`MAX_YAML_ALIAS_NODES` (or into themselves)."""


class BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that counts what its aliases expand to (:data:`MAX_YAML_ALIAS_NODES`).

    The one loader of every YAML file the project reads that someone else may have written (a
    run's ``config.yaml``, hyperparameter and search-space files, RL Zoo's ``config.yml`` and
    ``args.yml``): :func:`load_yaml`. The size of a node (1 per scalar, sequence or mapping,
    plus its children's) is computed once when it is complete, so counting costs as much as
    reading.
    """

    def __init__(self, stream):
        super().__init__(stream)
        self._sizes: dict[int, int] = {}
        self._expanded = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            anchor = self.peek_event().anchor
            target = self.anchors.get(anchor)
            if target is not None:
                size = self._sizes.get(id(target))
                if size is None:
                    raise YAMLAliasBomb(f"the alias *{anchor} lies inside the node it names "
                                        "(a document that never ends); refused")
                self._expanded += size
                if self._expanded > MAX_YAML_ALIAS_NODES:
                    raise YAMLAliasBomb(f"its aliases expand past {MAX_YAML_ALIAS_NODES} nodes (an "
                                        "alias bomb?); refused")
            return super().compose_node(parent, index)
        node = super().compose_node(parent, index)
        if id(node) not in self._sizes:
            if isinstance(node, yaml.MappingNode):
                children = [item for pair in node.value for item in pair]
            elif isinstance(node, yaml.SequenceNode):
                children = node.value
            else:
                children = []
            self._sizes[id(node)] = 1 + sum(self._sizes.get(id(child), 1) for child in children)
        return node


def load_yaml(text: str, loader: type[BoundedLoader] = BoundedLoader):
    """``text`` read as safe YAML by ``loader`` (:class:`BoundedLoader` or a subclass).

    Raises:
        yaml.YAMLError: for invalid YAML, or :class:`YAMLAliasBomb` for aliases past the bound.
    """
    return yaml.load(text, Loader=loader)  # noqa: S506  (a SafeLoader subclass)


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
                 yaml.safe_dump(_plain({**config, "model": model_section(model)}), sort_keys=False))
    atomic_write(folder / SUMMARY_FILE, json.dumps(_plain(summary), indent=2) + "\n")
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
    return _plain(value)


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


def save_replay_buffer(buffer, path: str | Path) -> None:
    """Write an SB3 replay buffer's filled rows and position (``pos``, ``full``) to ``path`` as a
    plain ``.npz`` (read back with ``allow_pickle=False``)."""
    rows = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {name: getattr(buffer, name)[:rows] for name in REPLAY_ARRAYS
              if isinstance(getattr(buffer, name, None), np.ndarray)}
    with atomic_path(path) as tmp:
        np.savez(tmp, pos=np.int64(buffer.pos), full=np.bool_(buffer.full), **arrays)


def load_replay_buffer(buffer, path: str | Path) -> None:
    """Fill ``buffer`` (same size and spaces) from :func:`save_replay_buffer`'s file.

    Raises:
        RunFolderError: if the file is corrupt or its arrays do not fit ``buffer``.
    """
    path = Path(path)
    if not path.is_file():
        raise RunFolderError(f"{path}: no such file; the run's replay buffer is missing (resuming "
                             "would start from an empty buffer)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise RunFolderError(f"{path}: not a readable replay buffer ({exc})") from None
    held = [name for name in REPLAY_ARRAYS if isinstance(getattr(buffer, name, None), np.ndarray)]
    for name in ("pos", "full", *held):
        if name not in arrays:
            raise RunFolderError(f"{path}: lacks the array {name!r}")
    pos, full = arrays["pos"], arrays["full"]
    size = int(buffer.buffer_size)
    # The arrays' shapes first: a file from a buffer of another size or other spaces is told as
    # such (its pos may well lie past this buffer's end: that is the size, not a corrupt pos).
    for name in held:
        target = getattr(buffer, name)
        if arrays[name].ndim < 1 or arrays[name].shape[1:] != target.shape[1:] or len(arrays[name]) > size:
            raise RunFolderError(f"{path}: {name} has shape {arrays[name].shape}; the run's buffer "
                                 f"{target.shape} holds at most {size} rows of shape {target.shape[1:]}")
    # SB3's ReplayBuffer.add wraps pos to 0 when it reaches buffer_size (and sets full), so a
    # saved pos is always in [0, buffer_size).
    if pos.shape != () or pos.dtype.kind not in "iu" or not 0 <= int(pos) < max(size, 1):
        raise RunFolderError(f"{path}: pos must be an integer in [0, {size}), got {_shown(pos.tolist())}")
    if full.shape != () or full.dtype.kind != "b":
        raise RunFolderError(f"{path}: full must be a boolean, got {_shown(full.tolist())}")
    rows = size if bool(full) else int(pos)
    for name in held:
        target = getattr(buffer, name)
        if arrays[name].shape[1:] != target.shape[1:] or len(arrays[name]) != rows:
            raise RunFolderError(f"{path}: {name} has shape {arrays[name].shape}; pos {int(pos)} and "
                                 f"full {bool(full)} of the run's buffer {target.shape} need {rows} rows")
        if arrays[name].dtype.kind not in "iufb":
            raise RunFolderError(f"{path}: {name} must hold numbers, got dtype {arrays[name].dtype}")
    for name in held:
        getattr(buffer, name)[:rows] = arrays[name]
    buffer.pos, buffer.full = int(pos), bool(full)


def is_run_folder(path: str | Path) -> bool:
    """Whether ``path`` holds a saved run (``model.zip`` and ``config.yaml``)."""
    path = Path(path)
    return (path / MODEL_FILE).is_file() and (path / CONFIG_FILE).is_file()


def run_status(folder: str | Path) -> str | None:
    """What ``folder`` holds: ``"complete"``, ``"interrupted"``, ``"checkpoint"``, ``"diverged"`` (its
    ``summary.json``'s status), ``"incomplete"`` (a run folder of the project's with no readable
    summary: a run still going, or killed before its first checkpoint), or ``None`` (no run)."""
    folder = Path(folder)
    if not folder.is_dir() or read_marker(folder) is None:
        return None
    try:
        summary = json.loads((folder / SUMMARY_FILE).read_text())
    except (OSError, ValueError):
        return "incomplete"
    status = summary.get("status", "complete") if isinstance(summary, dict) else None
    return status if status in STATUSES and is_run_folder(folder) else "incomplete"


def read_config(folder: str | Path) -> dict[str, Any]:
    """A run folder's ``config.yaml``, checked: a mapping with a registered ``task`` and a known
    ``algo``.

    Raises:
        RunFolderError: naming the folder and what is missing or corrupt.
    """
    folder = Path(folder)
    path = folder / CONFIG_FILE
    if not folder.is_dir():
        raise RunFolderError(f"{folder} is not a run folder (no such folder)")
    if not path.is_file():
        raise RunFolderError(f"{folder} is not a run folder: it has no {CONFIG_FILE}")
    try:
        config = load_yaml(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RunFolderError(f"{path}: not valid YAML ({reason})") from None
    if not isinstance(config, dict):
        raise RunFolderError(f"{path}: expected a mapping of settings, got {type(config).__name__}")
    for key in ("task", "algo"):
        if key not in config:
            raise RunFolderError(f"{path}: has no {key!r}")
    if config["task"] not in task_ids():
        raise RunFolderError(f"{path}: unknown task {config['task']!r}; known: {', '.join(task_ids())} "
                             f"({IMPORT_HINT})")
    if config["algo"] not in ALGO_CLASSES:
        raise RunFolderError(f"{path}: unknown algo {config['algo']!r}; expected one of "
                             f"{', '.join(ALGO_CLASSES)}")
    for key in ("env_kwargs", "eval_env_kwargs", "hyperparameters", "model"):
        if config.get(key) is not None and not isinstance(config[key], dict):
            raise RunFolderError(f"{path}: {key} must be a mapping, got {_shown(config[key])}")
    for key, (low, high) in CONFIG_INTEGERS.items():
        value = config.get(key)
        if value is not None and not _is_integer(value, low, high):
            raise RunFolderError(f"{path}: {key} must be an integer in [{low}, {high}], got "
                                 f"{_shown(value)}")
    for key in ("env_kwargs", "eval_env_kwargs"):
        if (config.get(key) or {}).get("n_impacts") is not None:
            from parkour_gym.tasks import check_count

            try:
                check_count(config[key]["n_impacts"])
            except ValueError as exc:
                raise RunFolderError(f"{path}: {key}.{exc}") from None
    return config


#: The integer settings of ``config.yaml`` and their ranges (``n_envs``: ``parkour-train``'s
#: own bound), checked by :func:`read_config` before anything is built from them.
CONFIG_INTEGERS = {"seed": (0, 2**32 - 1), "timesteps": (0, 10**12), "n_envs": (1, 1024),
                   "eval_freq": (0, 10**12), "n_eval_episodes": (1, 10**6),
                   "checkpoint_every": (0, 10**12)}


def _is_integer(value, low, high) -> bool:
    return (not isinstance(value, bool) and isinstance(value, int | np.integer)
            and low <= value <= high)


def _shown(value) -> str:
    """``repr(value)``, cut to 60 characters (a message stays one short line)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def read_summary(folder: str | Path) -> dict[str, Any]:
    """A run folder's ``summary.json`` (``{}`` if it has none).

    Raises:
        RunFolderError: if it is not a JSON object.
    """
    path = Path(folder) / SUMMARY_FILE
    if not path.is_file():
        return {}
    try:
        summary = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise RunFolderError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(summary, dict):
        raise RunFolderError(f"{path}: expected a JSON object, got {type(summary).__name__}")
    for key, kinds in (("task", str), ("algo", str), ("status", str)):
        if summary.get(key) is not None and not isinstance(summary[key], kinds):
            raise RunFolderError(f"{path}: {key} must be a string, got {_shown(summary[key])}")
    if summary.get("status") is not None and summary["status"] not in STATUSES:
        raise RunFolderError(f"{path}: status must be one of {', '.join(STATUSES)}, got "
                             f"{_shown(summary['status'])}")
    for key, (low, high) in (("seed", (0, 2**32 - 1)), ("env_steps", (0, 10**15))):
        if summary.get(key) is not None and not _is_integer(summary[key], low, high):
            raise RunFolderError(f"{path}: {key} must be an integer in [{low}, {high}], got "
                                 f"{_shown(summary[key])}")
    for key in ("wall_time", "final_eval_cost"):
        value = summary.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise RunFolderError(f"{path}: {key} must be a number, got {_shown(value)}")
    return summary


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


def load_evaluations(folder: str | Path) -> dict[str, np.ndarray] | None:
    """The run's ``evaluations.npz`` as a dict, or ``None`` if it has none.

    Raises:
        RunFolderError: if the file is corrupt or lacks SB3's keys.
    """
    path = Path(folder) / EVALUATIONS_FILE
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            history = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise RunFolderError(f"{path}: not a readable evaluation history ({exc})") from None
    missing = [key for key in ("timesteps", "results", "ep_lengths") if key not in history]
    if missing:
        raise RunFolderError(f"{path}: lacks {', '.join(missing)}")
    for key in ("timesteps", "results", "ep_lengths"):
        if history[key].dtype.kind not in "iuf":
            raise RunFolderError(f"{path}: {key} must hold numbers, got dtype {history[key].dtype}")
    timesteps, results, lengths = history["timesteps"], history["results"], history["ep_lengths"]
    evaluations = len(timesteps) if timesteps.ndim == 1 else -1
    if evaluations == 0 and results.size == 0 and lengths.size == 0:
        return history
    if evaluations < 0 or results.ndim != 2 or results.shape[0] != evaluations:
        raise RunFolderError(f"{path}: timesteps must have shape (E,) and results (E, episodes), "
                             f"got {timesteps.shape} and {results.shape}")
    if lengths.shape != results.shape:
        raise RunFolderError(f"{path}: ep_lengths has shape {lengths.shape}, results {results.shape}")
    if not (np.isfinite(timesteps).all() and (timesteps >= 0).all()):
        raise RunFolderError(f"{path}: timesteps must be finite env step counts >= 0")
    return history


def _plain(value):
    """``value`` with numpy scalars/arrays and tuples turned into plain YAML/JSON types."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value
