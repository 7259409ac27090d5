"""The ParkourBot of the paper's Section VI: a point mass bouncing between two walls.

This module is the one place the physics lives; the planner, the environments and the agents
all call it.

Model. A point mass ``m`` flies ballistically (gravity ``g`` downward) in a vertical chute whose
walls are the lines ``q1 = +d`` (the right wall) and ``q1 = -d`` (the left wall). The state is
``x = [q1, q2, q1dot, q2dot]`` (positions in length units, velocities in length per time). At
each impact a massless springy leg of length ``l`` at angle ``theta`` (radians, measured
clockwise from the +q1 axis, so the foot is at ``q + l [cos theta, -sin theta]``) touches the
wall ahead; the impulse acts along the leg, which reverses the radial velocity and adds the
energy ``E`` (eq. of Section VI: ``rdot^+ = sqrt(rdot^-^2 + 2 E / m)``); the normal velocity is
kept. The wall ahead is the one the body moves toward: the right wall when ``q1dot > 0``.

Angles that point the leg at the right wall have ``cos theta > 0`` (the paper's ``pi/4``), at
the left wall ``cos theta < 0`` (``3 pi/4``).

Two errata of the paper are corrected here:

* Section VI's impact-time formula ``(+-d - q1 - l cos theta) / q1dot`` is the flight
  *duration*; the impact time is ``tau_k = tau_{k-1} + duration``, hence ``D3 tau_k = 1``.
* The flight dynamics are written ``q2ddot = -g/m``; physically ``q2ddot = -g`` (the two agree
  at the paper's ``m = 1``). ``m`` enters only through the energy input ``2 E / m``.

Hot paths (one environment step) use the scalar functions :func:`fly` and :func:`rebound`,
written with :mod:`math` on Python floats; :func:`fly_and_rebound_batch` is the same physics
over numpy arrays for the vectorized environment.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from parkour_gym import errors
from parkour_gym.system import FlightDerivatives, HybridImpactSystem, ImpactMapDerivatives

#: The paper's start state ``x(tau_0) = [-1, -0.5, 1, 1]``.
PAPER_X0 = (-1.0, -0.5, 1.0, 1.0)


def _default_half_width(l: float) -> float:
    return 1.0 + l * math.cos(math.pi / 4)


@dataclass(frozen=True)
class ParkourBotParams:
    """Physical parameters of the ParkourBot and of its chute.

    Attributes:
        m: mass (> 0). Enters only the energy input ``2 E / m``.
        g: gravitational acceleration (>= 0), along -q2.
        l: leg length (> 0).
        d: distance from the chute's centre to either wall (> 0). ``None`` takes the paper's
            ``1 + l cos(pi/4)``, computed from ``l``.
        floor: lowest height ``q2`` the body may reach before an impact; lower is a
            :class:`~parkour_gym.errors.BelowFloor` failure.
        max_flight_time: longest flight allowed (> 0); longer is a
            :class:`~parkour_gym.errors.FlightTooLong` failure.
        energy_bounds: ``(E_min, E_max)``, the range of the energy input when it is a control.
    """

    m: float = 1.0
    g: float = 1.0
    l: float = 0.3
    d: float | None = None
    floor: float = -10.0
    max_flight_time: float = 20.0
    energy_bounds: tuple[float, float] = (-0.5, 0.5)

    def __post_init__(self):
        if self.d is None and isinstance(self.l, int | float):
            object.__setattr__(self, "d", _default_half_width(float(self.l)))
        try:
            bounds = tuple(float(e) for e in self.energy_bounds)
        except (TypeError, ValueError):
            bounds = ()
        if len(bounds) != 2:
            raise ValueError(
                f"ParkourBot parameter 'energy_bounds' must be two numbers (E_min, E_max), "
                f"got {self.energy_bounds!r}"
            )
        object.__setattr__(self, "energy_bounds", bounds)
        for name in ("m", "g", "l", "d", "floor", "max_flight_time"):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, int | float)
                    or not math.isfinite(value)):
                raise ValueError(f"ParkourBot parameter {name!r} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("m", "l", "d", "max_flight_time"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ParkourBot parameter {name!r} must be > 0, got {getattr(self, name)!r}")
        if self.g < 0:
            raise ValueError(f"ParkourBot parameter 'g' must be >= 0, got {self.g!r}")
        lo, hi = self.energy_bounds
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(
                f"ParkourBot parameter 'energy_bounds' must be finite (E_min, E_max) with "
                f"E_min <= E_max, got {self.energy_bounds!r}"
            )

    def to_dict(self) -> dict:
        """JSON-serializable dictionary of the parameters."""
        return asdict(self)


# --------------------------------------------------------------------------------------
# Scalar physics (Python floats; the hot path of one environment step)
# --------------------------------------------------------------------------------------


def fly(
    q1: float, q2: float, v1: float, v2: float, theta: float, p: ParkourBotParams, impact: int = 1
) -> tuple[float, float, float, float, float]:
    """Ballistic flight until the foot, at angle ``theta``, touches the wall ahead.

    Args:
        q1, q2, v1, v2: post-impact state ``x_{k-1}^+``.
        theta: leg angle of the coming impact (radians, clockwise from +q1).
        p: the parameters.
        impact: index ``k`` of the coming impact, for error messages.

    Returns:
        ``(duration, q1, q2, v1, v2)``: the flight duration ``tau_k - tau_{k-1}`` and the
        pre-impact state ``x_k^-``.

    Raises:
        ImpactError: one of its subclasses when the flight cannot end in an impact.
    """
    if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(v1) and math.isfinite(v2)):
        raise errors.NonFiniteInput(impact, f"state before the flight is {[q1, q2, v1, v2]}")
    if not math.isfinite(theta):
        raise errors.NonFiniteInput(impact, f"leg angle theta = {theta!r}")
    if v1 == 0.0:
        raise errors.NoHorizontalVelocity(impact, "q1dot = 0, the body never reaches a wall")
    wall = 1.0 if v1 > 0.0 else -1.0
    c = math.cos(theta)
    if wall * c <= 0.0:
        side = "right" if wall > 0 else "left"
        raise errors.LegPointsAway(
            impact,
            f"theta = {theta:.6g} rad has cos(theta) = {c:.3g}; the leg must point at the "
            f"{side} wall ahead (cos(theta) {'>' if wall > 0 else '<'} 0)",
        )
    duration = (wall * p.d - q1 - p.l * c) / v1
    if duration <= 0.0:
        raise errors.FootCannotReach(
            impact,
            f"the foot is already at or past the wall (q1 = {q1:.6g}, foot at "
            f"{q1 + p.l * c:.6g}, wall at {wall * p.d:.6g}); flight duration {duration:.3g}",
        )
    if duration > p.max_flight_time:
        raise errors.FlightTooLong(
            impact, f"flight of {duration:.6g} exceeds max_flight_time = {p.max_flight_time:.6g}"
        )
    q2m = q2 + v2 * duration - 0.5 * p.g * duration * duration
    if q2m < p.floor:
        raise errors.BelowFloor(
            impact, f"pre-impact height q2 = {q2m:.6g} is below the floor {p.floor:.6g}"
        )
    q1m, v2m = q1 + v1 * duration, v2 - p.g * duration
    if not (math.isfinite(q1m) and math.isfinite(q2m) and math.isfinite(v2m)):
        raise errors.NonFiniteInput(
            impact, f"the pre-impact state {[q1m, q2m, v1, v2m]} overflows"
        )
    return duration, q1m, q2m, v1, v2m


def rebound(
    q1: float,
    q2: float,
    v1: float,
    v2: float,
    theta: float,
    energy: float,
    p: ParkourBotParams,
    impact: int = 1,
) -> tuple[float, float, float, float]:
    """The impact map ``Delta_k``: the post-impact state from the pre-impact state.

    Args:
        q1, q2, v1, v2: pre-impact state ``x_k^-``.
        theta: leg angle (radians, clockwise from +q1).
        energy: net energy input ``E_k`` of the impact.
        p: the parameters.
        impact: index ``k``, for error messages.

    Returns:
        ``(q1, q2, v1, v2)`` after the impact.

    Raises:
        ImpactError: when the leg is not compressed, the energy is too negative, or the body
            would keep moving into the wall.
    """
    if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(v1) and math.isfinite(v2)):
        raise errors.NonFiniteInput(impact, f"pre-impact state is {[q1, q2, v1, v2]}")
    if not (math.isfinite(theta) and math.isfinite(energy)):
        raise errors.NonFiniteInput(impact, f"leg angle theta = {theta!r}, energy input E = {energy!r}")
    s, c = math.sin(theta), math.cos(theta)
    normal = s * v1 + c * v2
    radial = -c * v1 + s * v2
    if radial >= 0.0:
        raise errors.LegNotCompressed(
            impact, f"pre-impact radial velocity rdot = {radial:.6g} is not negative"
        )
    radial_sq = radial * radial + 2.0 * energy / p.m
    if radial_sq < 0.0:
        raise errors.InsufficientEnergy(
            impact,
            f"rdot^2 + 2E/m = {radial_sq:.6g} < 0 (rdot = {radial:.6g}, E = {energy:.6g})",
        )
    radial_plus = math.sqrt(radial_sq)
    v1p = s * normal - c * radial_plus
    v2p = c * normal + s * radial_plus
    if not (math.isfinite(v1p) and math.isfinite(v2p)):
        raise errors.NonFiniteInput(
            impact, f"the post-impact velocity {[v1p, v2p]} overflows (rdot^2 + 2E/m = {radial_sq:.6g})"
        )
    if v1p * v1 >= 0.0:
        raise errors.ReboundIntoWall(
            impact, f"post-impact q1dot = {v1p:.6g} still moves toward the wall just hit"
        )
    return q1, q2, v1p, v2p


# --------------------------------------------------------------------------------------
# Batched physics (numpy arrays; the vectorized environment)
# --------------------------------------------------------------------------------------


def fly_and_rebound_batch(
    x: np.ndarray, theta: np.ndarray, energy: np.ndarray, p: ParkourBotParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One flight and one impact for a batch of states, without raising.

    The same physics and the same checks, in the same order, as :func:`fly` then
    :func:`rebound`.

    Args:
        x: post-impact states, shape ``(B, 4)``.
        theta: leg angles, shape ``(B,)``.
        energy: energy inputs, shape ``(B,)``.
        p: the parameters.

    Returns:
        ``(duration, x_minus, x_plus, failure)``: shapes ``(B,)``, ``(B, 4)``, ``(B, 4)``,
        ``(B,)``. ``failure`` is 0 where the impact succeeded, else ``1 +`` the index of the
        reason in :data:`parkour_gym.errors.FAILURE_REASONS`. Failed rows hold finite
        placeholder values (``x_minus = x_plus = x``, ``duration = 0``). The state arrays
        are column-contiguous (Fortran order), so their columns are fast to step again.
    """
    with np.errstate(all="ignore"):
        return _fly_and_rebound_batch(x, theta, energy, p)


