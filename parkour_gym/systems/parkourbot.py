"""The ParkourBot of the paper's Section VI, as a definition: a point mass bouncing between walls.

Model. A point mass ``m`` flies ballistically (gravity ``g`` downward) in a vertical chute whose
walls are the lines ``q1 = +d`` (right) and ``q1 = -d`` (left). The state is ``x = [q1, q2,
q1dot, q2dot]`` (length, length per time). At each impact a massless springy leg of length
``l`` at angle ``theta`` (radians, clockwise from the +q1 axis, so the foot is at ``q + l [cos
theta, -sin theta]``) touches the wall ahead, the one the body moves toward (``wall = sign
q1dot``); the impulse acts along the leg, which reverses the radial velocity and adds the energy
``E`` (``rdot^+ = sqrt(rdot^-^2 + 2 E / m)``); the normal velocity is kept. Angles that point
the leg at the right wall have ``cos theta > 0`` (the paper's ``pi/4``), at the left ``cos theta
< 0`` (``3 pi/4``).

Two errata of the paper are corrected:

* Section VI's impact-time formula ``(+-d - q1 - l cos theta) / q1dot`` is the flight
  *duration*: ``tau_k = tau_{k-1} + duration``, hence ``D3 tau_k = 1``.
* The flight is written ``q2ddot = -g/m``; physically ``q2ddot = -g`` (equal at the paper's
  ``m = 1``). ``m`` enters only through the energy input ``2 E / m``.

The impact inputs are the leg angle ``theta`` (the paper's control) and the energy ``E`` (a
schedule, or a control within ``energy_bounds``).

Tasks (ids of :func:`parkour_gym.tasks.make_task`, built by :func:`make_parkourbot_task`):

* ``bounce-terminal`` (VI-A): only the last post-impact state is weighted (``Q_N = I``).
* ``bounce`` (VI-B): every post-impact state is tracked, ``Q_k = I``.
* ``climb`` (VI-C): ``Q_k = diag(0, 1, 0, 0)``, target heights ``q2_0 + (k-1) h``, and
  ``E_k = m g h`` at every impact.

Bounce targets are the mirrored start state at odd impacts and the start state at even ones
(for the paper's start this is bouncing in place between the two walls). Climb uses the same
states with the heights replaced (only ``q2`` is weighted).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from parkour_gym.actions import ActionMode, EnvConvention
from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import (
    TaskEntry,
    build_task,
    check_count,
    check_start,
    feasible_version,
    per_impact_weights,
    register_task,
)

#: The paper's start state ``x(tau_0) = [-1, -0.5, 1, 1]``.
PAPER_X0 = (-1.0, -0.5, 1.0, 1.0)

#: The paper's climb step ``h``.
PAPER_CLIMB_STEP = 0.15


def equations(s) -> Equations:
    import sympy as sp

    q1, q2, v1, v2, theta, E, t, T = s.q1, s.q2, s.v1, s.v2, s.theta, s.E, s.t, s.T
    wall = sp.Symbol("wall")
    sin, cos = sp.sin(theta), sp.cos(theta)
    height = q2 + v2 * T - s.g * T**2 / 2
    normal, radial = sin * v1 + cos * v2, -cos * v1 + sin * v2
    radial_sq = radial**2 + 2 * E / s.m
    v1_plus = sin * normal - cos * sp.sqrt(radial_sq)
    v2_plus = cos * normal + sin * sp.sqrt(radial_sq)
    return Equations(
        flight=[q1 + v1 * t, q2 + v2 * t - s.g * t**2 / 2, v1, v2 - s.g * t],
        duration=(wall * s.d - q1 - s.l * cos) / v1,
        impact_map=[q1, q2, v1_plus, v2_plus],
        constants={wall: sp.sign(v1)},
        flight_conditions=[
            ("no_horizontal_velocity", sp.Ne(v1, 0), "q1dot = 0, the body never reaches a wall"),
            ("leg_points_away", wall * cos > 0, "the leg must point at the wall ahead "
             "(cos theta > 0 for the right wall, < 0 for the left)"),
            ("foot_cannot_reach", T > 0, "the foot is already at or past the wall ahead"),
            ("flight_too_long", T <= s.max_flight_time, "the flight exceeds max_flight_time"),
            ("below_floor", height >= s.floor, "the body falls below the floor before the wall"),
        ],
        impact_conditions=[
            ("leg_not_compressed", radial < 0, "the pre-impact radial velocity is not negative"),
            ("insufficient_energy", radial_sq >= 0, "rdot^2 + 2 E / m < 0: the energy removed "
             "exceeds the radial kinetic energy"),
            ("rebound_into_wall", v1_plus * v1 < 0, "after the impact the body still moves "
             "toward the wall just hit"),
        ],
    )


def drag_equations(s) -> Equations:
    """The same impacts; between them gravity and quadratic air drag, ``q1ddot = -c |qdot|
    q1dot``, ``q2ddot = -c |qdot| q2dot - g``, integrated to the foot's reaching the wall ahead
    (the guard ``wall (q1 + l cos theta) - d``), which has no closed form (paper, Section IV)."""
    import sympy as sp

    closed = equations(s)
    wall = next(iter(closed.constants))
    speed = sp.sqrt(s.v1**2 + s.v2**2)
    by_reason = {reason: (reason, condition, message)
                 for reason, condition, message in closed.flight_conditions}
    return Equations(
        flight=None,
        flow=[s.v1, s.v2, -s.drag * speed * s.v1, -s.drag * speed * s.v2 - s.g],
        guard=wall * (s.q1 + s.l * sp.cos(s.theta)) - s.d,
        impact_map=closed.impact_map,
        constants=closed.constants,
        flight_conditions=[
            by_reason["no_horizontal_velocity"], by_reason["leg_points_away"],
            ("foot_cannot_reach", wall * (s.q1 + s.l * sp.cos(s.theta)) < s.d,
             "the foot is already at or past the wall ahead"),
        ],
        no_impact_reason="flight_too_long",
        landing_conditions=[("below_floor", s.q2 >= s.floor,
                             "the body falls below the floor before the wall")],
        impact_conditions=closed.impact_conditions,
    )


def leg_angle_bounds(x0, n_impacts: int) -> tuple[np.ndarray, np.ndarray]:
    """Leg angles that point at the wall ahead, for every impact of a plan from ``x0``.

    Every feasible impact reverses ``q1dot``, so the walls alternate, starting with the one
    ``x0`` moves toward (the right wall when ``q1dot >= 0``). The right wall needs ``theta`` in
    ``(0, pi/2)``, the left ``(pi/2, pi)``. Returns ``(lower, upper)``, each shape ``(N,)``.
    """
    lo, hi = np.full(n_impacts, 0.5 * math.pi), np.full(n_impacts, math.pi)
    right = slice(0 if float(x0[2]) >= 0.0 else 1, None, 2)  # the impacts on the right wall
    lo[right], hi[right] = 0.0, 0.5 * math.pi
    return lo, hi


def impact_bounds(system, x0, n_impacts):
    """Leg angles from :func:`leg_angle_bounds`, the energy within ``energy_bounds``."""
    lo, hi = (np.full((n_impacts, len(b)), b) for b in system.control_bounds)
    j = system.controls.index("theta")
    lo[:, j], hi[:, j] = leg_angle_bounds(x0, n_impacts)
    return lo, hi


def draw(ax, system, x_minus, u) -> None:
    """The chute's walls (scene) or the leg at one impact."""
    p = system.params
    if x_minus is None:
        ax.axvline(-p.d, color="0.3", lw=3)
        ax.axvline(p.d, color="0.3", lw=3)
        ax.set_xlim(-p.d - 0.15, p.d + 0.15)
        ax.set_xlabel("horizontal position $q_1$")
        ax.set_ylabel("vertical position $q_2$")
        return
    theta = u[0]
    foot = np.asarray(x_minus[:2]) + p.l * np.array([math.cos(theta), -math.sin(theta)])
    ax.plot([x_minus[0], foot[0]], [x_minus[1], foot[1]], "-", color="k", lw=2)


