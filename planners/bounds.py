"""The planners' feasible set: one box of impact controls for every method and the environments.

Every impact's control lies in a box, the intersection of

* the system's own per-impact bounds
  (:meth:`~parkour_gym.system.HybridImpactSystem.impact_control_bounds`): the ParkourBot's leg
  must point at the wall ahead (``theta`` in ``[0, pi/2]`` at the right wall, ``[pi/2, pi]`` at
  the left) and, when the energy is a control, ``E_k`` lies in ``params.energy_bounds``;
* the range the environments accept for that input (the system's
  :class:`~parkour_gym.actions.EnvConvention`: the hull over its action modes, a mirrored mode
  counted on both sides): the juggler's tilt ``phi`` in ``[-pi/6, pi/6]`` rad and paddle speed
  ``u`` in ``[-2, 2]`` m/s, the ParkourBot's ``theta`` in ``[0, pi]``.

So a planned control is one the environment can play. Every method keeps every iterate in the
box: the second-order methods and ``steepest`` project (``clip``) their trial points,
``l-bfgs-b`` takes it as scipy's ``bounds``, and ``bfgs`` and ``trust-exact`` (whose scipy
implementations take no bounds) run on unconstrained variables ``y`` mapped into the box by
:class:`BoxMap`. Optimality is measured for all of them by :func:`projected_gradient`.
"""

from __future__ import annotations

import weakref

import numpy as np

from parkour_gym.tasks import Task


def environment_bounds(system) -> tuple[np.ndarray, np.ndarray]:
    """The range the environments accept for each control, each shape ``(m,)``.

    For each control named in one of the system's action modes: the hull of its ranges over
    the modes (a mirrored mode ``input = mirror - a`` adds ``[mirror - high, mirror - low]``).
    A control no mode sets (or a system without a convention) is unbounded here.
    """
    lo, hi = _environment_box(system)
    return lo.copy(), hi.copy()


#: :func:`environment_bounds` by system, read-only (a system's convention does not change;
#: every plan, and so every receding-horizon re-solve, reads it).
_ENVIRONMENT_BOXES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _environment_box(system) -> tuple[np.ndarray, np.ndarray]:
    """:func:`environment_bounds`, read-only, made once per system (where it can be weakly
    referenced)."""
    try:
        return _ENVIRONMENT_BOXES[system]
    except (KeyError, TypeError):
        pass
    m = system.control_dim
    lo, hi = np.full(m, -np.inf), np.full(m, np.inf)
    convention = getattr(system, "convention", None)
    names = getattr(system, "controls", None)
    if convention is None or names is None:
        names = ()
    for j, name in enumerate(names):
        ranges = []
        for mode in convention.modes.values():
            if name in mode:
                a = mode[name]
                ranges.append((a.low, a.high))
                if a.mirror is not None:
                    ranges.append((a.mirror - a.high, a.mirror - a.low))
        if ranges:
            lo[j] = min(r[0] for r in ranges)
            hi[j] = max(r[1] for r in ranges)
    lo.flags.writeable = hi.flags.writeable = False
    try:
        _ENVIRONMENT_BOXES[system] = (lo, hi)
    except TypeError:  # a system that cannot be weakly referenced (or hashed): made each time
        pass
    return lo, hi


def control_bounds(task: Task) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the flattened controls ``z = xi.ravel()``, each ``(N m,)``:
    the system's per-impact bounds intersected with :func:`environment_bounds`.

    Raises:
        ValueError: if the two leave an empty range for some control (naming it).
    """
    lo, hi = task.system.impact_control_bounds(task.x0, task.n_impacts)
    env_lo, env_hi = _environment_box(task.system)
    lo = np.maximum(np.asarray(lo, dtype=float), env_lo).ravel()
    hi = np.minimum(np.asarray(hi, dtype=float), env_hi).ravel()
    empty = lo > hi
    if empty.any():
        i = int(np.argmax(empty))
        m = task.system.control_dim
        raise ValueError(f"impact {i // m + 1}: control {i % m} has an empty feasible range "
                         f"[{lo[i]:.6g}, {hi[i]:.6g}] (system bounds and environment range)")
    return lo, hi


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

    Equals ``g`` where no bound is near; its norm below ``tol`` is every method's success test.
    """
    return z - np.clip(z - g, lo, hi)


