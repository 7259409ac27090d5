"""Minari datasets of the project's policies: ``parkour-dataset``.

``parkour-dataset --env ParkourBot-Climb-v1 --policy mpc --episodes 100 --dataset-id
parkourbot/climb/mpc-v0`` flies ``--episodes`` episodes of a policy in the environment ``--env``
and writes them as a `Minari <https://minari.farama.org>`_ dataset into Minari's datasets folder
(``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``), so that ::

    dataset = minari.load_dataset("parkourbot/climb/mpc-v0")
    env = dataset.recover_environment()          # the same environment, noise included
    seed = next(dataset.storage.get_episode_metadata([0]))["seed"]
    env.reset(seed=seed)                         # then step dataset[0].actions: same rewards

What a dataset holds (one Minari episode per episode flown, HDF5 backend):

* ``observations`` float32 ``(T + 1, 2 n + 1)``, ``actions`` float32 ``(T, A)``, ``rewards``
  float64 ``(T,)`` (unscaled: ``-J`` summed), ``terminations``, ``truncations``; ``T`` the
  impacts flown (the failed one included);
* ``infos``: every key of the env's fixed info schema
  (:class:`~parkour_gym.envs.impact.ImpactEnv`), the reset's info first, ``(T + 1, ...)`` arrays
  of float64 or int64 (``failure`` an int code, names in the dataset metadata); no object dtype;
* per episode: ``seed`` (episode ``i`` has ``--seed + i``), and as episode metadata its ``cost``
  ``J``, ``impacts`` made and ``failure`` (the reason, ``""`` for none);
* the env spec (``gym.make``'s, of the raw env of ``--env``): its registered keywords, the
  condition's noise as keywords (``start_noise`` and the system's impact noise keyword, e.g.
  the ParkourBot's ``energy_noise``; a system without an impact-noise input: ``start_noise``
  alone, said in one line first) and any ``--env-kwargs``; the same spec is the evaluation
  env (``recover_environment(eval_env=True)``);
* dataset metadata ``parkour_dataset``: the writer, policy, condition, seeds, env id and
  keywords, the agents' action mode, the failure reasons.

Design:

* The actions are the raw env's (``--env``'s own action space, not the agents' ``[-1, 1]``):
  every policy acts in its own wrapped env (:class:`agents.runs.AgentActions` over the raw env),
  and :class:`EpisodeRecorder`, directly around ``gym.make``'s env and under that wrapper,
  records the action the raw env receives, cast to its float32 space and clipped to its bounds
  (what the env clips to anyway) *before* stepping, so the recorded action is exactly the
  applied one and a replay reproduces the rewards bit for bit.
* The planner policies and ``random`` act in the env's own action mode (rescaled); a run folder
  acts in the action mode it was trained in (its ``config.yaml``), converted by
  :class:`agents.runs.ActionModeWrapper` when that differs from the env's (its float64 action
  is then rounded to the env's float32 space before it is applied: ~1e-7 rad).
* The condition's noise is given to ``gym.make`` as keywords, not as reset options: Minari
  0.5.4 can store an episode's reset options, but ``recover_environment`` rebuilds the env from
  the spec alone, so with options a replay that resets with the seed only would draw no noise.
  ``reset(seed=s)`` of an env made with ``start_noise=s0, energy_noise=e`` draws exactly what
  ``reset(seed=s, options={"start_noise": s0, "energy_noise": e})`` draws, so the episodes are
  those of ``parkour-eval``'s condition with the same seeds.
* No jax: Minari's ``DataCollector`` (through ``EpisodeBuffer.add_step_data``) imports jax
  (``minari[create]``). The recorder keeps plain lists and builds each
  ``minari.data_collector.EpisodeBuffer`` whole, and :func:`minari.create_dataset_from_buffers`
  writes them; that path imports no jax. The ``datasets`` extra is ``minari[hdf5]`` (h5py) and
  pillow (Minari's storage modules import PIL without declaring it).

Interruptions and locks (issue 18): the command locks its :func:`work_folder` (a second
``parkour-dataset`` of the same id is refused with one line naming the first one's pid) and
keeps each episode there as it is flown. SIGINT or SIGTERM stops it with one line (exit 130 or
143), the episodes flown kept; the same command again flies only the rest (the episodes are
seeded, so the dataset is the uninterrupted one's). The dataset is written whole under the work
folder and moved to its id only when complete, so a killed command never leaves a half dataset
that Minari cannot load and ``--force`` refuses to replace.

:func:`replay_dataset` replays every episode in the recovered env (``parkour-dataset --check``
runs it after writing). :func:`agents.data.imitation.bc_from_dataset` clones a dataset's actions.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import json
import os
import re
import shutil
import sys
import time
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import parkour_gym  # noqa: F401  (registers the systems, their tasks and environments)
from agents.common import envs, models, run_folder
from agents.common.stopping import Stopped, check_stop, stop_on_signals
from agents.common.wrappers import AgentActions
from agents.evaluation.episodes import CONDITIONS, MAX_EPISODES, condition_options, noise_note, run_episode
from agents.evaluation.planner_policy import POLICY_NAMES as PLANNER_POLICIES
from agents.evaluation.planner_policy import PlannerPolicy
from parkour_gym.cli import ArgumentParser
from parkour_gym.files import atomic_path, atomic_write, folder_lock, load_json, overlapping_input
from parkour_gym.tasks import env_task

#: The policies by name (the planner policies' own list, then ``random``); anything else must be
#: a run folder.
POLICY_NAMES = (*PLANNER_POLICIES, "random")
#: The dataset metadata's line for each named policy.
DESCRIPTIONS = {"planner": "the open-loop planner", "mpc": "the receding-horizon planner",
                "robust-mpc": "the receding-horizon planner that plans under the noise",
                "adaptive-mpc": "the receding-horizon planner that fits its model to the impacts seen",
                "random": "uniform random actions"}
#: The dataset metadata key that marks a dataset this module wrote (``--force`` replaces only those).
METADATA_KEY = "parkour_dataset"
#: The writer named in that metadata.
WRITER = "parkour-dataset"
#: ``(namespace/)name-vN``: Minari's dataset id with the version required.
DATASET_ID_RE = re.compile(r"^(?:(?P<namespace>[-_\w][-_\w/]*[-_\w]+)/)?"
                           r"(?P<name>[-_\w]+?)-v(?P<version>\d+)$")
#: Minari's metadata warnings for fields left empty (author, email, permalink), which the
#: command records only when given.
_UNSET_METADATA = r"`(author|author_email|code_permalink)` is set to None"
#: The message for a missing extra.
MISSING_EXTRA = 'Minari is not installed; run `pip install "parkour-gym[datasets]"`'


class DatasetError(ValueError):
    """Bad input to the dataset writer (one line, for the command's exit 2)."""


def import_minari():
    """``minari``, or :class:`DatasetError` naming the ``datasets`` extra."""
    try:
        import minari
    except ImportError as exc:
        raise DatasetError(MISSING_EXTRA) from exc
    return minari


# -- checks ----------------------------------------------------------------------------------


def check_env_id(env_id: str) -> str:
    """The task of ``env_id`` (:func:`parkour_gym.tasks.env_task`), else :class:`DatasetError`
    naming the known ids and ``--import``."""
    try:
        return env_task(env_id)
    except ValueError as exc:
        raise DatasetError(str(exc)) from None


def check_dataset_id(dataset_id: str) -> str:
    """``dataset_id`` if it has the form ``(namespace/)name-vN``, else :class:`DatasetError`."""
    if DATASET_ID_RE.fullmatch(dataset_id):
        return dataset_id
    stem, dash, version = dataset_id.rpartition("-v")
    namespace, _, name = stem.rpartition("/")
    if not (dash and version.isdigit()):
        why = "it must end in -vVERSION (a number)"
    elif not re.fullmatch(r"[-_\w]+", name):
        why = f"its name {name!r} must be letters, digits, - and _ (at least one)"
    else:  # (Minari's namespace rule)
        why = (f"its namespace {namespace!r} must be at least 2 characters: letters, digits, -, _ "
               "and / (not at either end)")
    raise DatasetError(f"bad dataset id {dataset_id!r}: {why}; the form is NAMESPACE/NAME-vVERSION, "
                       "e.g. parkourbot/climb/mpc-v0")


def datasets_root() -> Path:
    """Minari's datasets folder: ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``
    (Minari's own rule; nothing is created)."""
    root = os.environ.get("MINARI_DATASETS_PATH")
    return Path(root) if root is not None else Path.home() / ".minari" / "datasets"


def check_datasets_root() -> Path:
    """:func:`datasets_root`, checked before any episode is flown: ``$MINARI_DATASETS_PATH``
    set must not be empty, and the datasets folder (or its nearest existing parent) and the
    folder beside it that :func:`work_folder` uses must be folders one can write in (not a file,
    not ``/proc`` or ``/sys``, not read-only): a file is made and removed in each to know.

    Raises:
        DatasetError: naming ``$MINARI_DATASETS_PATH`` (or the folder) and what is wrong.
    """
    import tempfile

    value = os.environ.get("MINARI_DATASETS_PATH")
    where = f"$MINARI_DATASETS_PATH {value!r}" if value is not None else str(datasets_root())
    if value is not None and not value.strip():
        raise DatasetError("$MINARI_DATASETS_PATH is set but empty: unset it (~/.minari/datasets) "
                           "or name a folder")
    root = datasets_root()
    for folder in dict.fromkeys([root, root.parent]):
        try:
            near = folder
            while not near.exists() and not near.is_symlink() and near != near.parent:
                near = near.parent
            if not near.is_dir():
                raise DatasetError(f"{where}: {near} is not a folder" + (
                    " (a file)" if near.is_file() else ""))
            resolved = near.resolve()
            if any(resolved == Path(p) or Path(p) in resolved.parents for p in ("/proc", "/sys")):
                raise DatasetError(f"{where}: {near} lies on a kernel file system; nothing can be "
                                   "written there")
            fd, probe = tempfile.mkstemp(prefix=".parkour-dataset-probe-", dir=near)
            os.close(fd)
            os.unlink(probe)
        except (OSError, RuntimeError) as exc:
            reason = getattr(exc, "strerror", None) or exc
            raise DatasetError(f"{where}: cannot write in {near} ({reason})") from None
    return root


def dataset_path(dataset_id: str) -> Path:
    """The folder of ``dataset_id`` in :func:`datasets_root`."""
    return datasets_root() / dataset_id


def work_folder(dataset_id: str) -> Path:
    """Where ``parkour-dataset`` keeps a dataset's work until it is whole: the episodes flown so
    far (``episodes/``, so that an interrupted command resumes) and the dataset being written
    (``staging/``, moved into :func:`dataset_path` when complete). A hidden sibling of
    :func:`datasets_root` (the same file system, outside Minari's listing)."""
    root = datasets_root()
    return root.parent / f".{root.name}.parkour-dataset" / dataset_id


def _save_episode(folder: Path, index: int, buffer, record: dict) -> None:
    """Keep episode ``index`` (its ``EpisodeBuffer`` as plain arrays, its record as JSON)."""
    check_stop()  # (a stop that compiled code swallowed mid-episode: the episode is not kept)
    arrays = {"observations": buffer.observations, "actions": buffer.actions,
              "rewards": np.asarray(buffer.rewards, dtype=float),
              "terminations": np.asarray(buffer.terminations, dtype=bool),
              "truncations": np.asarray(buffer.truncations, dtype=bool),
              **{f"info.{key}": value for key, value in buffer.infos.items()}}
    with atomic_path(folder / f"episode-{index:06d}.npz") as tmp:
        np.savez(tmp, **arrays)
    atomic_write(folder / f"episode-{index:06d}.json",
                 json.dumps({"seed": buffer.seed, "record": record}) + "\n")


#: The most bytes one step of a kept episode may hold (its observation, action, reward, flags
#: and infos: a few dozen numbers): an episode file is read only if it holds at most this per
#: step the env can take, so an npz bomb in the work folder is never read.
EPISODE_STEP_BYTES = 4096


def _kept_episodes(folder: Path, steps: int) -> list[tuple[Any, dict]]:
    """The episodes :func:`_save_episode` kept in ``folder``, 0, 1, ... up to the first missing
    or unreadable (one of more than ``steps`` steps' worth of bytes included)."""
    from minari.data_collector import EpisodeBuffer

    kept = []
    while True:
        stem = folder / f"episode-{len(kept):06d}"
        try:
            part = load_json(stem.with_suffix(".json"))
            arrays = run_folder.load_npz(stem.with_suffix(".npz"),
                                         steps * EPISODE_STEP_BYTES + run_folder.NPZ_SLACK_BYTES)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile):
            return kept
        infos = {key[len("info."):]: value for key, value in arrays.items() if key.startswith("info.")}
        kept.append((EpisodeBuffer(
            id=len(kept), seed=part["seed"], observations=arrays["observations"],
            actions=arrays["actions"], rewards=arrays["rewards"].tolist(),
            terminations=arrays["terminations"].tolist(), truncations=arrays["truncations"].tolist(),
            infos=infos), part["record"]))


