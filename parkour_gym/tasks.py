"""Impact-control problems, defined once for the planner and the environments, on any system.

A :class:`Task` holds the system, the start state, the number of impacts and the stage costs
``L_k(x_k^+, tau_k)`` of eq. (4)::

    L_k(x, tau) = 1/2 (x - x_{k,d})^T Q_k (x - x_{k,d}) + 1/2 w_k (tau - tau_{k,d})^2

(eq. 5 plus an optional impact-time term; the paper's cases have ``w_k = 0``). The planner's
cost ``J = sum_k L_k`` and the environment's reward ``-L_k`` both come from
:meth:`Task.stage_cost`.

Each system's module registers its tasks (:func:`register_task`) with the environment ids that
serve them (registered with Gymnasium by that call); :func:`make_task` builds any of them by id,
with every parameter as a keyword:

* the ParkourBot (:mod:`parkour_gym.systems.parkourbot`): ``bounce-terminal``, ``bounce``,
  ``climb`` (the paper's Section VI);
* the bat juggler (:mod:`parkour_gym.systems.juggler`): ``juggle``, ``juggle-walk``,
  ``juggle-height``;
* the stepping-stone hopper (:mod:`parkour_gym.systems.hopper`): ``hop``;
* a system of your own: any module that calls :func:`register_task`, loaded with ``--import``
  (:mod:`parkour_gym.plugins`).

The tables (:func:`task_ids`, :func:`env_ids`, ``TASK_IDS``) are read from the registry when
asked, so a task registered later is seen by everything that asks later.

:func:`build_task` checks and assembles the arrays of any system's task, so a task definition
only says its defaults.
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
from gymnasium.envs.registration import register as gym_register
from gymnasium.envs.registration import registry as gym_registry

from parkour_gym.plugins import IMPORT_HINT
from parkour_gym.rollout import Trajectory, as_controls, rollout
from parkour_gym.system import HybridImpactSystem


@dataclass(frozen=True)
class TaskEntry:
    """A registered task: its builder and the environments that serve it.

    Attributes:
        name: the task id.
        build: ``build(name, **kwargs) -> Task``.
        env_id: the Gymnasium id of its environment's first version (``...-v0``, the
            paper's convention), the id the project's agents and evaluation use.
        entry_point, vector_entry_point: the environment classes (``"module:Class"``).
        spec: the system's :class:`~parkour_gym.symbolic.SystemSpec` (its environment
            convention).
        success_threshold: cost under which an episode counts as a success; ``None`` (the
            default): twice the cost of the task's own optimal plan, at least ``1e-3``,
            computed on first use (:func:`agents.evaluation.episodes.success_threshold`;
            ``docs/systems.md``).
        versions: version number -> the default keywords of that version's id (the registered
            ``kwargs`` besides ``task``; ``gym.make`` keywords override them). Gymnasium's
            rule: a change of defaults is a new version, and an old id keeps its defaults.
            :func:`register_task` registers every one of them with Gymnasium.
    """

    name: str
    build: Callable[..., Task]
    env_id: str
    entry_point: str
    vector_entry_point: str
    spec: Any
    success_threshold: float | None = None
    versions: Mapping[int, Mapping[str, Any]] = field(default_factory=lambda: {0: {}})

    def __post_init__(self):
        if not self.env_id.endswith("-v0"):
            raise ValueError(f"env_id must be the first version's id (...-v0), got {self.env_id!r}")
        if 0 not in self.versions:
            raise ValueError(f"task {self.name!r}: versions must include 0 (the env_id's)")
        if hasattr(self.spec, "env_convention"):  # before any kernel is generated
            from parkour_gym.actions import check_feasible_range

            for n, keywords in self.versions.items():
                if keywords.get("feasible_actions"):
                    check_feasible_range(self.spec.env_convention(), keywords.get("action_mode"),
                                         f"task {self.name!r} version {n}")

    @property
    def env_ids(self) -> dict[str, dict[str, Any]]:
        """Every version's Gymnasium id -> its default keywords, oldest first."""
        base = self.env_id[:-len("-v0")]
        return {f"{base}-v{n}": dict(self.versions[n]) for n in sorted(self.versions)}

    @property
    def latest_env_id(self) -> str:
        """The id of the newest version (the trainable defaults)."""
        return next(reversed(self.env_ids))

    @property
    def convention(self):
        """The environment convention of the task's system."""
        return self.spec.env_convention()


