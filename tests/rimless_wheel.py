"""A system from outside the package whose flight is an integrated nonlinear flow: a rimless
wheel with rolling drag (tests/test_flow_hessian.py; docs/planners.md, "Flight without a closed
form").

State ``[q, w]``: the stance spoke's angle from the vertical (rad, positive ahead) and its rate
(rad/s). During stance the wheel vaults over the stance foot as an inverted pendulum with
quadratic drag, ``q' = w``, ``w' = (g / l) sin q - c w^2`` (no closed form), until the next spoke,
``2 alpha`` ahead, touches: the guard ``sin(q - alpha)``, negative in stance and 0 at ``q =
alpha``. The impact (the angular momentum about the new foot kept, then the push ``E`` of the
stance leg, per unit inertia) gives ``q+ = -alpha``, ``w+ = sqrt((w cos 2 alpha)^2 + 2 E)``. The
control is the half angle ``alpha`` between spokes (a wheel that folds its spokes), so the guard,
the impact map and the impact time all depend on it.

Task ``wheel-roll`` (:func:`make_roll_task`): hold the spoke rate after every impact at ``w*``
while the take-off angle stays near ``-0.35`` rad.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import build_task, check_count


def equations(s) -> Equations:
    import sympy as sp

    kept = s.w * sp.cos(2 * s.alpha)
    return Equations(
        flight=None,
        flow=[s.w, s.g_over_l * sp.sin(s.q) - s.c * s.w**2],
        guard=sp.sin(s.q - s.alpha),
        impact_map=[-s.alpha, sp.sqrt(kept**2 + 2 * s.E)],
        flight_conditions=[("rolls_back", s.w > 0, "the wheel does not roll forward")],
        no_impact_reason="stalls",
        impact_conditions=[("no_push", kept**2 + 2 * s.E > 0,
                            "(w cos 2 alpha)^2 + 2 E <= 0: the wheel stops at the impact")],
    )


SPEC = SystemSpec(
    name="rimless-wheel", state=("q", "w"),
    inputs=(ImpactInput("alpha", "half angle between spokes, rad", bounds=(0.15, 0.6)),
            ImpactInput("E", "push of the stance leg per unit inertia, rad^2/s^2", default=0.3)),
    parameters=(Parameter("g_over_l", 1.0, "gravity over spoke length, 1/s^2", "positive"),
                Parameter("c", 0.2, "rolling drag, 1/rad", "nonnegative"),
                Parameter("max_flight_time", 20.0, "longest stance, s", "positive")),
    equations=equations, controls=("alpha",), noise_input="E")


def make_roll_task(*, n_impacts: int = 3, x0=(-0.35, 1.0), rate: float = 1.1, **params):
    """Roll at ``rate`` rad/s after every impact, the take-off angle near ``-0.35`` rad."""
    n_impacts = check_count(n_impacts)
    system = SymbolicSystem(SPEC, **params)
    targets = np.tile([-0.35, rate], (n_impacts, 1))
    weights = np.repeat(np.diag([2.0, 1.0])[None], n_impacts, axis=0)
    return build_task("wheel-roll", system, np.asarray(x0, dtype=float), weights, targets,
                      np.full(n_impacts, 0.3), success_threshold=1.0,  # not registered
                      options=dict(n_impacts=n_impacts, x0=list(x0), rate=rate))
