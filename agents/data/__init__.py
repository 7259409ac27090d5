"""Policies as data: Minari datasets of the project's policies (:mod:`~agents.data.datasets`,
``parkour-dataset``) and imitation of the planner from them (:mod:`~agents.data.imitation`,
``parkour-imitate``)."""
