"""The planners' memory estimate (issue 10): an upper bound of what a solve allocates, and a
refusal, before any work, of a problem that would not fit."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tracemalloc

import pytest

import planners
from parkour_gym.tasks import make_task
from planners import METHODS, REGISTRY, memory_estimate, plan


@pytest.mark.parametrize("method", METHODS)
def test_the_estimate_bounds_the_measured_peak_and_is_not_far_above_it(method):
    task = make_task("climb", n_impacts=150)
    plan(task, method, maxiter=1)  # compiled kernels and caches warm before measuring
    tracemalloc.start()
    try:
        plan(task, method, maxiter=3)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    estimate = memory_estimate(task, method)
    # An upper bound, and not a wild one: within 3x (plus 1 MiB for the O(N) part, which the
    # compiled kernels keep smaller than the estimate's allowance).
    assert peak <= estimate <= 3 * peak + 2**20


def test_the_paper_form_gradient_is_counted_as_quadratic():
    # 300 impacts: the paper form's O(N^2) Jacobian (3.6 MB) well above the O(N) estimate.
    task = make_task("climb", n_impacts=300)
    plan(task, "steepest", maxiter=1, gradient="paper")  # compiled kernels warm before measuring
    tracemalloc.start()
    try:
        plan(task, "steepest", maxiter=3, gradient="paper")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert memory_estimate(task, "steepest") < peak <= memory_estimate(task, "steepest",
                                                                       gradient="paper")


def test_dense_methods_grow_quadratically_and_the_bounded_ones_linearly():
    small, large = make_task("bounce", n_impacts=1000), make_task("bounce", n_impacts=100000)
    for method in METHODS:
        ratio = memory_estimate(large, method) / memory_estimate(small, method)
        dense = REGISTRY[method].memory(REGISTRY[method].resolve(None))[:2] != (0, 0)
        assert ratio > 5000 if dense else ratio == pytest.approx(100, rel=0.01), method
    assert memory_estimate(large, "l-bfgs-b") < 2**30
    # l-bfgs-b keeps maxcor pairs of vectors: more pairs, more memory.
    assert memory_estimate(large, "l-bfgs-b", {"maxcor": 100}) > memory_estimate(large, "l-bfgs-b")


def test_a_problem_that_would_not_fit_is_refused_before_any_work(monkeypatch):
    def no_work(*args, **kwargs):
        raise AssertionError("the planner started working")

    monkeypatch.setattr(planners, "available_memory", lambda: 8 * 2**30)
    monkeypatch.setattr(planners, "Objective", no_work)
    task = make_task("bounce", n_impacts=100000)
    with pytest.raises(ValueError, match=r"^method 'bfgs' needs about 597 GiB for 100000 "
                       r"impacts .* more than the 8 GiB of memory available; use a method whose "
                       r"memory is O\(N\) \(steepest, gauss-newton, ilqr, newton, l-bfgs-b\)"):
        plan(task, "bfgs")
    with pytest.raises(ValueError, match="GiB of memory available"):
        plan(task, "trust-exact")
    with pytest.raises(ValueError, match="use the adjoint gradient and a method whose memory"):
        plan(task, "steepest", gradient="paper")


def test_available_memory_reads_the_system():
    have = planners.available_memory()
    assert have is not None and 2**20 < have


def test_the_riccati_methods_fit_100000_impacts_and_the_dense_ones_are_refused():
    task = make_task("climb", n_impacts=100000)
    for method in ("gauss-newton", "newton"):
        assert memory_estimate(task, method) < 2 * 2**30
    proc = subprocess.run([sys.executable, "-m", "planners.cli", "--task", "climb",
                           "--n-impacts", "100000", "--method", "bfgs"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("parkour-plan: error: method 'bfgs' needs about ")
    assert "GiB of memory available" in proc.stderr


@pytest.mark.slow
def test_the_issues_100000_impact_climb_plans_in_bounded_memory(tmp_path):
    """``parkour-plan --task climb --n-impacts 100000`` (issue 20): it plans, to the tolerance,
    and its largest resident set stays within the estimate (about 2.5 minutes here)."""
    out = tmp_path / "plan"
    proc = subprocess.run([sys.executable, "-m", "planners.cli", "--task", "climb",
                           "--n-impacts", "100000", "--json", "--out", str(out)],
                          capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["success"] and len(result["controls"]) == 100000
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    assert peak < memory_estimate(make_task("climb", n_impacts=100000), "gauss-newton") + 2**29