def written_here(path: Path) -> bool:
    """Whether the dataset folder ``path`` holds a dataset this module wrote (its
    ``data/metadata.json`` has :data:`METADATA_KEY` with :data:`WRITER`)."""
    try:
        metadata = load_json(path / "data" / "metadata.json")
    except (OSError, ValueError):
        return False
    mark = metadata.get(METADATA_KEY)
    return isinstance(mark, dict) and mark.get("writer") == WRITER


def check_target(dataset_id: str, force: bool) -> Path:
    """The dataset's folder, if it is free, or (with ``force``) holds a dataset of this module.

    Raises:
        DatasetError: if the folder exists and ``force`` is off, or it holds something else.
    """
    path = dataset_path(dataset_id)
    if path.exists():
        if not force:
            raise DatasetError(f"dataset {dataset_id} already exists at {path}; choose another "
                               "--dataset-id or pass --force")
        if not written_here(path):
            raise DatasetError(f"{path} exists and was not written by {WRITER}; --force replaces "
                               "only datasets this command wrote")
        clash = overlapping_input(path)
        if clash is not None:
            raise DatasetError(f"--force refuses to replace {path}: it is, contains or lies inside "
                               f"the input {clash}")
    return path


# -- policies --------------------------------------------------------------------------------


class RandomPolicy:
    """Uniform actions on an action space, seeded per episode (:meth:`seed`); SB3's ``predict``."""

    def __init__(self, action_space: gym.spaces.Box):
        self.action_space = action_space

    def seed(self, seed: int) -> None:
        self.action_space.seed(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.action_space.sample(), state


@dataclass
class PolicySource:
    """A policy to record: one of :data:`POLICY_NAMES` or a run folder.

    Attributes:
        name: the spec as given.
        kind: ``planner``, ``random`` or ``learned``.
        action_mode: the action mode it acts in (``None``: the env's own).
        model: the SB3 model of a run folder.
        description: one line for the dataset's metadata.
    """

    name: str
    kind: str
    action_mode: str | None = None
    model: Any = None
    description: str = ""
    config: dict = field(default_factory=dict)

    def actor(self, env: gym.Env):
        """An object with SB3's ``predict`` acting in ``env`` (the wrapped env)."""
        if self.kind == "planner":
            return PlannerPolicy(env, self.name)
        if self.kind == "random":
            return RandomPolicy(env.action_space)
        return self.model


def load_policy(spec: str, env: gym.Env) -> PolicySource:
    """The policy ``spec`` for the raw env ``env`` (a made env of ``--env``).

    A run folder must be trained on ``env``'s task with the same number of impacts and optional
    action inputs (the same observations and actions); it acts in its training action mode.

    Raises:
        DatasetError: for a spec that is neither a policy name nor a compatible run folder.
    """
    if spec in POLICY_NAMES:
        kind = "random" if spec == "random" else "planner"
        return PolicySource(spec, kind, description=DESCRIPTIONS.get(spec, f"the planner policy {spec}"))
    if not run_folder.is_run_folder(spec):
        raise DatasetError(f"--policy {spec!r} is neither {', '.join(POLICY_NAMES)} nor a run "
                           f"folder (with {run_folder.MODEL_FILE} and {run_folder.CONFIG_FILE})")
    try:
        model, config, _ = models.load_run(spec)
    except (ValueError, OSError) as exc:
        raise DatasetError(f"--policy {spec}: {exc}") from exc
    base = env.unwrapped
    task = config.get("task")
    if task != base.task.name:
        raise DatasetError(f"--policy {spec} was trained on {task}, the env's task is {base.task.name}")
    try:
        trained = envs.make_env(task, config.get("env_kwargs"))
    except ValueError as exc:
        raise DatasetError(f"--policy {spec}: its training env cannot be made: {exc}") from exc
    tb = trained.unwrapped
    for what, mine, theirs in (("n_impacts", base.task.n_impacts, tb.task.n_impacts),
                               ("optional actions", base.optional_actions, tb.optional_actions),
                               ("observation shape", base.observation_space.shape,
                                model.observation_space.shape),
                               ("action shape", tb.action_space.shape, model.action_space.shape)):
        if mine != theirs:
            raise DatasetError(f"--policy {spec} was trained with {what} {theirs}, the env has {mine}")
    return PolicySource(spec, "learned", action_mode=tb.action_mode, model=model, config=config,
                        description=f"{config.get('algo')} run folder {spec}")


# -- recording -------------------------------------------------------------------------------


def _stack(values: list, key: str) -> np.ndarray:
    """``values`` as one array (float64 / int64 / float32 as given), never of object dtype."""
    array = np.asarray(values)
    if array.dtype.kind == "O":
        raise TypeError(f"info[{key!r}] does not stack into a numeric array")
    if array.dtype.kind == "b":
        return array
    if array.dtype.kind in "iu":
        return array.astype(np.int64)
    return array


class EpisodeRecorder(gym.Wrapper):
    """Record what the raw env sees: its observations, the actions it receives, rewards, infos.

    Sits directly around ``gym.make``'s env, under the policy's action wrappers. Each action is
    cast to the env's action space (its dtype, shape and bounds: the env clips to the same
    bounds) *before* it is applied, so the recorded action is exactly the applied one.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._clear()

    def _clear(self):
        self.observations, self.actions, self.rewards = [], [], []
        self.terminations, self.truncations, self.infos = [], [], []

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._clear()
        self.observations.append(np.asarray(obs))
        self.infos.append(info)
        return obs, info

    def step(self, action):
        space = self.env.action_space
        action = np.clip(np.asarray(action, dtype=space.dtype).reshape(space.shape), space.low, space.high)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.actions.append(action)
        self.observations.append(np.asarray(obs))
        self.rewards.append(float(reward))
        self.terminations.append(bool(terminated))
        self.truncations.append(bool(truncated))
        self.infos.append(info)
        return obs, reward, terminated, truncated, info

    def episode_buffer(self, episode_id: int, seed: int):
        """The episode so far as a ``minari.data_collector.EpisodeBuffer`` (built whole: no jax)."""
        from minari.data_collector import EpisodeBuffer

        keys = list(self.infos[0])
        for i, info in enumerate(self.infos):
            if list(info) != keys:
                raise ValueError(f"info keys changed at step {i}: {list(info)} != {keys}")
        infos = {key: _stack([info[key] for info in self.infos], key) for key in keys}
        return EpisodeBuffer(
            id=episode_id, seed=seed,
            observations=np.stack(self.observations).astype(self.env.observation_space.dtype),
            actions=np.stack(self.actions), rewards=list(self.rewards),
            terminations=list(self.terminations), truncations=list(self.truncations), infos=infos,
        )


@dataclass
class Collection:
    """Episodes flown for a dataset.

    Attributes:
        buffers: one ``EpisodeBuffer`` per episode.
        records: :func:`agents.evaluation.episodes.run_episode`'s record per episode (``cost``, ...).
        env_spec: the raw env's spec (what ``recover_environment`` makes).
        metadata: the dataset metadata under :data:`METADATA_KEY`.
        seconds: wall time of the episodes.
    """

    buffers: list
    records: list[dict]
    env_spec: Any
    metadata: dict
    seconds: float


def dataset_env_kwargs(env_id: str, condition: str = "nominal", env_kwargs: dict | None = None) -> dict:
    """The ``gym.make`` keywords of a dataset's env: the condition's noise
    (:func:`agents.evaluation.episodes.condition_options`) and ``env_kwargs``.

    Raises:
        DatasetError: for an unknown env or condition, or noise keywords in ``env_kwargs``.
    """
    task = check_env_id(env_id)
    if condition not in CONDITIONS:
        raise DatasetError(f"unknown condition {condition!r}; choose from {', '.join(CONDITIONS)}")
    noise = condition_options(task, condition)
    clash = sorted(set(noise) & set(env_kwargs or {}))
    if clash:
        raise DatasetError(f"--env-kwargs may not set {', '.join(clash)}: the condition sets the noise")
    return {**(env_kwargs or {}), **noise}


def make_dataset_env(env_id: str, condition: str = "nominal", env_kwargs: dict | None = None) -> gym.Env:
    """``gym.make(env_id, **dataset_env_kwargs(...))``: the raw env a dataset is recorded in.

    Raises:
        DatasetError: as :func:`dataset_env_kwargs`, or for a keyword the env refuses.
    """
    kwargs = dataset_env_kwargs(env_id, condition, env_kwargs)
    try:
        return envs.make_raw_env(env_id, **kwargs)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"bad environment keyword for {env_id}: {exc}") from exc


def collect(
    env_id: str,
    policy: str | PolicySource,
    n_episodes: int,
    condition: str = "nominal",
    seed: int = 0,
    env_kwargs: dict | None = None,
    progress=None,
    done: list | None = None,
    saved=None,
) -> Collection:
    """Fly ``n_episodes`` episodes of ``policy`` in ``env_id`` and record them.

    Args:
        env_id: a registered id (:data:`parkour_gym.ENV_IDS`).
        policy: ``planner``, ``mpc``, ``random``, a run folder, or a :func:`load_policy` result.
        n_episodes: episodes, at least 1.
        condition: a condition of :data:`agents.evaluation.episodes.CONDITIONS` (its noise becomes env
            keywords).
        seed: episode ``i`` is reset with seed ``seed + i`` (and ``random`` seeded with it).
        env_kwargs: more ``gym.make`` keywords (not the noise's).
        progress: ``progress(message)`` called now and then.
        done: the first episodes, already flown (``(EpisodeBuffer, record)`` pairs of an
            interrupted command): used as they are.
        saved: ``saved(i, buffer, record)`` after each episode flown now.

    Raises:
        DatasetError: for bad input.
    """
    if n_episodes < 1:
        raise DatasetError(f"--episodes must be >= 1, got {n_episodes}")
    if n_episodes > MAX_EPISODES:
        raise DatasetError(f"--episodes must be at most {MAX_EPISODES} (10**6), got {n_episodes}")
    raw = make_dataset_env(env_id, condition, env_kwargs)
    source = policy if isinstance(policy, PolicySource) else load_policy(policy, raw)
    recorder = EpisodeRecorder(raw)
    acting = AgentActions(recorder, source.action_mode or raw.unwrapped.action_mode)
    actor = source.actor(acting)
    buffers, records = [], []
    start = time.perf_counter()
    every = max(1, n_episodes // 10)
    done = list(done or [])[:n_episodes]
    for i in range(n_episodes):
        if i < len(done):
            buffers.append(done[i][0])
            records.append(done[i][1])
            continue
        if isinstance(actor, RandomPolicy):
            actor.seed(seed + i)
        record = run_episode(acting, actor, seed=seed + i)
        buffers.append(recorder.episode_buffer(i, seed + i))
        records.append(record)
        if saved is not None:
            saved(i, buffers[-1], record)
        if progress is not None and ((i + 1) % every == 0 or i + 1 == n_episodes):
            progress(f"{i + 1}/{n_episodes} episodes, mean J {np.mean([r['cost'] for r in records]):.4g} "
                     f"({time.perf_counter() - start:.1f} s)")
    seconds = time.perf_counter() - start
    base = raw.unwrapped
    metadata = {
        "writer": WRITER, "policy": source.name, "policy_description": source.description,
        "condition": condition, "seed": seed, "episodes": n_episodes, "env_id": env_id,
        "task": base.task.name, "env_kwargs": dataset_env_kwargs(env_id, condition, env_kwargs),
        "policy_action_mode": acting.action_mode,
        "actions": "the raw env's action space (gym.make(env_id, **env_kwargs)), as applied",
        "failure_reasons": list(base.failure_reasons),
        "parkour_gym_version": _version("parkour-gym"),
    }
    spec = raw.spec
    raw.close()
    return Collection(buffers, records, spec, metadata, seconds)


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def write_dataset(dataset_id: str, collection: Collection, force: bool = False,
                  author: str | None = None, author_email: str | None = None,
                  code_permalink: str | None = None):
    """Write ``collection`` as the Minari dataset ``dataset_id`` (HDF5); a ``MinariDataset``.

    The dataset is written whole into ``staging/`` of :func:`work_folder` and then moved into
    place, so a killed writer never leaves a half dataset at the id. With ``force``, an existing
    dataset of that id is replaced, only if this module wrote it.

    Raises:
        DatasetError: for a bad id, or an existing dataset (see :func:`check_target`).
    """
    minari = import_minari()
    path = check_target(check_dataset_id(dataset_id), force)
    work = work_folder(dataset_id)
    staging, replaced = work / "staging", work / "replaced"
    for leftover in (staging, replaced):  # a killed writer's
        if leftover.exists():
            shutil.rmtree(leftover)
    staging.mkdir(parents=True)
    meta = collection.metadata
    version = _version("parkour-gym")
    root = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(staging)
    try:
        with warnings.catch_warnings(), envs.older_versions_quiet():
            warnings.filterwarnings("ignore", message=_UNSET_METADATA, category=UserWarning)
            dataset = minari.create_dataset_from_buffers(
                dataset_id, collection.buffers, env=collection.env_spec, eval_env=collection.env_spec,
                algorithm_name=meta["policy"], author=author, author_email=author_email,
                code_permalink=code_permalink, data_format="hdf5",
                description=(f"{meta['policy_description']} on {meta['env_id']} "
                             f"{json.dumps(meta['env_kwargs'])}, condition {meta['condition']}, "
                             f"{meta['episodes']} episodes with seeds {meta['seed']}.."
                             f"{meta['seed'] + meta['episodes'] - 1}; actions in the raw env's space"),
                requirements=[f"parkour-gym>={version}"] if version else None,
            )
        storage = dataset.storage
        storage.update_metadata({METADATA_KEY: meta})
        storage.update_episode_metadata(
            [{"cost": float(r["cost"]), "impacts": int(r["impacts"]), "failure": r["failure"] or ""}
             for r in collection.records])
        del dataset, storage
    finally:
        if root is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = root
    if path.exists():  # (force, and checked: a dataset of this module's)
        os.replace(path, replaced)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.replace(staging / dataset_id, path)
    except OSError:  # another file system after all
        shutil.move(str(staging / dataset_id), str(path))
    for leftover in (staging, replaced):
        shutil.rmtree(leftover, ignore_errors=True)
    _remove_empty(work, datasets_root().parent)  # (kept while the command holds its lock)
    return minari.load_dataset(dataset_id)


def episode_seeds(dataset) -> list[int | None]:
    """The reset seed of every episode of a ``MinariDataset`` (``None`` where none is stored)."""
    return [m.get("seed") for m in dataset.storage.get_episode_metadata(dataset.episode_indices)]


def dataset_env_id(dataset) -> str:
    """The registered id of the env a dataset was recorded in: its env spec's id, registered
    with the same entry point (a dataset is data: its spec names no module to import), checked
    before any work (``parkour-imitate --dataset``); ``ValueError`` otherwise, one line."""
    spec = dataset.env_spec
    if spec is None:
        raise ValueError(f"dataset {dataset.id} has no env spec")
    env_id = envs.registered_env_id(spec.id, f"dataset {dataset.id}")
    if gym.spec(env_id).entry_point != spec.entry_point:
        raise ValueError(f"dataset {dataset.id}: its env spec's entry point {spec.entry_point!r} "
                         f"is not the entry point of {env_id} ({gym.spec(env_id).entry_point!r}); "
                         "it is never imported")
    return env_id


def recovered_env(dataset) -> gym.Env:
    """The env a dataset was recorded in, as ``dataset.recover_environment()`` makes it, but from
    the project's registry (:func:`dataset_env_id`), ``ValueError`` otherwise."""
    return envs.make_raw_env(dataset_env_id(dataset), **(dataset.env_spec.kwargs or {}))


def replay_dataset(dataset, env: gym.Env | None = None) -> list[dict]:
    """Replay every episode's actions in the recovered env, reset with the episode's seed.

    Args:
        dataset: a ``MinariDataset``.
        env: the env to replay in (default :func:`recovered_env`).

    Returns:
        One dict per episode: ``seed``, ``steps``, ``rewards_equal`` (the rewards reproduce
        exactly), ``observations_equal``, ``max_reward_error``.
    """
    own = env is None
    if own:
        env = recovered_env(dataset)
    results = []
    for episode, seed in zip(dataset.iterate_episodes(), episode_seeds(dataset), strict=True):
        obs, _ = env.reset(seed=seed)
        observations, rewards = [obs], []
        for action in episode.actions:
            obs, reward, *_ = env.step(action)
            observations.append(obs)
            rewards.append(float(reward))
        rewards = np.asarray(rewards)
        results.append({
            "seed": seed, "steps": len(episode),
            "rewards_equal": bool(np.array_equal(rewards, episode.rewards)),
            "observations_equal": bool(np.array_equal(np.stack(observations), episode.observations)),
            "max_reward_error": float(np.max(np.abs(rewards - episode.rewards))) if len(rewards) else 0.0,
        })
    if own:
        env.close()
    return results


# -- command line ----------------------------------------------------------------------------


def _remove_empty(folder: Path, top: Path) -> None:
    """Remove ``folder`` and its parents below ``top`` while they are empty."""
    folder, top = Path(os.path.abspath(folder)), Path(os.path.abspath(top))
    while folder != top and top in folder.parents:
        try:
            folder.rmdir()
        except OSError:
            return
        folder = folder.parent


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="parkour-dataset",
        description="Fly a policy's episodes in an environment and write them as a Minari dataset "
                    "(into $MINARI_DATASETS_PATH, else ~/.minari/datasets).")
    parser.add_import_option()
    parser.add_argument("--env", required=True, help="environment id, e.g. ParkourBot-Climb-v1")
    parser.add_argument("--policy", required=True,
                        help=f"{', '.join(POLICY_NAMES)} or a run folder")
    parser.add_argument("--episodes", type=int, required=True, help="episodes to record, 1 to 10**6")
    parser.add_argument("--dataset-id", required=True,
                        help="Minari dataset id NAMESPACE/NAME-vVERSION, e.g. parkourbot/climb/mpc-v0")
    parser.add_argument("--condition", default="nominal", choices=list(CONDITIONS),
                        help="parkour-eval's conditions: the noise, as env keywords")
    parser.add_argument("--seed", type=int, default=0, help="episode i is reset with seed SEED + i")
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE", help="more gym.make keywords")
    parser.add_force_option("the dataset of --dataset-id", dest="dataset_id")
    parser.add_argument("--check", action="store_true",
                        help="replay every episode in the recovered env after writing")
    parser.add_argument("--author", default=None, help="the dataset's author (Minari metadata)")
    parser.add_argument("--author-email", default=None, help="the author's e-mail (Minari metadata)")
    parser.add_argument("--code-permalink", default=None,
                        help="a link to the code that made it (Minari metadata)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def main(argv: list[str] | None = None) -> int:
    """``parkour-dataset``: see the module docstring."""
    from agents.training.train_cli import parse_key_values
    from parkour_gym.cli import fail

    args = build_parser().parse_args(argv)
    prog = "parkour-dataset"
    try:
        check_env_id(args.env)
        check_dataset_id(args.dataset_id)
        if args.episodes < 1:
            raise DatasetError(f"--episodes must be >= 1, got {args.episodes}")
        if args.episodes > MAX_EPISODES:
            raise DatasetError(f"--episodes must be at most {MAX_EPISODES} (10**6), got {args.episodes}")
        if args.seed < 0:
            raise DatasetError(f"--seed must be >= 0, got {args.seed}")
        check_datasets_root()
        import_minari()
        check_target(args.dataset_id, args.force)
        env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
        raw = make_dataset_env(args.env, args.condition, env_kwargs)
        source = load_policy(args.policy, raw)
        steps = raw.unwrapped.task.n_impacts + 1  # an episode's most steps, and observations
        raw.close()
    except ValueError as exc:  # DatasetError and parse_key_values' errors
        fail(prog, str(exc))
    progress = None if args.quiet else (lambda message: print(f"[{prog}] {message}", flush=True))
    note = noise_note(check_env_id(args.env), [args.condition], [args.policy])
    if note is not None and progress is not None:
        progress(note)
    settings = {"env": args.env, "policy": args.policy, "episodes": args.episodes,
                "condition": args.condition, "seed": args.seed, "env_kwargs": env_kwargs}
    work = work_folder(args.dataset_id)
    try:
        with stop_on_signals(), contextlib.ExitStack() as held:
            try:
                held.enter_context(folder_lock(work, prog))
            except FileExistsError as exc:
                fail(prog, str(exc))
            episodes = work / "episodes"
            try:
                kept = load_json(work / "settings.json") == settings
            except (OSError, ValueError):
                kept = False
            if not kept:
                shutil.rmtree(episodes, ignore_errors=True)
                episodes.mkdir(parents=True)
                atomic_write(work / "settings.json", json.dumps(settings) + "\n")
            done = _kept_episodes(episodes, steps) if kept else []
            if done and progress is not None:
                progress(f"resuming: {len(done)} episodes kept in {episodes}")
            collection = collect(args.env, source, args.episodes, args.condition, args.seed,
                                 env_kwargs, progress, done=done,
                                 saved=lambda i, buffer, record: _save_episode(episodes, i, buffer, record))
            check_stop()
            try:
                dataset = write_dataset(args.dataset_id, collection, args.force, args.author,
                                        args.author_email, args.code_permalink)
            except DatasetError as exc:
                fail(prog, str(exc))
            shutil.rmtree(episodes, ignore_errors=True)
            (work / "settings.json").unlink(missing_ok=True)
    except Stopped as stopped:  # (after a stop the signals stay ignored until the exit)
        count = len(list((work / "episodes").glob("episode-*.json")))
        print(f"{prog}: {stopped}: stopped; {count} of {args.episodes} episodes kept in "
              f"{work / 'episodes'}: re-run the same command to resume", file=sys.stderr)
        return 128 + stopped.signum
    _remove_empty(work, datasets_root().parent)
    costs = [r["cost"] for r in collection.records]
    failures = sum(r["failure"] is not None for r in collection.records)
    size = dataset.storage.metadata.get("dataset_size")
    print(f"wrote {args.dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps, "
          f"mean J {np.mean(costs):.4g}, {failures} failed, {size} MB at {dataset_path(args.dataset_id)} "
          f"({collection.seconds:.1f} s)")
    if args.check:
        results = replay_dataset(dataset)
        exact = sum(r["rewards_equal"] and r["observations_equal"] for r in results)
        worst = max(r["max_reward_error"] for r in results)
        print(f"replay: {exact}/{len(results)} episodes reproduce their rewards and observations "
              f"exactly (max reward error {worst:.3g})")
        if exact != len(results):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
