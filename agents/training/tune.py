"""``parkour-tune``: an Optuna study over an algorithm's hyperparameters, RL Baselines3 Zoo style.

``parkour-tune --task bounce --algo sac --trials 40 --timesteps 50000 --out tune/sac-bounce``
samples hyperparameters from the algorithm's search space (:data:`SEARCH_DIR`
``/<algo>.yml``), trains each trial with ``parkour-train`` (a child process, so a pruned trial
is stopped cleanly), reports every periodic evaluation's cost ``J`` to the pruner and minimizes
the final evaluation's ``J`` (``summary.json``'s ``final_eval_cost``, the task's true cost:
never scaled).

Storage and workers
-------------------
Without ``--storage`` the study lives in ``<out>/study.db`` (SQLite through Optuna's
``RDBStorage``), so one command works on a laptop; more workers on the same machine may join
with the same command and ``--out``. With ``--storage postgresql://user@host:port/db`` the same
command, started on any number of machines (each with its own ``--out``), joins one study
(``--study``, default ``<task>-<algo>``):

* ``--trials N`` is the study's total: every worker stops once the study holds N finished
  (complete or pruned) trials. A worker starts a trial only while fewer than N are finished or
  running; two workers that start at the same instant are told apart by the trial number (the
  higher one is recorded as ``FAIL`` with the user attribute ``surplus`` and not trained), so
  the study finishes exactly N.
* Every running trial beats a heartbeat (``--heartbeat`` seconds); a trial whose worker died
  (SIGKILL, a lost machine) is failed after ``3 x --heartbeat`` without one and re-queued with
  the same hyperparameters (Optuna's ``RetryHeartbeatStaleTrialCallback``), for another worker.
* A study's settings (task, algo, timesteps, evaluations) are stored in it: a worker with other
  settings is refused.
* SIGINT or SIGTERM stops a worker at its next safe point (never inside a write to the storage):
  its running trial's training is stopped, the trial is failed (user attribute ``interrupted``)
  and queued again with the same values, the finished trials stay in the study, and the worker
  exits with one line, 130 or 143 (128 + the signal; a second signal changes nothing). The same
  command resumes: it runs only the trials missing to ``--trials`` finished ones.
* ``--out`` is locked while a worker runs (:func:`parkour_gym.files.folder_lock`'s lock, so
  ``--force`` and the other commands refuse it, naming the pid); another worker of the same
  study joining the same ``--out`` works beside the holder and takes the lock once it is gone.

The folder ``--out``
--------------------
==========================  ===================================================================
``tune.json``               the settings of this study (a worker joining this folder must match)
``tune.log``                one line per event of every worker on this folder (also on stderr)
``study.db``                the embedded storage (without ``--storage``)
``trials/trial_<n>/``       trial ``n``'s run folder (:mod:`agents.common.run_folder`); ``trial_<n>.log``
                            its training's stderr
``<algo>.yml``              the best trial as an RL Zoo entry keyed by the task's env id:
                            ``parkour-train --conf-file`` and ``python -m rl_zoo3.train
                            --conf-file`` read it as it is
``best.json``               the best trial: number, ``J``, sampled values, the entry
``*.png``                   Optuna's plots (optimization history, parameter importances,
                            intermediate values) through matplotlib
==========================  ===================================================================

The search space file
---------------------
One key per hyperparameter, an RL Zoo key of the algorithm's entry (``learning_rate``); a
dotted key sets a key inside a mapping of the entry (``policy_kwargs.net_arch``,
``env_kwargs.penalty``); ``reward_scale`` is ``parkour-train``'s shorthand for the
``ScaleReward`` wrapper. Each value is one distribution::

    learning_rate: {float: [1.0e-5, 2.0e-3], log: true}
    train_freq: {int: [1, 8]}
    batch_size: {categorical: [64, 128, 256]}
    policy_kwargs.net_arch: {categorical: {small: [64, 64], medium: [256, 256]}}

(a categorical mapping samples its names and sets their values). The entry of the hyperparameter
file (``agents/hyperparams/<algo>.yml``) gives every key the space does not sample.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import ctypes
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import yaml

from agents.common import envs, run_folder, safe_yaml
from agents.common.stopping import Stopped, check_stop, stop_on_signals, stop_signal
from agents.training.hyperparameters import ALGOS, hyperparams_path, load_hyperparams, zoo_settings
from agents.training.train import TrainConfig, resolve
from parkour_gym.cli import PROGRESS_LOG, ArgumentParser, fail, task_id, tasks_help
from parkour_gym.files import (
    FolderLockedError,
    RunExistsError,
    acquire_lock,
    atomic_path,
    atomic_write,
    check_output,
    holds_lock,
    load_json,
    lock_holder,
    new_folder,
    read_marker,
    release_lock,
)
from parkour_gym.plugins import imported

#: The search spaces, one RL Zoo-like file per algorithm.
SEARCH_DIR = Path(__file__).parent.parent / "hyperparams" / "search"
SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")
#: Settings a study and an ``--out`` folder record; a worker must match them to join.
STUDY_SETTINGS = ("task", "algo", "timesteps", "n_evaluations", "n_eval_episodes", "seed")
#: The marker kind of a tuning folder, and its settings file.
FOLDER_KIND, SETTINGS_FILE = "study", "tune.json"
#: Seconds between a worker's looks at the study while the last trials run elsewhere.
POLL_SECONDS = 1.0
#: The line ``parkour-train`` appends to ``progress.log`` after each evaluation.
EVALUATION_LINE = re.compile(r": (\d+)/\d+ env steps, evaluation J = (\S+)$")


class Surplus(Exception):
    """A trial started while the study already had its N trials finished or under way."""


# -- the search space ------------------------------------------------------------------------


def search_space_path(algo: str) -> Path:
    """``agents/hyperparams/search/<algo>.yml``; ``ValueError`` for an unknown algorithm."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    return SEARCH_DIR / f"{algo}.yml"


