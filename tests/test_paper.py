"""The three cases of Section VI reproduced, and the steepest-descent method behind them.

The expected figures are copied from the paper's text (Section VI-A, B, C) here, so that this
test does not depend on what the code says the paper reports.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from parkour_gym.errors import BelowFloor
from parkour_gym.tasks import make_task
from planners import REGISTRY, plan, steepest
from planners.bounds import control_bounds
from planners.objective import Objective
from planners.result import PlanResult

R, L = math.pi / 4, 3 * math.pi / 4

#: Section VI, from the text: initial cost, final-cost check, optimal angles.
PAPER = {
    # VI-A: "initial cost 0.0026", "xi* = [0.677, 2.484, 0.571, 2.484, 0.676, 2.356]",
    # "final cost ... 1.52e-9".
    "bounce-terminal": (0.0026, 5e-5, [0.677, 2.484, 0.571, 2.484, 0.676, 2.356]),
    # VI-B: "initial cost was 0.286", angles [0.785, 2.356, ...] (pi/4, 3pi/4), cost 8.6e-12.
    "bounce": (0.286, 5e-4, [R, L, R, L, R, L]),
    # VI-C: "initial cost of 0.0404", "[0.697, 2.572, 0.554, 2.588, 0.556, 2.509]", 0.000157.
    "climb": (0.0404, 5e-5, [0.697, 2.572, 0.554, 2.588, 0.556, 2.509]),
}


@pytest.fixture(scope="module")
def solved():
    return {name: plan(make_task(name), "steepest") for name in PAPER}


@pytest.mark.parametrize("name", list(PAPER))
def test_initial_cost_as_in_the_paper(name):
    initial, tol, _ = PAPER[name]
    task = make_task(name)
    # The paper's guess [pi/5, 4pi/5, ...].
    np.testing.assert_allclose(task.initial_guess[:, 0], [math.pi / 5, 4 * math.pi / 5] * 3)
    assert abs(task.cost(task.initial_guess) - initial) < tol


@pytest.mark.parametrize("name", list(PAPER))
def test_optimal_angles_as_in_the_paper(solved, name):
    _, _, angles = PAPER[name]
    res = solved[name]
    assert res.success, res.message
    assert res.grad_norm < 1e-5
    np.testing.assert_allclose(res.angles, angles, rtol=0, atol=0.005)


def test_final_costs_as_in_the_paper(solved):
    assert solved["bounce-terminal"].cost < 1e-8  # paper: 1.52e-9
    assert solved["bounce"].cost < 1e-10  # paper: 8.6e-12
    assert solved["climb"].cost == pytest.approx(0.000157, rel=0.02)  # paper: 0.000157
    for name, res in solved.items():
        assert res.initial_cost == pytest.approx(PAPER[name][0], abs=PAPER[name][1])
        assert res.cost < res.initial_cost


def test_paper_form_gradient_gives_the_same_optimum(solved):
    res = plan(make_task("climb"), "steepest", gradient="paper")
    np.testing.assert_allclose(res.angles, solved["climb"].angles, atol=1e-6)
    assert res.grad_norm < 1e-5


# -- the result object ----------------------------------------------------------------------


def test_result_object_reports_everything(solved):
    task = make_task("climb")
    res = solved["climb"]
    assert isinstance(res, PlanResult)
    assert res.task == "climb" and res.method == "steepest"
    assert res.x.shape == (6, 1) and res.angles.shape == (6,) and res.energies is None
    assert res.cost == pytest.approx(task.cost(res.x), rel=1e-12)
    assert res.initial_cost == pytest.approx(task.cost(task.initial_guess), rel=1e-12)
    fresh = Objective(task).gradient(res.x.ravel())
    np.testing.assert_allclose(res.gradient.ravel(), fresh, rtol=1e-9, atol=1e-15)
    assert res.grad_norm == pytest.approx(np.linalg.norm(fresh), rel=1e-9)
    assert res.iterations >= 1 and len(res.history) == res.iterations + 1
    assert res.njev == res.iterations + 1
    assert res.nfev >= res.iterations + 1
    assert res.nhev == 0
    assert res.seconds > 0
    assert "gradient norm below" in res.message
    # The history starts at the initial guess and decreases monotonically.
    costs = [c for c, _ in res.history]
    assert costs[0] == pytest.approx(res.initial_cost)
    assert all(b <= a for a, b in zip(costs, costs[1:], strict=False))
    assert res.history[-1][1] == pytest.approx(res.grad_norm)
    out = res.to_dict()
    for key in ("task", "method", "angles", "cost", "initial_cost", "grad_norm", "iterations",
                "nfev", "njev", "seconds", "message", "gradient"):
        assert key in out
    assert out["angles"] == res.angles.tolist()


def test_maxiter_stops_without_success():
    res = plan(make_task("bounce"), "steepest", maxiter=3)
    assert res.iterations == 3 and not res.success
    assert "maximum iterations" in res.message
    assert res.cost < res.initial_cost


def test_energy_as_control_result_reports_energies():
    task = make_task("climb", n_impacts=3, energy_as_control=True)
    res = plan(task, "gauss-newton", maxiter=50)
    assert res.energies is not None and res.energies.shape == (3,)
    assert "energies" in res.to_dict()
    assert res.cost <= res.initial_cost


def test_unknown_method_and_infeasible_guess():
    task = make_task("bounce")
    with pytest.raises(ValueError, match="newton-raphson"):
        plan(task, method="newton-raphson")
    with pytest.raises(Exception, match="impact 1"):
        plan(task, "steepest", initial_guess=[L, L, L, L, L, L])


# -- Armijo line search into infeasible regions -----------------------------------------------


class RecordingObjective(Objective):
    def __init__(self, task):
        super().__init__(task)
        self.values = []

    def value(self, z):
        v = super().value(z)
        self.values.append(v)
        return v


def test_infeasible_trial_step_fails_armijo_and_does_not_crash():
    task = make_task("bounce")
    obj = RecordingObjective(task)
    z = task.initial_guess.ravel()
    f, g = obj.value(z), obj.gradient(z)
    lo, hi = np.full(6, -np.inf), np.full(6, np.inf)  # unbounded: the paper's straight step
    c1 = REGISTRY["steepest"].options["c1"].default
    t, z_new, f_new = steepest.armijo_step(obj, z, f, g, 1e4, lo, hi, c1=c1, shrink=0.5,
                                           min_step=1e-16)
    assert math.inf in obj.values  # the huge first trial left the feasible set
    assert 0 < t < 1e4
    assert math.isfinite(f_new) and f_new <= f - c1 * t * (g @ g)
    np.testing.assert_allclose(z_new, z - t * g)


def test_armijo_steps_follow_the_projected_path_and_stay_in_the_box():
    task = make_task("bounce")
    obj = Objective(task)
    lo, hi = control_bounds(task)
    z = task.initial_guess.ravel()
    f, g = obj.value(z), obj.gradient(z)
    t, z_new, f_new = steepest.armijo_step(obj, z, f, g, 10.0, lo, hi, c1=1e-4, shrink=0.5,
                                           min_step=1e-16)
    assert t > 0 and ((z_new >= lo) & (z_new <= hi)).all()
    np.testing.assert_array_equal(z_new, np.clip(z - t * g, lo, hi))
    assert f_new <= f + 1e-4 * g @ (z_new - z) and f_new < f


def test_huge_first_step_near_infeasibility_still_converges(monkeypatch):
    task = make_task("bounce", n_impacts=4)
    # Close to infeasible: 0.02 rad more on the first leg and impact 4 is below the floor.
    guess = np.array([R + 0.2, L, R, L])
    task.cost(guess)  # feasible
    with pytest.raises(BelowFloor):
        task.cost(guess + [0.02, 0, 0, 0])
    obj_values = []
    original = Objective.value

    def value(self, z):
        obj_values.append(original(self, z))
        return obj_values[-1]

    monkeypatch.setattr(Objective, "value", value)
    res = plan(task, "steepest", initial_guess=guess, maxiter=2000, options={"first_step": 1e6})
    assert math.inf in obj_values
    assert res.success, res.message
    np.testing.assert_allclose(res.angles, [R, L, R, L], atol=1e-3)


def test_line_search_gives_up_without_crashing():
    class Cliff(Objective):
        """Feasible only at the start point: every trial step is infeasible."""

        def value(self, z):
            self.nfev += 1
            return 1.0 if np.array_equal(z, start) else math.inf

        def gradient(self, z):
            self.njev += 1
            return np.ones_like(z)

    task = make_task("bounce", n_impacts=2)
    start = task.initial_guess.ravel()
    lo, hi = control_bounds(task)
    options = REGISTRY["steepest"].resolve(None)
    z, f, g, nit, success, message, history = steepest.steepest_descent(
        Cliff(task), start, lo, hi, tol=1e-5, maxiter=10, **options
    )
    assert not success and nit == 0 and "line search" in message
    np.testing.assert_array_equal(z, start)
    assert f == 1.0 and len(history) == 1


def test_paper_without_matplotlib_says_so_before_any_work(tmp_path):
    """``--out`` needs matplotlib for the figures: one line naming the extra, exit 2, nothing
    solved or written (matplotlib made unimportable in a subprocess)."""
    import subprocess
    import sys

    code = (
        "import builtins, sys\n"
        "real = builtins.__import__\n"
        "def fake(name, *args, **kwargs):\n"
        "    if name.split('.')[0] == 'matplotlib':\n"
        "        raise ImportError(\"No module named 'matplotlib'\")\n"
        "    return real(name, *args, **kwargs)\n"
        "builtins.__import__ = fake\n"
        "from planners.paper import main\n"
        f"sys.exit(main(['--out', {str(tmp_path / 'paper')!r}]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and 'parkour-gym[plot]' in proc.stderr
    assert not (tmp_path / "paper").exists()
