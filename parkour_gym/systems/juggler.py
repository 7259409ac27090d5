"""Single-ball bat juggling (the paper's Section III), as a definition.

Model. A ball with state ``x = [p1, p2, v1, v2]`` (horizontal and vertical position in m,
velocity in m/s) flies ballistically under gravity ``g``. At impact ``k`` the paddle is at
height ``h`` (m), tilted by ``phi_k`` (rad; its unit normal ``n = [sin phi_k, cos phi_k]``) and
moves along its normal at speed ``u_k`` (m/s). The impact is the ball's descending crossing of
``p2 = h``, after a flight of ``T = (v2 + sqrt(v2^2 + 2 g (p2 - h))) / g``; the impact map keeps
the horizontal position, puts the ball exactly at the paddle's height (``p2^+ = h``: the flight's
``p2(T)`` is ``h`` only to rounding) and sets ``v^+ = v - (1 + e) (v . n - u_k) n`` with the
restitution ``e``. A ball that leaves the paddle moving down (``v2^+ <= 0``, a paddle moving
down faster than the ball) therefore fails its next flight (``never_reaches_paddle``, ``T <=
0``) whatever the rounding: with ``p2(T)`` kept, a rounding above ``h`` flew it, a second impact
after a flight of about 1e-14 s.

Impact inputs: the tilt ``phi`` and the paddle speed ``u`` (the controls ``xi_k = (phi_k,
u_k)``), the restitution ``e`` (a schedule, default 0.8 at every impact; the environments'
``restitution_noise`` perturbs it) and the paddle height ``h`` (a schedule, default 0, or a third
control with ``height_as_control``).

Tasks, with ``H = 1`` m the apex height above the paddle and ``v* = sqrt(2 g H)`` (stage cost
``1/2 (x_k^+ - x_kd)^T Q (x_k^+ - x_kd)``):

* ``juggle``: a steady vertical juggle, targets ``[0, 0, 0, v*]``, ``Q = diag(1, 0, 1, 1)``; its
  optimum is ``phi_k = 0``, ``u_k = (1 - e) / (1 + e) v*``, ``J = 0``;
* ``juggle-walk``: carry the ball sideways and back with the tilt, targets ``p1_k = 0.2 sin(pi
  (k - 1) / (N - 1))``, ``v2 = v*``, ``Q = diag(1, 0, 0, 1)``;
* ``juggle-height``: raise the apex, ``H_k = 1 + 0.1 (k - 1)``, targets ``[0, 0, 0, sqrt(2 g
  H_k)]``, ``Q = diag(1, 0, 1, 1)``.

Defaults: ``g = 9.81``, ``e = 0.8``, ``h = 0``, ``x0 = [0, 1, 0, 0]`` (the ball dropped from 1
m), ``N = 6``, initial guess ``phi = 0, u = 0`` at every impact.
"""

from __future__ import annotations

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

#: The ball dropped from 1 m above the paddle, at rest.
DEFAULT_X0 = (0.0, 1.0, 0.0, 0.0)

#: Range of the environments' actions: the tilt (rad) and the paddle speed (m/s).
TILT_RANGE, SPEED_RANGE = (-math.pi / 6, math.pi / 6), (-2.0, 2.0)


def equations(s) -> Equations:
    import sympy as sp

    p1, p2, v1, v2, phi, u, e, h, t, T = s.p1, s.p2, s.v1, s.v2, s.phi, s.u, s.e, s.h, s.t, s.T
    reach = v2**2 + 2 * s.g * (p2 - h)
    normal = (sp.sin(phi), sp.cos(phi))
    closing = v1 * normal[0] + v2 * normal[1] - u  # the ball's speed into the paddle
    return Equations(
        flight=[p1 + v1 * t, p2 + v2 * t - s.g * t**2 / 2, v1, v2 - s.g * t],
        duration=(v2 + sp.sqrt(reach)) / s.g,
        impact_map=[p1, h, v1 - (1 + e) * closing * normal[0], v2 - (1 + e) * closing * normal[1]],
        flight_conditions=[
            ("never_reaches_paddle", reach >= 0, "the ball never comes down to the paddle height"),
            ("never_reaches_paddle", T > 0, "the ball is at or below the paddle, moving down"),
            ("flight_too_long", T <= s.max_flight_time, "the flight exceeds max_flight_time"),
            ("outside_workspace", sp.Abs(p1 + v1 * T) <= s.workspace,
             "the impact falls outside the workspace |p1| <= workspace"),
        ],
        impact_conditions=[
            ("paddle_not_approaching", closing < 0, "the paddle does not approach the ball "
             "(v . n - u >= 0)"),
        ],
    )


