"""Rolling a sequence of impact controls through a hybrid system with impacts.

The one rollout loop of the project: the planner's cost, the plots and the tests all call
:func:`rollout`; the environments step the same ``system.step`` one impact at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parkour_gym.system import HybridImpactSystem


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The discrete trajectory of Section IV.

    Attributes:
        x0: start state ``x(tau_0)``, shape ``(n,)``.
        tau0: start time ``tau_0``.
        controls: impact controls ``xi_1..xi_N``, shape ``(N, m)``.
        taus: impact times ``tau_1..tau_N``, shape ``(N,)``.
        x_minus: pre-impact states ``x_1^-..x_N^-``, shape ``(N, n)``.
        x_plus: post-impact states ``x_1^+..x_N^+``, shape ``(N, n)``.
    """

    x0: np.ndarray
    tau0: float
    controls: np.ndarray
    taus: np.ndarray
    x_minus: np.ndarray
    x_plus: np.ndarray

    @property
    def n_impacts(self) -> int:
        return len(self.taus)

    def start_of(self, k: int) -> tuple[np.ndarray, float]:
        """``(x_{k-1}^+, tau_{k-1})``, the state and time the flight to impact ``k`` starts at."""
        if k == 1:
            return self.x0, self.tau0
        return self.x_plus[k - 2], float(self.taus[k - 2])


def as_controls(controls, n_impacts: int | None, control_dim: int) -> np.ndarray:
    """Validate impact controls and return them as a float array of shape ``(N, m)``.

    A 1-D array is accepted for ``m = 1`` (one angle per impact) or as the flattened
    ``(N * m,)`` vector the optimizers use.

    Raises:
        ValueError: naming the impact whose control is not finite, or the shape that is wrong.
    """
    arr = np.asarray(controls, dtype=float)
    if arr.ndim == 1 and arr.size % control_dim == 0:
        arr = arr.reshape(-1, control_dim)
    if arr.ndim != 2 or arr.shape[1] != control_dim:
        raise ValueError(
            f"impact controls must have shape (N, {control_dim}), got {np.shape(controls)}"
        )
    if n_impacts is not None and len(arr) != n_impacts:
        raise ValueError(f"expected controls for {n_impacts} impacts, got {len(arr)}")
    if not np.isfinite(arr).all():
        k = int(np.argmax(~np.isfinite(arr).all(axis=1))) + 1
        raise ValueError(f"impact {k}: impact control {arr[k - 1].tolist()} is not finite")
    return arr


def rollout(
    system: HybridImpactSystem, x0, controls, tau0: float = 0.0
) -> Trajectory:
    """Fly and impact ``N`` times from ``x0`` (eqs. 6-8): in one compiled call where the
    system has one (:meth:`~parkour_gym.system.HybridImpactSystem.compiled_rollout`), else, and
    for the error of an impact that fails, impact by impact through ``system.step``.

    Args:
        system: the hybrid system.
        x0: start state, shape ``(n,)``.
        controls: impact controls, shape ``(N, m)`` (or ``(N,)`` when ``m = 1``).
        tau0: start time.

    Returns:
        The :class:`Trajectory`.

    Raises:
        ImpactError: from the system, naming the impact that cannot happen.
        ValueError: for non-finite controls or wrong shapes.
    """
    xi = as_controls(controls, None, system.control_dim)
    x = np.asarray(x0, dtype=float)
    if x.shape != (system.state_dim,):
        raise ValueError(f"start state must have shape ({system.state_dim},), got {x.shape}")
    out = system.compiled_rollout(x, float(tau0), xi) if len(xi) else None
    if out is not None and out[0] == 0:
        return Trajectory(x0=x, tau0=float(tau0), controls=xi, taus=out[2], x_minus=out[3],
                          x_plus=out[4])
    n = len(xi)
    taus = np.empty(n)
    x_minus = np.empty((n, system.state_dim))
    x_plus = np.empty((n, system.state_dim))
    tau = float(tau0)
    state = x.tolist()
    for k, row in enumerate(xi.tolist(), start=1):
        duration, x_minus[k - 1], state = system.step(k, state, system.impact_inputs(k, row))
        x_plus[k - 1] = state
        tau += duration
        taus[k - 1] = tau
    return Trajectory(x0=x, tau0=float(tau0), controls=xi, taus=taus, x_minus=x_minus,
                      x_plus=x_plus)
