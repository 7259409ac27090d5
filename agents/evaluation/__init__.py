"""Judging policies: the planner as a policy (:mod:`~agents.evaluation.planner_policy`), the one
episode loop and the seeded conditions (:mod:`~agents.evaluation.episodes`), ``parkour-eval``
(:mod:`~agents.evaluation.evaluate`, with :mod:`~agents.evaluation.tables` and
:mod:`~agents.evaluation.figures`), ``parkour-compare`` (:mod:`~agents.evaluation.compare`,
:mod:`~agents.evaluation.crossover`) and the measurements behind the docs
(:mod:`~agents.evaluation.measure`, :mod:`~agents.evaluation.crash_rates`)."""