def load_search_space(path: str | Path) -> dict[str, dict]:
    """Read and check a search space file (the module docstring's format).

    Returns:
        ``{key: distribution}`` as written.

    Raises:
        ValueError: naming the key whose distribution is malformed.
    """
    path = Path(path)
    try:
        space = safe_yaml.load_yaml(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read the search space {path}: {_first_line(exc)}") from None
    if not isinstance(space, dict) or not space:
        raise ValueError(f"{path}: expected a mapping of hyperparameters to distributions")
    for key, spec in space.items():
        kinds = [k for k in ("float", "int", "categorical") if isinstance(spec, dict) and k in spec]
        if len(kinds) != 1 or not set(spec) <= {kinds[0], "log"}:
            raise ValueError(f"{path}: {key}: expected one of {{float: [low, high]}}, {{int: [low, high]}} "
                             f"or {{categorical: [...]}} (with log: true for a number), got {spec!r}")
        values = spec[kinds[0]]
        if kinds[0] == "categorical":
            if not isinstance(values, list | dict) or not values:
                raise ValueError(f"{path}: {key}: categorical needs a non-empty list or mapping")
            continue
        if not (isinstance(values, list) and len(values) == 2
                and all(isinstance(v, int | float) and math.isfinite(v) for v in values)
                and values[0] < values[1] and (not spec.get("log") or values[0] > 0)):
            raise ValueError(f"{path}: {key}: expected [low, high] with low < high (low > 0 with log), "
                             f"got {values!r}")
    return space


def sample(trial, space: dict[str, dict]) -> dict[str, Any]:
    """The trial's values of every key of ``space`` (``{key: value}``, categorical names resolved
    to their values)."""
    values = {}
    for key, spec in space.items():
        log = bool(spec.get("log", False))
        if "float" in spec:
            values[key] = trial.suggest_float(key, *map(float, spec["float"]), log=log)
        elif "int" in spec:
            values[key] = trial.suggest_int(key, *map(int, spec["int"]), log=log)
        else:
            choices = spec["categorical"]
            name = trial.suggest_categorical(key, list(choices))
            values[key] = copy.deepcopy(choices[name]) if isinstance(choices, dict) else name
    return values


def overrides(algo: str, task: str, values: dict[str, Any]) -> dict[str, Any]:
    """``parkour-train --hyperparams`` overrides setting ``values`` (dotted keys inside the
    entry's mappings, e.g. ``policy_kwargs.net_arch``, merged with the entry's other keys)."""
    entry = load_hyperparams(algo, task)
    result: dict[str, Any] = {}
    for key, value in values.items():
        top, _, inner = key.partition(".")
        if not inner:
            result[top] = value
            continue
        mapping = result.setdefault(top, copy.deepcopy(entry.get(top) or {}))
        if not isinstance(mapping, dict):
            raise ValueError(f"search space key {key}: the entry's {top} is not a mapping")
        mapping[inner] = value
    return result


def entry_params(algo: str, task: str, space: dict[str, dict]) -> dict[str, Any]:
    """The trial parameters (Optuna's ``params``) that reproduce the hyperparameter file's entry
    for ``task``: the baseline trial (``--baseline``) is the shipped entry, measured in the study.

    Raises:
        ValueError: naming a key whose entry value the space cannot express.
    """
    import inspect

    import stable_baselines3

    entry = load_hyperparams(algo, task)
    defaults = inspect.signature(getattr(stable_baselines3, run_folder.ALGO_CLASSES[algo])).parameters
    params = {}
    for key, spec in space.items():
        top, _, inner = key.partition(".")
        if key == "reward_scale":
            value = zoo_settings(entry)["reward_scale"]
        elif inner:
            value = (entry.get(top) or {}).get(inner)
        else:  # a key the entry leaves out has SB3's default
            value = entry[top] if top in entry else getattr(defaults.get(top), "default", None)
        choices = spec.get("categorical")
        if isinstance(choices, dict):
            names = [name for name, v in choices.items() if v == value]
            if not names:
                raise ValueError(f"--baseline: the entry's {key} {value!r} is none of the space's choices")
            params[key] = names[0]
        elif choices is not None:
            if value not in choices:
                raise ValueError(f"--baseline: the entry's {key} {value!r} is none of {choices}")
            params[key] = value
        else:
            low, high = spec.get("float", spec.get("int"))
            if not (isinstance(value, int | float) and low <= value <= high):
                raise ValueError(f"--baseline: the entry's {key} {value!r} is outside [{low}, {high}]")
            params[key] = value
    return params


def zoo_entry(algo: str, task: str, values: dict[str, Any], timesteps: int) -> dict[str, Any]:
    """The RL Zoo entry of a trial: the hyperparameter file's entry with ``values`` set and
    ``n_timesteps`` the study's training length."""
    entry = load_hyperparams(algo, task, overrides(algo, task, values))
    entry["n_timesteps"] = int(timesteps)
    return entry


# -- storage ---------------------------------------------------------------------------------


def storage_url(storage: str | None, out: Path) -> str:
    """The SQLAlchemy URL of ``--storage`` (default ``sqlite:///<out>/study.db``).

    ``postgresql://`` gets the installed driver (``postgresql+psycopg://``, psycopg 3).

    Raises:
        ValueError: for a URL that is neither SQLite nor PostgreSQL.
    """
    if storage is None:
        return f"sqlite:///{(out / 'study.db').resolve()}"
    if storage.startswith("postgresql://") or storage.startswith("postgres://"):
        return "postgresql+psycopg://" + storage.split("://", 1)[1]
    if storage.startswith(("postgresql+psycopg://", "sqlite:///")):
        return storage
    raise ValueError(f"--storage {storage!r}: expected postgresql://user@host:port/database or "
                     "sqlite:///path")


def shown_url(url: str) -> str:
    """``url`` without its password (for logs and files)."""
    return re.sub(r"://([^:/@]+):[^@]*@", r"://\1:***@", url)


#: Seconds a PostgreSQL storage may take to connect (``PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT``
#: overrides): a server that accepts and never answers is an error after it, not a hang.
CONNECT_TIMEOUT = 10
#: Seconds one statement may run on a PostgreSQL storage (its ``statement_timeout``;
#: ``PARKOUR_GYM_STORAGE_STATEMENT_TIMEOUT`` overrides). Optuna's statements take milliseconds;
#: one held up past this (a locked table, a stuck server) fails with a one-line error.
STATEMENT_TIMEOUT = 60
#: Seconds an SQLite storage waits for another worker's lock on its file.
SQLITE_TIMEOUT = 60


def storage_timeouts() -> tuple[float, float]:
    """``(connect, statement)`` timeouts in seconds: :data:`CONNECT_TIMEOUT` and
    :data:`STATEMENT_TIMEOUT`, or the environment's ``PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT`` and
    ``PARKOUR_GYM_STORAGE_STATEMENT_TIMEOUT`` (positive numbers of seconds).

    Raises:
        ValueError: for a variable that is not a positive number.
    """
    values = []
    for name, default in (("PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT", CONNECT_TIMEOUT),
                          ("PARKOUR_GYM_STORAGE_STATEMENT_TIMEOUT", STATEMENT_TIMEOUT)):
        text = os.environ.get(name, "").strip()
        try:
            value = float(text) if text else float(default)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and 0 < value <= 86400):
            raise ValueError(f"{name}={text!r}: expected a number of seconds in (0, 86400]")
        values.append(value)
    return values[0], values[1]


