"""The cost ``J`` and its exact derivatives as functions of a flat control vector.

Optimizers see ``z = xi.ravel()``, shape ``(N m,)``. An infeasible ``z`` (an impact that
cannot happen) has cost ``+inf``, so a line search rejects the step instead of crashing; the
gradient of an infeasible point raises the model's :class:`~parkour_gym.errors.ImpactError`.
"""

from __future__ import annotations

import math

import numpy as np

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import Task
from planners.compiled import compiled_cost
from planners.derivatives import (
    Linearization,
    adjoint_gradient,
    adjoints,
    compiled_gradient,
    linearize,
    paper_gradient,
    prepared_gradient,
)
from planners.hessian import hessian, stage_hessians, step_curvature
from planners.riccati import StageModel

GRADIENTS = ("adjoint", "paper")
#: :class:`Objective`'s compiled gradient before its first use.
_UNPREPARED = object()


class Objective:
    """``J(z)`` and ``D J(z)`` of a task, counting evaluations.

    Args:
        task: the task.
        gradient: ``"adjoint"`` (O(N), default; one compiled call where the system has a
            compiled planner kernel) or ``"paper"`` (eqs. 11-12 as written).

    Attributes:
        nfev: cost evaluations so far.
        njev: gradient evaluations so far.
        nhev: Hessian evaluations so far (for second-order methods).
        exact_hessians: how many of them were of the exact Hessian (:meth:`model` with
            ``exact``, :meth:`hessian`).
        progress: ``[iteration, cost, grad_norm]`` of the method's latest iterate, float64
            ``(3,)``, written by every method's loop (the compiled loops' too) as it goes, so
            another thread can report a long plan's progress (:func:`planners.plan`'s
            ``progress``); ``[0, nan, nan]`` before the first.
        first_iteration: added to the iteration a loop notes (a solve that continues with
            another method after ``first_iteration`` iterations: Gauss-Newton's hand-over).
    """

    def __init__(self, task: Task, gradient: str = "adjoint"):
        if gradient not in GRADIENTS:
            raise ValueError(f"gradient must be one of {GRADIENTS}, got {gradient!r}")
        self.task = task
        self.gradient_form = gradient
        self.shape = task.initial_guess.shape
        self.nfev = self.njev = self.nhev = self.exact_hessians = 0
        self._key: bytes | None = None
        self._lin: Linearization | None = None
        self._value_key: bytes | None = None
        self._value = math.inf
        self._compiled_gradient = _UNPREPARED
        self.progress = np.array([0.0, math.nan, math.nan])
        self.first_iteration = 0

    def note(self, iteration: int, cost: float, grad_norm: float) -> None:
        """Record a loop's iterate ``iteration`` (its ``history`` entry) in :attr:`progress`."""
        self.progress[1], self.progress[2] = cost, grad_norm
        self.progress[0] = self.first_iteration + iteration

    def linearization(self, z: np.ndarray) -> Linearization:
        """The (cached) :class:`~planners.derivatives.Linearization` at ``z``."""
        z = np.asarray(z, dtype=float)
        key = z.tobytes()
        if key != self._key:
            self._lin = linearize(self.task, z.reshape(self.shape))
            self._key = key
        return self._lin

    def start(self, z: np.ndarray) -> float:
        """``J(z)`` of a starting point: as :meth:`value`, but an infeasible ``z`` raises the
        model's :class:`~parkour_gym.errors.ImpactError` (naming the impact)."""
        z = np.asarray(z, dtype=float)
        self.nfev += 1
        value = self._cost(z)
        self._value_key, self._value = z.tobytes(), value
        return value

    def value(self, z: np.ndarray) -> float:
        """``J(z)``, or ``+inf`` where an impact cannot happen. The last point's value is
        remembered: asking again costs (and counts) nothing."""
        z = np.asarray(z, dtype=float)
        key = z.tobytes()
        if key == self._value_key:
            return self._value
        self.nfev += 1
        try:
            value = self._cost(z)
        except ImpactError:
            value = math.inf
        self._value_key, self._value = key, value
        return value

    def _cost(self, z: np.ndarray) -> float:
        """``J(z)`` by the compiled solver's cost (:func:`planners.compiled.compiled_cost`, the
        same value as ``task.cost``); ``task.cost`` where the system has none or an impact fails
        (so the model's own :class:`~parkour_gym.errors.ImpactError` is raised, naming it)."""
        value = compiled_cost(self.task, z.ravel())
        if value is not None and value < math.inf:
            return value
        return float(self.task.cost(z.reshape(self.shape)))

    def remember(self, z: np.ndarray, value: float) -> None:
        """Take ``J(z) = value`` as the last point's value (evaluated elsewhere: the compiled
        Gauss-Newton loop); counts nothing."""
        self._value_key, self._value = np.asarray(z, dtype=float).tobytes(), float(value)

    def gradient(self, z: np.ndarray) -> np.ndarray:
        """``D J(z)`` flattened, shape ``(N m,)``."""
        self.njev += 1
        if self.gradient_form == "adjoint":
            z = np.asarray(z, dtype=float)
            if z.tobytes() != self._key:  # a cached linearization is cheaper still
                if self._compiled_gradient is _UNPREPARED:
                    self._compiled_gradient = prepared_gradient(self.task)
                controls = z.reshape(self.shape)
                grad = (compiled_gradient(self.task, controls) if self._compiled_gradient is None
                        else self._compiled_gradient(controls))
                if grad is not None:
                    return grad.ravel()
        lin = self.linearization(z)
        if self.gradient_form == "paper":
            return paper_gradient(lin)[0].ravel()
        return adjoint_gradient(lin).ravel()

    def model(self, z: np.ndarray, exact: bool, count: bool = True) -> StageModel:
        """The second-order model at ``z`` as the chain of impacts (:mod:`planners.riccati`):
        the exact Hessian's (``exact``; the system's second slot derivatives) or the
        Gauss-Newton matrix's. O(N) memory; counts as one Hessian evaluation (with ``count``;
        the plan's feedback law after the solve does not)."""
        self.nhev += bool(count)
        self.exact_hessians += bool(count and exact)
        lin = self.linearization(z)
        curvature = step_curvature(self.task, lin, adjoints(lin)) if exact else None
        return StageModel(lin.Gamma, lin.Upsilon, stage_hessians(self.task, lin), curvature)

    def hessian(self, z: np.ndarray) -> np.ndarray:
        """The exact ``D^2 J(z)``, shape ``(N m, N m)`` (:func:`planners.hessian.hessian`)."""
        self.nhev += 1
        self.exact_hessians += 1
        return hessian(self.task, self.linearization(z))