#: The environments' actions: the paper's angle, or the angle below the horizontal toward the
#: wall ahead (``theta = a`` moving right, ``pi - a`` moving left); ``energy_action`` adds E.
CONVENTION = EnvConvention(
    modes={"paper": {"theta": ActionMode(0.0, math.pi)},
           "toward_wall": {"theta": ActionMode(0.0, math.pi / 2, mirror=math.pi, side=2)}},
    optional_inputs={"energy_action": "E"},
    noise_keyword="energy_noise",
    info_inputs={"angle": "theta", "energy": "E"},
    side=("wall", 2),
    title="ParkourBot",
    agent_mode="toward_wall",
    evaluation_noise=(0.05, 0.02),
)


def default_half_width(p: dict) -> float:
    """The paper's ``d = 1 + l cos(pi/4)`` (a named function, so that systems pickle)."""
    return 1.0 + p["l"] * math.cos(math.pi / 4)


SPEC = SystemSpec(
    name="parkourbot",
    state=("q1", "q2", "v1", "v2"),
    inputs=(
        ImpactInput("theta", "leg angle, radians clockwise from +q1", result_key="angles"),
        ImpactInput("E", "net energy input of the impact", default=0.0, bounds="energy_bounds",
                    result_key="energies"),
    ),
    parameters=(
        Parameter("m", 1.0, "mass (enters only 2 E / m)", "positive"),
        Parameter("g", 1.0, "gravitational acceleration, along -q2", "nonnegative"),
        Parameter("l", 0.3, "leg length", "positive"),
        Parameter("d", default_half_width,
                  "distance from the chute's centre to either wall (default 1 + l cos(pi/4))",
                  "positive"),
        Parameter("floor", -10.0, "lowest height q2 the body may reach before an impact"),
        Parameter("max_flight_time", 20.0, "longest flight allowed", "positive"),
        Parameter("energy_bounds", (-0.5, 0.5), "(E_min, E_max), the energy's range as a control"),
    ),
    equations=equations,
    controls=("theta",),
    noise_input="E",
    impact_bounds=impact_bounds,
    draw=draw,
    convention=CONVENTION,
)

