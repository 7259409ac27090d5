"""The compiled solver (:mod:`planners.compiled_solver`) against the Python it replaces.

The Levenberg-Marquardt and trust-region Newton loops against
:func:`planners.second_order.model_minimize` with :class:`Damping` and :class:`TrustRegion`: the
two make the same operations in the same order, so they must agree on
every iterate to the rounding of a BLAS dot product: the same iterations, endings, evaluation
counts and history, on every shipped task and on the guard-only and integrated twins, from
random starts in random boxes (bounds held and released along the way). The feedback gains
against :func:`planners.riccati.feedback_law` on the Python models (exact Hessian and
Gauss-Newton matrix), at random points with random held controls."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shipped import TASK_IDS

from parkour_gym.errors import ImpactError
from parkour_gym.systems import twins
from parkour_gym.tasks import make_task
from planners import compiled_solver, plan, second_order
from planners.bounds import control_bounds
from planners.compiled import compiled_cost, compiled_feedback
from planners.compiled_loops import compiled_minimize, compiled_newton
from planners.hessian import has_second_derivatives
from planners.least_squares import gauss_newton
from planners.objective import Objective
from planners.riccati import feedback_law
from planners.second_order import Damping, TrustRegion, model_minimize

NAMES = TASK_IDS + tuple(sorted(twins.TWINS))
TASKS = {name: make_task(name) for name in NAMES}


def _start(name, offsets, shrink):
    task = TASKS[name]
    lo, hi = control_bounds(task)
    z = np.clip(task.initial_guess.ravel() + np.resize(np.asarray(offsets), lo.size), lo, hi)
    width = np.resize(np.asarray(shrink), lo.size)  # some boxes narrowed around the start
    lo = np.where(width < 0.3, np.maximum(lo, z - width), lo)
    hi = np.where(width < 0.3, np.minimum(hi, z + 0.5 * width), hi)
    return task, z, lo, hi


def _both(task, z, lo, hi, tol, maxiter, make_rule):
    """The compiled loop's and the Python loop's results, counts and final rule state, for
    the rule ``make_rule()`` (a :class:`Damping`: Gauss-Newton, a :class:`TrustRegion`: Newton)."""
    out = []
    for compiled in (True, False):
        objective = Objective(task)
        try:
            objective.start(z)
        except ImpactError:
            assume(False)
        rule = make_rule()
        exact = isinstance(rule, TrustRegion)
        result = ((compiled_newton if exact else compiled_minimize)(objective, z, lo, hi, tol,
                                                                     maxiter, rule)
                  if compiled else
                  model_minimize(objective, z, lambda v, o=objective, e=exact: o.model(v, exact=e),
                                 rule, lo, hi, tol, maxiter))
        assert result is not None, "the compiled loop is not used"
        state = (rule.radius,) if exact else (rule.mu, rule.nu)
        out.append((result, (objective.nfev, objective.njev, objective.nhev), state))
    return out


def _agree(a, counts_a, b, counts_b, atol=1e-14, cost_atol=1e-300, z_rtol=1e-12, g_rtol=1e-9):
    """Two loops' results agree: counts and endings exactly, iterates to rounding (the
    controls to ``z_rtol`` of the largest, gradients and the history to ``g_rtol`` of their
    own size and to ``atol``, the cost to ``cost_atol``)."""
    za, fa, ga, nit_a, success_a, message_a, history_a = a
    zb, fb, gb, nit_b, success_b, message_b, history_b = b
    assert (nit_a, success_a, message_a, counts_a) == (nit_b, success_b, message_b, counts_b)
    scale = max(1.0, float(np.abs(zb).max()))
    np.testing.assert_allclose(za, zb, rtol=0, atol=z_rtol * scale)
    assert fa == pytest.approx(fb, rel=1e-12, abs=cost_atol)
    np.testing.assert_allclose(ga, gb, rtol=g_rtol, atol=atol)
    np.testing.assert_allclose(np.array(history_a), np.array(history_b), rtol=g_rtol, atol=atol)


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(NAMES),
       offsets=st.lists(st.floats(-0.05, 0.05), min_size=12, max_size=12),
       shrink=st.lists(st.floats(0.0, 1.0), min_size=12, max_size=12),
       maxiter=st.integers(0, 30), log_mu=st.floats(-6, 1), max_step=st.floats(0.01, 0.5),
       log_tol=st.floats(-12, -3))
def test_the_compiled_loop_is_the_python_loop(name, offsets, shrink, maxiter, log_mu, max_step,
                                             log_tol):
    task, z, lo, hi = _start(name, offsets, shrink)
    (a, counts_a, rule_a), (b, counts_b, rule_b) = _both(
        task, z, lo, hi, 10.0**log_tol, maxiter, lambda: Damping(10.0**log_mu, max_step))
    _agree(a, counts_a, b, counts_b)
    assert rule_a == pytest.approx(rule_b, rel=1e-9) if rule_b[0] is not None else rule_a[0] is None


SECOND_ORDER = tuple(name for name in NAMES if has_second_derivatives(TASKS[name].system))


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(NAMES),
       offsets=st.lists(st.floats(-0.3, 0.3), min_size=12, max_size=12))
def test_the_compiled_cost_is_the_tasks_cost_bit_for_bit(name, offsets):
    """The cost every Objective evaluation takes from the compiled solver equals the task's
    (the environments' sum of stage costs) exactly, and is inf exactly where it raises."""
    task = TASKS[name]
    z = task.initial_guess.ravel() + np.resize(np.asarray(offsets), task.initial_guess.size)
    value = compiled_cost(task, z)
    assert value is not None, "the compiled cost is not used"
    try:
        expected = task.cost(z.reshape(task.initial_guess.shape))
    except ImpactError:
        assert value == np.inf
        return
    assert value == expected


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(SECOND_ORDER),
       offsets=st.lists(st.floats(-0.05, 0.05), min_size=12, max_size=12),
       shrink=st.lists(st.floats(0.0, 1.0), min_size=12, max_size=12),
       maxiter=st.integers(0, 30), radius=st.floats(1e-3, 1.0), log_tol=st.floats(-7, -3))
