"""The 51 rows of the hostile review of cfe2ad4 (``shared/reviews/hostile-review-cfe2ad4.md``)
that held, kept as tests so that they keep holding.

:data:`HELD` maps every held case id (the 23 bad arguments of the review's B-ok row each by
itself) to the test that checks it: an existing test where one would fail if the case broke,
else a test of this file, the review's reproduction as a test (the one-line message, the exit
status, nothing lost or imported). :func:`test_every_held_case_names_a_test_that_exists` keeps
the map from rotting.
"""

from __future__ import annotations

import ast
import json
import math
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from parkour_gym import plugins
from parkour_gym.files import MARKER_FILE, mark

ROOT = Path(__file__).resolve().parent.parent
HERE = "tests/test_hostile_held.py"
B_OK_TEST = f"{HERE}::test_b_ok_a_bad_argument_is_one_line_before_any_work"

#: Held case id -> ``tests/<file>.py::<test function>`` that checks it.
HELD = {
    # cache trust
    "A1": f"{HERE}::test_a1_my_link_to_another_user_s_cache_folder_is_refused",
    "A2": "tests/test_cache_security.py::test_a_folder_open_to_group_or_others_is_refused",
    # the 23 bad arguments of the B-ok row
    "B-ok eval --n-episodes 0": B_OK_TEST,
    "B-ok eval --seed -5": B_OK_TEST,
    "B-ok eval --env-kwargs start_noise=abc": B_OK_TEST,
    "B-ok eval planner --env-kwargs bogus=1": B_OK_TEST,
    "B-ok eval run1/config.yaml": B_OK_TEST,
    "B-ok dataset --dataset-id ../../escape-v0": f"{HERE}::test_b_ok_a_bad_dataset_argument_is_one_line",
    "B-ok dataset --dataset-id 'a b/c d-v0'": f"{HERE}::test_b_ok_a_bad_dataset_argument_is_one_line",
    "B-ok dataset --env this:Evil-v0": f"{HERE}::test_b_ok_a_bad_dataset_argument_is_one_line",
    "B-ok tune --trials 0": "tests/test_tune.py::test_bad_arguments_are_refused_before_any_work",
    "B-ok tune --storage sqlite:////nonexistent/dir/x.db": B_OK_TEST,
    "B-ok tune --storage mysql://...": "tests/test_tune.py::test_bad_arguments_are_refused_before_any_work",
    "B-ok tune --storage junk": B_OK_TEST,
    "B-ok compare --tasks nope": B_OK_TEST,
    "B-ok compare --backend jax --seeds 5-2": B_OK_TEST,
    "B-ok paper --out /proc/paper": B_OK_TEST,
    "B-ok bench-env --bogus": B_OK_TEST,
    "B-ok bench-plan --sizes -5": B_OK_TEST,
    "B-ok train --hyperparams learning_rate=-1": B_OK_TEST,
    "B-ok train --hyperparams n_steps=abc": B_OK_TEST,
    "B-ok train --env-kwargs n_impacts=0": B_OK_TEST,
    "B-ok train --algo dqn": "tests/test_train_cli.py::test_bad_input_gives_a_message_not_a_traceback",
    "B-ok train --timesteps -5": B_OK_TEST,
    "B-ok imitate --episodes -1": B_OK_TEST,
    # plugins and --import
    "B1": "tests/test_outside_system.py::test_installed_entry_points_load_and_a_broken_one_warns_in_one_line",
    "B29": f"{HERE}::test_b29_warm_start_never_reads_the_evaluation_file",
    "C2": f"{HERE}::test_c2_c10_a_bad_import_is_one_line_naming_it",
    "C3": f"{HERE}::test_c2_c10_a_bad_import_is_one_line_naming_it",
    "C4": f"{HERE}::test_c2_c10_a_bad_import_is_one_line_naming_it",
    "C5": f"{HERE}::test_c2_c10_a_bad_import_is_one_line_naming_it",
    "C6": f"{HERE}::test_c2_c10_a_bad_import_is_one_line_naming_it",
    "C7": f"{HERE}::test_c2_c10_a_bad_import_is_one_line_naming_it",
    "C8": f"{HERE}::test_c2_c10_a_bad_import_is_one_line_naming_it",
    "C9": "tests/test_outside_system.py::test_a_module_that_cannot_be_imported_is_one_line_naming_it",
    "C10": f"{HERE}::test_c2_c10_a_bad_import_is_one_line_naming_it",
    "C13": f"{HERE}::test_c13_every_command_refuses_a_bad_import_before_help",
    "C14": "tests/test_outside_system.py::test_import_reaches_the_subprocvecenv_workers",
    # datasets are data
    "DS1": "tests/test_hostile.py::test_a_dataset_env_spec_imports_nothing",
    "DS3": f"{HERE}::test_ds3_a_dataset_s_additional_wrappers_are_never_imported",
    # --force, locks
    "E1": f"{HERE}::test_e1_force_refuses_home_however_it_is_spelled",
    "F1": "tests/test_hostile_signals.py::test_commands_refuse_a_folder_another_process_writes",
    # JAX training arguments
    "J1": f"{HERE}::test_j1_a_bad_seeds_argument_is_one_line_and_no_folder",
    "J4": f"{HERE}::test_j4_j5_a_jax_remnant_folder_is_refused_not_reused",
    "J5": f"{HERE}::test_j4_j5_a_jax_remnant_folder_is_refused_not_reused",
    "K1": f"{HERE}::test_k1_a_bad_noise_level_is_one_line_naming_it",
    "K2": f"{HERE}::test_k2_a_huge_noise_level_gives_finite_costs",
    # own systems with broken equations
    "N1": f"{HERE}::test_n1_a_nan_impact_map_is_non_finite_input_in_the_plan_and_the_env",
    "N3": f"{HERE}::test_n3_a_guard_never_crossed_is_no_impact_in_the_plan_and_the_env",
    "N4": f"{HERE}::test_n4_a_guard_only_flight_without_max_flight_time_is_named",
    # the planner
    "P1": "tests/test_planner_memory.py::test_the_issues_100000_impact_climb_plans_in_bounded_memory",
    "P2": "tests/test_hostile_inputs.py::test_parkour_plan_refuses_a_huge_horizon_in_one_line",
    "P3": "tests/test_plan_cli.py::test_malformed_input_exits_2_with_one_line_before_any_work",
    "P4": f"{HERE}::test_p4_a_bad_plan_option_is_one_line_before_any_work",
    "P5": f"{HERE}::test_p5_an_unreachable_tolerance_stops_by_itself",
    # storage
    "PG1": f"{HERE}::test_pg1_pg2_a_silent_storage_is_one_line_with_the_password_masked",
    "PG2": f"{HERE}::test_pg1_pg2_a_silent_storage_is_one_line_with_the_password_masked",
    "PG3": f"{HERE}::test_pg3_a_connect_timeout_of_zero_is_refused",
    # model.zip whose directory lies
    "R4": f"{HERE}::test_r4_r4b_a_model_zip_whose_directory_lies_is_refused",
    "R4b": f"{HERE}::test_r4_r4b_a_model_zip_whose_directory_lies_is_refused",
    # SB3 signals
    "S1": "tests/test_hostile_signals.py::test_two_ctrl_c_50_ms_apart_save_the_run_and_resume_continues",
    "S2": "tests/test_hostile_signals.py::"
          "test_sigkill_between_checkpoints_then_resume_repeats_no_evaluation_timestep",
    # -v2 environments
    "V1": f"{HERE}::test_v1_v4_a_bad_action_seed_or_reset_option_of_a_v2_env_is_one_line",
    "V2": f"{HERE}::test_v2_big_scalar_and_integer_actions_are_accepted",
    "V3": f"{HERE}::test_v1_v4_a_bad_action_seed_or_reset_option_of_a_v2_env_is_one_line",
    "V4": f"{HERE}::test_v1_v4_a_bad_action_seed_or_reset_option_of_a_v2_env_is_one_line",
    "V5": f"{HERE}::test_v5_a_bad_v2_keyword_is_refused_before_allocation",
    # the JAX API
    "X1": f"{HERE}::test_x1_an_unknown_id_or_keyword_of_the_jax_api_is_refused",
    "X3": f"{HERE}::test_x3_a_nan_action_in_jit_step_is_flagged_not_silent",
    "X6": f"{HERE}::test_x6_the_jax_api_treats_a_module_id_as_gym_make_does",
    "X7": "tests/test_jax_env.py::test_the_jax_env_equals_the_gymnasium_env",
    # YAML bombs
    "Y1": "tests/test_hostile_inputs.py::test_a_yaml_alias_bomb_is_refused_at_once",
    "Y2": f"{HERE}::test_y2_an_alias_bomb_through_merge_keys_is_refused",
}