def _fly_and_rebound_batch(x, theta, energy, p):
    q1, q2, v1, v2 = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
    s, c = np.sin(theta), np.cos(theta)
    # copysign(d, q1dot) is wall * d, the wall ahead being +1 when q1dot > 0; rows with
    # q1dot = 0 divide by zero here and fail below.
    duration = (np.copysign(p.d, v1) - q1 - p.l * c) / v1
    q2m = q2 + v2 * duration - 0.5 * p.g * duration * duration
    v2m = v2 - p.g * duration
    q1m = q1 + v1 * duration
    normal = s * v1 + c * v2m
    radial = -c * v1 + s * v2m
    radial_sq = radial * radial + 2.0 * energy / p.m
    radial_plus = np.sqrt(np.maximum(radial_sq, 0.0))
    v1p = s * normal - c * radial_plus
    v2p = c * normal + s * radial_plus
    # A row passing these cheap tests passes every check of fly() and rebound(): a sum is
    # finite only if every term is (and non-finite inputs reach these terms or fail a
    # comparison, as NaN does); v1p * v1 < 0 implies v1 != 0, and then v1 * c > 0 is the
    # leg-direction check wall * c > 0. Only the other rows go through the checks one by one.
    ok = np.isfinite(q1m + q2m + v2m + v1p + v2p)
    ok &= v1p * v1 < 0.0
    ok &= v1 * c > 0.0
    ok &= duration > 0.0
    ok &= duration <= p.max_flight_time
    ok &= q2m >= p.floor
    ok &= radial < 0.0
    ok &= radial_sq >= 0.0
    # Built as (4, B) and transposed: column-contiguous (B, 4) arrays, so that the next
    # step's columns x[:, i] are contiguous.
    x_minus = np.array((q1m, q2m, v1, v2m)).T
    x_plus = np.array((q1m, q2m, v1p, v2p)).T
    failure = np.zeros(len(x), dtype=np.int64)
    if not ok.all():
        rows = np.flatnonzero(~ok)
        failure[rows] = _failure_codes(
            *(a[rows] for a in (x, theta, energy, c, duration, q1m, q2m, v2m, radial, radial_sq,
                                v1p, v2p)),
            p,
        )
        bad = rows[failure[rows] > 0]
        duration[bad] = 0.0
        x_minus[bad] = np.nan_to_num(x[bad])
        x_plus[bad] = x_minus[bad]
    return duration, x_minus, x_plus, failure


