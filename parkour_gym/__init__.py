"""parkour-gym: hybrid systems with impacts (the ParkourBot, a bat juggler, a stepping-stone
hopper), their planners' derivatives, tasks and Gymnasium environments.

Importing the package registers every task's environment (idempotently):

* ``ParkourBot-Bounce-v0``: bounce in place, tracking cost (paper Section VI-B);
* ``ParkourBot-BounceTerminal-v0``: bounce in place, terminal cost (VI-A);
* ``ParkourBot-Climb-v0``: climb ``h`` per impact (VI-C);
* ``Juggler-v0``, ``Juggler-Walk-v0``, ``Juggler-Height-v0``: bat juggling (Section III);
* ``Hopper-Stones-v0``: the hopper on stepping stones.

``gym.make("parkour_gym:ParkourBot-Climb-v0")`` imports and registers in a fresh process.
"""

from gymnasium.envs.registration import register, registry

from parkour_gym.errors import ImpactError
from parkour_gym.symbolic import SymbolicSystem, SystemSpec
from parkour_gym.systems.parkourbot import PAPER_X0, parkourbot  # noqa: I001 (after tasks)
from parkour_gym.tasks import TASK_IDS, Task, make_task, task_entry

__all__ = [
    "ENV_IDS", "ImpactError", "PAPER_X0", "SymbolicSystem", "SystemSpec", "TASK_IDS", "Task",
    "make_task", "parkourbot",
]

#: Environment id -> task id.
ENV_IDS = {task_entry(name).env_id: name for name in TASK_IDS}

for _env_id, _task in ENV_IDS.items():
    if _env_id not in registry:
        _entry = task_entry(_task)
        register(
            id=_env_id,
            entry_point=_entry.entry_point,
            vector_entry_point=_entry.vector_entry_point,
            kwargs={"task": _task},
        )