#: The held rows of the review's "All cases" table (B-ok counted once).
HELD_ROWS = ["A1", "A2", "B-ok", "B1", "B29", *(f"C{i}" for i in range(2, 11)), "C13", "C14", "DS1",
             "DS3", "E1", "F1", "J1", "J4", "J5", "K1", "K2", "N1", "N3", "N4",
             *(f"P{i}" for i in range(1, 6)), "PG1", "PG2", "PG3", "R4", "R4b", "S1", "S2",
             *(f"V{i}" for i in range(1, 6)), "X1", "X3", "X6", "X7", "Y1", "Y2"]


def _defined_tests(path: Path) -> set[str]:
    return {node.name for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)}


def test_every_held_case_names_a_test_that_exists():
    assert len(HELD_ROWS) == 51 and len(set(HELD_ROWS)) == 51
    b_ok = [case for case in HELD if case.startswith("B-ok ")]
    assert len(b_ok) == 23
    assert {case.split(" ")[0] for case in HELD} == set(HELD_ROWS)
    defined: dict[str, set[str]] = {}
    for case, where in HELD.items():
        path, _, name = where.partition("::")
        if path not in defined:
            defined[path] = _defined_tests(ROOT / path)
        assert name.startswith("test_") and name in defined[path], (case, where)


# -- helpers -----------------------------------------------------------------------------------


def _main(target: str):
    import importlib

    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name or "main")


#: The commands by their prog name: the module whose ``main(argv)`` runs them.
COMMANDS = {
    "parkour-plan": "planners.cli", "parkour-paper": "planners.paper",
    "parkour-bench-plan": "planners.bench.plan", "parkour-bench-env": "parkour_gym.bench.env",
    "parkour-train": "agents.training.train_cli", "parkour-eval": "agents.evaluation.evaluate",
    "parkour-compare": "agents.evaluation.compare", "parkour-imitate": "agents.data.imitation",
    "parkour-dataset": "agents.data.datasets", "parkour-tune": "agents.training.tune",
    "parkour-bench-train": "agents.training.bench_train",
}


def run_main(prog: str, argv, capsys) -> tuple[int, str, str]:
    """``prog argv`` in this process (its module's ``main``): ``(status, stdout, stderr)``."""
    capsys.readouterr()
    try:
        code = _main(COMMANDS[prog])([str(a) for a in argv]) or 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    out, err = capsys.readouterr()
    return code, out, err