def engine_kwargs(url: str) -> dict:
    """SQLAlchemy's ``engine_kwargs`` of the storage at ``url``: the timeouts
    (:func:`storage_timeouts`) as the driver takes them (PostgreSQL: ``connect_timeout`` and
    ``-c statement_timeout``; SQLite: :data:`SQLITE_TIMEOUT` for a lock)."""
    if url.startswith("sqlite"):
        return {"connect_args": {"timeout": SQLITE_TIMEOUT}}
    connect, statement = storage_timeouts()
    return {"connect_args": {"connect_timeout": max(int(math.ceil(connect)), 2),
                             "options": f"-c statement_timeout={int(statement * 1000)}"},
            "pool_pre_ping": True}


def open_storage(url: str, heartbeat: int):
    """Optuna's ``RDBStorage`` at ``url`` with a heartbeat every ``heartbeat`` s, a grace period of
    three beats, and a dead worker's trial re-queued (up to 3 times) with the same values. Workers
    that start on a new database at once race to create its tables: the losers try again.

    The one place a storage is opened (``parkour-tune``, ``parkour-compare --storage``): a
    PostgreSQL server must connect within :data:`CONNECT_TIMEOUT` seconds and each statement end
    within :data:`STATEMENT_TIMEOUT` (``PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT`` and
    ``PARKOUR_GYM_STORAGE_STATEMENT_TIMEOUT`` override them; :func:`engine_kwargs`).

    Raises:
        ValueError: if the database cannot be reached in time (its message, one line).
    """
    import optuna
    import sqlalchemy.exc

    engine = engine_kwargs(url)
    for attempt in range(3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            try:
                return optuna.storages.RDBStorage(
                    url, engine_kwargs=engine,
                    heartbeat_interval=heartbeat, grace_period=3 * heartbeat,
                    heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=3),
                )
            except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.OperationalError) as exc:
                # workers creating a new database's tables at once (PostgreSQL's duplicate key,
                # SQLite's "table ... already exists"); any other operational error is the storage's
                if isinstance(exc, sqlalchemy.exc.OperationalError) and "already exists" not in str(exc):
                    raise ValueError(f"cannot open the storage {shown_url(url)}: {_first_line(exc)}") from exc
                if attempt == 2:
                    raise ValueError(f"cannot open the storage {shown_url(url)}: {_first_line(exc)}") from exc
                time.sleep(1.0)
            except (sqlalchemy.exc.SQLAlchemyError, ImportError, OSError) as exc:
                raise ValueError(f"cannot open the storage {shown_url(url)}: {_first_line(exc)}") from exc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# -- one trial -------------------------------------------------------------------------------