def draw(ax, system, x_minus, u) -> None:
    """The paddle's height and the workspace (scene), or the tilted paddle at one impact."""
    p = system.params
    if x_minus is None:
        ax.axvline(-p.workspace, color="0.6", lw=1, ls="--")
        ax.axvline(p.workspace, color="0.6", lw=1, ls="--")
        ax.set_xlabel("horizontal position $p_1$ (m)")
        ax.set_ylabel("vertical position $p_2$ (m)")
        return
    phi = u[system.input_names.index("phi")]
    along = 0.15 * np.array([math.cos(phi), -math.sin(phi)])
    ax.plot([x_minus[0] - along[0], x_minus[0] + along[0]],
            [x_minus[1] - along[1], x_minus[1] + along[1]], "-", color="k", lw=3)


CONVENTION = EnvConvention(
    modes={"direct": {"phi": ActionMode(*TILT_RANGE), "u": ActionMode(*SPEED_RANGE)}},
    optional_inputs={"height_action": "h"},
    noise_keyword="restitution_noise",
    info_inputs={"tilt": "phi", "paddle_speed": "u", "restitution": "e", "paddle_height": "h"},
    title="Juggler",
    evaluation_noise=(0.05, 0.02),
)

SPEC = SystemSpec(
    name="juggler",
    state=("p1", "p2", "v1", "v2"),
    inputs=(
        ImpactInput("phi", "paddle tilt, rad (normal [sin phi, cos phi])"),
        ImpactInput("u", "paddle speed along its normal, m/s"),
        ImpactInput("e", "restitution of the impact", default=0.8),
        ImpactInput("h", "paddle height, m", default=0.0, bounds="height_bounds"),
    ),
    parameters=(
        Parameter("g", 9.81, "gravitational acceleration, m/s^2", "positive"),
        Parameter("workspace", 1.0, "largest |p1| of an impact, m", "positive"),
        Parameter("max_flight_time", 10.0, "longest flight allowed, s", "positive"),
        Parameter("height_bounds", (-0.5, 0.5), "range of h as a control, m"),
    ),
    equations=equations,
    controls=("phi", "u"),
    noise_input="e",
    draw=draw,
    convention=CONVENTION,
)


def juggler(*, e=0.8, h=0.0, height_as_control: bool = False, **params) -> SymbolicSystem:
    """The juggler: ``xi_k = (phi_k, u_k)``, or ``(phi_k, u_k, h_k)`` with ``height_as_control``.

    ``e`` and ``h`` are one number for every impact or one per impact; ``g``, ``workspace``,
    ``max_flight_time``, ``height_bounds`` set the parameters.
    """
    controls = ("phi", "u", "h") if height_as_control else ("phi", "u")
    schedule = {"e": e} if height_as_control else {"e": e, "h": h}
    return SymbolicSystem(SPEC, controls=controls, schedule=schedule, **params)