def _failure_codes(x, theta, energy, c, duration, q1m, q2m, v2m, radial, radial_sq, v1p, v2p, p):
    """Failure code of each row (0: none), from the checks of fly() then rebound(), in order."""
    v1 = x[:, 2]
    wall = np.where(v1 > 0.0, 1.0, -1.0)
    non_finite = errors.FAILURE_TYPES.index(errors.NonFiniteInput) + 1
    code = {t: i + 1 for i, t in enumerate(errors.FAILURE_TYPES)}
    # (code, failed) in the order fly() then rebound() check them.
    checks = (
        (non_finite, ~(np.isfinite(x).all(axis=1) & np.isfinite(theta))),
        (code[errors.NoHorizontalVelocity], v1 == 0.0),
        (code[errors.LegPointsAway], wall * c <= 0.0),
        (code[errors.FootCannotReach], duration <= 0.0),
        (code[errors.FlightTooLong], duration > p.max_flight_time),
        (code[errors.BelowFloor], q2m < p.floor),
        (non_finite, ~(np.isfinite(q1m) & np.isfinite(q2m) & np.isfinite(v2m))),
        (non_finite, ~np.isfinite(energy)),
        (code[errors.LegNotCompressed], radial >= 0.0),
        (code[errors.InsufficientEnergy], radial_sq < 0.0),
        (non_finite, ~(np.isfinite(v1p) & np.isfinite(v2p))),
        (code[errors.ReboundIntoWall], v1p * v1 >= 0.0),
    )
    failure = np.zeros(len(x), dtype=np.int64)
    for value, failed in reversed(checks):  # the first failing check wins
        failure[failed] = value
    return failure


