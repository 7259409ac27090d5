"""The hostile campaign of issue 18, one case per line of the issue (the cases of this file: what
``--force`` must not delete, ids from files, and the remaining tracebacks of the command lines;
the locks and signals are in ``tests/test_hostile_signals.py``, the files and inputs in
``tests/test_hostile_inputs.py``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from parkour_gym.files import MARKER_FILE, RunExistsError, check_output, mark, new_folder
from parkour_gym.tasks import make_task


def _marked(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    mark(folder, "run")
    (folder / "data.txt").write_text("keep me")
    return folder


def test_force_refuses_every_ancestor_of_the_home_folder(tmp_path, monkeypatch):
    home = tmp_path / "users" / "alice"
    home.mkdir(parents=True)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(home)
    for ancestor, spelled in ((tmp_path / "users", home / ".."), (tmp_path, tmp_path)):
        _marked(ancestor)
        with pytest.raises(RunExistsError, match="home directory or a parent of it"):
            new_folder(spelled, force=True)
        assert (ancestor / "data.txt").read_text() == "keep me"
    assert home.is_dir()


@pytest.mark.parametrize("where", ["same", "inside", "around"])
def test_an_output_may_not_be_contain_or_lie_inside_an_input(tmp_path, where):
    run = _marked(tmp_path / "runs" / "ws")
    out = {"same": run, "inside": run / "eval", "around": tmp_path / "runs"}[where]
    with pytest.raises(RunExistsError, match="is, contains or lies inside the input"):
        new_folder(out, force=True, inputs=[run])
    assert (run / "data.txt").read_text() == "keep me"


def test_force_refuses_a_symbolic_link_to_a_marked_folder(tmp_path):
    run = _marked(tmp_path / "run")
    link = tmp_path / "link"
    link.symlink_to(run)
    with pytest.raises(RunExistsError, match="symbolic link"):
        check_output(link, force=True)
    assert (run / "data.txt").exists()


def test_force_does_not_cross_into_a_mount_point(tmp_path):
    run = _marked(tmp_path / "run")
    inner = run / "mnt"
    inner.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "none", str(inner)], capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        (inner / "other-fs.txt").write_text("keep me too")
        with pytest.raises(RunExistsError, match="mount point"):
            new_folder(run, force=True)
        assert (inner / "other-fs.txt").exists()
    finally:
        subprocess.run(["umount", str(inner)], check=False)


def test_a_marked_folder_of_the_project_is_still_replaced(tmp_path):
    run = _marked(tmp_path / "run")
    new_folder(run, force=True, inputs=[tmp_path / "elsewhere"])
    assert not (run / "data.txt").exists()
    assert json.loads((run / MARKER_FILE).read_text())["kind"] == "output"
    assert os.listdir(run) == [MARKER_FILE]


# -- files choose no module to import ----------------------------------------------------------


@pytest.fixture
def planted(tmp_path, monkeypatch):
    """A module on sys.path whose import leaves a marker file (it must never run)."""
    marker = tmp_path / "ran"
    for name in ("run_helpers", "zoohelpers", "this_helper"):
        (tmp_path / f"{name}.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return marker


def test_an_env_id_from_a_run_config_is_looked_up_not_imported(planted):
    from agents.common import envs

    with pytest.raises(ValueError, match="names a module to import"):
        envs.make_raw_env("run_helpers:ParkourBot-Bounce-v0")
    with pytest.raises(ValueError, match="unknown environment id 'Nope-v0'.*--import"):
        envs.registered_env_id("Nope-v0", "config.yaml")
    assert not planted.exists()


def test_a_zoo_folder_name_imports_nothing(planted, tmp_path):
    pytest.importorskip("stable_baselines3")
    from agents.training.zoo import load_zoo_run

    run = tmp_path / "logs" / "ppo" / "zoo_1"
    (run / "zoohelpers:ParkourBot-Climb-v0").mkdir(parents=True)
    (run / "zoohelpers:ParkourBot-Climb-v0" / "config.yml").write_text("[]\n")
    with pytest.raises(ValueError, match="names a module to import"):
        load_zoo_run(run)
    assert not planted.exists()


def test_a_dataset_env_spec_imports_nothing(planted):
    from types import SimpleNamespace

    from gymnasium.envs.registration import EnvSpec

    pytest.importorskip("minari")
    from agents.data.datasets import recovered_env
    from agents.data.imitation import dataset_task

    spec = EnvSpec("this_helper:ParkourBot-Bounce-v1", entry_point="this_helper:Env",
                   kwargs={"task": "bounce"})
    dataset = SimpleNamespace(id="planted/bounce-v0", env_spec=spec)
    for load in (dataset_task, recovered_env):
        with pytest.raises(ValueError, match="planted/bounce-v0.*names a module to import"):
            load(dataset)
    other = SimpleNamespace(id="planted/bounce-v0", env_spec=EnvSpec(
        "ParkourBot-Bounce-v1", entry_point="this_helper:Env", kwargs={"task": "bounce"}))
    with pytest.raises(ValueError, match="entry point 'this_helper:Env' is not"):
        recovered_env(other)
    assert not planted.exists()


def _run_command(*args):
    import sys

    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1])


def test_eval_and_train_refuse_an_output_onto_their_own_input(tmp_path):
    run = _marked(tmp_path / "ws")
    done = _run_command("agents.evaluation.evaluate", str(run), "planner", "--out", str(run), "--force")
    assert done.returncode == 2 and "lies inside the input" in done.stderr
    assert done.stderr.count("\n") == 1
    done = _run_command("agents.training.train_cli", "--task", "bounce", "--algo", "ppo", "--warm-start",
                        str(run), "--out", str(run), "--force")
    assert done.returncode == 2  # (this one is not a run folder: refused for that first)
    assert (run / "data.txt").read_text() == "keep me"


# --- every remaining traceback (LOW) -----------------------------------------------------------

def _console(script: str, *args: str, stdin=None) -> subprocess.CompletedProcess:
    """A console script of the venv (as a user runs it), with a private kernel cache."""
    exe = Path(sys.executable).with_name(script)
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"}, stdin=stdin)


@pytest.mark.parametrize("reader", ["head -c 1", "true"])
def test_a_closed_pipe_ends_a_command_quietly(reader):
    exe = Path(sys.executable).with_name("parkour-plan")
    done = subprocess.run(f"'{exe}' --task bounce --json | {reader}; exit ${{PIPESTATUS[0]}}",
                          shell=True, executable="/bin/bash", capture_output=True, text=True,
                          timeout=300)
    # 128 + SIGPIPE, as cat; head may read the whole small write before it exits, then 0
    assert done.returncode in ((141,) if reader == "true" else (0, 141)), done.stderr
    assert done.stderr == ""
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr


def test_a_climb_step_whose_heights_overflow_is_refused():
    with pytest.raises(ValueError, match="h must be finite and its 5 steps a finite height"):
        make_task("climb", h=1e308)
    done = _console("parkour-plan", "--task", "climb", "--h", "1e308")
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "h must be finite" in done.stderr


def test_bench_plan_refuses_a_long_climb_beyond_memory_before_timing_anything(monkeypatch, capsys):
    """The Riccati Gauss-Newton plans 100000 impacts in about 0.7 GiB; with 256 MiB available
    the benchmark's --long refuses it before timing anything."""
    import planners
    from planners.bench import plan as bench_plan

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")  # no re-execution
    monkeypatch.setattr(planners, "available_memory", lambda: 2**28)
    with pytest.raises(SystemExit) as stop:
        bench_plan.main(["--long", "100000"])
    out = capsys.readouterr()
    assert stop.value.code == 2 and out.out == ""
    assert out.err.startswith("parkour-bench-plan: error: --long 100000: method 'gauss-newton' needs")
    assert out.err.count("\n") == 1


