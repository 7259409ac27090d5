"""Every planning method on the paper's three cases, bounds, infeasible trials, the CLI.

The paper's figures (Section VI) are the reference: bounce's optimum is pi/4, 3pi/4; the
terminal case is underdetermined (4 residuals, 6 angles), so any zero-cost point is optimal; in
the climb, the cost is flat in the last two angles to below 1e-9 (the last impact's height is
met on a curve of (theta_5, theta_6)), so the first four angles and the cost are compared, or,
where a method lands in the climb's other, lower local minimum, its cost and curvature.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import make_task
from planners import DEFAULT_METHOD, METHODS, plan
from planners.bounds import control_bounds, projected_gradient
from planners.cli import main as plan_main
from planners.derivatives import linearize
from planners.hessian import hessian
from planners.paper import PAPER_RESULTS, PAPER_TASKS


@pytest.mark.parametrize("name", PAPER_TASKS)
@pytest.mark.parametrize("method", METHODS)
def test_every_method_reaches_the_papers_optimum(method, name):
    result = plan(make_task(name), method)
    paper = PAPER_RESULTS[name]
    assert result.success, result.message
    assert result.grad_norm < 1e-5
    assert result.cost < result.initial_cost
    assert result.initial_cost == pytest.approx(paper["initial_cost"], rel=0.02)
    if name == "bounce":
        np.testing.assert_allclose(result.angles, paper["angles"], atol=1e-3)
    elif name == "bounce-terminal":
        assert result.cost < 1e-8
    elif abs(result.cost - paper["cost"]) < 1e-6:
        np.testing.assert_allclose(result.angles[:4], paper["angles"][:4], atol=2e-3)
    else:
        # Another local minimum, and a lower one (Gauss-Newton finds J = 1.555e-4): the exact
        # Hessian there is positive semi-definite.
        assert result.cost < paper["cost"] - 1e-6
        task = make_task(name)
        eigenvalues = np.linalg.eigvalsh(hessian(task, linearize(task, result.x)))
        assert eigenvalues.min() > -1e-8 * eigenvalues.max()


@pytest.mark.parametrize("method", [m for m in METHODS if m != "steepest"])
def test_second_order_and_quasi_newton_methods_need_fewer_iterations_than_steepest(method):
    steepest = plan(make_task("bounce"), "steepest")
    assert plan(make_task("bounce"), method).iterations < steepest.iterations / 5


@pytest.mark.parametrize("method", METHODS)
def test_result_counts_and_history_are_consistent(method):
    task = make_task("climb")
    seen = []
    result = plan(task, method, callback=lambda it, z, f, g: seen.append((it, f)))
    assert result.method == method
    assert result.history[0][0] == pytest.approx(result.initial_cost)
    assert result.history[-1][0] == pytest.approx(result.cost)
    assert len(result.history) == result.iterations + 1
    assert result.cost == pytest.approx(task.cost(result.x))
    assert result.njev >= 1 and result.nfev >= 1
    assert (result.nhev > 0) == (method in ("gauss-newton", "ilqr", "newton", "trust-exact"))
    assert seen and seen[-1][0] <= result.iterations
    assert set(result.to_dict()) >= {"task", "method", "angles", "cost", "initial_cost",
                                     "grad_norm", "iterations", "seconds", "gradient"}


def test_unknown_method_and_bad_tolerances_are_named():
    with pytest.raises(ValueError, match="unknown method 'newtn'"):
        plan(make_task("bounce"), "newtn")
    with pytest.raises(ValueError, match="tol must be > 0"):
        plan(make_task("bounce"), tol=0.0)
    with pytest.raises(ValueError, match="maxiter"):
        plan(make_task("bounce"), maxiter=-1)


@settings(max_examples=15)
@given(method=st.sampled_from(METHODS),
       offsets=st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6))
def test_methods_from_poor_guesses_never_return_nan_or_increase_the_cost(method, offsets):
    """Large steps from far guesses fall into infeasible regions; they must be rejected."""
    task = make_task("bounce")
    guess = task.initial_guess[:, 0] + np.array(offsets)
    try:
        initial = task.cost(guess)
    except ImpactError:
        assume(False)
    result = plan(task, method, initial_guess=guess, maxiter=40)
    assert np.isfinite(result.x).all() and math.isfinite(result.cost)
    assert result.cost <= initial
    lo, hi = control_bounds(task)
    assert ((result.x.ravel() >= lo) & (result.x.ravel() <= hi)).all()


def test_infeasible_initial_guess_is_named():
    with pytest.raises(ImpactError, match="impact 1"):
        plan(make_task("bounce"), "newton", initial_guess=[2.0] * 6)


# -- energy as a control, and bounds -------------------------------------------------------

#: Steepest descent converges linearly: on the ill-conditioned climbs with the energy as a
#: control it reaches ``maxiter`` first (its bounds are tested by the property test).
FAST_METHODS = [m for m in METHODS if m != "steepest"]


@pytest.mark.parametrize("method", FAST_METHODS)
def test_climb_with_energy_as_control_reaches_zero_cost_within_the_bounds(method):
    task = make_task("climb", energy_as_control=True)
    result = plan(task, method)
    assert result.success, result.message
    assert result.cost < 1e-8 < make_task("climb").cost(plan(make_task("climb"), method).x)
    lo, hi = task.system.params.energy_bounds
    assert ((result.energies >= lo) & (result.energies <= hi)).all()


@pytest.mark.parametrize("method", FAST_METHODS)
def test_active_energy_bounds_are_respected_and_the_result_is_a_kkt_point(method):
    task = make_task("climb", energy_as_control=True, energy=0.13, energy_bounds=(0.12, 0.14))
    result = plan(task, method)
    assert result.success, result.message
    assert ((result.energies >= 0.12) & (result.energies <= 0.14)).all()
    assert np.isclose(result.energies, 0.12).any() or np.isclose(result.energies, 0.14).any()
    lo, hi = control_bounds(task)
    pg = projected_gradient(result.x.ravel(), result.gradient.ravel(), lo, hi)
    assert np.linalg.norm(pg) < 1e-5
    assert result.grad_norm > 1e-4  # the bound holds the gradient away from zero


def test_guess_outside_the_energy_bounds_is_named():
    task = make_task("climb", energy_as_control=True, energy=0.3, energy_bounds=(0.0, 0.2))
    with pytest.raises(ValueError, match=r"impact 1: control 1 .* outside its bounds \[0, 0.2\]"):
        plan(task, "newton")


def test_leg_angle_bounds_alternate_with_the_walls():
    lo, hi = control_bounds(make_task("bounce", n_impacts=3))
    np.testing.assert_allclose(lo, [0, math.pi / 2, 0])
    np.testing.assert_allclose(hi, [math.pi / 2, math.pi, math.pi / 2])
    lo, _ = control_bounds(make_task("bounce", n_impacts=2, x0=[1.0, -0.5, -1.0, 1.0]))
    np.testing.assert_allclose(lo, [math.pi / 2, 0])


# -- parkour-plan ---------------------------------------------------------------------------


def run_cli(capsys, *argv):
    code = plan_main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("method", ["steepest", "gauss-newton", "newton", "bfgs", "l-bfgs-b",
                                    "trust-exact"])
def test_cli_accepts_every_method_of_the_issue(capsys, method):
    code, out, _ = run_cli(capsys, "--task", "bounce", "--method", method, "--json")
    assert code == 0
    data = json.loads(out)
    assert data["method"] == method and data["grad_norm"] < 1e-5


def test_cli_default_method_and_energy_as_control(capsys):
    code, out, _ = run_cli(capsys, "--task", "climb", "--json")
    assert json.loads(out)["method"] == DEFAULT_METHOD
    code, out, _ = run_cli(capsys, "--task", "climb", "--energy-as-control", "--json")
    data = json.loads(out)
    assert code == 0 and len(data["energies"]) == 6 and data["cost"] < 1e-8
    code, out, _ = run_cli(capsys, "--task", "climb", "--energy-as-control", "--method", "bfgs",
                           "--json")
    data = json.loads(out)
    assert code == 0 and data["cost"] < 1e-8 and data["success"]


@pytest.mark.parametrize("x0", [[-1.1163, -0.5109, 0.9377, 0.9634], [-0.9785, -0.4652, 0.9408, 0.9669]])
def test_gauss_newton_switches_to_newton_on_a_large_residual(x0):
    """Perturbed climbs whose optimum keeps J ~ 1e-2: plain Gauss-Newton needs hundreds of
    iterations (linear convergence); the default continues with Newton and needs few."""
    task = make_task("climb", x0=x0)
    hybrid = plan(task, "gauss-newton")
    assert hybrid.success and hybrid.iterations <= 40
    assert hybrid.cost > 1e-3  # a large-residual optimum indeed
    plain = plan(task, "gauss-newton", maxiter=5000, options={"newton_after": 10**9})
    assert plain.success and plain.iterations > 100
    assert hybrid.cost == pytest.approx(plain.cost, rel=1e-4)  # the same minimum
    assert [c for c, _ in hybrid.history] == sorted((c for c, _ in hybrid.history), reverse=True)
    assert len(hybrid.history) == hybrid.iterations + 1