def feasible_version(action_mode: str | None, reward_scale: float, penalty: float) -> dict:
    """The keywords of a ``-v2`` id, any system's: the action in ``[-1, 1]`` across the feasible
    box of the coming impact (``feasible_actions``, :mod:`parkour_gym.feasible`) in
    ``action_mode`` (``None``: the environment's default mode), rewards times
    ``reward_scale``, ``penalty`` per impact not flown (in ``J``'s units, before the scale)."""
    out = {"feasible_actions": True, "reward_scale": float(reward_scale), "penalty": float(penalty)}
    return out if action_mode is None else {"action_mode": action_mode, **out}


_REGISTRY: dict[str, TaskEntry] = {}
#: Task id -> the module that registered it (its ``__name__`` and ``__file__``).
_REGISTRANTS: dict[str, tuple[str, str | None]] = {}


class TaskTakenError(ValueError):
    """A :func:`register_task` of an id another module registered, without ``replace=True``."""


def register_task(entry: TaskEntry, *, replace: bool = False) -> None:
    """Add a task and register its environment ids with Gymnasium (a system's module calls this
    for each of its tasks, once, on import).

    Every version of :attr:`TaskEntry.env_ids` (``<Id>-v0``, ``<Id>-v1``, ...) is registered
    with ``entry_point``, ``vector_entry_point`` and ``kwargs={"task": name, **defaults}``, so
    ``gym.make("<Id>-v1")`` works with no ``gym.register`` by hand.

    Idempotent: the module that registered an id may register it again (imported twice, or
    reloaded). An id another module registered is refused, so a plugin or an ``--import`` file
    never silently replaces a built-in task; ``replace=True`` replaces it (its Gymnasium ids
    too) with one warning line.

    Raises:
        TaskTakenError: naming the id and the module that registered it first.
    """
    caller = sys._getframe(1).f_globals
    registrant = (caller.get("__name__", "?"), caller.get("__file__"))
    first = _REGISTRANTS.get(entry.name)
    again = first is not None and (first[0] == registrant[0] or (
        first[1] is not None and first[1] == registrant[1]))
    if first is not None and not again:
        if not replace:
            raise TaskTakenError(f"task {entry.name!r} is already registered by {first[0]}; register "
                                 "yours under another id, or pass register_task(..., replace=True) "
                                 "to replace it")
        warnings.warn_explicit(f"{registrant[0]} replaces the task {entry.name!r} of {first[0]} "
                               "(register_task(..., replace=True))", UserWarning,
                               filename="parkour_gym", lineno=0)
    for env_id in _REGISTRY[entry.name].env_ids if first is not None and not again else ():
        gym_registry.pop(env_id, None)  # replace=True: gym.make builds the replacement
    _REGISTRY[entry.name] = entry
    _REGISTRANTS[entry.name] = registrant
    for env_id, defaults in entry.env_ids.items():
        if env_id not in gym_registry:
            gym_register(id=env_id, entry_point=entry.entry_point,
                         vector_entry_point=entry.vector_entry_point,
                         kwargs={"task": entry.name, **defaults})


def task_entry(name: str) -> TaskEntry:
    """The registered :class:`TaskEntry` of ``name``; ``ValueError`` naming the known ids and
    how to load another (``--import``)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(_REGISTRY)} ({IMPORT_HINT})")
    return _REGISTRY[name]


@contextlib.contextmanager
def older_versions_quiet():
    """Inside: no Gymnasium "is out of date, consider upgrading" warning for a task's older
    environment versions (:attr:`TaskEntry.versions`), which are made on purpose: the paper's
    ``-v0`` convention, or a version compared with the newest. The one home of that filter."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*is out of date\. You should consider",
                                category=DeprecationWarning)
        yield


