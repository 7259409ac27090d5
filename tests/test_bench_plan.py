"""parkour-bench-plan: its torch baseline is the same cost, and it prints every table and aim.

Timings are printed, never asserted.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import make_task
from planners.bench import plan as bench_plan
from planners.derivatives import adjoint_gradient, linearize
from planners.paper import PAPER_TASKS

torch = pytest.importorskip("torch")


@settings(max_examples=25)
@given(name=st.sampled_from(PAPER_TASKS), n_impacts=st.sampled_from([1, 4, 7]),
       as_control=st.booleans(), time_weight=st.sampled_from([0.0, 0.4]),
       offset=st.lists(st.floats(-0.1, 0.1), min_size=7, max_size=7))
def test_torch_rollout_is_the_same_cost_and_gradient(name, n_impacts, as_control, time_weight,
                                                     offset):
    task = make_task(name, n_impacts=n_impacts, energy_as_control=as_control,
                     time_weight=time_weight)
    controls = task.initial_guess.copy()
    controls[:, 0] += np.array(offset[:n_impacts])
    try:
        cost = task.cost(controls)
    except ImpactError:
        assume(False)
    z = torch.tensor(controls.ravel(), dtype=torch.float64)
    assert float(bench_plan.torch_cost(task)(z)) == pytest.approx(cost, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(bench_plan.torch_gradient(task)(controls.ravel()),
                               adjoint_gradient(linearize(task, controls)).ravel(),
                               rtol=1e-9, atol=1e-12)


@settings(max_examples=10)
@given(name=st.sampled_from(PAPER_TASKS), n_impacts=st.sampled_from([1, 4, 7]),
       as_control=st.booleans(), offset=st.lists(st.floats(-0.1, 0.1), min_size=7, max_size=7))
def test_jax_peer_is_the_same_gradient(name, n_impacts, as_control, offset):
    pytest.importorskip("jax")
    task = make_task(name, n_impacts=n_impacts, energy_as_control=as_control, time_weight=0.4)
    controls = task.initial_guess.copy()
    controls[:, 0] += np.array(offset[:n_impacts])
    try:
        task.cost(controls)
    except ImpactError:
        assume(False)
    np.testing.assert_allclose(bench_plan.jax_gradient(task)(controls.ravel()),
                               adjoint_gradient(linearize(task, controls)).ravel(),
                               rtol=1e-9, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(name=st.sampled_from(PAPER_TASKS), n_impacts=st.sampled_from([1, 4, 7, 60]),
       as_control=st.booleans(), time_weight=st.sampled_from([0.0, 0.4]),
       offset=st.lists(st.floats(-0.1, 0.1), min_size=60, max_size=60))
def test_hand_written_jax_is_the_objectives_cost_and_gradient(name, n_impacts, as_control,
                                                             time_weight, offset):
    pytest.importorskip("jax")
    import jax
    import jax.numpy as jnp

    from planners.bench.jax_peer import hand_written_gradient, parkourbot_cost
    from planners.objective import Objective

    task = make_task(name, n_impacts=n_impacts, energy_as_control=as_control,
                     time_weight=time_weight)
    controls = task.initial_guess.copy()
    controls[:, 0] += np.array(offset[:n_impacts])
    try:
        cost = task.cost(controls)
    except ImpactError:
        assume(False)
    cost_of = jax.jit(parkourbot_cost(task))  # turns jax_enable_x64 on: the input after it
    z = jnp.asarray(controls.ravel())
    assert float(cost_of(z)) == pytest.approx(cost, rel=1e-10, abs=1e-14)
    expected = Objective(task).gradient(controls.ravel())
    got = np.asarray(hand_written_gradient(task)(z))
    assert np.abs(got - expected).max() <= 1e-10 * max(1.0, np.abs(expected).max())


def test_hand_written_jax_is_the_parkourbots_only():
    pytest.importorskip("jax")
    from planners.bench.jax_peer import parkourbot_cost

    with pytest.raises(NotImplementedError, match="'juggler' has none"):
        parkourbot_cost(make_task("juggle"))


def test_benchmark_prints_every_case_method_size_and_aim(monkeypatch, capsys):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")  # no re-execution inside the test
    monkeypatch.setattr(bench_plan, "TIME_BUDGET_S", 0.01)
    assert bench_plan.main(["--repeats", "1", "--sizes", "3,6", "--methods", "gauss-newton,newton",
                            "--long", "12", "--peer-sizes", "12"]) == 0
    out = capsys.readouterr().out
    for name in PAPER_TASKS:
        assert f"| {name} | paper: steepest (Mathematica) |" in out
        for method in ("gauss-newton", "newton"):
            assert f"| {name} | {method} |" in out
    for n in (3, 6):
        for form in bench_plan.GRADIENT_FORMS:
            assert f"| {n} | {form} |" in out
    for method in bench_plan.LONG_METHODS:
        assert f"| 12 | {method} |" in out
    has_jax = importlib.util.find_spec("jax") is not None  # the bench extra
    # methods, Gauss-Newton per case, JAX at N = 6 (with jax), torch, FD, growth
    assert out.count("MET") >= (9 if has_jax else 8)
    assert "the adjoint at N = 6 within 150x its N = 3 time" in out
    assert ("Objective.gradient takes <= 0.5x the hand-written JAX jit(grad)'s time (on device, "
            "timed in turns, best of each) at N = 6, 60, 600: N = 6: " if has_jax
            else "N = 6 not measured (jax is not installed") in out
    assert "N = 60 not measured (not in --sizes)" in out
    assert "First compiled gradient in a fresh process (cached:" in out
    if importlib.util.find_spec("casadi") is not None:  # the bench extra's peer, side by side
        for name in PAPER_TASKS:
            assert f"| {name} | 6 |" in out
        assert "| climb N = 12 | 12 |" in out
    else:
        assert "CasADi not installed (pip install -e .[bench])" in out
    if importlib.util.find_spec("crocoddyl") is not None:  # the bench extra's second peer
        for planner in ("Gauss-Newton", "Crocoddyl FDDP", "Crocoddyl BoxFDDP"):
            assert f"| 12 | {planner} |" in out
        assert ("NOT MET GN cost <= Crocoddyl FDDP's and BoxFDDP's (1e-09 rel) in <= 0.5x their "
                "time at N = 100, 1000, 10000: N = 100 not measured (not run)") in out
    else:
        assert "Crocoddyl not installed (pip install -e .[bench])" in out


def test_benchmark_rejects_unknown_methods_and_sizes(capsys):
    with pytest.raises(SystemExit):
        bench_plan.main(["--methods", "newtn"])
    assert "unknown method 'newtn'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench_plan.main(["--sizes", "six"])
    assert "--sizes and --long must be comma-separated integers" in capsys.readouterr().err