def make_juggler_task(name: str, *, n_impacts: int = 6, x0=DEFAULT_X0, H: float = 1.0,
                      walk: float = 0.2, rise: float = 0.1, Q=None, targets=None,
                      initial_guess=None, e=0.8, h=0.0, height_as_control: bool = False,
                      time_weight: float = 0.0, time_targets=None,
                      success_threshold: float | None = None, **params):
    """One of the juggling tasks (module docstring).

    Args:
        name: ``"juggle"``, ``"juggle-walk"`` or ``"juggle-height"``.
        n_impacts: ``N`` (>= 1; ``juggle-walk`` needs >= 2).
        x0: the ball's start ``[p1, p2, v1, v2]``.
        H: the apex height above the paddle, m (> 0).
        walk: the sideways amplitude of ``juggle-walk``, m.
        rise: the apex increase per impact of ``juggle-height``, m.
        Q, targets: override the weights (``(4,)``, ``(4, 4)`` or ``(N, 4, 4)``) and targets.
        initial_guess: starting controls ``(N, m)`` (default ``phi = 0, u = 0``; ``h`` at its
            schedule's value with ``height_as_control``).
        e, h: restitution and paddle height, a number or one per impact.
        height_as_control: make the paddle height a third control.
        time_weight, time_targets, success_threshold: as every task.
        **params: ``g``, ``workspace``, ``max_flight_time``, ``height_bounds``.
    """
    n_impacts = check_count(n_impacts)
    x0 = check_start(x0, 4, SPEC.state)
    for label, value in (("H", H), ("walk", walk), ("rise", rise)):
        if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value)):
            raise ValueError(f"{label} must be a finite number, got {value!r}")
    if H <= 0:
        raise ValueError(f"H must be > 0, got {H!r}")
    system = juggler(e=e, h=h, height_as_control=height_as_control, **params)
    g, k = system.params.g, np.arange(n_impacts)
    apex = H + rise * k if name == "juggle-height" else np.full(n_impacts, float(H))
    if np.any(apex <= 0):
        raise ValueError(f"the apex heights must stay > 0, got {apex.tolist()}")
    default = np.zeros((n_impacts, 4))
    default[:, 3] = np.sqrt(2 * g * apex)
    diagonal = [1.0, 0.0, 1.0, 1.0]
    if name == "juggle-walk":
        if n_impacts < 2:
            raise ValueError("juggle-walk needs n_impacts >= 2")
        default[:, 0] = walk * np.sin(math.pi * k / (n_impacts - 1))
        diagonal = [1.0, 0.0, 0.0, 1.0]
    weights = per_impact_weights(Q, n_impacts, 4, np.diag(diagonal))
    if initial_guess is None:
        initial_guess = np.zeros((n_impacts, system.control_dim))
        if height_as_control:
            heights = np.asarray(h, dtype=float).ravel()
            if heights.size not in (1, n_impacts):
                raise ValueError(f"h must be one number or {n_impacts}, got {heights.size}")
            initial_guess[:, 2] = heights
    options = dict(n_impacts=n_impacts, x0=x0.tolist(), H=float(H), walk=float(walk),
                   rise=float(rise), height_as_control=bool(height_as_control),
                   **system.params.to_dict())
    return build_task(name, system, x0, weights, default if targets is None else targets,
                      initial_guess, time_weight=time_weight, time_targets=time_targets,
                      success_threshold=success_threshold, options=options)


#: The environment ids' default keywords by version (the Version History of
#: :class:`parkour_gym.envs.juggler.JugglerEnv`): v1 a penalty of 100 per impact not flown, above
#: the largest stage cost of a feasible impact found, 50.4 (the manual's Rewards section); v2 the
#: action in ``[-1, 1]`` across the feasible set of the coming impact, rewards times 0.03 (about
#: 1 / the median J of a uniform random v2 policy, 26-39 over the three tasks when chosen, on the
#: first, box-shaped map; docs/crash-rates.md has today's) and a penalty of 10 per impact not
#: flown (about 1 / N of the worst random v2 episode's J).
ENV_VERSIONS = {0: {}, 1: {"penalty": 100.0}, 2: feasible_version(None, 0.03, 10.0)}

for _name, _env_id in (("juggle", "Juggler-v0"), ("juggle-walk", "Juggler-Walk-v0"),
                       ("juggle-height", "Juggler-Height-v0")):
    register_task(TaskEntry(_name, make_juggler_task, _env_id,
                            "parkour_gym.envs.juggler:JugglerEnv",
                            "parkour_gym.envs.juggler:JugglerVectorEnv", SPEC, success_threshold=1e-3,
                            versions=ENV_VERSIONS))
