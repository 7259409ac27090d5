"""One result type for every planning method, read as ``scipy.optimize.OptimizeResult`` is.

Beside the project's names (``cost``, ``gradient``, ``iterations``) it answers to scipy's
(``fun``, ``jac``, ``nit``) for the same values; ``x``, ``nfev``, ``njev``, ``nhev``,
``success`` and ``message`` are scipy's names already.
"""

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
        success: whether the stopping test holds at ``x``: the projected gradient norm below
            ``tol`` (:func:`planners.bounds.projected_gradient`; ``grad_norm`` itself where no
            bound is active). Every method stops on that test, so a method reports success
            exactly when its own test succeeded.
        message: why it stopped.
        history: ``(cost, grad_norm)`` after every iteration, the initial guess first.
        gains: the feedback law of the plan, ``K_k`` of ``dxi_k = K_k dx_{k-1}^+ + t_k
            dtau_{k-1}``, shape ``(N, m, n)``: the derivative of the optimal controls of impact
            ``k`` with respect to the post-impact state they start from (re-planning the tail),
            from the Riccati factorization of the exact Hessian at ``x`` (the Gauss-Newton
            matrix where the system has no second slot derivatives or the Hessian is not
            positive definite there); zero rows for controls held at a bound. ``None`` where
            neither model is positive definite.
        time_gains: ``t_k``, the same for the start time, shape ``(N, m)``.
        result_keys: for each control, its column's key in :meth:`to_dict` beside ``controls``
            (the system's ``result_keys``: the ParkourBot's ``angles`` and ``energies``).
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
    result_keys: tuple[str | None, ...] = ()
    gains: np.ndarray | None = None
    time_gains: np.ndarray | None = None

    # scipy.optimize.OptimizeResult's names for the same values.

    @property
    def fun(self) -> float:
        """``J`` at ``x`` (scipy's name for :attr:`cost`)."""
        return self.cost

    @property
    def jac(self) -> np.ndarray:
        """``D_xi J`` at ``x``, shape ``(N, m)`` (scipy's name for :attr:`gradient`)."""
        return self.gradient

    @property
    def nit(self) -> int:
        """Iterations (scipy's name for :attr:`iterations`)."""
        return self.iterations

    @property
    def angles(self) -> np.ndarray:
        """The first control of every impact, shape ``(N,)`` (the ParkourBot's leg angles,
        radians clockwise from +q1)."""
        return self.x[:, 0]

    @property
    def energies(self) -> np.ndarray | None:
        """The second control of every impact (the ParkourBot's energy inputs when they are
        controls), shape ``(N,)``; ``None`` with one control per impact."""
        return self.x[:, 1] if self.x.shape[1] > 1 else None

    def to_dict(self) -> dict:
        """JSON-serializable summary (the keys of ``parkour-plan --json``).

        ``controls`` and ``gradient`` are flattened impact-major (``xi_1, xi_2, ...``: for the
        juggler ``phi_1, u_1, phi_2, u_2, ...``); each control with a result key (the
        ParkourBot's ``angles``, ``energies``) also has its own column. ``history`` is
        :attr:`history` as records ``{"iteration", "cost", "grad_norm"}``, iteration 0 the
        initial guess (:func:`history_records`).
        """
        out = {
            "task": self.task,
            "method": self.method,
            "controls": self.x.ravel().tolist(),
            **{key: self.x[:, j].tolist() for j, key in enumerate(self.result_keys) if key},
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
            "history": history_records(self.history),
        }
        return out


def history_records(history) -> list[dict]:
    """``(cost, grad_norm)`` per iteration as the JSON records of ``parkour-plan``:
    ``{"iteration": i, "cost": J, "grad_norm": |D J|}``, ``i`` from 0 (the initial guess)."""
    return [{"iteration": i, "cost": float(cost), "grad_norm": float(norm)}
            for i, (cost, norm) in enumerate(history)]
