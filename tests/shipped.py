"""The ids ``import parkour_gym`` registers by itself: the tests that cover "every id" cover these.

The registry also holds whatever a test module imported before (``parkour_gym.systems.twins``,
``tests/outside_system.py`` through ``--import``), and which of those a test worker has seen
depends on collection order, so the tests never parametrize over the live tables.
"""

from __future__ import annotations

import parkour_gym  # noqa: F401  (registers the built-in systems)
from parkour_gym import systems
from parkour_gym.tasks import env_ids, task_entry, task_ids

#: The modules of the built-in systems (those ``parkour_gym.systems`` imports).
BUILTIN_MODULES = frozenset(f"{systems.__name__}.{name}" for name in ("parkourbot", "juggler", "hopper"))

#: The built-in task ids, in registration order.
TASK_IDS = tuple(t for t in task_ids() if task_entry(t).build.__module__ in BUILTIN_MODULES)

#: The built-in environment ids (every version) -> task id.
ENV_IDS = {env_id: task for env_id, task in env_ids().items() if task in TASK_IDS}


def version_id(task: str, version: int) -> str:
    """The Gymnasium id of ``task``'s environment version ``version`` (``ParkourBot-Climb-v1``)."""
    return f"{task_entry(task).env_id[:-len('-v0')]}-v{version}"
