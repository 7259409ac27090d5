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

Then the systems from outside the package (:mod:`parkour_gym.plugins`): the installed
``parkour_gym.systems`` entry points and the modules named in ``PARKOUR_GYM_IMPORT`` (what
``--import`` passes on to the processes a command starts). ``ENV_IDS`` and ``TASK_IDS`` are read
from the registry when asked, so they include every task registered so far.
"""

# The systems first, in the order of the task ids (the paper's system first): each module
# registers its tasks and their environment ids (parkour_gym.tasks.register_task).
from parkour_gym import systems as _systems  # noqa: F401,I001
from parkour_gym.errors import ImpactError
from parkour_gym.plugins import load_plugins
from parkour_gym.symbolic import SymbolicSystem, SystemSpec
from parkour_gym.systems.parkourbot import PAPER_X0, parkourbot
from parkour_gym.tasks import Task, env_ids, make_task, task_entry, task_ids

__all__ = [
    "ENV_IDS", "ImpactError", "PAPER_X0", "SymbolicSystem", "SystemSpec", "TASK_IDS", "Task",
    "env_ids", "make_task", "parkourbot", "task_entry", "task_ids",
]


def __getattr__(name: str):
    """``ENV_IDS`` (environment id -> task id, every version of every registered task, each
    task's ids oldest first) and ``TASK_IDS`` (the registered task ids), read when asked."""
    if name == "ENV_IDS":
        return env_ids()
    if name == "TASK_IDS":
        return task_ids()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


load_plugins()