# --- the newcomer's findings: --help ------------------------------------------------------------

#: Every console script -> its module (pyproject.toml's [project.scripts]).
COMMANDS = {"parkour-plan": "planners.cli", "parkour-paper": "planners.paper",
            "parkour-bench-plan": "planners.bench.plan", "parkour-bench-env": "parkour_gym.bench.env",
            "parkour-bench-startup": "parkour_gym.bench.startup",
            "parkour-train": "agents.training.train_cli", "parkour-eval": "agents.evaluation.evaluate",
            "parkour-compare": "agents.evaluation.compare", "parkour-imitate": "agents.data.imitation",
            "parkour-dataset": "agents.data.datasets", "parkour-tune": "agents.training.tune",
            "parkour-bench-train": "agents.training.bench_train"}

#: What --help must not wait for (each costs from 0.3 s to several seconds to import).
HEAVY = ("torch", "stable_baselines3", "sympy", "numba", "scipy.optimize", "matplotlib", "minari",
         "optuna", "rl_zoo3")


def test_the_console_scripts_are_the_commands_listed_here():
    import tomllib

    scripts = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert set(scripts["project"]["scripts"]) == set(COMMANDS)


def _parser_of(module: str):
    """The parser ``main`` of ``module`` builds, caught as it parses."""
    import argparse
    import importlib

    caught = []

    def grab(self, *args, **kwargs):
        caught.append(self)
        raise SystemExit(0)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(argparse.ArgumentParser, "parse_known_args", grab)
        with pytest.raises(SystemExit):
            importlib.import_module(module).main([])
    return caught[0]


@pytest.mark.parametrize("prog", COMMANDS)
def test_help_describes_every_option_in_plain_text(prog):
    from parkour_gym.cli import FORCE_HELP

    parser = _parser_of(COMMANDS[prog])
    assert parser.prog == prog and parser.description
    for action in parser._actions:
        assert action.help, f"{prog} {'/'.join(action.option_strings) or action.dest} has no help"
        if "--force" in action.option_strings:
            rule = FORCE_HELP.split("{what}")[1]
            assert action.help.endswith(rule), f"{prog} --force: {action.help!r}"
    text = parser.format_help()
    assert "``" not in text and ":func:" not in text and ":mod:" not in text


@pytest.mark.parametrize("prog", COMMANDS)
def test_help_imports_nothing_heavy(prog):
    """--help answers in well under a second: it imports none of :data:`HEAVY` (a proxy for the
    time, which the tests do not assert)."""
    code = (f"import sys\nfrom {COMMANDS[prog]} import main\ntry:\n    main(['--help'])\n"
            "except SystemExit:\n    pass\n"
            f"print('imported:', *(m for m in {HEAVY!r} if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    imported = done.stdout.strip().splitlines()[-1]
    assert imported == "imported:", f"{prog} --help {imported}"


@pytest.mark.parametrize("text", ['{"meta": {"tasks": ["bou', "[]", '{"meta": 1, "episodes": []}', ""])
def test_a_truncated_or_foreign_comparison_unit_names_its_file(tmp_path, text):
    from agents.evaluation.compare import read_unit

    path = tmp_path / "bounce__planner__nominal.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"bounce__planner__nominal\.json is not a unit file") as info:
        read_unit(path)
    assert "\n" not in str(info.value)
