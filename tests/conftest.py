"""Shared test settings: a Hypothesis profile without deadlines (the model is pure Python, timings
vary across machines) and a modest number of examples so the suite stays quick.

Select another profile with ``HYPOTHESIS_PROFILE=thorough pytest ...``.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "parkour",
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    derandomize=False,
)
settings.register_profile(
    "thorough",
    deadline=None,
    max_examples=1000,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "parkour"))