def env_ids() -> dict[str, str]:
    """Every registered task's environment ids (each task's versions oldest first) -> task id,
    read now."""
    return {env_id: name for name, entry in _REGISTRY.items() for env_id in entry.env_ids}


def env_task(env_id: str) -> str:
    """The task id of environment id ``env_id``; ``ValueError`` naming the known ids and how to
    load another (``--import``)."""
    ids = env_ids()
    if env_id not in ids:
        raise ValueError(f"unknown environment id {env_id!r}; choose one of {', '.join(ids)} "
                         f"({IMPORT_HINT})")
    return ids[env_id]


@dataclass(frozen=True, eq=False)
class Task:
    """An impact-control problem: system, start, horizon and stage costs.

    Attributes:
        name: the task id.
        system: the hybrid system.
        x0: start state ``x(tau_0)``, shape ``(n,)``.
        weights: ``Q_k``, shape ``(N, n, n)``, symmetric positive semi-definite.
        targets: ``x_{k,d}^+``, shape ``(N, n)``.
        initial_guess: the default starting controls, shape ``(N, m)``.
        time_weights: ``w_k``, shape ``(N,)``.
        time_targets: ``tau_{k,d}``, shape ``(N,)``.
        tau0: start time.
        success_threshold: cost under which an episode counts as a success; ``None``: the
            registered task's rule (:attr:`TaskEntry.success_threshold`).
        options: the keyword arguments :func:`make_task` was called with (JSON-serializable).
        cold_start: optional ``cold_start(task, x0) -> (N, m)``: a guess from another start
            (:meth:`guess_from`).
    """

    name: str
    system: HybridImpactSystem
    x0: np.ndarray
    weights: np.ndarray
    targets: np.ndarray
    initial_guess: np.ndarray
    time_weights: np.ndarray
    time_targets: np.ndarray
    tau0: float = 0.0
    success_threshold: float | None = None
    options: dict = field(default_factory=dict)
    cold_start: Callable | None = None

    @property
    def n_impacts(self) -> int:
        return len(self.targets)

    # -- stage costs --------------------------------------------------------------------

    @cached_property
    def _stage_terms(self) -> tuple[tuple, ...]:
        """Per impact ``k``: the nonzero ``(i, j, Q_k[i, j])``, ``x_{k,d}``, ``w_k``, ``tau_{k,d}``.

        The operands of :meth:`stage_cost` as Python numbers, computed once (the task's arrays
        are not to be modified after construction).
        """
        return tuple(
            (
                tuple((int(i), int(j), float(Q[i, j])) for i, j in zip(*np.nonzero(Q), strict=True)),
                tuple(float(v) for v in target),
                float(w),
                float(t),
            )
            for Q, target, w, t in zip(
                self.weights, self.targets, self.time_weights, self.time_targets, strict=True
            )
        )

    def stage_cost(self, k: int, x, tau: float) -> float:
        """``L_k(x, tau)`` for impact ``k`` (1-based): the one definition of the stage cost.

        Evaluated on Python floats over the nonzero entries of ``Q_k``, because it is on the
        hot path of every environment step.

        Args:
            k: impact index, ``1..N``.
            x: post-impact state ``x_k^+``, ``n`` numbers (array, tuple or list).
            tau: impact time ``tau_k``.
        """
        terms, target, time_weight, time_target = self._stage_terms[k - 1]
        if isinstance(x, np.ndarray):
            x = x.tolist()
        quad = 0.0
        for i, j, q in terms:
            quad += q * (x[i] - target[i]) * (x[j] - target[j])
        dt = tau - time_target
        return 0.5 * quad + 0.5 * time_weight * dt * dt

    def stage_cost_gradient(self, k, x: np.ndarray, tau):
        """``C_k = [D1 L_k, D2 L_k]`` of impact ``k``, or of a batch of impacts.

        Args:
            k: impact index (1-based), or an array of them, shape ``(B,)``.
            x: post-impact state(s), shape ``(n,)`` or ``(B, n)``.
            tau: impact time(s), scalar or shape ``(B,)``.

        Returns:
            ``(D1 L_k, D2 L_k)``: shapes ``(n,)`` and scalar, or ``(B, n)`` and ``(B,)``.
        """
        idx = np.asarray(k) - 1
        error = np.asarray(x) - self.targets[idx]
        d_state = (self.weights[idx] @ error[..., None])[..., 0]
        return d_state, self.time_weights[idx] * (tau - self.time_targets[idx])

    def stage_cost_hessian(self, k: int, x: np.ndarray, tau: float):
        """Second slot derivatives ``(D11 L_k (n, n), D12 L_k (n,), D22 L_k)``."""
        return self.weights[k - 1], np.zeros(len(x)), float(self.time_weights[k - 1])

    def stage_cost_hessians(self) -> np.ndarray:
        """:meth:`stage_cost_hessian` of every impact over ``y_k = [x_k^+; tau_k]``, shape
        ``(N, n+1, n+1)``: ``blockdiag(Q_k, w_k)`` (the stage cost is quadratic)."""
        N, n = self.weights.shape[0], self.weights.shape[1]
        out = np.zeros((N, n + 1, n + 1))
        out[:, :n, :n] = self.weights
        out[:, n, n] = self.time_weights
        return out

    @cached_property
    def weight_pairs(self) -> np.ndarray:
        """The ``(i, j)`` where some ``Q_k`` is nonzero, shape ``(T, 2)`` (int64), in the order
        :meth:`stage_cost_batch` adds its terms (the compiled Gauss-Newton loop adds them so)."""
        return np.argwhere((self.weights != 0).any(axis=0)).astype(np.int64).reshape(-1, 2)

    @cached_property
    def _batch_terms(self) -> tuple[tuple[int, int, float | np.ndarray], ...]:
        """The :attr:`weight_pairs` with ``Q_k[i, j]`` over ``k`` (shape ``(N,)``), or one
        number when every impact shares it."""
        return tuple(
            (i, j, float(self.weights[0, i, j]) if (self.weights[:, i, j] == self.weights[0, i, j]).all()
             else self.weights[:, i, j].copy())
            for i, j in self.weight_pairs.tolist()
        )

    def stage_cost_batch(self, k: np.ndarray, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``L_k`` for a batch: ``k`` shape ``(B,)`` (1-based), ``x`` ``(B, n)``, ``tau`` ``(B,)``.

        The terms of :meth:`stage_cost` in the same order, so each row equals it exactly
        (entries ``Q_k[i, j] = 0`` of some impacts add exact zeros).
        """
        idx = np.asarray(k) - 1
        x = np.asarray(x)
        targets = self._target_columns
        e = {}  # x_i - x_{k,d,i} by component i
        quad = np.zeros(len(idx))
        for i, j, q in self._batch_terms:
            for a in (i, j):
                if a not in e:
                    e[a] = x[:, a] - targets[a].take(idx)
            if isinstance(q, float):  # 1.0 * e_i is e_i exactly
                quad += e[i] * e[j] if q == 1.0 else q * e[i] * e[j]
            else:
                quad += q.take(idx) * e[i] * e[j]
        if not self.time_weights.any():
            return 0.5 * quad
        dt = tau - self.time_targets.take(idx)
        return 0.5 * quad + 0.5 * self.time_weights.take(idx) * dt * dt

    @cached_property
    def _target_columns(self) -> np.ndarray:
        """``x_{k,d}`` by component, shape ``(n, N)`` (contiguous rows for
        :meth:`stage_cost_batch`'s gathers)."""
        return np.ascontiguousarray(self.targets.T)

    # -- whole trajectories -------------------------------------------------------------

    def trajectory_cost(self, trajectory: Trajectory) -> float:
        """``J = sum_k L_k(x_k^+, tau_k)`` (eq. 4) of a rolled-out trajectory.

        The stage costs of :meth:`stage_cost_batch` (each equal to :meth:`stage_cost`'s),
        added in impact order from ``0.0``, so ``J`` equals the sum of the environments'
        ``info["stage_cost"]`` exactly.
        """
        n = trajectory.n_impacts
        costs = self.stage_cost_batch(np.arange(1, n + 1), np.asarray(trajectory.x_plus),
                                      np.asarray(trajectory.taus))
        return sum(costs.tolist())

    def rollout(self, controls) -> Trajectory:
        """Roll ``controls`` (shape ``(N, m)`` or ``(N,)``) out from the task's start."""
        xi = as_controls(controls, self.n_impacts, self.system.control_dim)
        return rollout(self.system, self.x0, xi, self.tau0)

    def cost(self, controls) -> float:
        """``J(x_init, xi)``; raises :class:`~parkour_gym.errors.ImpactError` if infeasible."""
        return self.trajectory_cost(self.rollout(controls))

    def with_start(
        self, x0, n_impacts: int | None = None, first_impact: int = 1, tau0: float | None = None
    ) -> Task:
        """The same objective from another start state over impacts ``first_impact..``.

        Used by the receding-horizon planner: the stage costs, targets and energies of impacts
        ``first_impact .. first_impact + n_impacts - 1`` of this task, starting from ``x0`` at
        time ``tau0`` (default this task's ``tau0``). The impact-time targets ``tau_{k,d}`` are
        absolute times, so with a nonzero ``time_weight`` pass ``tau0 = tau_{first_impact-1}``
        to get the tail of this objective.
        """
        start = first_impact - 1
        stop = self.n_impacts if n_impacts is None else start + n_impacts
        if not 0 <= start < stop <= self.n_impacts:
            raise ValueError(
                f"impacts {first_impact}..{stop} are outside this task's 1..{self.n_impacts}"
            )
        tail = Task(
            name=self.name,
            system=self.system.sliced(start, stop),
            x0=np.asarray(x0, dtype=float),
            weights=self.weights[start:stop],
            targets=self.targets[start:stop],
            initial_guess=self.initial_guess[start:stop],
            time_weights=self.time_weights[start:stop],
            time_targets=self.time_targets[start:stop],
            tau0=self.tau0 if tau0 is None else float(tau0),
            success_threshold=self.success_threshold,
            options=self.options,
            cold_start=self.cold_start,
        )
        if self._same_pairs_everywhere:  # every slice has this task's pairs (a re-solve's tail)
            tail.__dict__["weight_pairs"] = self.weight_pairs
        return tail

    def with_params(self, **values) -> Task:
        """The same objective (start, targets, weights, guesses) on the system with ``values``
        set (:meth:`~parkour_gym.symbolic.SymbolicSystem.with_params`: naming a world
        variant's parameter gives the variant's system); this task itself when ``values`` is
        empty. What a planner given another model plans on.

        Raises:
            ValueError: one line naming an unknown parameter or a value outside its domain.
        """
        if not values:
            return self
        return replace(self, system=self.system.with_params(**values))

    @cached_property
    def _same_pairs_everywhere(self) -> bool:
        """Whether every ``Q_k`` has its nonzero entries where the others do, so every slice of
        the impacts has this task's :attr:`weight_pairs`."""
        nonzero = self.weights != 0
        return bool((nonzero == nonzero[:1]).all())

    def guess_from(self, x0) -> np.ndarray:
        """A starting guess ``(N, m)`` for this task's impacts from another start state ``x0``:
        the task's ``cold_start`` rule (the ParkourBot's alternating walls), else its guess."""
        if self.cold_start is None:
            return self.initial_guess.copy()
        return self.cold_start(self, np.asarray(x0, dtype=float))


def per_impact_weights(Q, n_impacts: int, n: int, default: np.ndarray, name: str = "Q") -> np.ndarray:
    """``Q_k`` of every impact, shape ``(N, n, n)``, from a diagonal ``(n,)``, one ``(n, n)``
    matrix, ``(N, n, n)``, or ``None`` (``default``); checked symmetric positive semi-definite."""
    if Q is None:
        return np.repeat(np.asarray(default, dtype=float)[None], n_impacts, axis=0)
    Q = np.asarray(Q, dtype=float)
    if Q.shape == (n,):
        Q = np.diag(Q)
    if Q.shape == (n, n):
        Q = np.repeat(Q[None], n_impacts, axis=0)
    if Q.shape != (n_impacts, n, n):
        raise ValueError(
            f"{name} must have shape ({n},), ({n}, {n}) or ({n_impacts}, {n}, {n}), got {Q.shape}"
        )
    if not np.isfinite(Q).all():
        raise ValueError(f"{name} must be finite")
    if not np.allclose(Q, np.swapaxes(Q, 1, 2)):
        raise ValueError(f"{name} must be symmetric")
    eig = np.linalg.eigvalsh(Q)
    if (eig < -1e-12).any():
        k = int(np.argmax((eig < -1e-12).any(axis=1))) + 1
        raise ValueError(f"{name} of impact {k} is not positive semi-definite")
    return Q


#: The most impacts a task may have (``PARKOUR_GYM_MAX_IMPACTS`` overrides it): checked from the
#: argument before any array is made, on every path to a task (:func:`make_task`,
#: ``gym.make(..., n_impacts=...)``, a run's ``config.yaml``, ``parkour-plan --n-impacts``), so a
#: horizon of ``10**8`` is one line, not gigabytes of arrays. A task's own arrays take
#: :func:`task_bytes` (a few hundred bytes an impact); what a planner holds on top is its own
#: estimate (:func:`planners.memory_estimate`).
MAX_IMPACTS = 100_000


def max_impacts() -> int:
    """:data:`MAX_IMPACTS`, or the environment's ``PARKOUR_GYM_MAX_IMPACTS`` (a positive integer;
    ``ValueError`` otherwise)."""
    text = os.environ.get("PARKOUR_GYM_MAX_IMPACTS", "").strip()
    if not text:
        return MAX_IMPACTS
    if not text.isdigit() or int(text) < 1:
        raise ValueError(f"PARKOUR_GYM_MAX_IMPACTS={text!r}: expected a positive integer")
    return int(text)


def task_bytes(n_impacts: int, n: int = 4, m: int = 2) -> int:
    """Bytes of a task's per-impact arrays (``Q_k``, targets, guess, time weights and targets,
    float64) and of its environment's per-impact rows, for ``n`` states and ``m`` controls."""
    return int(n_impacts) * 8 * (n * n + n + m + 2 + (2 * n + 1) + m)


def check_count(n_impacts, n: int = 4, m: int = 2) -> int:
    """``n_impacts`` as a positive int at most :func:`max_impacts`, or a one-line ``ValueError``
    naming the argument, the estimate (:func:`task_bytes` of ``n`` states, ``m`` controls) and the
    cap, before anything is allocated."""
    if isinstance(n_impacts, bool) or not isinstance(n_impacts, int | np.integer) or n_impacts < 1:
        raise ValueError(f"n_impacts must be a positive integer, got {n_impacts!r}")
    cap = max_impacts()
    if n_impacts > cap:
        raise ValueError(f"n_impacts = {int(n_impacts)} exceeds the cap of {cap} impacts (its task "
                         f"alone would take about {_size(task_bytes(n_impacts, n, m))}; "
                         "PARKOUR_GYM_MAX_IMPACTS raises the cap)")
    return int(n_impacts)


def _size(nbytes: float) -> str:
    """``nbytes`` in the largest unit that keeps a number >= 1 (``"2.3 GiB"``)."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if nbytes < 1024 or unit == "GiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024
    return f"{nbytes:.3g} TiB"


def check_start(x0, n: int, names) -> np.ndarray:
    """``x0`` as ``n`` finite floats, or ``ValueError`` naming the state's components."""
    try:
        x = np.asarray(x0, dtype=float)
    except (TypeError, ValueError):
        x = np.full(0, np.nan)
    if x.shape != (n,) or not np.isfinite(x).all():
        raise ValueError(f"x0 must be {n} finite numbers [{', '.join(names)}], got {x0!r}")
    return x


def build_task(
    name: str,
    system: HybridImpactSystem,
    x0: np.ndarray,
    weights: np.ndarray,
    targets,
    guess,
    *,
    time_weight: float = 0.0,
    time_targets=None,
    success_threshold: float | None = None,
    options: dict | None = None,
    cold_start: Callable | None = None,
) -> Task:
    """Check and assemble a :class:`Task` (every system's task builder ends here).

    Args:
        name: the task id.
        system: the system.
        x0: the start, shape ``(n,)`` (checked by :func:`check_start`).
        weights: ``Q_k``, shape ``(N, n, n)`` (from :func:`per_impact_weights`).
        targets: ``x_{k,d}^+``, shape ``(N, n)``.
        guess: the initial controls, ``(N, m)`` or ``(N,)`` for ``m = 1``.
        time_weight: ``w_k``, the same for every impact (>= 0).
        time_targets: ``tau_{k,d}``, shape ``(N,)`` (default ``2 k``).
        success_threshold: default the registered task's.
        options: the keyword arguments the task was built with (JSON-serializable).
        cold_start: see :class:`Task`.

    Raises:
        ValueError: naming the argument that is wrong.
    """
    n_impacts, n = weights.shape[0], system.state_dim
    targets = np.array(targets, dtype=float)
    if targets.shape != (n_impacts, n) or not np.isfinite(targets).all():
        raise ValueError(f"targets must be finite with shape ({n_impacts}, {n}), got "
                         f"{targets.shape}")
    try:
        guess = as_controls(guess, n_impacts, system.control_dim)
    except ValueError as exc:
        raise ValueError(f"initial_guess: {exc}") from exc
    if isinstance(time_weight, bool) or not (np.isfinite(time_weight) and time_weight >= 0):
        raise ValueError(f"time_weight must be a finite number >= 0, got {time_weight!r}")
    time_targets = 2.0 * np.arange(1, n_impacts + 1) if time_targets is None else time_targets
    time_targets = np.asarray(time_targets, dtype=float)
    if time_targets.shape != (n_impacts,) or not np.isfinite(time_targets).all():
        raise ValueError(f"time_targets must be finite with shape ({n_impacts},), got "
                         f"{time_targets.tolist()}")
    reversed_guard = system.guard_failure(x0, system.impact_inputs(1, guess[0]))
    if reversed_guard:
        raise ValueError(f"task {name!r}: {reversed_guard}")
    return Task(
        name=name, system=system, x0=x0, weights=weights, targets=targets, initial_guess=guess,
        time_weights=np.full(n_impacts, float(time_weight)), time_targets=time_targets,
        success_threshold=(task_entry(name).success_threshold if success_threshold is None
                           else float(success_threshold)),  # None: the task's rule, on first use
        options=dict(options or {}), cold_start=cold_start,
    )


def make_task(name: str, **kwargs) -> Task:
    """Build a registered task by id, with its parameters as keywords.

    The keywords are the task builder's (for example
    :func:`parkour_gym.systems.parkourbot.make_parkourbot_task`), and include every parameter of
    its system.

    Raises:
        ValueError: for an unknown task, or naming the keyword that is wrong.
    """
    entry = task_entry(name)
    if "n_impacts" in kwargs:  # before the builder makes any per-impact array
        spec = entry.spec
        n = len(getattr(spec, "state", ()) or ()) or 4
        m = len(getattr(spec, "controls", ()) or ()) or 2
        check_count(kwargs["n_impacts"], n, m)
    return entry.build(name, **kwargs)


def task_ids() -> tuple[str, ...]:
    """The registered task ids, in registration order."""
    return tuple(_REGISTRY)


def __getattr__(name: str):
    """``TASK_IDS`` (the registered task ids: the ParkourBot's, the juggler's, the hopper's,
    then any other system's) and ``SUCCESS_THRESHOLDS`` (cost under which an episode counts a
    success, per task; ``None``: twice the optimal plan's, computed on use), read from the
    registry when asked: a constant computed at import time would miss the tasks registered
    after it (``from parkour_gym.tasks import TASK_IDS`` copies the tuple of that moment)."""
    if name == "TASK_IDS":
        return task_ids()
    if name == "SUCCESS_THRESHOLDS":
        return {task: entry.success_threshold for task, entry in _REGISTRY.items()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

