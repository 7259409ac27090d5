"""A linear-inverted-pendulum walker from outside the package, its guard as written: not a
polynomial in ``t`` (docs/systems.md, Impact detection; tests/test_outside_lipm.py).
``parkour_gym`` does not register it: ``--import tests/outside_lipm.py`` does.

The centre of mass at constant height ``z0`` over the stance foot, state ``[x, v]`` (m, m/s)
relative to the foot, flies ``x'' = x / Tc^2`` (``Tc = sqrt(z0 / g)``, s): ``x(t) = x cosh(t/Tc)
+ Tc v sinh(t/Tc)``. The next step comes when the centre of mass is ``d`` ahead of the foot: the
guard ``x(t) - d``, along the flight ``x cosh(t/Tc) + Tc v sinh(t/Tc) - d``. The impact places
the new foot ``s`` ahead of the old one (the control, m): ``x+ = x- - s``, ``v+ = v-``. A step
onto the instantaneous capture point, ``s = x- + Tc v-``, leaves the orbital energy ``v^2 -
x^2 / Tc^2`` at 0: the walker comes to rest over the new foot.

Task ``lipm-stop``: the speed ``pace`` at each impact after the first (whose speed the start
decides), and the last step onto the capture point: the last impact's cost adds ``(x+ + Tc
v+)^2`` (``Q = [1, Tc] [1, Tc]^T``), zero on the capture point. Its optimum is 0; a pace above
``d / Tc`` (0.70 m/s at the defaults) is needed for the centre of mass to pass over the foot.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import TaskEntry, build_task, check_count, register_task

TASK, ENV_ID = "lipm-stop", "LipmStop-v0"


def equations(s) -> Equations:
    import sympy as sp

    c, h = sp.cosh(s.t / s.Tc), sp.sinh(s.t / s.Tc)
    return Equations(flight=[s.x * c + s.Tc * s.v * h, s.x / s.Tc * h + s.v * c],
                     guard=s.x - s.d, impact_map=[s.x - s.s, s.v])


SPEC = SystemSpec(
    name="lipm", state=("x", "v"),
    inputs=(ImpactInput("s", "step length, the new foot ahead of the old, m", default=0.3,
                        bounds=(0.0, 1.0), result_key="steps"),),
    parameters=(Parameter("g", 9.81, "m/s^2", "positive"),
                Parameter("z0", 0.8, "height of the centre of mass, m", "positive"),
                Parameter("Tc", lambda p: float(np.sqrt(p["z0"] / p["g"])),
                          "time constant sqrt(z0 / g), s", "positive"),
                Parameter("d", 0.2, "the step comes with the centre of mass d ahead, m"),
                Parameter("max_flight_time", 3.0, "longest stance, s", "positive")),
    equations=equations, controls=("s",))


def make_stop_task(name, *, n_impacts=3, x0=(-0.1, 0.5), pace=0.8, initial_guess=None,
                   success_threshold=None, **params):
    """Walk at ``pace`` m/s, then stop over the foot with the last step."""
    n_impacts = check_count(n_impacts, 2, 1)
    system = SymbolicSystem(SPEC, **params)
    Tc = system.params.Tc
    targets = np.zeros((n_impacts, 2))
    targets[:, 1] = pace
    targets[-1, 0] = -Tc * pace  # the capture point of the pace: x + Tc v = 0 there
    weights = np.zeros((n_impacts, 2, 2))
    weights[1:, 1, 1] = 1.0
    weights[-1] += np.outer([1.0, Tc], [1.0, Tc])
    guess = np.full((n_impacts, 1), 0.3) if initial_guess is None else initial_guess
    options = dict(n_impacts=n_impacts, x0=list(map(float, x0)), pace=float(pace),
                   **system.params.to_dict())
    return build_task(name, system, np.asarray(x0, dtype=float), weights, targets, guess,
                      success_threshold=success_threshold, options=options)


register_task(TaskEntry(TASK, make_stop_task, ENV_ID, "parkour_gym.envs.impact:ImpactEnv",
                        "parkour_gym.envs.impact:ImpactVectorEnv", SPEC, success_threshold=1e-6))