def test_the_compiled_newton_loop_is_the_python_loop(name, offsets, shrink, maxiter, radius,
                                                    log_tol):
    """Trust-region Newton on the exact Hessian: the curvature is summed in another order
    than :func:`planners.hessian.step_curvature`'s, so the gradient norms agree to the rounding
    of the largest one. Tolerances stop above 1e-7: below it Newton's last steps change ``J``
    by about its rounding, so the ratio test's verdict is rounding too (the two loops' steps
    and predicted decreases differ by the curvature's rounding), and one loop may accept a step
    the other rejects.
    A small final cost agrees to the rounding of the first. The terminal case's Hessian is
    singular (4 residuals, 6 angles): along its null directions the rounding grows, to about
    1e-9 in the controls and the trust radius, and the final gradient, taken at those controls,
    follows them: 1.9e-8 of its size at a point Hypothesis found (bounce-terminal, 25
    iterations), so gradients agree to 1e-7 here. Near convergence a gradient of about 1e-6
    takes an absolute rounding of the controls' (1e-9) times the curvature: 2e-12 at another
    bounce-terminal point of a clean-clone CI run, 2.3e-6 of its own size; so the absolute
    tolerance is the controls' rounding, 1e-9, of the largest gradient norm seen."""
    task, z, lo, hi = _start(name, offsets, shrink)
    (a, counts_a, rule_a), (b, counts_b, rule_b) = _both(
        task, z, lo, hi, 10.0**log_tol, maxiter, lambda: TrustRegion(radius, 10.0))
    _agree(a, counts_a, b, counts_b, atol=1e-9 * max(h[1] for h in b[6]),
           cost_atol=1e-12 * b[6][0][0], z_rtol=1e-8, g_rtol=1e-7)
    assert rule_a == pytest.approx(rule_b, rel=1e-6)


@pytest.mark.parametrize("name", ["climb", "hop"])
def test_gauss_newton_hands_over_from_the_compiled_loop_as_from_the_python_one(name):
    """A solve past ``newton_after`` continues (Newton, or more Levenberg-Marquardt) from the
    compiled loop's point and damping exactly as from the Python loop's (a callback forces the
    Python loop)."""
    task = TASKS[name]
    lo, hi = control_bounds(task)
    z0 = task.initial_guess.ravel().copy()
    settings_ = dict(newton_after=2, relative_mu=1e-3, max_step=0.075, initial_trust_radius=0.25,
                     max_trust_radius=10.0)
    results = []
    for callback in (None, lambda *args: None):
        objective = Objective(task)
        objective.start(z0)
        out = gauss_newton(objective, z0, lo, hi, 1e-9, 40, callback, **settings_)
        results.append((out, (objective.nfev, objective.njev, objective.nhev)))
    (a, counts_a), (b, counts_b) = results
    assert a[3] == b[3] and a[4] == b[4] and counts_a == counts_b
    assert a[3] > 2  # it handed over
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-12)
    # Newton's curvature is summed in another order (the compiled loops' docstring): near the
    # optimum the gradient norms agree to the rounding of the largest one, not their own
    np.testing.assert_allclose(np.array(a[6]), np.array(b[6]), rtol=1e-9,
                               atol=1e-12 * max(h[1] for h in b[6]))


