"""``parkour-plan`` and ``parkour-paper`` run as a user runs them: subprocesses."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import planners
from parkour_gym.tasks import make_task
from planners.cli import main as plan_main

R, L = math.pi / 4, 3 * math.pi / 4
BIN = Path(sys.executable).parent
PLAN_KEYS = {"task", "method", "angles", "cost", "initial_cost", "grad_norm", "iterations",
             "seconds", "gradient"}


def run(*args, module="planners.cli", timeout=120):
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True,
                          timeout=timeout)


def run_json(*args):
    proc = run(*args, "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.parametrize(
    ("task", "angles", "cost_below"),
    [
        ("bounce-terminal", [0.677, 2.484, 0.571, 2.484, 0.676, 2.356], 1e-8),
        ("bounce", [R, L, R, L, R, L], 1e-10),
        ("climb", [0.697, 2.572, 0.554, 2.588, 0.556, 2.509], 1.6e-4),
    ],
)
def test_plan_json_each_task(task, angles, cost_below):
    out = run_json("--task", task, "--method", "steepest")
    assert PLAN_KEYS <= set(out)
    assert out["task"] == task and out["method"] == "steepest"
    np.testing.assert_allclose(out["angles"], angles, atol=0.005)
    assert out["cost"] < cost_below and out["cost"] < out["initial_cost"]
    assert out["grad_norm"] < 1e-5
    assert out["grad_norm"] == pytest.approx(np.linalg.norm(out["gradient"]), rel=1e-9)
    assert out["iterations"] > 0 and out["seconds"] >= 0


def test_plan_n_impacts_and_initial_angles():
    out = run_json("--task", "bounce", "--method", "steepest", "--n-impacts", "3")
    np.testing.assert_allclose(out["angles"], [R, L, R], atol=1e-3)
    out = run_json("--task", "bounce", "--method", "steepest", "--angles", "0.7,2.4,0.8,2.3")
    assert len(out["angles"]) == 4
    assert out["initial_cost"] == pytest.approx(make_task("bounce", n_impacts=4).cost(
        [0.7, 2.4, 0.8, 2.3]), rel=1e-12)


def test_evaluate_prints_cost_and_gradient_without_optimizing():
    angles = [0.7, 2.4, 0.8, 2.3]
    out = run_json("--task", "climb", "--angles", ",".join(map(str, angles)), "--evaluate")
    assert PLAN_KEYS <= set(out)
    assert out["iterations"] == 0 and out["angles"] == angles
    task = make_task("climb", n_impacts=4)
    assert out["cost"] == pytest.approx(task.cost(angles), rel=1e-12)
    assert out["initial_cost"] == out["cost"]
    # The gradient against central differences of the cost.
    h, z = 1e-6, np.array(angles)
    fd = [(task.cost(z + h * e) - task.cost(z - h * e)) / (2 * h) for e in np.eye(4)]
    np.testing.assert_allclose(out["gradient"], fd, rtol=1e-5, atol=1e-8)
    assert out["grad_norm"] == pytest.approx(np.linalg.norm(out["gradient"]))


@pytest.mark.parametrize("task", ["climb", "juggle-walk", "hop"])
def test_check_prints_the_derivative_checks_at_the_result(task, capsys):
    """``--check``: the gradient's absolute and the parameter Jacobian's relative error against
    central differences at the planned controls, within the issue's 1e-7 for the latter."""
    assert plan_main(["--task", task, "--check", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["gradient_check"] < 1e-6 and out["parameter_jacobian_check"] < 1e-7, out


def test_the_parameter_check_sees_a_wrong_jacobian(monkeypatch):
    """The check can fail: a parameter Jacobian off by 1e-6 of one entry's scale is reported."""
    from planners.checks import check_parameter_jacobian

    task = make_task("climb")
    system = task.system
    right = type(system).parameter_jacobian

    def wrong(self, x, inputs, names):
        d_duration, d_x_plus = right(self, x, inputs, names)
        d_x_plus = d_x_plus.copy()
        d_x_plus[0, 0] += 1e-6 * np.abs(d_x_plus).max()
        return d_duration, d_x_plus

    assert check_parameter_jacobian(task) < 1e-10
    monkeypatch.setattr(type(system), "parameter_jacobian", wrong)
    assert check_parameter_jacobian(task) > 5e-7


@pytest.mark.parametrize("form", ["space", "equals"])
def test_a_list_may_start_with_a_negative_number(form):
    """``--controls -0.1,0.5`` (a tilt is negative as often as not), with or without ``=``, and
    exponents: argparse alone takes ``-0.1,0.5`` for an unknown option."""
    def option(name, value):
        return [f"{name}={value}"] if form == "equals" else [name, value]

    out = run_json("--task", "juggle", *option("--controls", "-0.1,0.5,-1e-2,5e-1"),
                   *option("--x0", "-0.05,1,-.1,0"), "--evaluate")
    assert out["controls"] == [-0.1, 0.5, -0.01, 0.5]
    task = make_task("juggle", n_impacts=2, x0=[-0.05, 1.0, -0.1, 0.0])
    assert out["cost"] == pytest.approx(task.cost([[-0.1, 0.5], [-0.01, 0.5]]), rel=1e-12)
    out = run_json("--task", "juggle", *option("--angles", "-0.1,-2e-2"), "--evaluate")
    assert out["controls"] == [-0.1, 0.0, -0.02, 0.0]


@pytest.mark.parametrize("n", [2, 3, 5])
def test_juggle_walk_takes_controls_for_every_n(n):
    controls = [v for k in range(n) for v in ((-1) ** k * 0.05, 0.5)]  # tilts back and forth
    out = run_json("--task", "juggle-walk", f"--controls={','.join(map(str, controls))}", "--evaluate")
    assert out["controls"] == controls
    assert out["cost"] == pytest.approx(make_task("juggle-walk", n_impacts=n).cost(
        np.reshape(controls, (n, 2))), rel=1e-12)
    out = run_json("--task", "juggle-walk", "--n-impacts", str(n), "--controls",
                   ",".join(map(str, controls)), "--evaluate")
    assert out["controls"] == controls


def test_every_command_takes_a_negative_number_as_a_value():
    """No option of any command looks like a negative number, so argparse gives every value
    that starts with one (``-1``, ``-.5``, ``-1e-3``, ``-0.1,0.5``) to its option."""
    from agents.data import datasets
    from agents.evaluation import compare, evaluate
    from agents.training import train_cli, tune
    from parkour_gym.cli import NEGATIVE_NUMBER, ArgumentParser
    from planners.bench import plan as bench_plan
    from planners.cli import build_parser

    for parser in (build_parser(), bench_plan.build_parser(), train_cli.build_parser(),
                   compare.build_parser(), evaluate.build_parser(), datasets.build_parser(),
                   tune.build_parser()):
        assert parser._negative_number_matcher is NEGATIVE_NUMBER
        assert not parser._has_negative_number_optionals
    parser = ArgumentParser(prog="demo")
    parser.add_argument("--values", type=float, nargs="+")
    parser.add_argument("--list")
    args = parser.parse_args(["--values", "-1e-3", "-.5", "2", "--list", "-1,-2e3"])
    assert args.values == [-1e-3, -0.5, 2.0] and args.list == "-1,-2e3"
    with pytest.raises(SystemExit):
        parser.parse_args(["--values", "1", "-x"])  # an unknown option is still one


def test_console_script_human_output():
    proc = subprocess.run([str(BIN / "parkour-plan"), "--task", "bounce", "--n-impacts", "2",
                           "--angles", "0.785398,2.356194", "--evaluate"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = dict(line.split(None, 1) for line in proc.stdout.splitlines())
    assert lines["task"] == "bounce" and float(lines["cost"]) < 1e-10
    assert "gradient" in lines


@pytest.mark.parametrize("evaluate", [True, False])
def test_infeasible_angles_exit_nonzero_naming_the_impact(evaluate):
    args = ["--task", "bounce", "--angles", f"{R},{R},{R}"] + (["--evaluate"] if evaluate else [])
    proc = run(*args)
    assert proc.returncode != 0
    assert "impact 2" in proc.stderr and "leg_points_away" in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--task", "bounce", "--n-impacts", "0"], "--n-impacts"),
        (["--task", "bounce", "--n-impacts", "-2"], "--n-impacts"),
        (["--task", "bounce", "--n-impacts", "3", "--angles", "0.7,2.4"], "--angles"),
        (["--task", "bounce", "--angles", "0.7,nan"], "not finite"),
        (["--task", "bounce", "--angles", "1,,2"], "value 2 of '1,,2' is empty"),
        (["--task", "bounce", "--angles", "0.7,2.4,"], "is empty"),
        (["--task", "bounce", "--controls", "0.7,x"], "not a number"),
        (["--task", "bounce", "--x0=-1,-0.5,inf,1"], "not finite"),
        (["--task", "bounce", "--drag", "inf"], "--drag"),
        (["--task", "bounce", "--tol", "0"], "--tol"),
        (["--task", "bounce", "--tol", "-1e-5"], "--tol"),
        (["--task", "bounce", "--tol", "nan"], "--tol"),
        (["--task", "bounce", "--maxiter", "-1"], "--maxiter"),
        (["--task", "bounce", "--maxiter", "2.5"], "--maxiter"),
        (["--task", "jump"], "jump"),
        (["--task", "bounce", "--method", "newtn"], "newtn"),
        (["--task", "bounce", "--options", "trust=1"], "unknown option 'trust' for method "
         "'gauss-newton'; its options are newton_after, relative_mu, max_step"),
        (["--task", "bounce", "--options", "max_step"], "expected key=value"),
        (["--task", "bounce", "--options", "max_step=-0.1"], "max_step must be in"),
        (["--task", "bounce", "--options", "newton_after=1.5"], "must be an integer"),
        (["--task", "bounce", "--method", "bfgs", "--options", "c1=0.9", "c2=0.5"], "c1 < c2"),
        (["--task", "bounce", "--out", "/proc/x"], "not writable"),
        (["--task", "bounce", "--force"], "--force needs --out"),
        (["--task", "bounce", "--method", "bfgs", "--n-impacts", "100000"],
         "GiB of memory available"),
    ],
)
def test_malformed_input_exits_2_with_one_line_before_any_work(args, word, tmp_path, monkeypatch,
                                                              capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(planners, "Objective", None)  # any work would fail with a TypeError
    try:
        code = plan_main(args)
    except SystemExit as stop:  # argparse's errors
        code = stop.code
    out = capsys.readouterr()
    assert code == 2, out.err
    assert out.out == "" and out.err.count("\n") == 1
    assert out.err.startswith("parkour-plan: error: ") and word in out.err
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("args", [["--angles", "1,,2"], ["--tol", "nan"], ["--out", "/proc/x"],
                                  ["--options", "trust=1"],
                                  ["--method", "bfgs", "--n-impacts", "100000"]])
def test_malformed_input_as_a_user_runs_it(args, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "planners.cli", "--task", "bounce", *args],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == "" and proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("parkour-plan: error: ") and "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_out_that_is_a_file_or_exists_is_refused_and_left_alone(tmp_path):
    target = tmp_path / "result"
    target.write_text("mine")
    for extra in ([], ["--force"]):
        proc = run("--task", "bounce", "--out", str(target), *extra)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and proc.stdout == ""
        assert target.read_text() == "mine"


def test_out_writes_the_json_and_options_reach_the_method(tmp_path):
    out = tmp_path / "plan"
    proc = run("--task", "bounce", "--options", "max_step=0.01", "newton_after=1000", "--out",
               str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "result.json").read_text())
    assert data == json.loads(proc.stdout) and PLAN_KEYS <= set(data)
    default = run_json("--task", "bounce")
    # No angle moves by more than 0.01 rad a step: one angle of the guess is 0.157 rad from the
    # optimum.
    assert data["iterations"] >= 16 > default["iterations"]
    assert data["success"] and default["success"]


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--out", "/proc/x"], "not writable"),
        (["--method", "newtn"], "newtn"),
        (["--force"], "--force needs --out"),
    ],
)
def test_paper_malformed_input_exits_2_with_one_line_before_any_work(args, word, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "planners.paper", *args], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == "" and proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("parkour-paper: error: ") and word in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_paper_out_that_is_a_file_is_refused_before_the_compute(tmp_path):
    target = tmp_path / "paper"
    target.write_text("mine")
    for extra in ([], ["--force"]):
        proc = run("--out", str(target), *extra, module="planners.paper")
        assert proc.returncode == 2 and proc.stdout == "" and proc.stderr.count("\n") == 1
        assert target.read_text() == "mine"


