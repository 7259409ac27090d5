"""A system from outside the package, for the test of the walk through every command with
``--import`` (tests/test_outside_system.py; docs/systems.md, "Your own system through every
command"). ``parkour_gym`` does not register it: ``--import tests/outside_system.py`` does.

A 3D bat juggler, written with a guard only (no closed-form flight time). The ball, state
``[px, py, pz, vx, vy, vz]`` (m, m/s), flies ballistically under ``g``; the paddle at height
``h`` (m) is tilted by ``a`` about the y axis and ``b`` about the x axis (rad; unit normal
``n = [sin a cos b, sin b, cos a cos b]``) and moves along ``n`` at speed ``u`` (m/s). The
impact is the ball's descending crossing of ``pz = h``: the guard ``h - pz``, negative in flight
and zero at the impact; the impact map sets ``v+ = v - (1 + e) (v . n - u) n``.

Task ``bat3d-walk``: step the ball ``0.1`` m along x per impact while it keeps no sideways speed
and bounces back to ``v* = sqrt(2 g)`` (1 m above the paddle). Moving the ball needs sideways
speed, so the optimum trades the two: its cost is above zero, and the task gives no
``success_threshold`` (the default rule: twice the optimal plan's cost).
"""

from __future__ import annotations

import numpy as np

from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import TaskEntry, build_task, check_count, register_task

TASK, ENV_ID = "bat3d-walk", "Bat3D-Walk-v0"


def equations(s) -> Equations:
    import sympy as sp

    normal = (sp.sin(s.a) * sp.cos(s.b), sp.sin(s.b), sp.cos(s.a) * sp.cos(s.b))
    closing = s.vx * normal[0] + s.vy * normal[1] + s.vz * normal[2] - s.u  # speed into the paddle
    t = s.t
    return Equations(
        flight=[s.px + s.vx * t, s.py + s.vy * t, s.pz + s.vz * t - s.g * t**2 / 2,
                s.vx, s.vy, s.vz - s.g * t],
        guard=s.h - s.pz,
        impact_map=[s.px, s.py, s.pz, *(v - (1 + s.e) * closing * n
                                        for v, n in zip((s.vx, s.vy, s.vz), normal, strict=True))],
        impact_conditions=[("paddle_not_approaching", closing < 0,
                            "the paddle does not approach the ball (v . n - u >= 0)")],
    )


SPEC = SystemSpec(
    name="bat3d", state=("px", "py", "pz", "vx", "vy", "vz"),
    inputs=(ImpactInput("a", "paddle tilt about y, rad", bounds=(-0.4, 0.4)),
            ImpactInput("b", "paddle tilt about x, rad", bounds=(-0.4, 0.4)),
            ImpactInput("u", "paddle speed along its normal, m/s", bounds=(-1.0, 2.0)),
            ImpactInput("e", "restitution", default=0.8),
            ImpactInput("h", "paddle height, m", default=0.0)),
    parameters=(Parameter("g", 9.81, "m/s^2", "positive"),
                Parameter("max_flight_time", 3.0, "longest flight, s", "positive")),
    equations=equations, controls=("a", "b", "u"), noise_input="e")


def make_walk_task(name, *, n_impacts=3, x0=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0), step=0.1,
                   initial_guess=None, success_threshold=None, **params):
    """Walk the ball ``step`` m along x per impact, bouncing 1 m high."""
    n_impacts = check_count(n_impacts)
    system = SymbolicSystem(SPEC, **params)
    targets = np.zeros((n_impacts, 6))
    targets[:, 0] = step * np.arange(1, n_impacts + 1)
    targets[:, 5] = np.sqrt(2 * system.params.g)
    guess = np.tile([0.0, 0.0, 0.5], (n_impacts, 1)) if initial_guess is None else initial_guess
    weights = np.repeat(np.diag([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])[None], n_impacts, axis=0)
    options = dict(n_impacts=n_impacts, x0=list(map(float, x0)), step=float(step),
                   **system.params.to_dict())
    return build_task(name, system, np.asarray(x0, dtype=float), weights, targets, guess,
                      success_threshold=success_threshold, options=options)


register_task(TaskEntry(TASK, make_walk_task, ENV_ID, "parkour_gym.envs.impact:ImpactEnv",
                        "parkour_gym.envs.impact:ImpactVectorEnv", SPEC,
                        versions={0: {}, 1: {"penalty": 50.0}}))
