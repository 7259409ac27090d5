"""The environment every agent sees: the one convention that training, imitation and evaluation
share.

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
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

import parkour_gym  # noqa: F401  (registers the systems, their tasks and environments)
from agents.common.wrappers import AgentActions, ScaleReward
from parkour_gym.tasks import TaskEntry, older_versions_quiet, task_entry, task_ids


def task_env_ids() -> dict[str, str]:
    """Task id -> environment id (its first version's, ``...-v0``), every registered task, read
    now (also as ``TASK_ENV_IDS``; ``TASK_IDS`` is :func:`parkour_gym.tasks.task_ids`)."""
    return {task: task_entry(task).env_id for task in task_ids()}


def version_env(task: str | TaskEntry, version: int | None) -> tuple[str, dict]:
    """The environment id of ``task``'s version ``version`` and that version's default keywords
    (``None``: the first version, ``...-v0``, the agents' default); ``ValueError`` naming the
    task's versions."""
    entry = entry_of(task)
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


def entry_of(task: str | TaskEntry) -> TaskEntry:
    """The door of a task id: its registered :class:`~parkour_gym.tasks.TaskEntry` (an entry
    passes as it is), else ``ValueError`` naming the registered tasks and how to load another
    (``--import``).

    The public functions here take either: a caller that holds an entry passes it on, so one id
    is looked up once, where it comes in (a command line, a user's call), not at every step.
    """
    return task if isinstance(task, TaskEntry) else task_entry(task)


def check_task(task: str | TaskEntry) -> str:
    """The id of ``task`` if it is registered (:func:`entry_of`)."""
    return entry_of(task).name


def base_env_kwargs(task: str | TaskEntry) -> dict:
    """The keywords every agent's env of ``task`` starts from: the action mode its system's
    convention names for agents (``{"action_mode": convention.agents_mode}``).

    Raises:
        ValueError: for an unknown task.
    """
    return resolve_env_kwargs(task)


def resolve_env_kwargs(task: str | TaskEntry, env_kwargs: dict | None = None) -> dict:
    """:func:`base_env_kwargs` of ``task`` updated with ``env_kwargs`` (idempotent)."""
    return {"action_mode": entry_of(task).convention.agents_mode, **(env_kwargs or {})}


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


def make_env(
    task: str | TaskEntry,
    env_kwargs: dict | None = None,
    seed: int | None = None,
    monitor_file: str | Path | None = None,
    reward_scale: float = 1.0,
) -> gym.Env:
    """The environment every agent and planner policy acts in (see the module docstring).

    Args:
        task: a registered task id (:func:`parkour_gym.tasks.task_ids`), or its entry.
        env_kwargs: keywords of ``gym.make`` (``start_noise``, the impact noise keyword,
            ``penalty``, ``n_impacts``, ...), on top of :func:`base_env_kwargs`.
        seed: if given, the env is reset once with it and its action space seeded.
        monitor_file: if given, a ``Monitor`` writes the true returns there.
        reward_scale: training-only reward multiplier (1 = none).

    Raises:
        ValueError: for an unknown task, or a keyword the env refuses (named with its message).
    """
    entry = entry_of(task)
    env_id = entry.env_id
    try:
        env = make_raw_env(env_id, **resolve_env_kwargs(entry, env_kwargs))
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
