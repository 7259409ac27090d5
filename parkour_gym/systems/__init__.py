"""The systems of the class: each module is one definition (its equations, tasks and drawing).

* :mod:`~parkour_gym.systems.parkourbot`: the paper's ParkourBot (Section VI);
* :mod:`~parkour_gym.systems.juggler`: single-ball bat juggling (Section III);
* :mod:`~parkour_gym.systems.hopper`: a hopper on stepping stones (Brown and Zeglin, ref. [6]).
"""

from parkour_gym.systems import hopper, juggler, parkourbot  # noqa: F401  (each registers its tasks)
