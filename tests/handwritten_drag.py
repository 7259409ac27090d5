"""Test reference: the hand-written integrated flight of the ParkourBot with air drag.

Once the package's ``parkour_gym/drag.py``; the package now generates the same system from
``DRAG_SPEC`` (a vector field in ``parkour_gym.systems.parkourbot``), and ``test_drag.py`` checks the
two agree. The text below is the original module's.

The ParkourBot with air drag: a flight without a closed form (paper, Section IV).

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
D f(x) Phi``, ``Phi(0) = I`` along the flight. Everything else (the impact map and its
derivatives, the inputs, the failure reasons, the drawing) is the ParkourBot's definition
(:mod:`parkour_gym.systems.parkourbot`): this class is that system with its flight replaced.

At ``c = 0`` the flight is the ballistic one to the integrator's tolerance. The planner optimizes
this system unchanged with its first-order and Gauss-Newton methods; it provides no second slot
derivatives (Newton's method says so). ``parkourbot(drag=c)`` and ``make_task(..., drag=c)``
build it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from parkour_gym import errors
from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.system import FlightDerivatives
from parkour_gym.systems.parkourbot import SPEC

#: Integrator tolerances of the flight and of the variational equation.
DEFAULT_RTOL, DEFAULT_ATOL = 1e-11, 1e-12


class DragParkourBot(SymbolicSystem):
    """The ParkourBot whose flights have quadratic air drag, integrated numerically.

    Args:
        drag: ``c >= 0``, quadratic drag per unit mass (1 / length).
        controls, schedule, **params: as :class:`~parkour_gym.symbolic.SymbolicSystem` of the
            ParkourBot's spec.
        rtol, atol: integrator tolerances.
    """

    #: No second slot derivatives: Newton's method and the exact Hessian refuse it.
    second_order = False

    def __init__(self, drag: float = 0.0, *, controls=("theta",), schedule=None,
                 rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, **params):
        if isinstance(drag, bool) or not (isinstance(drag, int | float) and math.isfinite(drag)
                                          and drag >= 0):
            raise ValueError(f"drag must be a finite number >= 0, got {drag!r}")
        for name, value in (("rtol", rtol), ("atol", atol)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        self.drag, self.rtol, self.atol = float(drag), float(rtol), float(atol)
        super().__init__(SPEC, controls=controls, schedule=schedule, **params)

    def __getstate__(self):
        return {**super().__getstate__(), "drag": self.drag, "rtol": self.rtol, "atol": self.atol}

    def __repr__(self):
        return f"DragParkourBot(drag={self.drag}, {super().__repr__()})"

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

    def _fail(self, k, reason, x, u):
        self._raise(k, self.failure_reasons.index(reason) + 1, x, u)

    def _fly(self, k, x, u):
        """The checks of the closed-form flight that need no duration, then the integration
        to the event ``wall (q1 + l cos theta) = d``, then the floor."""
        x = [float(v) for v in x]
        if not all(math.isfinite(v) for v in (*x, *u)):
            self._fail(k, "non_finite_input", x, u)
        p, theta, v1 = self.params, u[0], x[2]
        if v1 == 0.0:
            self._fail(k, "no_horizontal_velocity", x, u)
        wall = 1.0 if v1 > 0.0 else -1.0
        if wall * math.cos(theta) <= 0.0:
            self._fail(k, "leg_points_away", x, u)
        foot = p.l * math.cos(theta)
        if p.d - wall * (x[0] + foot) <= 0.0:
            self._fail(k, "foot_cannot_reach", x, u)

        def reaches_wall(t, y):
            return wall * (y[0] + foot) - p.d

        reaches_wall.terminal, reaches_wall.direction = True, 1.0
        sol = solve_ivp(lambda t, y: self.flow(y), (0.0, p.max_flight_time), np.array(x),
                        method="DOP853", events=reaches_wall, rtol=self.rtol, atol=self.atol)
        if not sol.t_events[0].size:
            self._fail(k, "flight_too_long", x, u)
        x_minus = tuple(float(v) for v in sol.y_events[0][0])
        if x_minus[1] < p.floor:
            self._fail(k, "below_floor", x, u)
        return float(sol.t_events[0][0]), x_minus

    def step_batch(self, x, u):
        """The rows one at a time (about a millisecond each): the same contract and codes as
        the closed-form system's batch."""
        n = len(x)
        duration, x_minus, x_plus = np.zeros(n), np.nan_to_num(x), np.nan_to_num(x)
        failure = np.zeros(n, dtype=np.int64)
        for i in range(n):
            try:
                duration[i], x_minus[i], x_plus[i] = self.step(1, x[i].tolist(), u[i].tolist())
            except errors.ImpactError as err:
                failure[i] = self.failure_reasons.index(err.reason) + 1
                x_minus[i] = x_plus[i] = np.nan_to_num(x[i])
        return duration, x_minus, x_plus, failure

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
        d_control[self.controls.index("theta")] = (self.params.l * math.sin(float(xi[0]))
                                                   / v1_minus)
        return FlightDerivatives(
            d_tau_d_control=d_control,
            d_tau_d_state=-phi[0] / v1_minus,
            d_tau_d_time=1.0,
            phi=phi,
            f_start=self.flow(x_prev),
            f_end=f_end,
        )

    def flight_derivatives_batch(self, k, x_prev, tau_prev, xi, tau, x_minus):
        parts = [self.flight_derivatives(int(k[b]), x_prev[b], float(tau_prev[b]), xi[b],
                                         float(tau[b]), x_minus[b]) for b in range(len(k))]
        return FlightDerivatives(**{
            name: np.array([getattr(part, name) for part in parts], dtype=float)
            for name in FlightDerivatives.__dataclass_fields__
        })

    def flight_second_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus):
        raise NotImplementedError(
            "DragParkourBot does not provide flight_second_derivatives (its flight is "
            "integrated numerically); use a first-order or Gauss-Newton method"
        )

    def sample_flight(self, x_prev, tau_prev, tau, num=50):
        t = np.linspace(0.0, float(tau) - float(tau_prev), num)
        sol = solve_ivp(lambda s, x: self.flow(x), (0.0, t[-1]), np.asarray(x_prev, dtype=float),
                        method="DOP853", t_eval=t, rtol=self.rtol, atol=self.atol)
        return sol.y.T
