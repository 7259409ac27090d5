"""Shared test settings: a Hypothesis profile without deadlines (the model is pure Python, timings
vary across machines) and a modest number of examples so the suite stays quick.

Select another profile with ``HYPOTHESIS_PROFILE=thorough pytest ...``.

BLAS runs single-threaded in the tests: the planners' matrices are tiny, and with two test
workers on two cores a threaded OpenBLAS makes small solves many times slower (set before numpy
is first imported, so it reaches every worker).

XLA compiles JAX without fused multiply-adds on x86 (``--xla_cpu_max_isa=AVX``, set before jax
is first imported): the numba kernels round every product, so the JAX environments then equal
the Gymnasium ones bit for bit, -v2's feasible intervals included (``docs/jax.md``).
"""

from __future__ import annotations

import os
import platform

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
if platform.machine().lower() in ("x86_64", "amd64"):
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_max_isa=AVX")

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

# tests/outside_system.py and outside_system_nonoise.py register their tasks on import: only
# ``--import`` loads them (the doctest collection would import them into every worker).
collect_ignore = ["outside_system.py", "outside_system_nonoise.py"]
