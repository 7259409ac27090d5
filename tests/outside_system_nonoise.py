"""A system from outside the package that declares no impact-noise input, for the walk through
every command on such a system (tests/test_outside_nonoise.py; docs/systems.md, "Your own system
through every command"). ``parkour_gym`` does not register it: ``--import
tests/outside_system_nonoise.py`` does.

A ball bouncing on a paddle, closed form. The ball, state ``[p, v]`` (height above the paddle in
m, vertical speed in m/s, up positive), flies ballistically under ``g`` and lands on the paddle
(``p = 0``) after ``T = (v + sqrt(v^2 + 2 g p)) / g``; the paddle meets it moving up at speed
``u`` (m/s, the one control) and the impact map sets ``p+ = 0``, ``v+ = -e v- + (1 + e) u``
with the restitution ``e`` a parameter: nothing of the impact is noisy, so ``noise_input`` is
``None`` and the evaluation's noisy conditions are the start noise alone
(agents.evaluation.episodes.condition_options).

Task ``ball-heights``: bounce to the heights 1.0, 0.5, 1.0 m (the take-off speed
``sqrt(2 g h)``), from 1 m at rest.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import TaskEntry, build_task, check_count, register_task

TASK, ENV_ID = "ball-heights", "BallHeights-v0"
HEIGHTS = (1.0, 0.5, 1.0)


def equations(s) -> Equations:
    import sympy as sp

    t = s.t
    landing = -sp.sqrt(s.v**2 + 2 * s.g * s.p)  # the speed at p = 0, downward
    return Equations(
        flight=[s.p + s.v * t - s.g * t**2 / 2, s.v - s.g * t],
        duration=(s.v - landing) / s.g,
        impact_map=[0 * s.p, -s.e * s.v + (1 + s.e) * s.u],
        flight_conditions=[("below_paddle", s.v**2 + 2 * s.g * s.p > 0,
                            "the ball never comes down onto the paddle (v^2 + 2 g p <= 0)")],
        impact_conditions=[("paddle_not_approaching", s.v - s.u < 0,
                            "the paddle does not meet the falling ball (v- - u >= 0)")],
    )


SPEC = SystemSpec(
    name="ball", state=("p", "v"),
    inputs=(ImpactInput("u", "paddle speed up, m/s", bounds=(-1.0, 3.0)),),
    parameters=(Parameter("g", 9.81, "m/s^2", "positive"),
                Parameter("e", 0.8, "restitution", "positive")),
    equations=equations, controls=("u",))


def make_heights_task(name, *, n_impacts=3, x0=(1.0, 0.0), success_threshold=None, **params):
    """Bounce to :data:`HEIGHTS` (repeated to ``n_impacts``) from ``x0``."""
    n_impacts = check_count(n_impacts)
    system = SymbolicSystem(SPEC, **params)
    targets = np.zeros((n_impacts, 2))
    heights = np.resize(HEIGHTS, n_impacts)
    targets[:, 1] = np.sqrt(2 * system.params.g * heights)
    weights = np.repeat(np.diag([0.0, 1.0])[None], n_impacts, axis=0)
    options = dict(n_impacts=n_impacts, x0=list(map(float, x0)), **system.params.to_dict())
    return build_task(name, system, np.asarray(x0, dtype=float), weights, targets,
                      np.full(n_impacts, 0.5), success_threshold=success_threshold, options=options)


register_task(TaskEntry(TASK, make_heights_task, ENV_ID, "parkour_gym.envs.impact:ImpactEnv",
                        "parkour_gym.envs.impact:ImpactVectorEnv", SPEC))