def one_line(prog: str, argv, capsys, *words) -> str:
    """``prog argv`` exits 2 with one ``prog: error: ...`` line naming ``words``, no stdout."""
    code, out, err = run_main(prog, argv, capsys)
    assert code == 2, (code, err[-2000:])
    assert err.startswith(f"{prog}: error: ") and err.count("\n") == 1, err
    for word in words:
        assert word in err, (word, err)
    return err


@pytest.fixture
def clean_imports(monkeypatch, tmp_path):
    """``--import`` in this process leaves no module of ``tmp_path``, no record and no variable
    behind."""
    monkeypatch.setattr(plugins, "_IMPORTED", {})
    monkeypatch.delenv(plugins.IMPORT_VARIABLE, raising=False)
    yield
    for name, module in list(sys.modules.items()):
        if str(getattr(module, "__file__", "") or "").startswith(str(tmp_path)):
            del sys.modules[name]


@pytest.fixture
def planted(tmp_path, monkeypatch):
    """``planted(name)``: a module ``name`` on sys.path whose import writes ``tmp_path/ran``."""
    marker = tmp_path / "ran"
    monkeypatch.syspath_prepend(str(tmp_path))

    def plant(name: str) -> Path:
        (tmp_path / f"{name}.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\nclass W: pass\n")
        return marker

    return plant


@pytest.fixture(scope="module")
def run1(tmp_path_factory):
    """A small SB3 PPO run folder of the bounce task (256 steps)."""
    from agents.training.train import TrainConfig, train

    out = tmp_path_factory.mktemp("held") / "run1"
    train(TrainConfig(task="bounce", algo="ppo", timesteps=128, eval_freq=0, n_eval_episodes=1,
                      out=str(out), hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1},
                      n_envs=1))
    return out


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# -- A1: a cache reached through my own link to another user's folder -------------------------


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to give a folder to another uid")
def test_a1_my_link_to_another_user_s_cache_folder_is_refused(tmp_path):
    from parkour_gym.codegen import cache

    other = tmp_path / "c1" / "other"
    other.mkdir(parents=True, mode=0o700)
    (other / "__pycache__").mkdir(mode=0o700)
    os.chown(other, 65534, 65534)
    link = tmp_path / "c1" / "link"
    link.symlink_to(other)  # the link is mine, the folder is not
    problem, about_trust = cache._make_private(link)
    assert "owned by uid 65534" in problem and about_trust
    assert os.listdir(other) == ["__pycache__"]


# -- B-ok: 23 bad arguments, one line each -----------------------------------------------------

TINY_TRAIN = ["--task", "bounce", "--timesteps", "64", "--hyperparams", "n_steps=64", "batch_size=64",
              "--n-envs", "1", "--no-progress"]

B_OK = [
    ("parkour-eval", ["{run1}", "--n-episodes", "0"], "--n-episodes"),
    ("parkour-eval", ["{run1}", "--seed", "-5"], "-5"),
    ("parkour-eval", ["{run1}", "--env-kwargs", "start_noise=abc"], "start_noise"),
    ("parkour-eval", ["planner", "--env-kwargs", "bogus=1"], "bogus"),
    ("parkour-eval", ["{run1}/config.yaml"], "config.yaml"),
    ("parkour-tune", ["--task", "bounce", "--algo", "ppo", "--trials", "1", "--timesteps", "64",
                      "--storage", "sqlite:////nonexistent/dir/x.db"], "/nonexistent/dir"),
    ("parkour-tune", ["--task", "bounce", "--algo", "ppo", "--trials", "1", "--timesteps", "64",
                      "--storage", "junk"], "junk"),
    ("parkour-compare", ["--tasks", "nope"], "nope"),
    ("parkour-compare", ["--backend", "jax", "--tasks", "bounce", "--noise-levels", "0,0.01",
                         "--seeds", "5-2"], "5-2"),
    ("parkour-paper", ["--out", "/proc/paper"], "/proc/paper"),
    ("parkour-bench-env", ["--bogus"], "--bogus"),
    ("parkour-bench-plan", ["--sizes", "-5"], "every N must be >= 1"),
    ("parkour-train", [*TINY_TRAIN, "--hyperparams", "learning_rate=-1"], "learning_rate"),
    ("parkour-train", [*TINY_TRAIN, "--hyperparams", "n_steps=abc"], "n_steps"),
    ("parkour-train", [*TINY_TRAIN, "--env-kwargs", "n_impacts=0"], "n_impacts"),
    ("parkour-train", ["--task", "bounce", "--timesteps", "-5"], "timesteps must be >= 1, got -5"),
    ("parkour-imitate", ["--task", "climb", "--episodes", "-1"], "--episodes"),
]


