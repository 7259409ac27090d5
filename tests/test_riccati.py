"""The Riccati recursion of the second-order planners (planners.riccati) against the dense forms.

On random feasible controls of every built-in task: the recursion's step ``-(H_ff + mu I)^{-1}
g`` equals the dense solve (the Gauss-Newton matrix ``R^T R`` and the exact Hessian, restricted to
random free masks) to 1e-10; its quadratic form and Gauss-Newton diagonal equal the dense ones;
it reports "not positive definite" exactly where the dense matrix is not. The plan's feedback
gains equal the derivative of the re-solved plan with respect to the start (central
differences). A box-constrained one-impact problem against scipy's bounded least squares.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from dense_models import residual_jacobian, residuals
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shipped import TASK_IDS

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import make_task
from planners import plan
from planners.bounds import control_bounds
from planners.derivatives import linearize
from planners.hessian import has_second_derivatives, hessian
from planners.least_squares import gauss_newton
from planners.objective import Objective

TASKS = {name: make_task(name) for name in TASK_IDS}


def _problem(name, offsets):
    task = TASKS[name]
    z = task.initial_guess.ravel() + np.resize(np.asarray(offsets), task.initial_guess.size)
    lo, hi = control_bounds(task)
    z = np.clip(z, lo, hi)
    objective = Objective(task)
    try:
        lin = objective.linearization(z)
    except ImpactError:
        assume(False)
    return task, objective, z, lin


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(TASK_IDS), exact=st.booleans(),
       offsets=st.lists(st.floats(-0.05, 0.05), min_size=12, max_size=12),
       log_mu=st.floats(-6, 1), mask=st.lists(st.booleans(), min_size=12, max_size=12))
def test_the_riccati_step_is_the_dense_solve(name, exact, offsets, log_mu, mask):
    task, objective, z, lin = _problem(name, offsets)
    exact = exact and has_second_derivatives(task.system)
    if exact:
        H = hessian(task, lin)
    else:
        R = residual_jacobian(task, lin)
        H = R.T @ R
    model = objective.model(z, exact=exact)
    g = objective.gradient(z)
    free = np.resize(np.asarray(mask), z.size)
    free[0] = True
    mu = 10.0**log_mu * max(1.0, np.abs(np.diag(H)).max())
    Hf = H[np.ix_(free, free)] + mu * np.eye(int(free.sum()))
    definite = np.linalg.eigvalsh(Hf).min() > 1e-9 * np.abs(Hf).max()
    factor = model.factor(mu, free)
    if not definite:
        assume(np.linalg.eigvalsh(Hf).min() < -1e-9 * np.abs(Hf).max())  # clearly indefinite
        assert factor is None
        return
    assert factor is not None
    dense = np.zeros_like(z)
    dense[free] = -np.linalg.solve(Hf, g[free])
    step = -factor.solve(g)
    scale = max(1.0, np.abs(dense).max())
    np.testing.assert_allclose(step, dense, rtol=0, atol=1e-10 * scale)
    assert model.quadratic(dense) == pytest.approx(dense @ H @ dense, rel=1e-10, abs=1e-14)
    if not exact:
        assert model.max_diagonal() == pytest.approx(np.diag(H).max(), rel=1e-12)


def test_the_dense_residuals_are_the_riccati_models_gauss_newton_part():
    """At a zero residual (bounce's exact optimum) the Gauss-Newton matrix is the Hessian: the
    two models' steps agree."""
    task = make_task("bounce")
    z = np.tile([np.pi / 4, 3 * np.pi / 4], 3)
    objective = Objective(task)
    lin = linearize(task, z)
    assert 0.5 * residuals(task, lin) @ residuals(task, lin) < 1e-20
    g = np.linspace(-1, 1, z.size)
    gn = objective.model(z, exact=False).factor(1e-3).solve(g)
    newton = objective.model(z, exact=True).factor(1e-3).solve(g)
    np.testing.assert_allclose(gn, newton, atol=1e-8)


def _replanned_first_controls(task, start, guess):
    """The first controls of the plan re-solved from ``start`` (Newton: quadratic convergence
    keeps the central differences clean)."""
    return plan(task.with_start(start), "newton", initial_guess=guess, tol=1e-12).x[0]


@pytest.mark.parametrize("name,method", [("bounce", "newton"), ("bounce", "gauss-newton"),
                                         ("juggle", "newton")])
def test_the_gains_are_the_derivative_of_the_replanned_controls(name, method):
    task = make_task(name)
    result = plan(task, method, tol=1e-11)
    assert result.success and result.gains.shape == (task.n_impacts, task.system.control_dim,
                                                     task.system.state_dim)
    eps = 1e-6
    x0 = np.asarray(task.x0, dtype=float)
    fd = np.empty_like(result.gains[0])
    for i in range(len(x0)):
        e = np.zeros_like(x0)
        e[i] = eps
        fd[:, i] = (_replanned_first_controls(task, x0 + e, result.x)
                    - _replanned_first_controls(task, x0 - e, result.x)) / (2 * eps)
    np.testing.assert_allclose(result.gains[0], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_the_gains_of_a_later_impact_are_the_tails_derivative():
    task = make_task("bounce")
    result = plan(task, "newton", tol=1e-11)
    k = 2  # impacts done: the tail from x_2^+
    start = task.rollout(result.x).x_plus[k - 1]
    eps = 1e-6
    fd = np.empty_like(result.gains[k])
    for i in range(len(start)):
        e = np.zeros_like(start)
        e[i] = eps
        ends = [plan(task.with_start(start + s * e, first_impact=k + 1), "newton",
                     initial_guess=result.x[k:], tol=1e-12).x[0] for s in (1, -1)]
        fd[:, i] = (ends[0] - ends[1]) / (2 * eps)
    np.testing.assert_allclose(result.gains[k], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_a_box_constrained_stage_matches_scipys_bounded_least_squares():
    """One impact of the climb with its angle's box narrowed so that the optimum sits on a bound:
    Levenberg-Marquardt over the Riccati model against scipy.optimize.least_squares (trf)."""
    task = make_task("climb", n_impacts=1)
    objective = Objective(task)
    free_opt = plan(task, tol=1e-12).x.ravel()
    lo, hi = control_bounds(task)
    lo = np.maximum(lo, free_opt - 0.2)
    hi = np.minimum(hi, free_opt - 0.05)  # the unconstrained optimum lies above the box
    z0 = 0.5 * (lo + hi)
    z, f, *_ = gauss_newton(objective, z0, lo, hi, 1e-12, 200, newton_after=200,
                            relative_mu=1e-3, max_step=0.15, initial_trust_radius=0.25,
                            max_trust_radius=10.0)

    def r(v):
        return residuals(task, linearize(task, v))

    def jac(v):
        return residual_jacobian(task, linearize(task, v))

    ref = scipy.optimize.least_squares(r, z0, jac=jac, bounds=(lo, hi), method="trf",
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15)
    np.testing.assert_allclose(z, ref.x, atol=1e-9)
    assert z[0] == pytest.approx(hi[0], abs=1e-12)
    assert f == pytest.approx(ref.cost, rel=1e-9)