def _die_with_parent() -> None:
    """In the child: be killed when the worker dies (Linux ``PR_SET_PDEATHSIG``), so a SIGKILLed
    worker leaves no training behind."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)


def train_command(settings: dict, trial_values: dict, folder: Path) -> list[str]:
    """The ``parkour-train`` command line of one trial into ``folder``."""
    eval_freq = max(settings["timesteps"] // settings["n_evaluations"], 1)
    command = [sys.executable, "-m", "agents.training.train_cli", "--task", settings["task"],
               "--algo", settings["algo"],
               "--timesteps", str(settings["timesteps"]), "--seed", str(settings["seed"]),
               "--eval-freq", str(eval_freq), "--n-eval-episodes", str(settings["n_eval_episodes"]),
               "--out", str(folder), "--no-progress"]
    for name in imported():  # the systems this worker imported (also in PARKOUR_GYM_IMPORT)
        command += ["--import", name]
    extra = overrides(settings["algo"], settings["task"], trial_values)
    if extra:
        command += ["--hyperparams"] + [
            f"{k}={_flow(v)}" for k, v in extra.items()]
    return command


def _flow(value) -> str:
    """``value`` as one line of YAML (``parkour-train --hyperparams key=<this>`` reads it back)."""
    return yaml.safe_dump(value, default_flow_style=True, width=10**6).strip().removesuffix("...").strip()


def run_trial(trial, settings: dict, space: dict, out: Path, log) -> float:
    """Train one trial, reporting each evaluation's ``J`` to the pruner; returns the final ``J``.

    Raises:
        optuna.TrialPruned: when the pruner stops it (the training is sent SIGTERM).
        RuntimeError: when the training fails (the last line of its log named).
    """
    import optuna

    values = sample(trial, space)
    folder = out / "trials" / f"trial_{trial.number:04d}"
    trial.set_user_attr("worker", worker_name())
    trial.set_user_attr("run_folder", str(folder.resolve()))
    log(f"trial {trial.number}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    folder.parent.mkdir(parents=True, exist_ok=True)
    check_stop()
    reported, started = set(), time.perf_counter()
    with open(folder.parent / f"{folder.name}.log", "w") as stderr:
        child = subprocess.Popen(train_command(settings, values, folder), stdout=stderr, stderr=stderr,
                                 preexec_fn=_die_with_parent)
        try:
            while True:
                done = child.poll() is not None
                if stop_signal() is not None and not (done and child.returncode == 0):
                    _stop_child(child)
                    check_stop()
                for step, cost in _evaluations(folder / PROGRESS_LOG):
                    if step not in reported:
                        reported.add(step)
                        trial.report(cost, step)
                        if trial.should_prune():
                            child.send_signal(signal.SIGTERM)
                            child.wait()
                            log(f"trial {trial.number}: pruned at {step} env steps (J = {cost:.4g})")
                            raise optuna.TrialPruned(f"J = {cost:.4g} at {step} env steps")
                if done:
                    break
                time.sleep(0.5)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
    summary_file = folder / run_folder.SUMMARY_FILE
    if child.returncode != 0 or not summary_file.is_file():
        lines = (folder.parent / f"{folder.name}.log").read_text().strip().splitlines()
        trial.set_user_attr("error", lines[-1] if lines else f"exit {child.returncode}")
        raise RuntimeError(f"trial {trial.number}: training exited {child.returncode}: "
                           f"{lines[-1] if lines else 'no output'}")
    cost = float(json.loads(summary_file.read_text())["final_eval_cost"])
    log(f"trial {trial.number}: J = {cost:.4g} ({time.perf_counter() - started:.0f} s)")
    return cost


def _stop_child(child: subprocess.Popen) -> None:
    """Stop a trial's training: SIGTERM (it saves its run), SIGKILL after 30 s."""
    if child.poll() is None:
        child.send_signal(signal.SIGTERM)
        try:
            child.wait(timeout=30)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def requeue_interrupted(study, trial, signum: int, log) -> None:
    """Fail ``trial`` (stopped by ``signum``; never left ``RUNNING``) and queue its values again,
    so that the next worker, or the same command re-run, trains it (the baseline stays the
    baseline)."""
    from optuna.trial import TrialState

    name = signal.Signals(signum).name
    storage = study._storage
    storage.set_trial_user_attr(trial._trial_id, "interrupted", name)
    if storage.get_trial(trial._trial_id).state == TrialState.RUNNING:
        storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
    attrs = {k: v for k, v in trial.user_attrs.items() if k == "baseline"}
    study.enqueue_trial(dict(trial.params), user_attrs={**attrs, "retry_of": trial.number},
                        skip_if_exists=False)
    log(f"trial {trial.number}: stopped by {name}; failed and queued again with the same values")