def leg_angle_bounds(x0, n_impacts: int) -> tuple[np.ndarray, np.ndarray]:
    """Leg angles that point at the wall ahead, for every impact of a plan from ``x0``.

    Every feasible impact reverses ``q1dot``, so the walls alternate, starting with the one
    ``x0`` moves toward (the right wall when ``q1dot >= 0``). The right wall needs ``theta`` in
    ``(0, pi/2)``, the left ``(pi/2, pi)`` (radians, clockwise from +q1).

    Returns:
        ``(lower, upper)``, each shape ``(N,)``.
    """
    first_right = float(x0[2]) >= 0.0
    right = (np.arange(n_impacts) % 2 == 0) == first_right
    return np.where(right, 0.0, 0.5 * math.pi), np.where(right, 0.5 * math.pi, math.pi)


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched outer product: ``(B, p), (B, p) -> (B, p, p)``."""
    return a[:, :, None] * b[:, None, :]


def _d2_product(a, da, d2a, b, db, d2b) -> np.ndarray:
    """Second derivative of ``a b`` from those of ``a`` and ``b`` (batched, ``(B, p, p)``)."""
    return (d2a * b[:, None, None] + _outer(da, db) + _outer(db, da)
            + a[:, None, None] * d2b)


def _floats(x) -> list:
    """A state as Python numbers (``tolist`` is the fast path for an array)."""
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


_EYE4 = np.eye(4)


def _identities(B: int, n: int) -> np.ndarray:
    """``B`` identity matrices, shape ``(B, n, n)``."""
    eye = np.empty((B, n, n))
    eye[:] = _EYE4 if n == 4 else np.eye(n)
    return eye


def _single(batch):
    """The only entry of a batched derivative dataclass, as the unbatched dataclass."""
    return type(batch)(**{name: getattr(batch, name)[0] for name in batch.__dataclass_fields__})


# --------------------------------------------------------------------------------------
# The system of Section V
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParkourBot(HybridImpactSystem):
    """The ParkourBot as a :class:`~parkour_gym.system.HybridImpactSystem`.

    The impact control is ``xi_k = [theta_k]`` (the paper), or ``xi_k = [theta_k, E_k]`` when
    ``energy_as_control`` is set. Otherwise ``E_k`` comes from ``energy``: one number for every
    impact, or a sequence indexed by impact (``energy[k-1]``).

    Attributes:
        params: the physical parameters.
        energy: net energy input per impact when it is not a control.
        energy_as_control: whether ``xi_k`` includes ``E_k``.
    """

    params: ParkourBotParams = field(default_factory=ParkourBotParams)
    energy: float | tuple[float, ...] = 0.0
    energy_as_control: bool = False

    state_dim = 4

    def __post_init__(self):
        energy = self.energy
        if isinstance(energy, Sequence | np.ndarray):
            energy = tuple(float(e) for e in energy)
            bad = [i + 1 for i, e in enumerate(energy) if not math.isfinite(e)]
        else:
            energy = float(energy)
            bad = [] if math.isfinite(energy) else [1]
        if bad:
            raise ValueError(f"energy input must be finite; impact {bad[0]} has {self.energy!r}")
        object.__setattr__(self, "energy", energy)

    @property
    def control_dim(self) -> int:  # type: ignore[override]
        return 2 if self.energy_as_control else 1

    @property
    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.energy_as_control:
            lo, hi = self.params.energy_bounds
            return np.array([-np.inf, lo]), np.array([np.inf, hi])
        return np.array([-np.inf]), np.array([np.inf])

    def energy_at(self, k: int, xi: np.ndarray | None = None) -> float:
        """Energy input ``E_k`` of impact ``k`` (from ``xi`` when energy is a control)."""
        if self.energy_as_control:
            return float(xi[1])
        if isinstance(self.energy, tuple):
            if not 1 <= k <= len(self.energy):
                raise ValueError(
                    f"impact {k}: the energy schedule has only {len(self.energy)} entries"
                )
            return self.energy[k - 1]
        return self.energy

    def energies_at(self, k: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """:meth:`energy_at` of a batch: ``k`` shape ``(B,)`` (1-based), ``xi`` ``(B, m)``."""
        if self.energy_as_control:
            return np.asarray(xi[:, 1], dtype=float)
        if isinstance(self.energy, tuple):
            k = np.asarray(k)
            if k.min() < 1 or k.max() > len(self.energy):
                raise ValueError(
                    f"impact {int(k.max())}: the energy schedule has only {len(self.energy)} entries"
                )
            return np.asarray(self.energy)[k - 1]
        return np.full(len(k), self.energy)

    def impact_control_bounds(self, x0, n_impacts):
        """Leg angles from :func:`leg_angle_bounds`, energies from ``params.energy_bounds``."""
        lo, hi = (np.tile(b, (n_impacts, 1)) for b in self.control_bounds)
        lo[:, 0], hi[:, 0] = leg_angle_bounds(x0, n_impacts)
        return lo, hi

    # -- the four methods of Section V ------------------------------------------------

    def flight(self, k, x_prev, tau_prev, xi):
        duration, *x_minus = fly(*_floats(x_prev), float(xi[0]), self.params, k)
        return float(tau_prev) + duration, np.array(x_minus)

    def impact_map(self, k, x_minus, xi):
        return np.array(
            rebound(*_floats(x_minus), float(xi[0]), self.energy_at(k, xi), self.params, k)
        )

    def flight_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus):
        return _single(self.flight_derivatives_batch(
            np.array([k]), np.asarray(x_prev, dtype=float)[None], np.array([tau_prev], dtype=float),
            np.asarray(xi, dtype=float)[None], np.array([tau], dtype=float),
            np.asarray(x_minus, dtype=float)[None],
        ))

    def impact_map_derivatives(self, k, x_minus, xi):
        return _single(self.impact_map_derivatives_batch(
            np.array([k]), np.asarray(x_minus, dtype=float)[None], np.asarray(xi, dtype=float)[None]
        ))

    # -- the same, vectorized over impacts (the planner's linearization) ---------------

    def flight_derivatives_batch(self, k, x_prev, tau_prev, xi, tau, x_minus):
        p = self.params
        B = len(k)
        inv_v1 = 1.0 / x_prev[:, 2]
        duration = tau - tau_prev
        d_control = np.zeros((B, self.control_dim))
        d_control[:, 0] = p.l * np.sin(xi[:, 0]) * inv_v1
        phi = _identities(B, 4)
        phi[:, 0, 2] = phi[:, 1, 3] = duration
        d_tau_d_state = np.zeros((B, 4))
        d_tau_d_state[:, 0] = -inv_v1
        d_tau_d_state[:, 2] = -duration * inv_v1
        f_start = np.empty((B, 4))
        f_start[:, :2] = x_prev[:, 2:]
        f_start[:, 2:] = (0.0, -p.g)
        f_end = f_start.copy()
        f_end[:, 1] = x_minus[:, 3]
        return FlightDerivatives(
            d_tau_d_control=d_control,
            d_tau_d_state=d_tau_d_state,
            d_tau_d_time=np.ones(B),
            phi=phi,
            f_start=f_start,
            f_end=f_end,
        )

    def _impact_velocities(self, k, x_minus, xi):
        """``sin, cos, n, rdot^-, rdot^+`` of a batch of impacts (Section VI)."""
        theta, v1, v2 = xi[:, 0], x_minus[:, 2], x_minus[:, 3]
        s, c = np.sin(theta), np.cos(theta)
        normal = s * v1 + c * v2
        radial = -c * v1 + s * v2
        radial_plus = np.sqrt(radial * radial + 2.0 * self.energies_at(k, xi) / self.params.m)
        return s, c, normal, radial, radial_plus

    def impact_map_derivatives_batch(self, k, x_minus, xi):
        B = len(k)
        s, c, normal, radial, radial_plus = self._impact_velocities(k, x_minus, xi)
        # v^+ = R(theta) [n, rdot^+] with R = [[s, -c], [c, s]], d n / d v = (s, c),
        # d rdot^+ / d v = ratio (-c, s), ratio = rdot^- / rdot^+; so the velocity block is
        # R diag(1, ratio) R^T = I - (1 - ratio) [-c, s]^T [-c, s].
        squeeze = 1.0 - radial / radial_plus
        d_state = _identities(B, 4)
        d_state[:, 2, 2] -= c * c * squeeze
        d_state[:, 2, 3] = d_state[:, 3, 2] = s * c * squeeze
        d_state[:, 3, 3] -= s * s * squeeze
        # d n / d theta = -rdot^-, d rdot^+ / d theta = ratio n, d R / d theta = [[c, s], [-s, c]].
        d_control = np.zeros((B, 4, self.control_dim))
        bend, lift = normal * squeeze, radial_plus - radial
        d_control[:, 2, 0] = c * bend + s * lift
        d_control[:, 3, 0] = c * lift - s * bend
        if self.energy_as_control:
            drp_denergy = 1.0 / (self.params.m * radial_plus)
            d_control[:, 2, 1] = -c * drp_denergy
            d_control[:, 3, 1] = s * drp_denergy
        return ImpactMapDerivatives(d_state=d_state, d_control=d_control)

    def flight_second_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus):
        """Closed form: ``tau_k = tau_{k-1} + T``, ``T = (+-d - q1 - l cos theta) / q1dot``.

        With ``dT``, ``d^2 T`` the first and second derivatives of the duration, ``q1^- = q1 +
        q1dot T``, ``q2^- = q2 + q2dot T - g T^2 / 2``, ``q2dot^- = q2dot - g T`` and
        ``q1dot^- = q1dot`` follow by the product rule. Inputs ``(q1, q2, q1dot, q2dot,
        tau_{k-1}, theta[, E])``.
        """
        p = self.params
        B, P = len(k), 5 + self.control_dim
        v1, v2, theta = x_prev[:, 2], x_prev[:, 3], xi[:, 0]
        s, c = np.sin(theta), np.cos(theta)
        T = tau - tau_prev
        dT = np.zeros((B, P))
        dT[:, 0], dT[:, 2], dT[:, 5] = -1.0 / v1, -T / v1, p.l * s / v1
        d2T = np.zeros((B, P, P))
        d2T[:, 0, 2] = d2T[:, 2, 0] = 1.0 / v1**2
        d2T[:, 2, 2] = 2.0 * T / v1**2
        d2T[:, 2, 5] = d2T[:, 5, 2] = -p.l * s / v1**2
        d2T[:, 5, 5] = p.l * c / v1
        e_v1, e_v2 = np.zeros((B, P)), np.zeros((B, P))
        e_v1[:, 2] = e_v2[:, 3] = 1.0
        zero = np.zeros((B, P, P))
        H = np.zeros((B, 5, P, P))
        H[:, 0] = _d2_product(v1, e_v1, zero, T, dT, d2T)
        H[:, 1] = _d2_product(v2, e_v2, zero, T, dT, d2T) - p.g * _d2_product(T, dT, d2T, T, dT, d2T) / 2
        H[:, 3] = -p.g * d2T
        H[:, 4] = d2T
        return H

    def impact_map_second_derivatives(self, k, x_minus, xi):
        """Closed form from ``v^+ = R(theta) [n, rdot^+]`` (Section VI) by the product rule.

        ``n = s q1dot + c q2dot``, ``rdot^- = -c q1dot + s q2dot`` with ``s, c = sin, cos
        theta``, and ``rdot^+ = sqrt(rho)``, ``rho = rdot^-^2 + 2 E / m``. Inputs ``(q1, q2,
        q1dot, q2dot, theta[, E])``.
        """
        B, P = len(k), 4 + self.control_dim
        s, c, normal, radial, radial_plus = self._impact_velocities(k, x_minus, xi)
        dn, dr, ds, dc = (np.zeros((B, P)) for _ in range(4))
        dn[:, 2], dn[:, 3], dn[:, 4] = s, c, -radial
        dr[:, 2], dr[:, 3], dr[:, 4] = -c, s, normal
        ds[:, 4], dc[:, 4] = c, -s
        d2n, d2r, d2s, d2c = (np.zeros((B, P, P)) for _ in range(4))
        d2n[:, 2, 4] = d2n[:, 4, 2] = c
        d2n[:, 3, 4] = d2n[:, 4, 3] = -s
        d2n[:, 4, 4] = -normal
        d2r[:, 2, 4] = d2r[:, 4, 2] = s
        d2r[:, 3, 4] = d2r[:, 4, 3] = c
        d2r[:, 4, 4] = -radial
        d2s[:, 4, 4], d2c[:, 4, 4] = -s, -c
        d_rho = 2.0 * radial[:, None] * dr
        if self.energy_as_control:
            d_rho[:, 5] += 2.0 / self.params.m
        d2_rho = 2.0 * _outer(dr, dr) + 2.0 * radial[:, None, None] * d2r
        d_rp = d_rho / (2.0 * radial_plus[:, None])
        d2_rp = (d2_rho / (2.0 * radial_plus[:, None, None])
                 - _outer(d_rho, d_rho) / (4.0 * radial_plus[:, None, None] ** 3))
        H = np.zeros((B, 4, P, P))
        H[:, 2] = (_d2_product(s, ds, d2s, normal, dn, d2n)
                   - _d2_product(c, dc, d2c, radial_plus, d_rp, d2_rp))
        H[:, 3] = (_d2_product(c, dc, d2c, normal, dn, d2n)
                   + _d2_product(s, ds, d2s, radial_plus, d_rp, d2_rp))
        return H

    def sample_flight(self, x_prev, tau_prev, tau, num=50):
        t = np.linspace(0.0, tau - tau_prev, num)
        q1, q2, v1, v2 = (float(v) for v in x_prev)
        return np.stack(
            [q1 + v1 * t, q2 + v2 * t - 0.5 * self.params.g * t * t, np.full_like(t, v1),
             v2 - self.params.g * t],
            axis=1,
        )

    def mechanical_energy(self, x: np.ndarray) -> float:
        """Kinetic plus potential energy ``m (|qdot|^2 / 2 + g q2)`` of a state."""
        m, g = self.params.m, self.params.g
        return float(m * (0.5 * (x[2] ** 2 + x[3] ** 2) + g * x[1]))