@pytest.mark.parametrize("prog, argv, word", B_OK, ids=[f"{p[8:]} {' '.join(a)}" for p, a, _ in B_OK])
def test_b_ok_a_bad_argument_is_one_line_before_any_work(prog, argv, word, run1, tmp_path, capsys,
                                                         monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = _tree(run1)
    argv = [a.replace("{run1}", str(run1)) for a in argv]
    out = [] if "--out" in argv or prog in ("parkour-bench-env", "parkour-bench-plan") else ["--out", "o"]
    one_line(prog, [*argv, *out], capsys, word.replace("{run1}", str(run1)))
    assert sorted(os.listdir(tmp_path)) == [] and _tree(run1) == before


@pytest.mark.parametrize("args, word", [
    (["--env", "ParkourBot-Climb-v1", "--dataset-id", "../../escape-v0"], "../../escape-v0"),
    (["--env", "ParkourBot-Climb-v1", "--dataset-id", "a b/c d-v0"], "a b/c d-v0"),
    (["--env", "held_evil:Evil-v0", "--dataset-id", "test/evil-v0"], "held_evil:Evil-v0"),
])
def test_b_ok_a_bad_dataset_argument_is_one_line(args, word, tmp_path, capsys, monkeypatch, planted):
    pytest.importorskip("minari")
    marker = planted("held_evil")
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    monkeypatch.chdir(tmp_path)
    one_line("parkour-dataset", [*args, "--policy", "random", "--episodes", "1"], capsys, word)
    assert not root.exists() and not marker.exists() and not (tmp_path.parent / "escape-v0").exists()


# -- B29: --warm-start reads model.zip only ----------------------------------------------------


def _lying_npy_header(path: Path, shape: tuple[int, ...]) -> None:
    """An ``.npz`` whose ``results.npy`` header declares ``shape`` (float64) over 8 bytes of data."""
    header = f"{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}"
    header += " " * (63 - (len(header) + 10) % 64) + "\n"
    npy = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + b"\0" * 8
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("results.npy", npy)
        for name in ("timesteps.npy", "ep_lengths.npy"):
            archive.writestr(name, npy)


def test_b29_warm_start_never_reads_the_evaluation_file(run1, tmp_path, capsys):
    source = tmp_path / "r2"
    shutil.copytree(run1, source)
    _lying_npy_header(source / "evaluations.npz", (100000, 100000))  # 74.5 GiB if believed
    before = _tree(source)
    code, _, err = run_main("parkour-train", [*TINY_TRAIN, "--warm-start", source, "--eval-freq", "0",
                                              "--out", tmp_path / "b29"], capsys)
    assert code == 0, err
    assert (tmp_path / "b29" / "model.zip").is_file() and _tree(source) == before


# -- C2-C10, C13: --import failures are one line, before --help --------------------------------


def _import_files(folder: Path) -> None:
    (folder / "dirmod").mkdir()
    (folder / "dirmod" / "__init__.py").write_text("")
    (folder / "compiled.pyc").write_bytes(b"\0" * 16)
    (folder / "raises.py").write_text("raise RuntimeError('robot.yaml not found\\nsecond line')\n")
    (folder / "syntax.py").write_text("def (:\n")
    for sub in ("a", "b"):
        (folder / sub).mkdir()
        (folder / sub / "heldsame.py").write_text("X = 1\n")


C_CASES = {
    "C2": (["dirmod"], "--import dirmod: no module named 'dirmod' on sys.path"),
    "C3": (["./compiled.pyc"], "--import ./compiled.pyc: not a .py file"),
    "C4": (["compiled.pyc"], "--import compiled.pyc: no module named 'compiled' on sys.path"),
    "C5": (["./raises.py"], "--import ./raises.py: RuntimeError: robot.yaml not found"),
    "C6": (["./syntax.py"], "--import ./syntax.py: SyntaxError: invalid syntax"),
    "C7": (["./a/heldsame.py", "./b/heldsame.py"],
           "--import ./b/heldsame.py: a module named 'heldsame' is already imported from"),
    "C8": ([""], "--import needs a module name or a .py path, got ''"),
    "C9": (["./nonexistent.py"], "--import ./nonexistent.py: no such file"),
    "C10": (["no_such_mod.sub"], "--import no_such_mod.sub: no module named 'no_such_mod' on sys.path"),
}


@pytest.mark.parametrize("case", list(C_CASES))
def test_c2_c10_a_bad_import_is_one_line_naming_it(case, tmp_path, capsys, monkeypatch, clean_imports):
    import planners

    _import_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(planners, "Objective", None)  # any planning would fail with a TypeError
    names, message = C_CASES[case]
    imports = [f"--import={n}" for n in names]
    err = one_line("parkour-plan", [*imports, "--task", "climb", "--evaluate"], capsys, message)
    assert "second line" not in err and "dirmod" not in sys.modules


@pytest.mark.parametrize("prog", ["parkour-bench-env", "parkour-paper", "parkour-compare",
                                  "parkour-bench-plan", "parkour-bench-train", "parkour-imitate"])
@pytest.mark.parametrize("case", ["C5", "C6", "C7", "C2", "C9"])
def test_c13_every_command_refuses_a_bad_import_before_help(prog, case, tmp_path, capsys, monkeypatch,
                                                            clean_imports):
    _import_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    names, message = C_CASES[case]
    imports = [x for n in names for x in ("--import", n)]
    one_line(prog, [*imports, "--help"], capsys, message)
    assert sorted(os.listdir(tmp_path)) == ["a", "b", "compiled.pyc", "dirmod", "raises.py", "syntax.py"]


# -- DS3: a dataset's additional wrappers are never imported -----------------------------------


def test_ds3_a_dataset_s_additional_wrappers_are_never_imported(planted):
    from types import SimpleNamespace

    import gymnasium as gym
    from gymnasium.envs.registration import EnvSpec, WrapperSpec

    from agents.data.datasets import recovered_env
    from agents.data.imitation import dataset_task

    marker = planted("held_wrapper")
    registered = gym.spec("ParkourBot-Climb-v1")
    spec = EnvSpec("ParkourBot-Climb-v1", entry_point=registered.entry_point, kwargs={"task": "climb"},
                   additional_wrappers=(WrapperSpec("W", "held_wrapper:W", None),))
    dataset = SimpleNamespace(id="test/wrap-v0", env_spec=spec)
    assert dataset_task(dataset) == "climb"
    env = recovered_env(dataset)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    assert "held_wrapper" not in sys.modules and not marker.exists()


# -- E1: --force never replaces HOME -----------------------------------------------------------


@pytest.mark.parametrize("spelled", ["homelink", "homelink/", "t/../home", "hp/up/home"])
def test_e1_force_refuses_home_however_it_is_spelled(spelled, tmp_path, capsys, monkeypatch):
    home = tmp_path / "home"
    home.mkdir()
    (home / MARKER_FILE).write_text("marker\n")
    (home / "notes.txt").write_text("keep me")
    (tmp_path / "t").mkdir()
    (tmp_path / "homelink").symlink_to(home)
    (tmp_path / "hp").mkdir()
    (tmp_path / "hp" / "up").symlink_to(tmp_path)  # hp/up -> $HOME/..
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(tmp_path)
    one_line("parkour-plan", ["--task", "climb", "--out", spelled, "--force"], capsys,
             "--force refuses to replace it", "home directory")
    assert sorted(os.listdir(home)) == [MARKER_FILE, "notes.txt"]
    assert (home / "notes.txt").read_text() == "keep me"


# -- J1, J4, J5: the JAX backend's arguments ---------------------------------------------------


@pytest.mark.parametrize("seeds, word", [
    ("0-", "'0-' is not a seed or a range"), ("5-2", "the range '5-2' is empty"),
    ("0-100000", "at most 4096"), ("-1", "-1"), ("", "''"), ("0x10", "0x10"),
    ("1,,2", "'' is not a seed or a range")])
def test_j1_a_bad_seeds_argument_is_one_line_and_no_folder(seeds, word, tmp_path, capsys, monkeypatch):
    pytest.importorskip("jax")
    monkeypatch.chdir(tmp_path)
    one_line("parkour-train", ["--task", "bounce", "--backend", "jax", f"--seeds={seeds}",
                               "--timesteps", "512", "--out", "jxs"], capsys, word)
    assert os.listdir(tmp_path) == []


def test_j4_j5_a_jax_remnant_folder_is_refused_not_reused(tmp_path, capsys, monkeypatch):
    pytest.importorskip("jax")
    monkeypatch.chdir(tmp_path)
    remnant = tmp_path / "jx2"  # what a SIGTERM'd JAX run left at cfe2ad4: its marker and log
    remnant.mkdir()
    mark(remnant, "output")
    (remnant / "train.log").write_text("17280/40064 env steps\n")
    before = _tree(remnant)
    one_line("parkour-train", ["--task", "bounce", "--backend", "jax", "--seeds", "0-1", "--timesteps",
                               "512", "--out", "jx2"], capsys, "jx2 already exists",
             "choose a new --out or pass --force")
    one_line("parkour-train", ["--resume", "jx2", "--backend", "jax"], capsys, "drop --backend")
    assert _tree(remnant) == before and os.listdir(tmp_path) == ["jx2"]


# -- K1, K2: --noise-levels --------------------------------------------------------------------


@pytest.mark.parametrize("levels, word", [("-0.01,0.02", "'-0.01' must be a finite std >= 0"),
                                          ("nan,0.01", "'nan' must be a finite std >= 0"),
                                          ("0,inf", "'inf' must be a finite std >= 0"),
                                          ("0.01", "give at least two distinct levels"),
                                          ("0,0", "give at least two distinct levels"),
                                          ("0,0.01,abc", "'abc' is not a number")])
def test_k1_a_bad_noise_level_is_one_line_naming_it(levels, word, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_line("parkour-compare", ["--backend", "jax", "--tasks", "bounce", "--seeds", "0-1",
                                 f"--noise-levels={levels}", "--n-episodes", "2", "--out", "cx1"],
             capsys, word)
    assert os.listdir(tmp_path) == []


def test_k2_a_huge_noise_level_gives_finite_costs():
    from agents.evaluation import crossover

    levels = crossover.parse_levels("0,1e9")
    flown = crossover.evaluate_levels("bounce", ["planner", "mpc"], [], levels, n_episodes=2, seed=0,
                                      start_noise=0.0)
    for name, per_level in flown["costs"].items():
        assert len(per_level) == 2 and all(math.isfinite(c) for costs in per_level for c in costs), name
    assert all(c > 1e3 for c in flown["costs"]["planner"][1])  # every episode fails at 1e9
    band = crossover.bands(flown, levels)
    assert all(math.isfinite(row["mean"]) for rows in band.values() for row in rows)


# -- N1, N3, N4: own systems with broken equations ---------------------------------------------

#: An own system whose module name says what is broken: ``heldnan`` has a NaN in its impact map,
#: ``heldnoguard`` a guard that never crosses 0 within ``max_flight_time``, ``heldnomft`` a
#: guard-only flight without a ``max_flight_time`` parameter.
OWN_SYSTEM = """
import numpy as np
import sympy as sp
from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import TaskEntry, build_task, register_task

KIND = __name__


def equations(s):
    t = s.t
    flight = [s.z + s.w * t - s.g * t**2 / 2, s.w - s.g * t]
    if KIND == "heldnan":
        return Equations(flight=flight, duration=(s.w + sp.sqrt(s.w**2 + 2 * s.g * s.z)) / s.g,
                         impact_map=[s.z, sp.nan * s.w])
    guard = -(s.z**2) - 1 if KIND == "heldnoguard" else s.z
    return Equations(flight=flight, guard=guard, impact_map=[s.z, -s.w + s.E])


PARAMETERS = (Parameter("g", 9.81, "m/s^2", "positive"),)
if KIND == "heldnoguard":
    PARAMETERS += (Parameter("max_flight_time", 5.0, "s", "positive"),)
SPEC = SystemSpec(name=KIND, state=("z", "w"), inputs=(ImpactInput("E", "energy, J", bounds=(-5.0, 5.0)),),
                  parameters=PARAMETERS, equations=equations, controls=("E",))


def make_task(name, *, n_impacts=1, initial_guess=None, **params):
    system = SymbolicSystem(SPEC, **params)
    guess = np.ones((n_impacts, 1)) if initial_guess is None else initial_guess
    return build_task(name, system, np.array([1.0, 0.0]), np.repeat(np.eye(2)[None], n_impacts, 0),
                      np.zeros((n_impacts, 2)), guess, options={"n_impacts": n_impacts})


register_task(TaskEntry(f"{KIND}-apex", make_task, f"{KIND.capitalize()}-Apex-v0",
                        "parkour_gym.envs.impact:ImpactEnv", "parkour_gym.envs.impact:ImpactVectorEnv", SPEC))
"""


def _own_system(tmp_path: Path, kind: str, *, env: bool = True):
    """``parkour-plan --import ./<kind>.py --task <kind>-apex --json`` and, with ``env``, one step
    of its env (``PARKOUR_GYM_IMPORT``): ``(plan process, step's (reward, terminated, failure))``."""
    (tmp_path / f"{kind}.py").write_text(OWN_SYSTEM)
    variables = {**os.environ, "PYTHONPATH": str(ROOT)}
    plan = subprocess.run([sys.executable, "-m", "planners.cli", "--import", f"./{kind}.py", "--task",
                           f"{kind}-apex", "--json"], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path, env=variables)
    if not env:
        return plan, None
    code = (f"import gymnasium as gym, json, parkour_gym\n"
            f"env = gym.make('{kind.capitalize()}-Apex-v0'); env.reset(seed=0)\n"
            "_, r, term, trunc, info = env.step([1.0])\n"
            "print(json.dumps([float(r), bool(term), int(info['failure'])]))\n")
    step = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path, env={**variables, plugins.IMPORT_VARIABLE: f"./{kind}.py"})
    assert step.returncode == 0, step.stderr
    return plan, json.loads(step.stdout)


def _plan_refused(plan, *words):
    assert plan.returncode == 2, plan.stderr
    assert plan.stdout == "" and plan.stderr.startswith("parkour-plan: error: ")
    assert plan.stderr.count("\n") == 1, plan.stderr
    for word in words:
        assert word in plan.stderr, plan.stderr


@pytest.mark.slow  # its kernels take about 20 s to generate on a cold cache
def test_n1_a_nan_impact_map_is_non_finite_input_in_the_plan_and_the_env(tmp_path):
    plan, (reward, terminated, failure) = _own_system(tmp_path, "heldnan")
    _plan_refused(plan, "impact 1: non_finite_input: a state, input or result is not finite",
                  "(state [0.0, -4.4", "E = 1)")
    assert terminated and failure == 1 and reward == -1.0  # the penalty, no NaN


@pytest.mark.slow  # its kernels take about 25 s to generate on a cold cache
def test_n3_a_guard_never_crossed_is_no_impact_in_the_plan_and_the_env(tmp_path):
    plan, (reward, terminated, failure) = _own_system(tmp_path, "heldnoguard")
    _plan_refused(plan, "impact 1: no_impact: the guard is not crossed within max_flight_time",
                  "(state [1.0, 0.0], E = 1)")
    assert terminated and failure == 2 and reward == -1.0


def test_n4_a_guard_only_flight_without_max_flight_time_is_named(tmp_path):
    plan, _ = _own_system(tmp_path, "heldnomft", env=False)
    _plan_refused(plan, "system 'heldnomft': a guard-only flight", "needs Parameter('max_flight_time'")


# -- P4, P5: planner options -------------------------------------------------------------------


@pytest.mark.parametrize("args, word", [
    (["--method", "newton", "--options", "max_trust_radius=-1"], "max_trust_radius"),
    (["--method", "newton", "--options", "initial_trust_radius=1e308"], "initial_trust_radius"),
    (["--method", "newton", "--options", "initial_trust_radius=5", "max_trust_radius=1"],
     "initial_trust_radius"),
    (["--options", "bogus=1"], "unknown option 'bogus'"),
    (["--method", "steepest", "--options", "max_step=nan"], "max_step"),
    (["--options", "max_step=0"], "max_step"),
    (["--method", "riccati"], "riccati"),
    (["--method", "ddp"], "ddp"),
    (["--n-impacts", "0"], "--n-impacts"),
    (["--x0", "1,2"], "x0 must be 4 finite numbers"),
    (["--x0", "nan,0,1,1"], "not finite"),
    (["--h", "1e308"], "1e+308"),
    (["--drag", "-1"], "--drag"),
    (["--angles", "1,2,3", "--n-impacts", "5"], "--angles"),
    (["--controls", "1e308,1e308,1e308,1e308", "--evaluate"], "impact 1"),
])
def test_p4_a_bad_plan_option_is_one_line_before_any_work(args, word, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_line("parkour-plan", ["--task", "climb", *args], capsys, word)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("args", [["--tol", "1e-300", "--maxiter", "100000000"],
                                  ["--maxiter", "99999999999999999999999"]])
def test_p5_an_unreachable_tolerance_stops_by_itself(args, capsys):
    start = time.perf_counter()
    code, out, err = run_main("parkour-plan", ["--task", "climb", "--json", *args], capsys)
    assert code == 0, err
    result = json.loads(out)
    assert all(math.isfinite(c) for c in result["controls"]) and math.isfinite(result["cost"])
    assert time.perf_counter() - start < 60


# -- PG1-PG3: a storage that does not answer ---------------------------------------------------


@pytest.fixture
def silent_postgres(request):
    """A localhost server that accepts and never answers (``"silent"``), or that answers the
    SSL/GSS requests with ``N`` and the startup with an MD5 authentication request, then goes
    silent (``"auth"``): ``(port, mode)``."""
    mode = request.param
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held, stop = [], threading.Event()

    def serve(connection):
        try:
            while not stop.is_set():
                head = connection.recv(8)
                if len(head) < 8:
                    return
                length, code = struct.unpack("!ii", head)
                if length == 8 and code in (80877103, 80877104):  # SSLRequest, GSSENCRequest
                    connection.sendall(b"N")
                    continue
                connection.recv(max(length - 8, 0))
                connection.sendall(b"R" + struct.pack("!ii", 12, 5) + b"salt")  # MD5 password
                while not stop.is_set() and connection.recv(4096):
                    pass
                return
        except OSError:
            return

    def accept():
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                connection = server.accept()[0]
            except OSError:
                continue
            held.append(connection)
            if mode == "auth":
                connection.settimeout(0.5)
                threading.Thread(target=serve, args=(connection,), daemon=True).start()

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield server.getsockname()[1], mode
    stop.set()
    thread.join()
    for connection in held:
        connection.close()
    server.close()


@pytest.mark.parametrize("silent_postgres", ["silent", "auth"], indirect=True)
def test_pg1_pg2_a_silent_storage_is_one_line_with_the_password_masked(silent_postgres, tmp_path,
                                                                      capsys, monkeypatch):
    pytest.importorskip("psycopg")
    port, _ = silent_postgres
    monkeypatch.setenv("PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT", "2")
    monkeypatch.chdir(tmp_path)
    start = time.perf_counter()
    err = one_line("parkour-tune", ["--task", "bounce", "--algo", "ppo", "--trials", "1", "--timesteps",
                                    "64", "--storage", f"postgresql://u:sekrit@127.0.0.1:{port}/db",
                                    "--out", "pg-silent"], capsys,
                   f"cannot open the storage postgresql+psycopg://u:***@127.0.0.1:{port}/db", "timeout")
    assert "sekrit" not in err and time.perf_counter() - start < 20
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("value", ["0", "-1", "abc", "1e9"])
def test_pg3_a_connect_timeout_of_zero_is_refused(value, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT", value)
    monkeypatch.chdir(tmp_path)
    one_line("parkour-compare", ["--storage", "postgresql://u:p@127.0.0.1:9/db", "--study", "s1",
                                 "--tasks", "bounce", "--out", "pgc"], capsys,
             f"PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT={value!r}: expected a number of seconds in (0, 86400]")
    assert os.listdir(tmp_path) == []


# -- R4, R4b: a model.zip whose central directory lies -----------------------------------------


def _lie_about_size(path: Path, entry: str, size: int) -> None:
    """Patch the central directory of ``path`` so that ``entry`` claims ``size`` bytes."""
    data = bytearray(path.read_bytes())
    name = entry.encode()
    at = data.find(b"PK\x01\x02")
    while at >= 0:
        name_length = struct.unpack_from("<H", data, at + 28)[0]
        if bytes(data[at + 46:at + 46 + name_length]) == name:
            struct.pack_into("<I", data, at + 24, size)  # uncompressed size
            path.write_bytes(bytes(data))
            return
        at = data.find(b"PK\x01\x02", at + 4)
    raise AssertionError(f"{entry} not in {path}")


@pytest.mark.parametrize("size, words", [
    (1000, ["model.zip: not a readable SB3 model", "Bad CRC-32 for file 'policy.pth'"]),
    (4294967295, ["policy.pth holds 4294967295 bytes, more than the", "refused"]),
])
def test_r4_r4b_a_model_zip_whose_directory_lies_is_refused(size, words, run1, tmp_path, capsys,
                                                           monkeypatch):
    run = tmp_path / "r4"
    shutil.copytree(run1, run)
    _lie_about_size(run / "model.zip", "policy.pth", size)
    monkeypatch.chdir(tmp_path)
    one_line("parkour-eval", [run, "--conditions", "nominal", "--no-figures", "--out", "e-r4"], capsys,
             *words)
    assert not (tmp_path / "e-r4").exists()


# -- V1-V5: the -v2 environments' inputs -------------------------------------------------------


def test_v1_v4_a_bad_action_seed_or_reset_option_of_a_v2_env_is_one_line():
    import gymnasium as gym

    env = gym.make("ParkourBot-Climb-v2")
    env.reset(seed=0)
    for action, message in [([math.nan], "action must be finite, got [nan]: entry [0] is nan"),
                            ([math.inf], "entry [0] is inf"), ([-math.inf], "entry [0] is -inf"),
                            (np.zeros(3), "action must have shape (1,), got shape (3,)"),
                            ([[1.0]], "got shape (1, 1)"), ([1 + 1j], "(complex)"), (["a"], "(text)"),
                            (None, "action must be real numbers, got None (object)"),
                            ([True], "(boolean)")]:
        with pytest.raises(ValueError) as err:
            env.step(action)
        assert message in str(err.value) and "\n" not in str(err.value), (action, str(err.value))
    for seed in (-1, 1.5, "abc"):
        with pytest.raises(ValueError, match=r"^a seed must be an integer >= 0 or None, got "):
            env.reset(seed=seed)
    env.reset(seed=2**64)
    for options, message in [({"x0": [math.nan, 0, 1, 1]}, "x0 must be finite"),
                             ({"x0": [1, 2]}, "x0 must have shape (4,), got shape (2,)"),
                             ({"bogus": 1}, "unknown reset option(s) ['bogus']; use energy_noise, "
                                            "start_noise, world, x0"),
                             ({"start_noise": -1}, "start_noise must be a finite number >= 0"),
                             ({"start_noise": math.nan}, "start_noise must be a finite number >= 0"),
                             ({"x0": [1e300, 0, 1, 1]}, "q1 = 1e+300 exceeds float32's range")]:
        with pytest.raises(ValueError) as err:
            env.reset(seed=0, options=options)
        assert message in str(err.value) and "\n" not in str(err.value), (options, str(err.value))
    env.close()


def test_v2_big_scalar_and_integer_actions_are_accepted():
    import gymnasium as gym

    env = gym.make("ParkourBot-Climb-v2")
    rewards = {}
    for name, action in [("huge", [1e30]), ("top", env.action_space.high), ("scalar", 0.5),
                         ("float", [0.5]), ("int", [1]), ("one", [1.0])]:
        env.reset(seed=0)
        rewards[name] = env.step(action)[1]
        assert math.isfinite(rewards[name])
    env.close()
    assert rewards["huge"] == rewards["top"] and rewards["scalar"] == rewards["float"]
    assert rewards["int"] == rewards["one"]


@pytest.mark.parametrize("kwargs, message", [
    ({"n_impacts": 10**6}, "n_impacts = 1000000 exceeds the cap of 100000 impacts"),
    ({"energy_noise": math.nan}, "energy_noise must be a finite number >= 0"),
    ({"penalty": -1e308}, "penalty must be a finite number >= 0"),
    ({"reward_scale": math.inf}, "reward_scale must be a finite number >= 0"),
])
def test_v5_a_bad_v2_keyword_is_refused_before_allocation(kwargs, message):
    import gymnasium as gym

    with pytest.raises(ValueError) as err:
        gym.make("ParkourBot-Climb-v2", **kwargs)
    assert message in str(err.value)
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"num_envs = 2097152 exceeds the cap .*about 2 GiB"):
        gym.make_vec("ParkourBot-Climb-v2", num_envs=2**21, vectorization_mode="vector_entry_point")
    assert time.perf_counter() - start < 5


# -- X1, X3, X6: the JAX API -------------------------------------------------------------------


def test_x1_an_unknown_id_or_keyword_of_the_jax_api_is_refused():
    pytest.importorskip("jax")
    import gymnasium as gym

    import parkour_gym.jax as pj

    with pytest.raises(gym.error.NameNotFound, match="ParkourBot-Nope"):
        pj.make("ParkourBot-Nope-v2")
    with pytest.raises(ValueError, match=r"^parkourbot: unknown parameter\(s\) \['bogus'\]; known: "):
        pj.make("ParkourBot-Climb-v2", bogus=1)


# the review's id is -v2, whose feasible map takes about 40 s to compile here: -v1 (8 s) runs
# the same step and failure code in the quick tests
@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v1",
                                    pytest.param("ParkourBot-Climb-v2", marks=pytest.mark.slow)])