def test_paper_writes_results_and_refuses_existing_folder(tmp_path):
    out = tmp_path / "paper"
    proc = run("--out", str(out), module="planners.paper")
    assert proc.returncode == 0, proc.stderr
    names = {p.name for p in out.iterdir()}
    assert {"table.md", "results.json", "bounce-terminal.png", "bounce.png", "climb.png"} <= names
    for png in ("bounce-terminal.png", "bounce.png", "climb.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    results = json.loads((out / "results.json").read_text())
    assert set(results) == {"bounce-terminal", "bounce", "climb"}
    assert results["climb"]["cost"] == pytest.approx(0.000157, rel=0.02)
    assert results["bounce"]["initial_cost"] == pytest.approx(0.286, abs=5e-4)
    table = (out / "table.md").read_text()
    assert table.count("| paper |") == 3 and "climb" in table

    (out / "table.md").write_text("mine")
    again = run("--out", str(out), module="planners.paper")
    assert again.returncode != 0 and "--force" in again.stderr
    assert "Traceback" not in again.stderr
    assert (out / "table.md").read_text() == "mine"  # nothing overwritten


def test_paper_force_overwrites(tmp_path):
    out = tmp_path / "paper"
    out.mkdir()
    proc = subprocess.run([str(BIN / "parkour-paper"), "--out", str(out), "--force"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (out / "results.json").exists()


def test_a_long_plan_prints_progress_lines_and_logs_them(tmp_path, monkeypatch, capsys):
    # The threshold (one second) patched to a millisecond: a 300-impact bounce (about 50
    # iterations) is long enough to be reported while it runs.
    monkeypatch.setattr(planners, "PROGRESS_SECONDS", 1e-3)
    out = tmp_path / "plan"
    assert plan_main(["--task", "bounce", "--n-impacts", "300", "--json", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    lines = captured.err.splitlines()
    assert lines and all(line.startswith("parkour-plan: iteration ") for line in lines)
    assert (out / "progress.log").read_text().splitlines() == lines
    iterations = [int(line.split()[2].rstrip(",")) for line in lines]
    assert iterations == sorted(iterations) and iterations[-1] <= data["iterations"]
    assert len(set(iterations)) > 1  # reported while the compiled loop runs, not only after it
    # each line's cost is the JSON history's at that iteration
    costs = {r["iteration"]: r["cost"] for r in data["history"]}
    for line, iteration in zip(lines, iterations, strict=True):
        if iteration:
            assert float(line.split("J = ")[1].split(",")[0]) == pytest.approx(
                costs[iteration], rel=1e-5)


def test_a_short_plan_prints_no_progress_line(tmp_path, capsys):
    out = tmp_path / "plan"
    assert plan_main(["--task", "bounce", "--json", "--out", str(out)]) == 0
    assert capsys.readouterr().err == ""
    assert not (out / "progress.log").exists()


@pytest.mark.parametrize("method", ["gauss-newton", "steepest", "l-bfgs-b"])
def test_the_json_history_runs_from_the_guess_to_the_result(method):
    data = run_json("--task", "climb", "--method", method)
    history = data["history"]
    assert [r["iteration"] for r in history] == list(range(data["iterations"] + 1))
    assert set(history[0]) == {"iteration", "cost", "grad_norm"}
    assert history[0]["cost"] == data["initial_cost"]
    assert history[-1]["cost"] == data["cost"]
    assert history[-1]["grad_norm"] == pytest.approx(data["grad_norm"], rel=1e-12)
    evaluated = run_json("--task", "climb", "--evaluate")
    assert evaluated["history"] == [{"iteration": 0, "cost": evaluated["cost"],
                                     "grad_norm": evaluated["grad_norm"]}]


def test_progress_does_not_change_the_plan(monkeypatch):
    monkeypatch.setattr(planners, "PROGRESS_SECONDS", 1e-3)
    task = make_task("bounce", n_impacts=300)
    seen = []
    reported = planners.plan(task, progress=lambda *record: seen.append(record))
    quiet = planners.plan(task)
    assert seen and reported.iterations == quiet.iterations
    np.testing.assert_array_equal(reported.x, quiet.x)
    assert reported.history == quiet.history
    assert all(seconds > 0 for *_, seconds in seen)
