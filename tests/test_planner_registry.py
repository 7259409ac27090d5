"""The method registry (issue 11): options declared per method, passed as ``plan(...,
options=...)``, validated before any work; ``PlanResult``'s scipy names."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import planners
from parkour_gym.tasks import make_task
from planners import METHODS, REGISTRY, Method, plan

DOCS = Path(__file__).resolve().parents[1] / "docs" / "planners.md"


def test_every_method_is_registered_with_its_solver_and_options():
    assert tuple(REGISTRY) == METHODS
    for name, method in REGISTRY.items():
        assert isinstance(method, Method) and method.name == name and callable(method.solve)
        resolved = method.resolve(None)
        assert resolved == {key: opt.default for key, opt in method.options.items()}
        for key, opt in method.options.items():
            assert opt.problem(key, opt.default) is None, (name, key)


def test_docs_list_every_option_with_its_default():
    text = DOCS.read_text()
    for name, method in REGISTRY.items():
        for key, opt in method.options.items():
            rows = [line for line in text.splitlines()
                    if re.match(rf"\|[^|]*`{re.escape(name)}`[^|]*\| `{key}` \|", line)]
            assert rows, f"docs/planners.md has no row for {name} option {key}"
            assert f"| `{opt.default!r}` |" in rows[0] or f"| `{opt.default}` |" in rows[0], rows[0]


def test_an_unknown_option_names_the_valid_keys_before_any_work(monkeypatch):
    monkeypatch.setattr(planners, "Objective", None)  # any work would fail with a TypeError
    with pytest.raises(ValueError, match=r"^unknown option 'radius' for method 'newton'; its "
                       r"options are initial_trust_radius, max_trust_radius$"):
        plan(make_task("bounce"), "newton", options={"radius": 1.0})
    with pytest.raises(ValueError, match="option newton_after must be an integer, got 2.5"):
        plan(make_task("bounce"), options={"newton_after": 2.5})
    with pytest.raises(ValueError, match=r"option c1 must be in \(0, 1\), got 1.5"):
        plan(make_task("bounce"), "steepest", options={"c1": 1.5})
    with pytest.raises(ValueError, match="must be a finite number, got nan"):
        plan(make_task("bounce"), "bfgs", options={"c2": float("nan")})
    with pytest.raises(ValueError, match="must be a finite number, got True"):
        plan(make_task("bounce"), "l-bfgs-b", options={"barrier_factor": True})
    with pytest.raises(ValueError, match="initial_trust_radius 5 exceeds max_trust_radius 1"):
        plan(make_task("bounce"), "trust-exact",
             options={"initial_trust_radius": 5.0, "max_trust_radius": 1.0})
    with pytest.raises(ValueError, match="tol must be > 0 and finite"):
        plan(make_task("bounce"), tol=float("inf"))
    with pytest.raises(ValueError, match="gradient must be one of"):
        plan(make_task("bounce"), gradient="forward")


def test_options_reach_the_solver():
    task = make_task("bounce")
    seen = [task.initial_guess.ravel().copy()]
    capped = plan(task, "gauss-newton", options={"max_step": 0.01, "newton_after": 1000},
                  callback=lambda it, z, f, g: seen.append(z.copy()))
    steps = np.abs(np.diff(np.array(seen), axis=0)).max(axis=1)  # no control moves more
    assert capped.success and steps.max() <= 0.01 + 1e-12 and steps.max() > 0.009
    # Armijo: a first trial step of 1e-3 that may not grow descends more slowly.
    slow = plan(task, "steepest", maxiter=50, options={"first_step": 1e-3, "grow": 1.0})
    assert slow.cost > 10 * plan(task, "steepest", maxiter=50).cost
    # scipy's options: L-BFGS-B with one correction pair is a different (slower) method.
    one = plan(task, "l-bfgs-b", options={"maxcor": 1})
    assert one.success and one.nit != plan(task, "l-bfgs-b").nit


def test_plan_result_answers_to_scipys_names():
    result = plan(make_task("climb"), "bfgs")
    assert result.fun == result.cost and result.nit == result.iterations
    assert result.jac is result.gradient and result.jac.shape == result.x.shape == (6, 1)
    assert result.nfev >= result.nit and result.njev >= 1 and isinstance(result.success, bool)
    data = result.to_dict()  # the JSON contract keeps its keys
    assert {"cost", "gradient", "iterations", "grad_norm", "controls", "angles"} <= set(data)
