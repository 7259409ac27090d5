"""Units of a job shared by several workers through an Optuna study (``--storage URL --study
NAME``): the main job's grid (:mod:`agents.evaluation.compare`) and the crossover and mismatch
curves (:mod:`agents.evaluation.crossover`).

A unit is a frozen dataclass with an ``id`` (``asdict`` gives its trial's user attributes);
each is a trial of the study, queued once by the worker that creates it. Workers claim waiting
units one at a time (:func:`work_shared`), beat a heartbeat while they work on one, and a unit
whose worker died is failed after three missed beats and queued again (Optuna's
``RetryHeartbeatStaleTrialCallback``, :func:`agents.training.tune.open_storage`). The workers
share one folder; :func:`write_lock` lets them write its results in turn.
"""

from __future__ import annotations

import contextlib
import fcntl
import threading
import time
from dataclasses import asdict
from pathlib import Path

from agents.training.tune import open_storage, shown_url, storage_url, worker_name

#: Seconds between a shared worker's looks at the study while no unit can be claimed.
POLL_SECONDS = 1.0


@contextlib.contextmanager
def write_lock(out: Path):
    """An exclusive lock on ``out/.write.lock`` (workers sharing ``out`` write its files in turn)."""
    with open(out / ".write.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def open_study(storage: str, study_name: str | None, heartbeat: int, settings: dict, units: list):
    """The shared study of a job (created with every one of ``units`` queued, or joined), its
    user attribute ``compare_grid`` the ``settings`` every worker must share.

    Raises:
        ValueError: without ``study_name``, for an unreachable storage, or a study of other
            settings.
    """
    import optuna

    if not study_name:
        raise ValueError("--storage needs --study NAME (the grid's study in the storage)")
    url = storage_url(storage, Path("."))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(storage=open_storage(url, heartbeat), study_name=study_name,
                                load_if_exists=True)
    recorded = study.user_attrs.get("compare_grid")
    if recorded is None:
        study.set_user_attr("compare_grid", settings)
    elif recorded != settings:
        raise ValueError(f"study {study_name!r} in {shown_url(url)} holds a grid of other settings "
                         f"({recorded}); use its settings or another --study")
    if not study.get_trials(deepcopy=False):
        for unit in units:
            study.enqueue_trial({}, user_attrs={"unit": unit.id, **asdict(unit)})
    return study


def work_shared(study, units: list, heartbeat: int, do, ready) -> int:
    """Claim and do units of the shared study until every unit is complete; returns how many
    this worker did.

    A unit is claimable when its trial waits, no trial of a lower number holds the same unit
    (two workers that queued the grid at once: the lower copy is the one done), and
    ``ready(unit, complete)`` (``complete``: the ids of the complete units; the main job's
    evaluation waits for its task's training units). ``do(unit)`` does it (and returns whether
    it did it now, not found it finished). A unit this worker stops on (an error, SIGINT) is
    failed and queued again, as a dead worker's is by the heartbeat.
    """
    import warnings

    import optuna
    from optuna.trial import TrialState

    storage, by_id, done_now = study._storage, {u.id: u for u in units}, 0
    while True:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
        trials = study.get_trials(deepcopy=False)
        complete = {t.user_attrs["unit"] for t in trials if t.state == TrialState.COMPLETE}
        if complete >= set(by_id):
            return done_now
        claimed = None
        for t in trials:
            if t.state != TrialState.WAITING:
                continue
            unit = by_id[t.user_attrs["unit"]]
            earlier = [o for o in trials if o.user_attrs.get("unit") == unit.id and o.number < t.number
                       and o.state != TrialState.FAIL]
            if earlier or unit.id in complete:
                if storage.set_trial_state_values(t._trial_id, TrialState.RUNNING):
                    study.tell(t.number, state=TrialState.FAIL)  # a duplicate of the grid's
                continue
            if not ready(unit, complete):
                continue
            if storage.set_trial_state_values(t._trial_id, TrialState.RUNNING):
                claimed = (t, unit)
                break
        if claimed is None:
            time.sleep(POLL_SECONDS)
            continue
        trial, unit = claimed
        start = time.perf_counter()
        try:  # (from the claim on: a signal before the first heartbeat must not leave it RUNNING)
            study._storage.set_trial_user_attr(trial._trial_id, "worker", worker_name())
            with _heartbeat(storage, trial._trial_id, heartbeat):
                done_now += do(unit)
        except BaseException:  # an error or an interrupt: the unit goes back to the queue
            study.tell(trial.number, state=TrialState.FAIL)
            study.enqueue_trial({}, user_attrs={"unit": unit.id, **asdict(unit)})
            raise
        study.tell(trial.number, time.perf_counter() - start)


@contextlib.contextmanager
def _heartbeat(storage, trial_id: int, seconds: int):
    """Record the trial's heartbeat now and every ``seconds`` while the block runs."""
    stop = threading.Event()
    storage.record_heartbeat(trial_id)

    def beat():
        while not stop.wait(seconds):
            storage.record_heartbeat(trial_id)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