#: The ParkourBot with quadratic air drag: the same definition, its flight integrated.
DRAG_SPEC = dataclasses.replace(
    SPEC, name="parkourbot-drag", equations=drag_equations,
    parameters=(*SPEC.parameters,
                Parameter("drag", 0.0, "quadratic air drag per unit mass, 1/length", "nonnegative")))

#: The closed-form ParkourBot declares the drag one its world variant (``drag = 0`` reduces it
#: to the closed form): a world that names ``drag`` flies drag against the drag-free model.
SPEC = dataclasses.replace(SPEC, world_variant=DRAG_SPEC)


def parkourbot(*, energy=0.0, energy_as_control: bool = False, drag: float = 0.0,
               **params) -> SymbolicSystem:
    """The ParkourBot: ``xi_k = theta_k`` with the energy ``energy`` (a number, or one per impact),
    or ``xi_k = (theta_k, E_k)`` with ``energy_as_control``; with ``drag > 0`` the flights have
    quadratic air drag and are integrated (:data:`DRAG_SPEC`).

    Keywords ``m, g, l, d, floor, max_flight_time, energy_bounds`` set the parameters.
    """
    controls = ("theta", "E") if energy_as_control else ("theta",)
    schedule = {} if energy_as_control else {"E": energy}
    if isinstance(drag, bool) or not (isinstance(drag, int | float) and math.isfinite(drag)
                                      and drag >= 0):
        raise ValueError(f"drag must be a finite number >= 0, got {drag!r}")
    if drag > 0:
        return SymbolicSystem(DRAG_SPEC, controls=controls, schedule=schedule, drag=drag, **params)
    return SymbolicSystem(SPEC, controls=controls, schedule=schedule, **params)


def bounce_targets(x0: np.ndarray, n_impacts: int) -> np.ndarray:
    """Mirrored start state at odd impacts, the start state at even ones, shape ``(N, 4)``."""
    mirrored = np.array([-x0[0], x0[1], -x0[2], x0[3]])
    return np.array([mirrored if k % 2 == 1 else x0 for k in range(1, n_impacts + 1)])


def alternating_guess(x0, n_impacts: int) -> np.ndarray:
    """The paper's guess ``[pi/5, 4 pi/5, ...]``, starting with the wall ``x0`` moves toward."""
    first_right = x0[2] >= 0
    right, left = math.pi / 5, 4 * math.pi / 5
    return np.array([right if (k % 2 == 0) == first_right else left for k in range(n_impacts)])


def _cold_start(task, x0) -> np.ndarray:
    """The task's guess with the leg angles alternating from the wall ``x0`` moves toward."""
    guess = task.initial_guess.copy()
    guess[:, 0] = alternating_guess(x0, task.n_impacts)
    return guess


