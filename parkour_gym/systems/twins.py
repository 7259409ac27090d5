"""The shipped systems written the other way: the same physics, the impact time found differently.

Each twin keeps its original's state, inputs, parameters, impact map and tasks, and swaps how the
flight ends:

* ``juggler-guard``: the juggler with only the guard ``h - p2`` (the paddle's height reached
  from above) instead of its closed-form duration;
* ``parkourbot-guard``: the ParkourBot with only the guard ``wall (q1 + l cos theta) - d`` (the
  foot reaching the wall ahead);
* ``hopper-closed``: the hopper with the closed-form duration ``(v2 + sqrt(v2^2 + 2 g (q2 - l
  cos theta - s))) / g`` (the later root: the foot coming down onto the stone) instead of its
  guard.

They are the cross-check of the exact guard-only impact detection (``tests/``) and the pairs
``parkour-bench-plan`` and ``parkour-bench-env`` time side by side. Importing this module
registers the tasks ``juggle-guard``, ``bounce-guard`` and ``hop-closed`` (the originals' tasks,
built on the twin); ``import parkour_gym`` does not import it.
"""

from __future__ import annotations

import dataclasses

from parkour_gym.definition import Equations
from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.systems import hopper, juggler, parkourbot
from parkour_gym.tasks import TaskEntry, make_task, register_task, task_entry


def juggler_guard_equations(s) -> Equations:
    closed = juggler.equations(s)
    kept = [c for c in closed.flight_conditions if c[0] == "outside_workspace"]
    return dataclasses.replace(closed, duration=None, guard=s.h - s.p2, flight_conditions=kept,
                               no_impact_reason="never_reaches_paddle")


def parkourbot_guard_equations(s) -> Equations:
    import sympy as sp

    closed = parkourbot.equations(s)
    wall = next(iter(closed.constants))
    kept = [c for c in closed.flight_conditions if c[0] != "foot_cannot_reach"]
    return dataclasses.replace(closed, duration=None, flight_conditions=kept,
                               guard=wall * (s.q1 + s.l * sp.cos(s.theta)) - s.d)


def hopper_closed_equations(s) -> Equations:
    import sympy as sp

    guarded = hopper.equations(s)
    reach = s.v2**2 + 2 * s.g * (s.q2 - s.l * sp.cos(s.theta) - s.stone)
    return dataclasses.replace(guarded, guard=None, duration=(s.v2 + sp.sqrt(reach)) / s.g,
                               flight_conditions=[
                                   ("no_impact", reach >= 0, "the foot never comes down to the stone"),
                                   ("no_impact", s.T > 0, "the foot is at or below the stone, moving down"),
                                   ("no_impact", s.T <= s.max_flight_time,
                                    "the flight exceeds max_flight_time")])


#: Twin spec -> the original's spec and the original task its tasks copy.
TWINS = {
    "juggle-guard": (dataclasses.replace(juggler.SPEC, name="juggler-guard",
                                         equations=juggler_guard_equations), "juggle"),
    "bounce-guard": (dataclasses.replace(parkourbot.SPEC, name="parkourbot-guard",
                                         equations=parkourbot_guard_equations), "bounce"),
    "hop-closed": (dataclasses.replace(hopper.SPEC, name="hopper-closed",
                                       equations=hopper_closed_equations), "hop"),
}

#: The original task of each twin task.
ORIGINALS = {twin: original for twin, (_, original) in TWINS.items()}


def twin_system(spec, system: SymbolicSystem) -> SymbolicSystem:
    """``system`` (an original's) with its spec replaced by the twin ``spec``."""
    return SymbolicSystem(spec, controls=system.controls, schedule=system.schedule,
                          **system.params.to_dict())


def make_twin_task(name: str, **kwargs):
    """The original task of twin ``name`` with the same keywords, flown by the twin system."""
    spec, original = TWINS[name]
    task = make_task(original, **kwargs)
    return dataclasses.replace(task, name=name, system=twin_system(spec, task.system))


_ENV_IDS = {"juggle-guard": "JugglerGuard-v0", "bounce-guard": "ParkourBotGuard-Bounce-v0",
            "hop-closed": "HopperClosed-Stones-v0"}

for _name, (_spec, _original) in TWINS.items():
    _entry = task_entry(_original)
    register_task(TaskEntry(_name, make_twin_task, _ENV_IDS[_name], _entry.entry_point,
                            _entry.vector_entry_point, _spec,
                            success_threshold=_entry.success_threshold, versions=_entry.versions))