def _evaluations(progress_log: Path) -> list[tuple[int, float]]:
    """``(env steps, J)`` of every evaluation line ``parkour-train`` wrote so far."""
    if not progress_log.is_file():
        return []
    found = []
    for line in progress_log.read_text().splitlines():
        match = EVALUATION_LINE.search(line)
        if match:
            found.append((int(match.group(1)), float(match.group(2))))
    return found


def worker_name() -> str:
    """``host:pid`` of this worker."""
    return f"{socket.gethostname()}:{os.getpid()}"


# -- the study -------------------------------------------------------------------------------


def counts(study) -> dict[str, int]:
    """The study's trials by state name (``COMPLETE``, ``PRUNED``, ``RUNNING``, ``WAITING``, ``FAIL``)."""
    result: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        result[t.state.name] = result.get(t.state.name, 0) + 1
    return result


def finished(study) -> int:
    """Trials that count toward ``--trials``: complete or pruned."""
    c = counts(study)
    return c.get("COMPLETE", 0) + c.get("PRUNED", 0)


def check_not_surplus(study, trial, n_trials: int) -> None:
    """Raise :class:`Surplus` if the study's N trials are finished or held by trials numbered below
    ``trial`` (two workers that asked at the same instant: the higher number steps back)."""
    from optuna.trial import TrialState

    ahead = 0
    for t in study.get_trials(deepcopy=False):
        if t.state in (TrialState.COMPLETE, TrialState.PRUNED) or (
                t.state == TrialState.RUNNING and t.number < trial.number):
            ahead += 1
    if ahead >= n_trials:
        trial.set_user_attr("surplus", True)
        raise Surplus(f"trial {trial.number}: the study's {n_trials} trials are finished or under way")


def make_sampler(name: str, seed: int | None, n_startup_trials: int = 5):
    """``tpe`` (multivariate, with a constant liar for parallel workers; random for the first
    ``n_startup_trials``) or ``random``."""
    import optuna

    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=n_startup_trials, multivariate=True,
                                      constant_liar=True)


def make_pruner(name: str, timesteps: int, n_startup_trials: int = 5):
    """RL Zoo's pruners: ``median`` (after ``n_startup_trials`` trials, from a third of the
    ``timesteps`` env steps on; the reported steps are env steps), ``halving`` (successive
    halving), ``none``."""
    import optuna

    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=timesteps // 3)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=1, reduction_factor=4)
    return optuna.pruners.NopPruner()


def tune(settings: dict, n_trials: int, out: Path, url: str, study_name: str, sampler: str = "tpe",
         pruner: str = "median", sampler_seed: int | None = None, heartbeat: int = 10,
         baseline: bool = False, n_startup_trials: int = 5, log=None, keep_lock=None):
    """Join (or create) the study and run trials until it holds ``n_trials`` finished ones; then
    write the best entry, ``best.json`` and the plots into ``out``. Returns the study.

    Args:
        settings: :data:`STUDY_SETTINGS` (task, algo, timesteps per trial, evaluations per trial,
            episodes per evaluation, training seed).
        n_trials: the study's total of complete and pruned trials, over all workers.
        out: this worker's folder (:func:`check_folder`, :func:`make_folder`).
        url: the storage (:func:`storage_url`).
        study_name: the study.
        sampler, pruner: :data:`SAMPLERS`, :data:`PRUNERS`.
        sampler_seed: the sampler's seed (default: random, so workers do not propose alike).
        heartbeat: seconds between heartbeats of a running trial.
        baseline: queue the hyperparameter file's entry (:func:`entry_params`) as the study's
            first trial, when the study has no trial yet: the peer the tuned trials are read
            against, on the same evaluation.
        n_startup_trials: trials before TPE models and the median pruner prunes (RL Zoo's
            ``--n-startup-trials``).
        log: ``log(message)``.
        keep_lock: called before each trial (``parkour-tune`` takes ``out``'s lock there once the
            worker that held it is gone).

    A signal noted by :func:`agents.common.stopping.stop_on_signals` stops the worker before its
    next trial, or its running trial at once (:func:`requeue_interrupted`): the finished trials
    stay in the study.

    Raises:
        ValueError: if the study exists with other settings, or the storage cannot be opened.
        Stopped: after SIGINT or SIGTERM (:func:`agents.common.stopping.stop_on_signals`).
    """
    import optuna

    log = log or (lambda message: None)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space = load_search_space(search_space_path(settings["algo"]))
    storage = open_storage(url, heartbeat)
    study = optuna.create_study(storage=storage, study_name=study_name, direction="minimize",
                                sampler=make_sampler(sampler, sampler_seed, n_startup_trials),
                                pruner=make_pruner(pruner, settings["timesteps"], n_startup_trials),
                                load_if_exists=True)
    recorded = {k: study.user_attrs[k] for k in STUDY_SETTINGS if k in study.user_attrs}
    if recorded and recorded != {k: settings[k] for k in recorded}:
        raise ValueError(f"study {study_name!r} in {shown_url(url)} was made with "
                         + ", ".join(f"{k}={v}" for k, v in recorded.items())
                         + "; use the same settings or another --study")
    for key in STUDY_SETTINGS:
        if key not in study.user_attrs:
            study.set_user_attr(key, settings[key])
    if baseline and not study.get_trials(deepcopy=False):
        study.enqueue_trial(entry_params(settings["algo"], settings["task"], space),
                            user_attrs={"baseline": True})
        log(f"queued the baseline trial: the entry of agents/hyperparams/{settings['algo']}.yml")
    log(f"{worker_name()} joined study {study_name!r} in {shown_url(url)} "
        f"({finished(study)}/{n_trials} trials finished)")

    def objective(trial):
        check_not_surplus(study, trial, n_trials)
        try:
            return run_trial(trial, settings, space, out, log)
        except Stopped as stopped:
            requeue_interrupted(study, trial, stopped.signum, log)
            raise

    keep_lock = keep_lock or (lambda: None)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        while True:
            check_stop()
            keep_lock()
            optuna.storages.fail_stale_trials(study)
            c = counts(study)
            done = c.get("COMPLETE", 0) + c.get("PRUNED", 0)
            if done >= n_trials:
                break
            errors = [t.number for t in study.get_trials(deepcopy=False) if "error" in t.user_attrs]
            if len(errors) >= max(3, n_trials):
                raise ValueError(f"training failed in {len(errors)} trials (e.g. trial {errors[-1]}: "
                                 f"{study.trials[errors[-1]].user_attrs['error']}); see {out}/trials/")
            if done + c.get("RUNNING", 0) >= n_trials and not c.get("WAITING", 0):
                time.sleep(POLL_SECONDS)  # the last trials run elsewhere; one may die and return
                continue
            study.optimize(objective, n_trials=1, catch=(Surplus, RuntimeError))
    write_best(study, settings, out, study_name, url, log)
    return study


