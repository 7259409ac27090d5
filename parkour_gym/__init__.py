"""parkour-gym: the ParkourBot hybrid system with impacts, its tasks and Gymnasium environments.

Importing the package registers the environments (idempotently):

* ``ParkourBot-Bounce-v0``: bounce in place, tracking cost (paper Section VI-B);
* ``ParkourBot-BounceTerminal-v0``: bounce in place, terminal cost (VI-A);
* ``ParkourBot-Climb-v0``: climb ``h`` per impact (VI-C).

``gym.make("parkour_gym:ParkourBot-Climb-v0")`` imports and registers in a fresh process.
"""

from gymnasium.envs.registration import register, registry

from parkour_gym.errors import ImpactError
from parkour_gym.parkourbot import PAPER_X0, ParkourBot, ParkourBotParams
from parkour_gym.tasks import TASK_IDS, Task, make_task

__all__ = [
    "ENV_IDS", "ImpactError", "PAPER_X0", "ParkourBot", "ParkourBotParams", "TASK_IDS", "Task",
    "make_task",
]

#: Environment id -> task id.
ENV_IDS = {
    "ParkourBot-Bounce-v0": "bounce",
    "ParkourBot-BounceTerminal-v0": "bounce-terminal",
    "ParkourBot-Climb-v0": "climb",
}

for _env_id, _task in ENV_IDS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point="parkour_gym.envs.parkour:ParkourBotEnv",
            vector_entry_point="parkour_gym.envs.parkour:ParkourBotVectorEnv",
            kwargs={"task": _task},
        )
