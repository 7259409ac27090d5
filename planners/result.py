"""One result type for every planning method (the shape of ``scipy.optimize.OptimizeResult``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(eq=False)
class PlanResult:
    """What a planner returns, whichever method ran.

    Attributes:
        task: the task id.
        method: the method name (one of :data:`planners.METHODS`).
        x: the optimal impact controls, shape ``(N, m)`` (column 0 the leg angles, radians,
            the paper's convention; column 1 the energy inputs when they are controls).
        cost: ``J`` at ``x``.
        initial_cost: ``J`` at the initial guess.
        gradient: ``D_xi J`` at ``x``, shape ``(N, m)``.
        grad_norm: Euclidean norm of ``gradient``.
        iterations: iterations of the method.
        nfev: cost evaluations (rollouts).
        njev: gradient evaluations.
        nhev: Hessian evaluations (0 for first-order methods).
        seconds: wall time of the solve.
        success: whether the stopping test was met: the projected gradient norm below ``tol``
            (:func:`planners.bounds.projected_gradient`; ``grad_norm`` itself where no bound
            is active).
        message: why it stopped.
        history: ``(cost, grad_norm)`` after every iteration, the initial guess first.
    """

    task: str
    method: str
    x: np.ndarray
    cost: float
    initial_cost: float
    gradient: np.ndarray
    grad_norm: float
    iterations: int
    nfev: int
    njev: int
    nhev: int
    seconds: float
    success: bool
    message: str
    history: list[tuple[float, float]] = field(default_factory=list)

    @property
    def angles(self) -> np.ndarray:
        """The leg angles, shape ``(N,)`` (radians, clockwise from +q1)."""
        return self.x[:, 0]

    @property
    def energies(self) -> np.ndarray | None:
        """The energy inputs, shape ``(N,)``, when they are controls; else ``None``."""
        return self.x[:, 1] if self.x.shape[1] > 1 else None

    def to_dict(self) -> dict:
        """JSON-serializable summary (the keys of ``parkour-plan --json``)."""
        out = {
            "task": self.task,
            "method": self.method,
            "angles": self.angles.tolist(),
            "cost": self.cost,
            "initial_cost": self.initial_cost,
            "grad_norm": self.grad_norm,
            "iterations": self.iterations,
            "nfev": self.nfev,
            "njev": self.njev,
            "nhev": self.nhev,
            "seconds": self.seconds,
            "success": self.success,
            "message": self.message,
            "gradient": self.gradient.ravel().tolist(),
        }
        if self.energies is not None:
            out["energies"] = self.energies.tolist()
        return out
