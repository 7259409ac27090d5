"""The numba-compiled kernels: the same numbers as the numpy kernels, used everywhere, cached.

Every closed-form and guard-only system runs numba's kernels (:func:`parkour_gym.codegen.
load_compiled`); the numpy kernels, generated from the same expressions, are the fallback.
Here: compiled == numpy to 1e-12 (Hypothesis) for the step, the failure codes and the first and
second slot derivatives of every registered system; the environments, the rollout and the
planner's linearization call the compiled kernels; a fresh process loads them from numba's
cache without compiling.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from parkour_gym import codegen
from parkour_gym.tasks import make_task

pytest.importorskip("numba")
pytestmark = pytest.mark.skipif(bool(os.environ.get(codegen.NO_NUMBA_VARIABLE)),
                                reason=f"{codegen.NO_NUMBA_VARIABLE} selects the numpy kernels")

#: One task of each system and control choice.
TASKS = [("bounce", {}), ("bounce", {"energy_as_control": True}), ("juggle", {}),
         ("juggle-height", {}), ("hop", {})]


def _systems():
    return [make_task(name, **kwargs) for name, kwargs in TASKS]


@pytest.mark.parametrize("name, kwargs", TASKS)
def test_every_system_runs_the_compiled_kernels(name, kwargs):
    system = make_task(name, **kwargs).system
    assert system._fast is not system._kernels
    assert system._fast.__name__ == system._kernels.__name__ + "_compiled"
    assert not codegen.COMPILE_FAILURES


def _close(a, b):
    return np.allclose(a, b, rtol=1e-12, atol=1e-12, equal_nan=True)


def _rows(task, seed: int, count: int, spread: float):
    """Start states near the task's start and controls across their bounds."""
    rng = np.random.default_rng(seed)
    system = task.system
    x = task.x0 + spread * rng.standard_normal((count, system.state_dim))
    lo, hi = task.system.impact_control_bounds(task.x0, 1)
    lo, hi = np.where(np.isfinite(lo), lo, -2.0), np.where(np.isfinite(hi), hi, 2.0)
    xi = lo + (hi - lo) * rng.random((count, system.control_dim))
    if system.state_dim >= 3 and task.name.startswith("bounce"):
        right = x[:, 2] > 0  # the leg toward the wall each row moves to, most of the time
        xi[:, 0] = np.where(right, xi[:, 0] % (np.pi / 2), np.pi / 2 + xi[:, 0] % (np.pi / 2))
    return x, xi


@pytest.mark.parametrize("name, kwargs", TASKS)
@given(seed=st.integers(0, 2**32 - 1), spread=st.sampled_from([0.0, 0.1, 1.0, 10.0]))
def test_compiled_equals_numpy_step_codes_and_derivatives(name, kwargs, seed, spread):
    task = make_task(name, **kwargs)
    system, fast, slow, P = task.system, task.system._fast, task.system._kernels, task.system._P
    x, xi = _rows(task, seed, 16, spread)
    k = np.ones(len(x), dtype=int)
    u = system.impact_inputs_batch(k, xi)
    args = (x, u, P)
    with np.errstate(all="ignore"):
        slow_step = slow.step_batch(*args)
    fast_step = fast.step_batch(*args)
    assert np.array_equal(fast_step[3], slow_step[3])  # the failure codes
    ok = fast_step[3] == 0
    for a, b in zip(fast_step[:3], slow_step[:3], strict=True):
        assert _close(a[ok], b[ok])
    # The scalar kernels are the batch's rows.
    for i in range(len(x)):
        code, _, x_minus = fast.flight(*x[i], *u[i], *P)
        if code == 0:
            code, _, x_plus = fast.impact(*x_minus, *u[i], *P)
        assert code == fast_step[3][i]
        if code == 0:
            assert x_plus == tuple(fast_step[2][i])
    if not ok.any():
        return
    xs, us, T, xm = x[ok], u[ok], fast_step[0][ok], fast_step[1][ok]
    for fn, call in (("flight_jacobian", (xs, us, T, P)), ("impact_jacobian", (xm, us, P)),
                     ("flight_hessian", (xs, us, T, P)), ("impact_hessian", (xm, us, P))):
        with np.errstate(all="ignore"):
            expected = getattr(slow, fn)(*call)
        got = getattr(fast, fn)(*call)
        expected, got = ((v,) if isinstance(v, np.ndarray) else v for v in (expected, got))
        for a, b in zip(got, expected, strict=True):
            assert a.shape == b.shape and _close(a, b), fn


