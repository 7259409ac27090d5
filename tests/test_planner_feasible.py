"""One feasible set for every planning method (issue 10): iterates and results stay in the box of
:func:`planners.bounds.control_bounds` (the system's bounds within the environments' ranges),
and ``success`` is exactly the projected-gradient test at the returned point."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shipped import TASK_IDS

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import make_task
from planners import METHODS, plan
from planners.bounds import BoxMap, control_bounds, environment_bounds, projected_gradient
from planners.objective import Objective

TOL = 1e-5


def _inside(z, lo, hi) -> bool:
    return bool(((z >= lo) & (z <= hi)).all())


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=st.data(), name=st.sampled_from(TASK_IDS), method=st.sampled_from(METHODS),
       maxiter=st.sampled_from([2, 30]))
def test_every_method_stays_in_the_box_and_success_is_the_projected_gradient_test(
        data, name, method, maxiter):
    task = make_task(name, n_impacts=3)
    lo, hi = control_bounds(task)
    # A random point of the box, and the guess part way from the task's (feasible) guess to it.
    guess = task.initial_guess.ravel().copy()
    finite = np.isfinite(lo) & np.isfinite(hi)
    u = np.array(data.draw(st.lists(st.floats(0.0, 1.0), min_size=len(lo), max_size=len(lo))))
    point = np.where(finite, lo + u * np.where(finite, hi - lo, 0.0), guess + u - 0.5)
    spread = data.draw(st.floats(0.0, 1.0))
    guess = np.clip(guess + spread * (point - guess), lo, hi)
    try:
        task.cost(guess.reshape(task.initial_guess.shape))
    except ImpactError:
        assume(False)
    iterates = []
    result = plan(task, method, initial_guess=guess.reshape(task.initial_guess.shape), tol=TOL,
                  maxiter=maxiter, callback=lambda it, z, f, g: iterates.append(np.array(z)))
    x = result.x.ravel()
    env_lo, env_hi = environment_bounds(task.system)
    m = task.system.control_dim
    assert _inside(x, lo, hi) and _inside(result.x, env_lo, env_hi)
    assert all(_inside(z, lo, hi) for z in iterates)
    fresh = Objective(task).gradient(x)
    np.testing.assert_allclose(result.jac.ravel(), fresh, rtol=1e-9, atol=1e-12)
    assert result.fun == pytest.approx(task.cost(result.x), rel=1e-12, abs=1e-300)
    converged = float(np.linalg.norm(projected_gradient(x, fresh, lo, hi))) < TOL
    assert result.success == converged, result.message
    assert ("gradient norm below" in result.message) == result.success
    assert result.x.shape == (3, m) and result.nit == result.iterations <= maxiter


def test_bfgs_results_stay_in_the_legs_range_from_every_start_of_the_issue():
    """The issue's failure: BFGS left the leg's range (theta = 3.33 > pi) in 21-25% of solves
    from perturbed starts, and reported failure at optima."""
    rng = np.random.default_rng(0)
    task = make_task("bounce")
    lo, hi = control_bounds(task)
    solved = tried = 0
    for _ in range(12):
        guess = np.clip(task.initial_guess.ravel() + rng.normal(0.0, 0.2, 6), lo, hi)
        try:
            task.cost(guess)
        except ImpactError:
            continue
        result = plan(task, "bfgs", initial_guess=guess)
        tried += 1
        assert _inside(result.x.ravel(), lo, hi)
        assert result.success == (np.linalg.norm(
            projected_gradient(result.x.ravel(), result.jac.ravel(), lo, hi)) < TOL)
        solved += result.success
    assert tried >= 5 and solved == tried  # every feasible start reaches the optimum


def test_environment_bounds_are_the_action_modes_hull():
    juggle = make_task("juggle").system
    lo, hi = environment_bounds(juggle)
    np.testing.assert_allclose(lo, [-math.pi / 6, -2.0])
    np.testing.assert_allclose(hi, [math.pi / 6, 2.0])
    # The ParkourBot's toward_wall mode mirrors about pi: the hull is [0, pi], as the paper mode.
    lo, hi = environment_bounds(make_task("bounce").system)
    np.testing.assert_allclose([lo[0], hi[0]], [0.0, math.pi])
    z_lo, z_hi = control_bounds(make_task("juggle", n_impacts=2))
    np.testing.assert_allclose(z_hi, [math.pi / 6, 2.0] * 2)


def test_a_guess_outside_the_environments_range_is_named():
    task = make_task("juggle", n_impacts=2)
    guess = task.initial_guess.copy()
    guess[1, 1] = 2.5
    with pytest.raises(ValueError, match=r"impact 2: control 1 .* outside its bounds \[-2, 2\]"):
        plan(task, initial_guess=guess)


# -- the box map's derivatives against finite differences --------------------------------------

bounds = st.sampled_from([(-1.0, 2.0), (0.0, math.pi / 2), (-math.inf, 1.0), (0.5, math.inf),
                          (-math.inf, math.inf)])


@settings(max_examples=80, deadline=None)
@given(pairs=st.lists(bounds, min_size=1, max_size=4), data=st.data())
def test_box_map_slope_curvature_and_hessian_against_finite_differences(pairs, data):
    lo, hi = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    n = len(pairs)
    y = np.array(data.draw(st.lists(st.floats(-3.0, 3.0), min_size=n, max_size=n)))
    box = BoxMap(lo, hi)
    eps = 1e-6
    z = box.to_box(y)
    assert _inside(z, lo, hi)
    fd_slope = (box.to_box(y + eps) - box.to_box(y - eps)) / (2 * eps)
    np.testing.assert_allclose(box.slope(y), fd_slope, rtol=1e-6, atol=1e-8)
    fd_curv = (box.slope(y + eps) - box.slope(y - eps)) / (2 * eps)
    np.testing.assert_allclose(box.curvature(y), fd_curv, rtol=1e-5, atol=1e-7)
    # J(z) = sum(c z + z^2 / 2 + z_0 z_-1): its gradient and Hessian in y by the chain rule.
    c = np.arange(1.0, n + 1.0)

    def grad_z(zz):
        g = c + zz
        g[0] += zz[-1]
        g[-1] += zz[0]
        return g

    H_z = np.eye(n)
    H_z[0, -1] += 1.0
    H_z[-1, 0] += 1.0
    fd_hess = np.array([(box.gradient(y + eps * e, grad_z(box.to_box(y + eps * e)))
                         - box.gradient(y - eps * e, grad_z(box.to_box(y - eps * e)))) / (2 * eps)
                        for e in np.eye(n)])
    np.testing.assert_allclose(box.hessian(y, grad_z(z), H_z), fd_hess, rtol=1e-5, atol=1e-6)


def test_box_map_inverts_within_the_box():
    lo, hi = np.array([0.0, -math.inf, 1.0, -math.inf]), np.array([1.0, 2.0, math.inf, math.inf])
    box = BoxMap(lo, hi)
    z = np.array([0.3, -4.0, 7.0, 0.25])
    np.testing.assert_allclose(box.to_box(box.from_box(z)), z, rtol=1e-12)


def test_environment_bounds_are_the_callers_to_change():
    system = make_task("bounce").system
    lo, hi = environment_bounds(system)
    lo[:], hi[:] = 5.0, -5.0
    again = environment_bounds(system)
    assert (again[0] < again[1]).all()  # the copy changed, not the system's ranges
