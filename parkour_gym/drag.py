"""The ParkourBot with air drag: a flight without a closed form (paper, Section IV).

Between impacts the body feels gravity and quadratic air drag,::

    q1ddot = -c |qdot| q1dot,      q2ddot = -c |qdot| q2dot - g,

with ``c >= 0`` the drag coefficient per unit mass (1 / length). The flight is integrated
numerically (:func:`scipy.integrate.solve_ivp`, DOP853); the impact time is the root of the
event ``h(x, theta) = wall (q1 + l cos theta) - d = 0`` (the foot reaches the wall ahead), found
by the integrator's event root-finding. As Section IV allows, the impact-time derivatives come
from the implicit function theorem on ``h(x(tau_k), theta_k) = 0``::

    D1 tau_k = -(dh/dtheta) / (dh/dx f(x_k^-)) = l sin theta / q1dot^-
    D2 tau_k = -(dh/dx Phi) / (dh/dx f(x_k^-)) = -Phi[0, :] / q1dot^-
    D3 tau_k = 1                                  (the flow is autonomous)

and ``Phi = d x(tau_k) / d x(tau_{k-1})`` from integrating the variational equation ``Phi' =
D f(x) Phi``, ``Phi(0) = I`` along the flight. The impact map is the ParkourBot's
(:func:`~parkour_gym.parkourbot.rebound` and its derivatives), reused, not copied.

At ``c = 0`` the flight is the ballistic one of :class:`~parkour_gym.parkourbot.ParkourBot`
to the integrator's tolerance. The planner optimizes this system unchanged with its first-order
and Gauss-Newton methods; it provides no second slot derivatives (Newton's method says so).

For the environments, :func:`parkourbot_system` returns the closed-form ParkourBot when ``drag
== 0`` and this system otherwise; both step as ``tau_k, x_k^- = system.flight(k, x_prev,
tau_prev, xi)`` and ``x_k^+ = system.impact_map(k, x_k^-, xi)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from parkour_gym import errors
from parkour_gym.parkourbot import ParkourBot, ParkourBotParams, rebound
from parkour_gym.system import FlightDerivatives, HybridImpactSystem

#: Integrator tolerances of the flight and of the variational equation.
DEFAULT_RTOL, DEFAULT_ATOL = 1e-11, 1e-12


@dataclass(frozen=True)
class DragParkourBot(HybridImpactSystem):
    """The ParkourBot whose flights have quadratic air drag, integrated numerically.

    Attributes:
        params: the physical parameters (as :class:`~parkour_gym.parkourbot.ParkourBot`).
        drag: ``c >= 0``, quadratic drag per unit mass (1 / length).
        energy: net energy input per impact when it is not a control (a number, or one per
            impact).
        energy_as_control: whether ``xi_k = (theta_k, E_k)``.
        rtol, atol: integrator tolerances.
    """

    params: ParkourBotParams = field(default_factory=ParkourBotParams)
    drag: float = 0.0
    energy: float | tuple[float, ...] = 0.0
    energy_as_control: bool = False
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL

    state_dim = 4

    def __post_init__(self):
        if not (isinstance(self.drag, int | float) and math.isfinite(self.drag) and self.drag >= 0):
            raise ValueError(f"drag must be a finite number >= 0, got {self.drag!r}")
        for name in ("rtol", "atol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        object.__setattr__(self, "drag", float(self.drag))
        # The impacts are the ParkourBot's; it also validates the energy.
        object.__setattr__(self, "_impacts",
                           ParkourBot(self.params, self.energy, self.energy_as_control))

    # -- what the impacts share with the ParkourBot ---------------------------------------

    @property
    def control_dim(self) -> int:  # type: ignore[override]
        return self._impacts.control_dim

    @property
    def control_bounds(self):
        return self._impacts.control_bounds

    def impact_control_bounds(self, x0, n_impacts):
        return self._impacts.impact_control_bounds(x0, n_impacts)

    def energy_at(self, k, xi=None):
        return self._impacts.energy_at(k, xi)

    def impact_map(self, k, x_minus, xi):
        return self._impacts.impact_map(k, x_minus, xi)

    def impact_map_derivatives(self, k, x_minus, xi):
        return self._impacts.impact_map_derivatives(k, x_minus, xi)

    def impact_map_derivatives_batch(self, k, x_minus, xi):
        return self._impacts.impact_map_derivatives_batch(k, x_minus, xi)

    # -- the flight ---------------------------------------------------------------------

    def flow(self, x: np.ndarray) -> np.ndarray:
        """``f(x) = [q1dot, q2dot, -c |qdot| q1dot, -c |qdot| q2dot - g]``, shape ``(4,)``."""
        v1, v2 = x[2], x[3]
        speed = math.hypot(v1, v2)
        return np.array([v1, v2, -self.drag * speed * v1,
                         -self.drag * speed * v2 - self.params.g])

    def flow_jacobian(self, x: np.ndarray) -> np.ndarray:
        """``A = D f(x)``, shape ``(4, 4)``."""
        v1, v2 = x[2], x[3]
        speed = math.hypot(v1, v2)
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        if speed > 0.0:
            c = self.drag
            A[2, 2] = -c * (speed + v1 * v1 / speed)
            A[2, 3] = A[3, 2] = -c * v1 * v2 / speed
            A[3, 3] = -c * (speed + v2 * v2 / speed)
        return A

    def _wall_and_checks(self, k, x_prev, theta) -> float:
        """The wall ahead (+1 right, -1 left), after the checks :func:`fly` makes first."""
        if not np.isfinite(x_prev).all():
            raise errors.NonFiniteInput(k, f"state before the flight is {list(x_prev)}")
        if not math.isfinite(theta):
            raise errors.NonFiniteInput(k, f"leg angle theta = {theta!r}")
        v1 = float(x_prev[2])
        if v1 == 0.0:
            raise errors.NoHorizontalVelocity(k, "q1dot = 0, the body never reaches a wall")
        wall = 1.0 if v1 > 0.0 else -1.0
        if wall * math.cos(theta) <= 0.0:
            side = "right" if wall > 0 else "left"
            raise errors.LegPointsAway(
                k, f"theta = {theta:.6g} rad does not point the leg at the {side} wall ahead"
            )
        gap = self.params.d - wall * (float(x_prev[0]) + self.params.l * math.cos(theta))
        if gap <= 0.0:
            raise errors.FootCannotReach(k, f"the foot is already at or past the wall (gap {gap:.3g})")
        return wall

    def flight(self, k, x_prev, tau_prev, xi):
        x_prev = np.asarray(x_prev, dtype=float)
        theta = float(xi[0])
        wall = self._wall_and_checks(k, x_prev, theta)
        p = self.params
        foot = p.l * math.cos(theta)

        def reaches_wall(t, x):
            return wall * (x[0] + foot) - p.d

        reaches_wall.terminal, reaches_wall.direction = True, 1.0
        sol = solve_ivp(lambda t, x: self.flow(x), (0.0, p.max_flight_time), x_prev,
                        method="DOP853", events=reaches_wall, rtol=self.rtol, atol=self.atol)
        if not sol.t_events[0].size:
            raise errors.FlightTooLong(
                k, f"the foot does not reach the wall within max_flight_time = "
                f"{p.max_flight_time:.6g} (drag {self.drag:.3g})"
            )
        duration = float(sol.t_events[0][0])
        x_minus = np.array(sol.y_events[0][0])
        if x_minus[1] < p.floor:
            raise errors.BelowFloor(
                k, f"pre-impact height q2 = {x_minus[1]:.6g} is below the floor {p.floor:.6g}"
            )
        return float(tau_prev) + duration, x_minus

    def flight_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus):
        x_prev = np.asarray(x_prev, dtype=float)
        duration = float(tau) - float(tau_prev)

        def variational(t, y):
            x, phi = y[:4], y[4:].reshape(4, 4)
            return np.concatenate([self.flow(x), (self.flow_jacobian(x) @ phi).ravel()])

        sol = solve_ivp(variational, (0.0, duration), np.concatenate([x_prev, np.eye(4).ravel()]),
                        method="DOP853", rtol=self.rtol, atol=self.atol)
        phi = sol.y[4:, -1].reshape(4, 4)
        f_end = self.flow(np.asarray(x_minus, dtype=float))
        # Implicit function theorem on h(x(tau_k), theta_k) = wall (q1 + l cos theta) - d = 0.
        v1_minus = f_end[0]
        d_control = np.zeros(self.control_dim)
        d_control[0] = self.params.l * math.sin(float(xi[0])) / v1_minus
        return FlightDerivatives(
            d_tau_d_control=d_control,
            d_tau_d_state=-phi[0] / v1_minus,
            d_tau_d_time=1.0,
            phi=phi,
            f_start=self.flow(x_prev),
            f_end=f_end,
        )

    def sample_flight(self, x_prev, tau_prev, tau, num=50):
        t = np.linspace(0.0, float(tau) - float(tau_prev), num)
        sol = solve_ivp(lambda s, x: self.flow(x), (0.0, t[-1]), np.asarray(x_prev, dtype=float),
                        method="DOP853", t_eval=t, rtol=self.rtol, atol=self.atol)
        return sol.y.T


def parkourbot_system(params: ParkourBotParams | None = None, *, drag: float = 0.0,
                      energy: float | tuple[float, ...] = 0.0,
                      energy_as_control: bool = False) -> HybridImpactSystem:
    """The ParkourBot in closed form when ``drag == 0``, with air drag otherwise.

    Args:
        params: the physical parameters (default the paper's).
        drag: quadratic drag per unit mass, ``>= 0``.
        energy: energy input per impact when it is not a control.
        energy_as_control: whether ``xi_k = (theta_k, E_k)`` (bounds ``params.energy_bounds``).
    """
    params = ParkourBotParams() if params is None else params
    if drag == 0.0:
        return ParkourBot(params, energy, energy_as_control)
    return DragParkourBot(params, drag, energy, energy_as_control)


def fly_and_rebound_rows(
    system: DragParkourBot, x: np.ndarray, theta: np.ndarray, energy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~parkour_gym.parkourbot.fly_and_rebound_batch`'s contract for the drag system.

    Its flights have no batched form, so the rows are integrated one at a time (about a
    millisecond each): same arguments, same returns, same failure codes.
    """
    n = len(x)
    duration = np.zeros(n)
    x_minus, x_plus = x.copy(), x.copy()
    failure = np.zeros(n, dtype=np.int64)
    for i in range(n):
        try:
            tau, xm = system.flight(1, x[i], 0.0, (float(theta[i]),))
            xp = rebound(*xm.tolist(), float(theta[i]), float(energy[i]), system.params)
        except errors.ImpactError as err:
            failure[i] = errors.FAILURE_REASONS.index(err.reason) + 1
            continue
        duration[i], x_minus[i], x_plus[i] = tau, xm, xp
    return duration, x_minus, x_plus, failure
