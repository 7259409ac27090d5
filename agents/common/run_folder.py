"""The run-folder format: the contract between training, imitation and evaluation.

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

:func:`agents.common.models.save_run` writes a run folder and
:func:`agents.common.models.load_run` reads one back (the model rebuilt, never unpickled);
this module holds the format itself: its files, the checked readers of its plain pieces and
the replay buffer.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.common.safe_yaml import load_yaml
from parkour_gym.files import atomic_path, load_json, new_folder, read_marker
from parkour_gym.plugins import IMPORT_HINT
from parkour_gym.tasks import task_ids

#: ``algo`` name -> the SB3 class its ``model.zip`` loads with.
ALGO_CLASSES = {"ppo": "PPO", "sac": "SAC", "td3": "TD3", "bc": "PPO", "dagger": "PPO"}

#: Files of a run folder.
MODEL_FILE, CONFIG_FILE, SUMMARY_FILE = "model.zip", "config.yaml", "summary.json"
EVALUATIONS_FILE, MONITOR_DIR, TENSORBOARD_DIR = "evaluations.npz", "monitor", "tensorboard"

#: Keys every ``summary.json`` has.
SUMMARY_KEYS = ("task", "algo", "seed", "env_steps", "wall_time", "final_eval_cost")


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

class RunFolderError(ValueError):
    """A run folder with a missing or corrupt piece (the message names the file and what is wrong)."""



#: What an ``.npz`` file holds besides its arrays' data (headers, small scalars such as a replay
#: buffer's ``pos`` and ``full``): :func:`load_npz`'s bound is the data plus this.
NPZ_SLACK_BYTES = 2**20
#: The most an ``evaluations.npz`` may hold uncompressed: SB3's ``timesteps``, ``results`` and
#: ``ep_lengths``, 8 bytes per evaluation and 16 per episode evaluated (a million evaluations
#: of 40 episodes fit): an npz bomb is refused before it is read.
MAX_EVALUATIONS_BYTES = 2**26


def load_npz(path: str | Path, max_bytes: int) -> dict[str, np.ndarray]:
    """The arrays of the ``.npz`` file ``path`` (``np.savez``'s), each read only once its size is
    known to fit: the zip's directory says how many bytes its entries hold uncompressed (at most
    ``max_bytes`` in all: what the file should hold), and each ``.npy`` header's shape and dtype
    must describe exactly what its entry holds. So an npz bomb (a few MB deflating to GBs) and a
    header that lies (``(100000, 100000)`` float64 over 8 bytes of data) are refused before
    anything is allocated; ``np.load`` would read every array whole first.

    Raises:
        ValueError: one line saying what is wrong (the caller names the file);
        ``zipfile.BadZipFile``, ``OSError``, ``EOFError`` for a damaged file.
    """
    fmt = np.lib.format
    headers = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}
    arrays = {}
    with zipfile.ZipFile(path) as archive:
        entries = archive.infolist()
        total = sum(entry.file_size for entry in entries)
        if total > max_bytes:
            raise ValueError(f"its arrays hold {total} bytes uncompressed, more than the {max_bytes} "
                             "bytes it can hold here; refused before reading")
        for entry in entries:
            name = entry.filename.removesuffix(".npy")
            if name == entry.filename:
                raise ValueError(f"its entry {entry.filename!r} is not a .npy array")
            with archive.open(entry) as member:
                version = fmt.read_magic(member)
                if version not in headers:
                    raise ValueError(f"its array {name!r} has the .npy format version {version}")
                shape, fortran, dtype = headers[version](member)
                if dtype.hasobject:
                    raise ValueError(f"its array {name!r} holds Python objects (dtype {dtype})")
                data = entry.file_size - member.tell()
                if int(np.prod(shape, dtype=object)) * dtype.itemsize != data:
                    raise ValueError(f"its array {name!r} declares shape {shape} of {dtype}, but its "
                                     f"entry holds {data} bytes of data; refused")
            with archive.open(entry) as member:  # (from its start: read_array reads the header)
                arrays[name] = fmt.read_array(member, allow_pickle=False)
    return arrays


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
    held = [name for name in REPLAY_ARRAYS if isinstance(getattr(buffer, name, None), np.ndarray)]
    try:  # at most the run's buffer itself (its arrays, pos, full, the headers)
        arrays = load_npz(path, sum(getattr(buffer, name).nbytes for name in held) + NPZ_SLACK_BYTES)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise RunFolderError(f"{path}: not a readable replay buffer ({exc})") from None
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
        summary = load_json(folder / SUMMARY_FILE)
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


#: The most training envs one run may have: ``parkour-train``'s bound on ``n_envs`` (a file's or
#: ``--n-envs``), and so what a ``config.yaml`` may say. An SB3 run steps its envs one by one in
#: one process (or one process each, ``--vec-env subproc``); the vector env's own cap is
#: :data:`parkour_gym.envs.impact.MAX_NUM_ENVS`.
MAX_N_ENVS = 1024

#: The integer settings of ``config.yaml`` and their ranges, checked by :func:`read_config`
#: before anything is built from them.
CONFIG_INTEGERS = {"seed": (0, 2**32 - 1), "timesteps": (0, 10**12), "n_envs": (1, MAX_N_ENVS),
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
        summary = load_json(path)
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


def load_evaluations(folder: str | Path) -> dict[str, np.ndarray] | None:
    """The run's ``evaluations.npz`` as a dict, or ``None`` if it has none.

    Raises:
        RunFolderError: if the file is corrupt or lacks SB3's keys.
    """
    path = Path(folder) / EVALUATIONS_FILE
    if not path.is_file():
        return None
    try:
        history = load_npz(path, MAX_EVALUATIONS_BYTES)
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


def plain(value):
    """``value`` with numpy scalars/arrays and tuples turned into plain YAML/JSON types."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value
