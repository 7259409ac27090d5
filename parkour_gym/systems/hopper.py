"""A one-legged hopper on stepping stones (Brown and Zeglin's BowLeg hopper, the paper's ref. [6]).

A point mass ``m`` (hip, state ``[q1, q2, v1, v2]``, m and m/s) flies under gravity ``g``; at
impact ``k`` its massless leg of length ``l`` at touchdown angle ``theta`` (rad from the
vertical, positive forward: the foot at ``q + l [sin theta, -cos theta]``) lands on stone ``k``
at height ``s_k``. Only the guard is given, ``s_k - (q2 - l cos theta)`` (the foot reaching the
stone), so the impact time and its derivatives come from the implicit function theorem. The
impact reverses the radial velocity along the leg and adds the energy ``E``; the velocity normal
to the leg is kept. Controls ``(theta, E)``; the stone heights are a schedule. Task ``hop``:
place the hip over stones every ``step`` m at the speed ``speed``. This file is the whole
definition, tasks included: the planners and ``Hopper-Stones-v0`` need nothing else.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import TaskEntry, build_task, check_count, check_start, feasible_version, register_task

STONES = (0.0, 0.1, 0.05, 0.15, 0.05, 0.1)  # default stone heights (m), repeated as needed


def equations(s) -> Equations:
    import sympy as sp

    sin, cos = sp.sin(s.theta), sp.cos(s.theta)
    radial, normal = -sin * s.v1 + cos * s.v2, cos * s.v1 + sin * s.v2  # along / across the leg
    radial_sq = radial**2 + 2 * s.E / s.m
    v2_plus = sin * normal + cos * sp.sqrt(radial_sq)
    return Equations(
        flight=[s.q1 + s.v1 * s.t, s.q2 + s.v2 * s.t - s.g * s.t**2 / 2, s.v1, s.v2 - s.g * s.t],
        guard=s.stone - (s.q2 - s.l * cos),
        impact_map=[s.q1, s.q2, cos * normal - sin * sp.sqrt(radial_sq), v2_plus],
        impact_conditions=[
            ("leg_not_compressed", radial < 0, "the leg is not compressed at touchdown"),
            ("insufficient_energy", radial_sq >= 0, "the energy removed exceeds the radial kinetic energy"),
            ("no_lift_off", v2_plus > 0, "the hip does not move up after the impact"),
        ])


SPEC = SystemSpec(
    name="hopper", state=("q1", "q2", "v1", "v2"),
    inputs=(ImpactInput("theta", "touchdown angle from the vertical, rad", bounds=(-0.8, 0.8)),
            ImpactInput("E", "energy input, J", bounds=(-2.0, 2.0)),
            ImpactInput("stone", "height of the stone landed on, m")),
    parameters=(Parameter("m", 1.0, "mass, kg", "positive"), Parameter("g", 9.81, "m/s^2", "positive"),
                Parameter("l", 0.5, "leg length, m", "positive"),
                Parameter("max_flight_time", 5.0, "longest flight, s", "positive")),
    equations=equations, controls=("theta", "E"), noise_input="E")


def make_hop_task(name, *, n_impacts=6, x0=(0.0, 0.8, 1.5, 0.0), step=0.6, speed=1.5, stones=None,
                  initial_guess=None, success_threshold=None, **params):
    """Hop over ``n_impacts`` stones ``step`` m apart (heights ``stones``), holding ``speed``."""
    n_impacts, x0 = check_count(n_impacts), check_start(x0, 4, SPEC.state)
    heights = np.resize(np.asarray(STONES if stones is None else stones, dtype=float), n_impacts)
    system = SymbolicSystem(SPEC, schedule={"stone": tuple(heights)}, **params)
    targets = np.zeros((n_impacts, 4))
    targets[:, 0], targets[:, 2] = x0[0] + step * np.arange(1, n_impacts + 1), speed
    guess = np.zeros((n_impacts, 2)) if initial_guess is None else initial_guess
    options = dict(n_impacts=n_impacts, x0=x0.tolist(), step=float(step), speed=float(speed),
                   stones=heights.tolist(), **system.params.to_dict())
    return build_task(name, system, x0, np.repeat(np.diag([1.0, 0.0, 0.1, 0.0])[None], n_impacts, 0),
                      targets, guess, success_threshold=success_threshold, options=options)


# v1: a failure penalty of 200 per impact not flown, above the largest stage cost of a feasible
# impact found, 84.1 (parkour_gym.envs.impact.ImpactEnv's Version History); v2 the action across
# the feasible set, rewards times 0.05 (about 1 / the median J of a uniform random v2 policy, 14
# over 300 episodes when chosen, on the first, box-shaped map) and a penalty of 15 per impact not
# flown (about the worst random v2 episode's J / N).
register_task(TaskEntry("hop", make_hop_task, "Hopper-Stones-v0", "parkour_gym.envs.impact:ImpactEnv",
                        "parkour_gym.envs.impact:ImpactVectorEnv", SPEC, success_threshold=1e-2,
                        versions={0: {}, 1: {"penalty": 200.0},
                                  2: feasible_version(None, 0.05, 15.0)}))
