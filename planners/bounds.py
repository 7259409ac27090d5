"""Box bounds on the impact controls, and the projected gradient that measures optimality.

Every impact's control lies in a box: the ParkourBot's leg must point at the wall ahead
(``theta`` in ``(0, pi/2)`` at the right wall, ``(pi/2, pi)`` at the left) and, when the energy
is a control, ``E_k`` lies in ``params.energy_bounds``. The system says which
(:meth:`~parkour_gym.system.HybridImpactSystem.impact_control_bounds`). Methods that take bounds
(``gauss-newton``, ``newton``, ``l-bfgs-b``) keep every iterate in the box;
the others refuse a system whose own :attr:`control_bounds` are finite rather than ignore them.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.tasks import Task


def control_bounds(task: Task) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the flattened controls ``z = xi.ravel()``, each ``(N m,)``."""
    lo, hi = task.system.impact_control_bounds(task.x0, task.n_impacts)
    return np.asarray(lo, dtype=float).ravel(), np.asarray(hi, dtype=float).ravel()


def has_system_bounds(task: Task) -> bool:
    """Whether the system bounds a control (the energy), beyond the leg's feasible angles."""
    lo, hi = task.system.control_bounds
    return bool(np.isfinite(lo).any() or np.isfinite(hi).any())


def check_within(task: Task, z: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Raise a ValueError naming the impact and control of ``z`` that lies outside the box."""
    outside = (z < lo) | (z > hi)
    if outside.any():
        i = int(np.argmax(outside))
        m = task.system.control_dim
        raise ValueError(
            f"impact {i // m + 1}: control {i % m} of the initial guess is {z[i]:.6g}, outside "
            f"its bounds [{lo[i]:.6g}, {hi[i]:.6g}]"
        )


def projected_gradient(z: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``z - clip(z - g, lo, hi)``: zero exactly at a first-order (KKT) point of the box.

    Equals ``g`` where no bound is near; its norm is the stopping test of every method.
    """
    return z - np.clip(z - g, lo, hi)


def free_variables(z: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mask of the controls a descent step may move: not held at a bound by the gradient."""
    at_lo = (z <= lo) & (g > 0.0)
    at_hi = (z >= hi) & (g < 0.0)
    return ~(at_lo | at_hi)