def write_best(study, settings: dict, out: Path, study_name: str, url: str, log) -> None:
    """``<algo>.yml`` (the best trial's RL Zoo entry), ``best.json`` and the plots, into ``out``."""
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if not complete:
        log("no complete trial: nothing to write (every trial was pruned or failed)")
        return
    best = min(complete, key=lambda t: t.value)
    space = load_search_space(search_space_path(settings["algo"]))
    values = {}
    for key, v in best.params.items():  # a trial's values as the shared storage holds them
        if key not in space:
            continue
        choices = space[key].get("categorical")
        if isinstance(choices, dict):
            if not isinstance(v, str) or v not in choices:
                raise ValueError(f"study {study_name!r} in {shown_url(url)}: trial {best.number}'s "
                                 f"{key} = {v!r} is not one of {', '.join(choices)} (the search space's)")
            v = choices[v]
        values[key] = v
    task, algo = settings["task"], settings["algo"]
    entry = zoo_entry(algo, task, values, settings["timesteps"])
    env_id = envs.TASK_ENV_IDS[task]
    header = (f"# {algo} on {env_id}: the best trial of the parkour-tune study {study_name!r}\n"
              f"# (trial {best.number}, final evaluation J = {best.value:.6g}, "
              f"{settings['timesteps']} env steps, seed {settings['seed']}; "
              f"{len(complete)} complete trials).\n"
              f"# parkour-train --task {task} --algo {algo} --conf-file {algo}.yml\n"
              f"# python -m rl_zoo3.train --algo {algo} --env {env_id} --gym-packages parkour_gym "
              f"--conf-file {algo}.yml\n")
    atomic_write(out / f"{algo}.yml", header + yaml.safe_dump({env_id: entry}, sort_keys=False))
    atomic_write(out / "best.json", json.dumps({
        "study": study_name, "storage": shown_url(url), "settings": settings, "trial": best.number,
        "J": best.value, "params": best.params, "values": values, "entry": {env_id: entry},
        "counts": counts(study),
    }, indent=2) + "\n")
    peer = [t for t in complete if t.user_attrs.get("baseline")]
    if peer:
        ratio = best.value / peer[0].value if peer[0].value else math.nan
        log(f"baseline (the shipped entry): trial {peer[0].number}, J = {peer[0].value:.4g}; "
            f"best / baseline = {ratio:.3g}")
    log(f"best: trial {best.number}, J = {best.value:.4g}; wrote {out / f'{algo}.yml'}")
    write_plots(study, out, log)


