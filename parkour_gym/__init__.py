"""parkour-gym: hybrid systems with impacts (the ParkourBot, a bat juggler, a stepping-stone
hopper), their planners' derivatives, tasks and Gymnasium environments.

Importing the package registers every task's environment (idempotently), each in two
versions: ``-v0``, the paper's convention (the leg angle as the paper writes it, a failure
penalty of 1 per impact not flown), and ``-v1``, defaults a reinforcement-learning client can
train on without a keyword (the ParkourBot's angle toward the wall ahead, a failure penalty
above any feasible impact's cost; the environment classes' Version History says which):

* ``ParkourBot-Bounce-v0/v1``: bounce in place, tracking cost (paper Section VI-B);
* ``ParkourBot-BounceTerminal-v0/v1``: bounce in place, terminal cost (VI-A);
* ``ParkourBot-Climb-v0/v1``: climb ``h`` per impact (VI-C);
* ``Juggler-v0/v1``, ``Juggler-Walk-v0/v1``, ``Juggler-Height-v0/v1``: bat juggling (Section III);
* ``Hopper-Stones-v0/v1``: the hopper on stepping stones.

``gym.make("parkour_gym:ParkourBot-Climb-v1")`` imports and registers in a fresh process.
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

#: Environment id -> task id, every version of every task (each task's ids oldest first).
ENV_IDS = {env_id: name for name in TASK_IDS for env_id in task_entry(name).env_ids}

for _task in TASK_IDS:
    _entry = task_entry(_task)
    for _env_id, _defaults in _entry.env_ids.items():
        if _env_id not in registry:
            register(
                id=_env_id,
                entry_point=_entry.entry_point,
                vector_entry_point=_entry.vector_entry_point,
                kwargs={"task": _task, **_defaults},
            )