@pytest.mark.parametrize("name, kwargs", [("bounce", {"n_impacts": 12}), ("climb", {}),
                                          ("bounce", {"energy_as_control": True}),
                                          ("juggle", {"n_impacts": 4})])
@given(seed=st.integers(0, 2**32 - 1))
def test_compiled_planner_kernels_equal_the_numpy_path(name, kwargs, seed):
    from planners.derivatives import (
        adjoint_gradient,
        compiled_gradient,
        linearize,
        prepared_gradient,
    )

    task = make_task(name, **kwargs)
    rng = np.random.default_rng(seed)
    xi = task.initial_guess + 0.01 * rng.standard_normal(task.initial_guess.shape)
    try:
        task.rollout(xi)
    except ValueError:  # an infeasible draw: both paths raise the same error
        with pytest.raises(ValueError):
            linearize(task, xi)
        assert compiled_gradient(task, xi) is None
        assert prepared_gradient(task)(xi) is None
        return
    compiled = linearize(task, xi)
    grad = compiled_gradient(task, xi)
    prepared = prepared_gradient(task)
    assert np.array_equal(prepared(xi), grad)  # its inputs filled per call: the same numbers,
    assert np.array_equal(prepared(xi + 1e-3), compiled_gradient(task, xi + 1e-3))  # each call
    system = task.system
    fast, system._fast = system._fast, system._kernels
    try:
        reference = linearize(task, xi)
    finally:
        system._fast = fast
    for field in ("C", "Gamma", "Upsilon"):
        assert _close(getattr(compiled, field), getattr(reference, field)), field
    for field in ("taus", "x_minus", "x_plus"):
        assert np.array_equal(getattr(compiled.trajectory, field),
                              getattr(reference.trajectory, field)), field  # the same rollout
    assert _close(grad, adjoint_gradient(reference)) and _close(adjoint_gradient(compiled), grad)


FRESH = ("import parkour_gym, gymnasium as gym, numpy as np\n"
         "env = gym.make('ParkourBot-Bounce-v1')\n"
         "env.reset(seed=0); env.step(np.array([0.7], np.float32))\n"
         "kernels = env.unwrapped.task.system._fast\n"
         "stats = [kernels.flight.stats, kernels.impact.stats, kernels.step_batch.stats]\n"
         "print(kernels.__name__, sum(sum(s.cache_hits.values()) for s in stats),"
         " sum(sum(s.cache_misses.values()) for s in stats))\n")


@pytest.mark.slow
def test_a_fresh_process_loads_the_compiled_kernels_from_the_cache(tmp_path):
    source = Path(make_task("bounce").system.kernel_path)
    for path in (source, source.with_name(source.stem + "_compiled.py")):  # no sympy: only numba
        shutil.copy(path, tmp_path / path.name)
    env = {**os.environ, "PARKOUR_GYM_CACHE": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", FRESH], env=env, capture_output=True, text=True,
                           check=True).stdout.split() for _ in range(2)]
    (name, hits, misses), (name2, hits2, misses2) = runs
    assert name == name2 and name.endswith("_compiled")
    assert int(hits) == 0 and int(misses) == 3  # compiled in the first process
    assert int(hits2) == 3 and int(misses2) == 0  # loaded from numba's cache in the second
    assert (tmp_path / "__pycache__").is_dir()


def test_no_numba_variable_selects_the_numpy_kernels(tmp_path):
    code = ("from parkour_gym.tasks import make_task\n"
            "s = make_task('bounce').system\nprint(s._fast is s._kernels)\n")
    env = {**os.environ, codegen.NO_NUMBA_VARIABLE: "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["True"]
