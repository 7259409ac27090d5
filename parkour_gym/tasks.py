"""The objectives of the paper's Section VI, defined once for the planner and the environments.

A :class:`Task` holds the system, the start state, the number of impacts and the stage costs
``L_k(x_k^+, tau_k)`` of eq. (4)::

    L_k(x, tau) = 1/2 (x - x_{k,d})^T Q_k (x - x_{k,d}) + 1/2 w_k (tau - tau_{k,d})^2

(eq. 5 plus an optional impact-time term; the paper's cases have ``w_k = 0``). The planner's
cost ``J = sum_k L_k`` and the environment's reward ``-L_k`` both come from
:meth:`Task.stage_cost`.

Tasks (ids as used by ``parkour-plan --task`` and the environments):

* ``bounce-terminal`` (VI-A): only the last post-impact state is weighted (``Q_N = I``).
* ``bounce`` (VI-B): every post-impact state is tracked, ``Q_k = I``.
* ``climb`` (VI-C): ``Q_k = diag(0, 1, 0, 0)``, target heights ``q2_0 + (k-1) h``, and
  ``E_k = m g h`` at every impact.

Bounce targets are the mirrored start state at odd impacts and the start state at even ones
(for the paper's start this is bouncing in place between the two walls). Climb uses the same
states with the heights replaced (only ``q2`` is weighted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from parkour_gym.drag import parkourbot_system
from parkour_gym.parkourbot import PAPER_X0, ParkourBotParams
from parkour_gym.rollout import Trajectory, as_controls, rollout
from parkour_gym.system import HybridImpactSystem

TASK_IDS = ("bounce-terminal", "bounce", "climb")

#: The paper's climb step ``h``.
PAPER_CLIMB_STEP = 0.15

#: Costs under which an episode counts as a success, per task (see README, "Success").
SUCCESS_THRESHOLDS = {"bounce-terminal": 1e-3, "bounce": 1e-3, "climb": 1e-3}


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
        success_threshold: cost under which an episode counts as a success.
        options: the keyword arguments :func:`make_task` was called with (JSON-serializable).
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
    success_threshold: float = 1e-3
    options: dict = field(default_factory=dict)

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

    @cached_property
    def _batch_terms(self) -> tuple[tuple[int, int, float | np.ndarray], ...]:
        """The ``(i, j)`` where some ``Q_k`` is nonzero, in :meth:`stage_cost`'s order, with
        ``Q_k[i, j]`` over ``k`` (shape ``(N,)``), or one number when every impact shares it."""
        pairs = sorted({(i, j) for terms, *_ in self._stage_terms for i, j, _ in terms})
        return tuple(
            (i, j, float(self.weights[0, i, j]) if (self.weights[:, i, j] == self.weights[0, i, j]).all()
             else self.weights[:, i, j].copy())
            for i, j in pairs
        )

    def stage_cost_batch(self, k: np.ndarray, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``L_k`` for a batch: ``k`` shape ``(B,)`` (1-based), ``x`` ``(B, n)``, ``tau`` ``(B,)``.

        The terms of :meth:`stage_cost` in the same order, so each row equals it exactly
        (entries ``Q_k[i, j] = 0`` of some impacts add exact zeros).
        """
        idx = np.asarray(k) - 1
        e = {}  # x_i - x_{k,d,i} by component i
        quad = np.zeros(len(idx))
        for i, j, q in self._batch_terms:
            for a in (i, j):
                if a not in e:
                    e[a] = x[:, a] - np.take(self.targets[:, a], idx)
            if isinstance(q, float):
                quad += e[i] * e[j] if q == 1.0 else q * e[i] * e[j]  # 1.0 * e_i is e_i exactly
            else:
                quad += np.take(q, idx) * e[i] * e[j]
        if not self.time_weights.any():
            return 0.5 * quad
        dt = tau - np.take(self.time_targets, idx)
        return 0.5 * quad + 0.5 * np.take(self.time_weights, idx) * dt * dt

    # -- whole trajectories -------------------------------------------------------------

    def trajectory_cost(self, trajectory: Trajectory) -> float:
        """``J = sum_k L_k(x_k^+, tau_k)`` (eq. 4) of a rolled-out trajectory."""
        return sum(
            self.stage_cost(k, trajectory.x_plus[k - 1], trajectory.taus[k - 1])
            for k in range(1, trajectory.n_impacts + 1)
        )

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
        system = self.system
        if isinstance(getattr(system, "energy", None), tuple):
            system = replace(system, energy=system.energy[start:stop])
        return Task(
            name=self.name,
            system=system,
            x0=np.asarray(x0, dtype=float),
            weights=self.weights[start:stop],
            targets=self.targets[start:stop],
            initial_guess=self.initial_guess[start:stop],
            time_weights=self.time_weights[start:stop],
            time_targets=self.time_targets[start:stop],
            tau0=self.tau0 if tau0 is None else float(tau0),
            success_threshold=self.success_threshold,
            options=self.options,
        )