def test_the_compiled_loops_constants_are_the_python_loops():
    assert compiled_solver.ACCEPT_RATIO == second_order.ACCEPT_RATIO
    assert (compiled_solver.POOR_RATIO, compiled_solver.GOOD_RATIO) == (second_order.POOR_RATIO,
                                                                        second_order.GOOD_RATIO)
    assert compiled_solver.SECULAR_ITERATIONS == second_order.SECULAR_ITERATIONS
    rule = Damping(1e-3, 0.1)
    rule.mu = compiled_solver.COLLAPSED_MU
    assert not rule.collapsed
    rule.mu = np.nextafter(compiled_solver.COLLAPSED_MU, np.inf)
    assert rule.collapsed
    trust = TrustRegion(compiled_solver.COLLAPSED_RADIUS, 1.0)
    assert not trust.collapsed
    trust.radius = np.nextafter(compiled_solver.COLLAPSED_RADIUS, 0.0)
    assert trust.collapsed


PLANS = {}


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(NAMES), at_plan=st.booleans(),
       offsets=st.lists(st.floats(-0.02, 0.02), min_size=12, max_size=12),
       mask=st.lists(st.booleans(), min_size=12, max_size=12))
def test_the_compiled_feedback_gains_are_the_python_models(name, at_plan, offsets, mask):
    task = TASKS[name]
    if name not in PLANS:
        PLANS[name] = plan(task, feedback=False).x.ravel()
    lo, hi = control_bounds(task)
    z = PLANS[name] if at_plan else np.clip(PLANS[name] + np.resize(np.asarray(offsets), lo.size),
                                            lo, hi)
    try:
        Objective(task).start(z)
    except ImpactError:
        assume(False)
    free = np.resize(np.asarray(mask), z.size) | at_plan
    for exact in (True, False) if has_second_derivatives(task.system) else (False,):
        done, gains = compiled_feedback(task, z, free, exact)
        assert done, "the compiled feedback is not used"
        objective = Objective(task)
        python = feedback_law(objective.model(z, exact=exact), free)
        if exact and python is None:
            python = feedback_law(objective.model(z, exact=False), free)
        assert (gains is None) == (python is None)
        if python is not None:
            scale = max(1.0, float(np.abs(python).max()))
            np.testing.assert_allclose(gains, python, rtol=0, atol=1e-9 * scale)


def test_a_plan_compiles_the_solver_only_once_it_costs_less_than_python(monkeypatch):
    """A plan whose compiled solver is not compiled yet runs the Python loop, its CPU seconds
    counted; once the process has spent ``COMPILE_AFTER_SECONDS`` so the next plan runs the
    compiled solver, with the same iterates, and a later process finds it in numba's cache."""
    import os

    from planners import compiled

    task = TASKS["bounce"]
    module, name = compiled._arguments(task)[:2]
    monkeypatch.setattr(compiled, "_PYTHON_SECONDS", {})
    monkeypatch.setattr(compiled, "solver_compiled", lambda module: False)
    python = plan(task)
    spent = compiled._PYTHON_SECONDS[name]
    assert spent > 0.0
    monkeypatch.setattr(compiled, "COMPILE_AFTER_SECONDS", spent)
    fast = plan(task)
    assert compiled._PYTHON_SECONDS[name] == spent  # not counted: the compiled solver ran
    assert (fast.iterations, fast.nfev, fast.njev, fast.nhev) == (
        python.iterations, python.nfev, python.njev, python.nhev)
    np.testing.assert_allclose(fast.x, python.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.gains, python.gains, rtol=1e-8, atol=1e-10)
    monkeypatch.undo()
    assert compiled.solver_compiled(module)
    assert os.path.exists(module.levenberg_marquardt._cache._cache_file._index_path)