def free_variables(z: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mask of the controls a descent step may move: not held at a bound by the gradient."""
    at_lo = (z <= lo) & (g > 0.0)
    at_hi = (z >= hi) & (g < 0.0)
    return ~(at_lo | at_hi)


class BoxMap:
    """A smooth map of unconstrained ``y`` onto the box ``[lo, hi]`` (MINUIT's, as in lmfit).

    Per coordinate: two finite bounds ``z = lo + (hi - lo) (1 + sin y) / 2``; only a lower
    bound ``z = lo - 1 + sqrt(y^2 + 1)``; only an upper bound ``z = hi + 1 - sqrt(y^2 + 1)``;
    none ``z = y``. The map is diagonal, so ``dJ/dy = (dz/dy) dJ/dz``.
    A bound is reached at finite ``y`` where ``dz/dy = 0``: there the gradient in ``y``
    vanishes, so an optimum held at a bound is a stationary point in ``y`` too.

    Args:
        lo, hi: bounds, each shape ``(n,)`` (``-inf``/``inf`` where none).
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray):
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        fin_lo, fin_hi = np.isfinite(self.lo), np.isfinite(self.hi)
        self.both = fin_lo & fin_hi
        self.lower = fin_lo & ~fin_hi
        self.upper = ~fin_lo & fin_hi
        self.half = np.where(self.both, 0.5 * (self.hi - self.lo), 0.0)

    def to_box(self, y: np.ndarray) -> np.ndarray:
        """``z(y)``, in ``[lo, hi]`` for every ``y`` (clipped against rounding)."""
        z = np.array(y, dtype=float)
        b, lw, up = self.both, self.lower, self.upper
        z[b] = self.lo[b] + self.half[b] * (1.0 + np.sin(y[b]))
        z[lw] = self.lo[lw] + np.sqrt(y[lw] ** 2 + 1.0) - 1.0
        z[up] = self.hi[up] - np.sqrt(y[up] ** 2 + 1.0) + 1.0
        return np.clip(z, self.lo, self.hi)

    def from_box(self, z: np.ndarray) -> np.ndarray:
        """A ``y`` with ``to_box(y) = z`` (``z`` within the box): the branch through ``y = 0``
        at the box's middle (two bounds) or at the bound itself (one bound)."""
        y = np.array(z, dtype=float)
        b, lw, up = self.both, self.lower, self.upper
        y[b] = np.arcsin(np.clip((z[b] - self.lo[b]) / self.half[b] - 1.0, -1.0, 1.0))
        y[lw] = np.sqrt((z[lw] - self.lo[lw] + 1.0) ** 2 - 1.0)
        y[up] = np.sqrt((self.hi[up] - z[up] + 1.0) ** 2 - 1.0)
        return y

    def slope(self, y: np.ndarray) -> np.ndarray:
        """``dz/dy``, shape ``(n,)`` (the map is diagonal)."""
        d = np.ones_like(y, dtype=float)
        b, lw, up = self.both, self.lower, self.upper
        d[b] = self.half[b] * np.cos(y[b])
        d[lw] = y[lw] / np.sqrt(y[lw] ** 2 + 1.0)
        d[up] = -y[up] / np.sqrt(y[up] ** 2 + 1.0)
        return d

    def curvature(self, y: np.ndarray) -> np.ndarray:
        """``d^2 z / dy^2``, shape ``(n,)``."""
        d = np.zeros_like(y, dtype=float)
        b, lw, up = self.both, self.lower, self.upper
        d[b] = -self.half[b] * np.sin(y[b])
        d[lw] = (y[lw] ** 2 + 1.0) ** -1.5
        d[up] = -((y[up] ** 2 + 1.0) ** -1.5)
        return d

    def gradient(self, y: np.ndarray, g_z: np.ndarray) -> np.ndarray:
        """``d J / dy = (dz/dy) g_z`` from the gradient ``g_z`` in the box's variables."""
        return self.slope(y) * g_z

    def hessian(self, y: np.ndarray, g_z: np.ndarray, H_z: np.ndarray) -> np.ndarray:
        """``d^2 J / dy^2 = D H_z D + diag(g_z z''(y))`` with ``D = diag(dz/dy)``."""
        d = self.slope(y)
        H = H_z * d[:, None] * d[None, :]
        H.flat[:: len(y) + 1] += g_z * self.curvature(y)
        return H

