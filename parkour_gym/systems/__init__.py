"""The systems of the class: each module is one definition (its equations, tasks and drawing).

* :mod:`~parkour_gym.systems.parkourbot`: the paper's ParkourBot (Section VI);
* :mod:`~parkour_gym.systems.juggler`: single-ball bat juggling (Section III);
* :mod:`~parkour_gym.systems.hopper`: a hopper on stepping stones (Brown and Zeglin, ref. [6]).
"""

# The registration order is the order of the task ids: the paper's system first.
# isort: off
from parkour_gym.systems import parkourbot  # noqa: F401  (each module registers its tasks)
from parkour_gym.systems import juggler  # noqa: F401
from parkour_gym.systems import hopper  # noqa: F401
# isort: on