def write_plots(study, out: Path, log) -> list[Path]:
    """Optuna's matplotlib plots as PNG: ``optimization_history`` and ``intermediate_values`` (J on
    a log axis), ``param_importances`` (with two or more complete trials)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as oplt

    written = []
    for name, plot in (("optimization_history", oplt.plot_optimization_history),
                       ("param_importances", oplt.plot_param_importances),
                       ("intermediate_values", oplt.plot_intermediate_values)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                axes = plot(study)
            except (ValueError, RuntimeError, ZeroDivisionError) as exc:
                log(f"no {name} plot: {exc}")
                continue
        figure = axes.figure if hasattr(axes, "figure") else axes.flat[0].figure
        if name != "param_importances":  # costs span decades (a crash costs 1e2, a bounce 1e-1)
            axes.set_yscale("log")
        figure.set_size_inches(7, 4.5)
        figure.tight_layout()
        with atomic_path(out / f"{name}.png") as tmp:
            figure.savefig(tmp, dpi=110)
        plt.close(figure)
        written.append(out / f"{name}.png")
    return written


# -- the folder and the command line ---------------------------------------------------------


def check_folder(out: Path, kind: str, settings_file: str, settings: dict, force: bool = False,
                 inputs=()) -> bool:
    """Whether ``out`` is a folder of ``kind`` whose ``settings_file`` holds ``settings`` (to join or
    resume: ``True``); else check that :func:`make_folder` may make it there (``False``). Makes
    nothing.

    Raises:
        ValueError: for a folder of ``kind`` with other settings, naming each (unless ``force``).
        RunExistsError: for anything else that is not empty (``force`` replaces only a folder the
            project made), a path that cannot be written, or one that is, holds or lies in one of
            ``inputs`` (:func:`parkour_gym.files.check_output`).
    """
    marker = read_marker(out) if out.is_dir() else None
    if not force and marker is not None and marker.get("kind") == kind and (out / settings_file).is_file():
        path = out / settings_file
        try:
            recorded = load_json(path)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ValueError(f"{path}: not valid JSON ({_first_line(exc)})") from None
        if not isinstance(recorded, dict):
            raise ValueError(f"{path}: expected a JSON object of settings, got {type(recorded).__name__}")
        if recorded != settings:
            differ = [k for k in settings if recorded.get(k) != settings[k]]
            raise ValueError(f"{out} holds a {kind} of other settings ("
                             + "; ".join(f"{k}: {recorded.get(k)} there, {settings[k]} now" for k in differ)
                             + "); re-run with its settings to continue it, choose another --out, or "
                               "--force to replace it")
        return True
    check_output(out, force, inputs)
    return False


def make_folder(out: Path, kind: str, settings_file: str, settings: dict, force: bool = False) -> Path:
    """A new folder of ``kind`` (:func:`parkour_gym.files.new_folder`) holding ``settings`` in
    ``settings_file``."""
    out = new_folder(out, force=force, kind=kind)
    atomic_write(out / settings_file, json.dumps(settings, indent=2) + "\n")
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="parkour-tune",
        description="Tune an algorithm's hyperparameters with Optuna (RL Zoo style): trials trained by "
                    "parkour-train, pruned on their periodic evaluations, minimizing the final evaluation "
                    "cost J. Several workers (several machines with --storage postgresql://...) share one "
                    "study; --trials is the study's total.",
    )
    parser.add_import_option()
    parser.add_argument("--task", required=True, type=task_id, metavar="TASK", help=tasks_help())
    parser.add_argument("--algo", required=True, help=f"one of {', '.join(ALGOS)}")
    parser.add_argument("--trials", type=int, required=True, help="the study's total of finished trials")
    parser.add_argument("--timesteps", type=int, required=True, help="env steps per trial")
    parser.add_argument("--storage", default=None,
                        help="postgresql://user@host:port/db or sqlite:///path (default: <out>/study.db)")
    parser.add_argument("--study", "--study-name", default=None, help="study name (default <task>-<algo>)")
    parser.add_argument("--out", required=True, help="this worker's folder (a new one, or the same "
                                                     "settings' folder to join)")
    parser.add_argument("--seed", type=int, default=0, help="training seed of every trial (default 0)")
    parser.add_argument("--sampler-seed", type=int, default=None,
                        help="the sampler's seed (default: random, so that workers propose apart)")
    parser.add_argument("--n-evaluations", type=int, default=10,
                        help="evaluations per trial, the pruner's steps (default 10)")
    parser.add_argument("--n-eval-episodes", type=int, default=5, help="episodes per evaluation (default 5)")
    parser.add_argument("--sampler", default="tpe", choices=SAMPLERS, help="Optuna's sampler")
    parser.add_argument("--pruner", default="median", choices=PRUNERS, help="Optuna's pruner")
    parser.add_argument("--n-startup-trials", type=int, default=5,
                        help="trials before TPE models the space and the median pruner prunes (default 5)")
    parser.add_argument("--heartbeat", type=int, default=10,
                        help="seconds between a running trial's heartbeats; a trial silent for 3 beats is "
                             "failed and re-queued (default 10)")
    parser.add_argument("--baseline", action="store_true",
                        help="a new study's first trial is the hyperparameter file's entry (the peer)")
    parser.add_force_option()
    return parser


def check_args(args) -> dict:
    """The study's settings from the parsed arguments; ``ValueError`` naming the first bad one."""
    envs.check_task(args.task)
    search_space_path(args.algo)
    if args.n_startup_trials < 0:
        raise ValueError(f"--n-startup-trials must be >= 0, got {args.n_startup_trials}")
    for name in ("trials", "timesteps", "n_evaluations", "n_eval_episodes", "heartbeat"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.seed < 0 or (args.sampler_seed is not None and args.sampler_seed < 0):
        raise ValueError(f"seeds must be >= 0, got {args.seed if args.seed < 0 else args.sampler_seed}")
    if args.n_evaluations > args.timesteps:
        raise ValueError(f"--n-evaluations {args.n_evaluations} exceeds --timesteps {args.timesteps}")
    if args.study is not None and not args.study.strip():
        raise ValueError("--study must not be empty")
    space = load_search_space(search_space_path(args.algo))
    if args.baseline:
        entry_params(args.algo, args.task, space)
    # the base entry and the training settings must resolve (the same check parkour-train makes)
    resolve(TrainConfig(task=args.task, algo=args.algo, timesteps=args.timesteps, seed=args.seed,
                        n_eval_episodes=args.n_eval_episodes))
    return {"task": args.task, "algo": args.algo, "timesteps": args.timesteps,
            "n_evaluations": args.n_evaluations, "n_eval_episodes": args.n_eval_episodes, "seed": args.seed}


def take_lock(out: Path, joining: bool) -> str | None:
    """Take ``out``'s lock (:func:`parkour_gym.files.folder_lock`'s, held until the worker ends);
    returns ``None``, or the holder (``"pid N, parkour-tune"``) when another live worker of the same
    study holds it and this one joins (``joining``) the folder without it.

    Raises:
        FolderLockedError: another process holds it that is not a worker joining the same
            study's folder.
    """
    if holds_lock(out):
        return None
    try:
        acquire_lock(out, "parkour-tune")
        return None
    except FolderLockedError:
        holder = lock_holder(out)
        if holder is None:  # let go just now: take it
            acquire_lock(out, "parkour-tune")
            return None
        if joining and holder.endswith(", parkour-tune"):
            return holder
        raise


def main(argv: list[str] | None = None) -> None:
    """``parkour-tune``. SIGINT or SIGTERM stops the worker (one line, exit 130 or 143): the
    finished trials stay in the study, the running one is failed and queued again with the same
    values (:func:`requeue_interrupted`), and the same command resumes, running only the trials
    missing to ``--trials`` finished ones. ``--out`` is locked while the worker runs
    (:func:`parkour_gym.files.folder_lock`'s lock, so ``--force`` and the other commands refuse
    it): a second worker joining the same study's folder works beside the holder, and takes the
    lock when the holder is gone."""
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    try:
        with stop_on_signals(at_once=False):  # (a trial runs in a child: the worker stops between polls)
            _main(args, out)
    except Stopped as stopped:  # (after a stop the signals stay ignored until the exit)
        print(f"parkour-tune: {stopped}: stopped; the finished trials are kept in the study "
              f"(the running one is queued again): re-run the same command to resume", file=sys.stderr)
        raise SystemExit(128 + stopped.signum) from None
    finally:
        while holds_lock(out):
            release_lock(out)


def _main(args, out: Path) -> None:
    """:func:`main`'s work (signals noted by :func:`agents.common.stopping.stop_on_signals`)."""
    try:
        settings = check_args(args)
        study_name = args.study or f"{args.task}-{args.algo}"
        url = storage_url(args.storage, out)
        record = {**settings, "study": study_name,
                  "storage": None if args.storage is None else shown_url(url)}
        joining = check_folder(out, FOLDER_KIND, SETTINGS_FILE, record, args.force,
                               inputs=[search_space_path(args.algo), hyperparams_path(args.algo)])
        if args.storage is not None:
            open_storage(url, args.heartbeat)  # reachable before any folder is made
        check_stop()
        made = not out.exists()
        if made:
            out.mkdir(parents=True)
        try:
            holder = take_lock(out, joining)
        except FolderLockedError:
            if made:
                with contextlib.suppress(OSError):
                    out.rmdir()
            raise
        if not joining:
            out = make_folder(out, FOLDER_KIND, SETTINGS_FILE, record, args.force)
    except (ValueError, RunExistsError) as exc:
        fail("parkour-tune", str(exc))

    def log(message: str) -> None:
        line = f"{time.strftime('%H:%M:%S')} {message}"
        print(line, file=sys.stderr, flush=True)
        with open(out / "tune.log", "a") as handle:
            handle.write(line + "\n")

    if holder is not None:
        log(f"joining {out} beside the worker that holds its lock ({holder})")

    def keep_lock() -> None:
        with contextlib.suppress(FolderLockedError):
            take_lock(out, True)

    try:
        study = tune(settings, args.trials, out, url, study_name, args.sampler, args.pruner,
                     args.sampler_seed, args.heartbeat, args.baseline, args.n_startup_trials, log,
                     keep_lock=keep_lock)
    except ValueError as exc:
        fail("parkour-tune", str(exc))
    c = counts(study)
    print(f"study {study_name}: " + ", ".join(f"{v} {k.lower()}" for k, v in sorted(c.items())))


if __name__ == "__main__":
    main()