def _per_impact_weights(Q, n_impacts: int, n: int, default: np.ndarray, name: str) -> np.ndarray:
    if Q is None:
        return np.repeat(default[None], n_impacts, axis=0)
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


def bounce_targets(x0: np.ndarray, n_impacts: int) -> np.ndarray:
    """Mirrored start state at odd impacts, the start state at even ones, shape ``(N, 4)``."""
    mirrored = np.array([-x0[0], x0[1], -x0[2], x0[3]])
    return np.array([mirrored if k % 2 == 1 else x0 for k in range(1, n_impacts + 1)])


def alternating_guess(x0: np.ndarray, n_impacts: int) -> np.ndarray:
    """The paper's guess ``[pi/5, 4 pi/5, ...]``, starting with the wall ``x0`` moves toward."""
    first_right = x0[2] >= 0
    right, left = math.pi / 5, 4 * math.pi / 5
    return np.array(
        [right if (k % 2 == 0) == first_right else left for k in range(n_impacts)]
    )


def make_task(
    name: str,
    *,
    n_impacts: int = 6,
    x0=PAPER_X0,
    h: float = PAPER_CLIMB_STEP,
    Q=None,
    targets=None,
    energy: float | list[float] | None = None,
    initial_guess=None,
    time_weight: float = 0.0,
    time_targets=None,
    energy_as_control: bool = False,
    drag: float = 0.0,
    success_threshold: float | None = None,
    params: ParkourBotParams | None = None,
    **param_overrides,
) -> Task:
    """Build one of the paper's tasks on the ParkourBot.

    Args:
        name: ``"bounce-terminal"``, ``"bounce"`` or ``"climb"``.
        n_impacts: ``N`` (>= 1).
        x0: start state ``[q1, q2, q1dot, q2dot]``.
        h: climb step per impact (climb only).
        Q: weights ``Q_k``: a diagonal ``(4,)``, one ``(4, 4)`` matrix, or ``(N, 4, 4)``.
            Defaults: ``I`` (bounce), ``I`` at the last impact only (bounce-terminal),
            ``diag(0, 1, 0, 0)`` (climb).
        targets: ``x_{k,d}^+`` as ``(N, 4)``; for climb also ``(N,)`` target heights.
        energy: energy input per impact (number or list of ``N``). Default ``0``, climb
            ``m g h``. With ``energy_as_control`` it is the initial guess of ``E_k``.
        initial_guess: starting controls ``(N,)`` angles or ``(N, m)``.
        time_weight: ``w_k`` of the impact-time term (default 0, as in the paper).
        time_targets: ``tau_{k,d}``, shape ``(N,)`` (default ``2 k``: the paper's period).
        energy_as_control: optimize ``xi_k = (theta_k, E_k)`` instead of ``theta_k``.
        drag: quadratic air drag per unit mass (1 / length, >= 0); above 0 the system is the
            numerically integrated :class:`~parkour_gym.drag.DragParkourBot`.
        success_threshold: cost of a successful episode (default :data:`SUCCESS_THRESHOLDS`).
        params: the ParkourBot's parameters; or give them as keywords (``m, g, l, d, floor,
            max_flight_time, energy_bounds``).

    Raises:
        ValueError: naming the argument that is wrong.
    """
    if name not in TASK_IDS:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASK_IDS)}")
    if not isinstance(n_impacts, int | np.integer) or n_impacts < 1:
        raise ValueError(f"n_impacts must be a positive integer, got {n_impacts!r}")
    n_impacts = int(n_impacts)
    if params is None:
        params = ParkourBotParams(**param_overrides)
    elif param_overrides:
        raise ValueError(f"give either params or keywords, not both: {sorted(param_overrides)}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (4,) or not np.isfinite(x0).all():
        raise ValueError(f"x0 must be 4 finite numbers [q1, q2, q1dot, q2dot], got {x0.tolist()}")
    if not math.isfinite(h):
        raise ValueError(f"h must be finite, got {h!r}")
    if not (math.isfinite(time_weight) and time_weight >= 0):
        raise ValueError(f"time_weight must be a finite number >= 0, got {time_weight!r}")

    n = 4
    if name == "climb":
        default_Q = np.diag([0.0, 1.0, 0.0, 0.0])
        default_energy = params.m * params.g * h
    else:
        default_Q = np.eye(n)
        default_energy = 0.0
    weights = _per_impact_weights(Q, n_impacts, n, default_Q, "Q")
    if name == "bounce-terminal" and Q is None:
        weights[:-1] = 0.0

    default_targets = bounce_targets(x0, n_impacts)
    if name == "climb":
        default_targets[:, 1] = x0[1] + h * np.arange(n_impacts)
    if targets is None:
        targets = default_targets
    else:
        targets = np.array(targets, dtype=float)
        if name == "climb" and targets.shape == (n_impacts,):
            heights, targets = targets, default_targets
            targets[:, 1] = heights
        if targets.shape != (n_impacts, n) or not np.isfinite(targets).all():
            raise ValueError(f"targets must be finite with shape ({n_impacts}, {n}), got "
                             f"{targets.shape}")

    energy = default_energy if energy is None else energy
    if isinstance(energy, list | tuple | np.ndarray):
        energy = tuple(float(e) for e in energy)
        if len(energy) != n_impacts:
            raise ValueError(f"energy must have {n_impacts} entries, got {len(energy)}")
    system = parkourbot_system(params, drag=drag, energy=0.0 if energy_as_control else energy,
                               energy_as_control=energy_as_control)

    if initial_guess is None:
        guess = alternating_guess(x0, n_impacts)[:, None]
        if energy_as_control:
            e = np.broadcast_to(np.asarray(energy, dtype=float), (n_impacts,))
            guess = np.column_stack([guess[:, 0], e])
    else:
        try:
            guess = as_controls(initial_guess, n_impacts, system.control_dim)
        except ValueError as exc:
            raise ValueError(f"initial_guess: {exc}") from exc

    time_targets = 2.0 * np.arange(1, n_impacts + 1) if time_targets is None else time_targets
    time_targets = np.asarray(time_targets, dtype=float)
    if time_targets.shape != (n_impacts,) or not np.isfinite(time_targets).all():
        raise ValueError(f"time_targets must be finite with shape ({n_impacts},), got "
                         f"{time_targets.tolist()}")
    options = dict(
        n_impacts=n_impacts, x0=x0.tolist(), h=float(h), time_weight=float(time_weight),
        energy_as_control=bool(energy_as_control), drag=float(drag), **params.to_dict(),
    )
    return Task(
        name=name,
        system=system,
        x0=x0,
        weights=weights,
        targets=targets,
        initial_guess=guess,
        time_weights=np.full(n_impacts, float(time_weight)),
        time_targets=time_targets,
        success_threshold=(SUCCESS_THRESHOLDS[name] if success_threshold is None
                           else float(success_threshold)),
        options=options,
    )