def test_x3_a_nan_action_in_jit_step_is_flagged_not_silent(env_id):
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    import parkour_gym.jax as pj

    env, params = pj.func_env(env_id)
    key = jax.random.PRNGKey(0)
    _, state = env.reset(key, params)
    obs, state, reward, done, info = jax.jit(env.step)(key, state, jnp.array([jnp.nan]), params)
    assert bool(done) and int(info["failure"]) == 1  # non_finite
    # the penalty for the 6 impacts left, scaled: 30 x 6 x 0.1
    assert float(reward) == pytest.approx(-float(params.penalty) * 6 * float(params.reward_scale))
    assert np.isfinite(np.asarray(obs)).all()


def test_x6_the_jax_api_treats_a_module_id_as_gym_make_does(planted):
    pytest.importorskip("jax")
    import gymnasium as gym

    import parkour_gym.jax as pj

    marker = planted("held_x6")
    with pytest.raises(gym.error.NameNotFound, match="Evil"):
        pj.make("held_x6:Evil-v0")
    # a caller's own id, as gym.make takes it (its module imported); no id here is read from a file
    assert marker.exists()
    with pytest.raises(gym.error.NameNotFound, match="Evil"):
        gym.make("held_x6:Evil-v0")


# -- Y2: alias bombs through merge keys --------------------------------------------------------


def test_y2_an_alias_bomb_through_merge_keys_is_refused():
    from agents.common import safe_yaml

    text = "m0: &m0 {x: 1, y: [1, 2, 3, 4, 5, 6, 7, 8, 9]}\n"
    for level in range(1, 10):
        aliases = ", ".join(f"k{i}: *m{level - 1}" for i in range(10))
        text += f"m{level}: &m{level} {{<<: *m{level - 1}, {aliases}}}\n"
    start = time.perf_counter()
    with pytest.raises(safe_yaml.YAMLAliasBomb, match="expand past"):
        safe_yaml.load_yaml(text)
    assert time.perf_counter() - start < 5