def make_parkourbot_task(
    name: str,
    *,
    n_impacts: int = 6,
    x0=PAPER_X0,
    h: float = PAPER_CLIMB_STEP,
    Q=None,
    targets=None,
    energy=None,
    initial_guess=None,
    time_weight: float = 0.0,
    time_targets=None,
    energy_as_control: bool = False,
    drag: float = 0.0,
    success_threshold: float | None = None,
    **params,
):
    """One of the paper's tasks on the ParkourBot.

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
        drag: quadratic air drag per unit mass (1 / length, >= 0); above 0 the flights are
            integrated (:data:`DRAG_SPEC`).
        success_threshold: cost of a successful episode (default the registered task's).
        **params: the ParkourBot's parameters ``m, g, l, d, floor, max_flight_time,
            energy_bounds``.

    Raises:
        ValueError: naming the argument that is wrong.
    """
    n_impacts = check_count(n_impacts)
    resolved = SPEC.resolve_parameters(params)
    x0 = check_start(x0, 4, SPEC.state)
    if (isinstance(h, bool) or not (isinstance(h, int | float) and math.isfinite(h))
            or not math.isfinite(x0[1] + abs(h) * (n_impacts - 1))):
        raise ValueError(f"h must be finite and its {n_impacts - 1} steps a finite height, got {h!r}")
    climb = name == "climb"
    weights = per_impact_weights(Q, n_impacts, 4, np.diag([0.0, 1.0, 0.0, 0.0]) if climb
                                 else np.eye(4))
    if name == "bounce-terminal" and Q is None:
        weights[:-1] = 0.0
    default_targets = bounce_targets(x0, n_impacts)
    if climb:
        default_targets[:, 1] = x0[1] + h * np.arange(n_impacts)
    if targets is None:
        targets = default_targets
    elif climb and np.shape(targets) == (n_impacts,):
        heights, targets = targets, default_targets
        targets[:, 1] = heights
    if energy is None:
        energy = resolved["m"] * resolved["g"] * h if climb else 0.0
    if isinstance(energy, list | tuple | np.ndarray):
        energy = tuple(float(e) for e in energy)
        if len(energy) != n_impacts:
            raise ValueError(f"energy must have {n_impacts} entries, got {len(energy)}")
    if isinstance(energy, bool) or not all(isinstance(e, int | float) and math.isfinite(e)
                                           for e in np.atleast_1d(energy).tolist()):
        raise ValueError(f"energy must be a finite number or {n_impacts} of them, got {energy!r}")
    system = parkourbot(energy=0.0 if energy_as_control else energy,
                        energy_as_control=energy_as_control, drag=drag, **params)
    if initial_guess is None:
        guess = alternating_guess(x0, n_impacts)[:, None]
        if energy_as_control:
            e = np.broadcast_to(np.asarray(energy, dtype=float), (n_impacts,))
            guess = np.column_stack([guess[:, 0], e])
    else:
        guess = initial_guess
    options = {**system.params.to_dict(), "n_impacts": n_impacts, "x0": x0.tolist(), "h": float(h),
               "time_weight": float(time_weight), "energy_as_control": bool(energy_as_control),
               "drag": float(drag)}
    return build_task(name, system, x0, weights, targets, guess, time_weight=time_weight,
                      time_targets=time_targets, success_threshold=success_threshold,
                      options=options, cold_start=_cold_start)


#: The environment ids' default keywords by version (the Version History of
#: :class:`parkour_gym.envs.parkour.ParkourBotEnv`): v0 the paper's angle and a penalty of 1;
#: v1 the angle toward the wall ahead and a penalty of 100 per impact not flown, above the
#: largest stage cost of any feasible impact (at most 63.2 for bounce, 52.6 for climb, from the
#: energy and the floor; the manual's Rewards section); v2 (:func:`feasible_version`) the
#: action in ``[-1, 1]`` across the feasible box of the coming impact, rewards scaled
#: (:func:`parkour_gym.tasks.feasible_version`).
ENV_VERSIONS = {0: {}, 1: {"action_mode": "toward_wall", "penalty": 100.0}}

#: v2's reward scale and penalty per task: the scale about 1 / the median J of a uniform random
#: policy on v2 (7.8 climb, 15.4 bounce, 2.1 bounce-terminal over 300 episodes), the penalty per
#: impact not flown about 1 / N of the worst random v2 episode's J (166, 181, 53).
V2 = {"climb": (0.1, 30.0), "bounce": (0.05, 30.0), "bounce-terminal": (0.5, 10.0)}


for _name, _env_id in (("bounce-terminal", "ParkourBot-BounceTerminal-v0"),
                       ("bounce", "ParkourBot-Bounce-v0"), ("climb", "ParkourBot-Climb-v0")):
    register_task(TaskEntry(_name, make_parkourbot_task, _env_id,
                            "parkour_gym.envs.parkour:ParkourBotEnv",
                            "parkour_gym.envs.parkour:ParkourBotVectorEnv", SPEC, success_threshold=1e-3,
                            versions={**ENV_VERSIONS, 2: feasible_version("toward_wall", *V2[_name])}))
