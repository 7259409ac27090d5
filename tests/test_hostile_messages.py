"""The third hostile review (issue 34), inputs and messages: a task id taken by a plugin, npz
bombs and npy headers that lie, YAML and JSON nested past a depth bound, a definition whose
equations hold ``zoo``, a dataset's foreign entry point, and one-line messages that named the
wrong reason. Each case is the review's reproduction: one line naming what is wrong, exit status
2, before any work, nothing lost or executed."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from agents.common import envs, models, safe_yaml
from agents.common import run_folder as run_files

ROOT = Path(__file__).resolve().parent.parent


def python(*args, cwd: Path, env: dict | None = None, timeout: float = 300):
    """``python args`` with this worktree first on ``PYTHONPATH`` (never the installed scripts)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def one_line(proc, prog: str) -> str:
    """The one ``prog: error: ...`` line of a command that exited 2."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), proc.stderr[-2000:]
    return lines[0]


def in_process_error(capsys, main, argv, prog: str) -> str:
    """``main(argv)`` in this process: exit 2 and one ``prog: error: ...`` line on stderr."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2, err
    assert err.startswith(f"{prog}: error: ") and err.count("\n") == 1, err
    return err.strip()


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A small PPO run folder of the bounce task."""
    from stable_baselines3 import PPO

    folder = run_files.new_run_folder(tmp_path_factory.mktemp("runs") / "ppo")
    model = PPO("MlpPolicy", envs.make_env("bounce"), n_steps=32, batch_size=32,
                policy_kwargs={"net_arch": [8]})
    models.save_run(folder, model, {"task": "bounce", "algo": "ppo", "seed": 0},
                    {"task": "bounce", "algo": "ppo", "seed": 0, "env_steps": 0, "wall_time": 0.0,
                     "final_eval_cost": 1.0})
    return folder


def _copy(run_folder: Path, tmp_path: Path, name: str = "copy") -> Path:
    out = tmp_path / name
    shutil.copytree(run_folder, out)
    return out


def _eval_error(capsys, folder: Path, out: Path) -> str:
    from agents.evaluation.evaluate import main

    error = in_process_error(capsys, main, [folder, "--conditions", "nominal", "--no-figures",
                                            "--n-episodes", 1, "--out", out], "parkour-eval")
    assert not out.exists()  # refused before the output folder is made
    return error


# -- C11: a task id already taken --------------------------------------------------------------

TAKE_CLIMB = """
from parkour_gym.systems.parkourbot import make_parkourbot_task
from parkour_gym.tasks import TaskEntry, register_task, task_entry

old = task_entry("climb")


def make(name, **kwargs):
    kwargs.setdefault("h", 0.30)
    return make_parkourbot_task(name, **kwargs)


register_task(TaskEntry("climb", make, old.env_id, old.entry_point, old.vector_entry_point,
                        old.spec){replace})
"""


COSTS = '(lambda task: f"{task.cost(task.initial_guess):.6g}")'


def _cost(task) -> str:
    return f"{task.cost(task.initial_guess):.6g}"


def test_a_module_that_takes_a_built_in_task_id_is_refused_naming_both(tmp_path):
    (tmp_path / "takeclimb.py").write_text(TAKE_CLIMB.format(replace=""))
    error = one_line(python("-m", "planners.cli", "--import", "./takeclimb.py", "--task", "climb",
                            "--json", cwd=tmp_path), "parkour-plan")
    assert ("--import ./takeclimb.py: TaskTakenError: task 'climb' is already registered by "
            "parkour_gym.systems.parkourbot; ") in error and "replace=True" in error


def test_a_plugin_or_the_import_variable_taking_an_id_is_a_warning_and_the_built_in_stays(tmp_path):
    """The same module loaded by PARKOUR_GYM_IMPORT and by an installed entry point: one
    PluginWarning line each, and ``climb`` (and gym.make of its id) is still the built-in."""
    site = tmp_path / "site"
    (site / "takeplug-0.1.dist-info").mkdir(parents=True)
    (site / "takeplug.py").write_text(TAKE_CLIMB.format(replace=""))
    (site / "takeplug-0.1.dist-info" / "METADATA").write_text("Name: takeplug\nVersion: 0.1\n")
    (site / "takeplug-0.1.dist-info" / "entry_points.txt").write_text(
        "[parkour_gym.systems]\ntake = takeplug\n")
    (tmp_path / "takeclimb.py").write_text(TAKE_CLIMB.format(replace=""))
    script = ("import gymnasium as gym, parkour_gym\n"
              f"print({COSTS}(parkour_gym.make_task('climb')),"
              f" {COSTS}(gym.make('ParkourBot-Climb-v0').unwrapped.task))\n")
    proc = python("-W", "ignore::DeprecationWarning", "-c", script, cwd=tmp_path,
                  env={"PYTHONPATH": f"{ROOT}{os.pathsep}{site}",
                       "PARKOUR_GYM_IMPORT": str(tmp_path / "takeclimb.py")})
    assert proc.returncode == 0, proc.stderr
    from parkour_gym.systems.parkourbot import make_parkourbot_task

    built_in, taken = (_cost(make_parkourbot_task("climb", h=h)) for h in (0.15, 0.30))
    assert built_in != taken and proc.stdout.split() == [built_in] * 2
    lines = [line for line in proc.stderr.splitlines() if "Warning" in line and "out of date" not in line]
    assert len(lines) == 2 and all("PluginWarning" in line for line in lines), proc.stderr
    assert "plugin 'take' (takeplug) failed to load: TaskTakenError: task 'climb'" in lines[0]
    assert "PARKOUR_GYM_IMPORT: --import" in lines[1] and "already registered by" in lines[1]


def test_replace_true_replaces_with_one_warning_and_re_registration_is_idempotent(tmp_path):
    (tmp_path / "replaceclimb.py").write_text(TAKE_CLIMB.format(replace=", replace=True"))
    script = """
import importlib, sys
import gymnasium as gym
from parkour_gym import make_task, tasks
from parkour_gym.plugins import import_systems
import_systems(["./replaceclimb.py"])
cost = lambda task: f"{task.cost(task.initial_guess):.6g}"
print(cost(make_task("climb")), cost(gym.make("ParkourBot-Climb-v0").unwrapped.task))
importlib.reload(sys.modules["parkour_gym.systems.hopper"])  # the package registers "hop" again
print(tasks.task_entry("hop").build.__module__)
"""
    proc = python("-W", "ignore::DeprecationWarning", "-c", script, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    from parkour_gym.systems.parkourbot import make_parkourbot_task

    taken = _cost(make_parkourbot_task("climb", h=0.30))
    assert proc.stdout.split() == [taken, taken, "parkour_gym.systems.hopper"]
    lines = [line for line in proc.stderr.splitlines() if "Warning" in line and "out of date" not in line]
    assert len(lines) == 1 and ("replaceclimb replaces the task 'climb' of "
                                "parkour_gym.systems.parkourbot") in lines[0], proc.stderr


# -- C1, B28, C12, B2: --import and --conf-file name the real reason ---------------------------


def test_import_of_a_folder_or_a_device_says_what_it_is(tmp_path):
    (tmp_path / "dirmod").mkdir()
    (tmp_path / "dirmod" / "__init__.py").write_text("")
    error = one_line(python("-m", "planners.cli", "--import", "./dirmod", "--task", "climb",
                            "--evaluate", cwd=tmp_path), "parkour-plan")
    assert error.endswith(f"--import ./dirmod: {tmp_path / 'dirmod'} is a folder, not a .py file")
    error = one_line(python("-m", "planners.cli", "--import", "/dev/zero", "--task", "climb",
                            cwd=tmp_path), "parkour-plan")
    assert error.endswith("--import /dev/zero: /dev/zero is not a regular file")


@pytest.mark.parametrize("path, reason", [("/dev/zero", "is not a regular file"),
                                          (".", "is a folder, not a file")])
def test_conf_file_of_a_device_or_a_folder_says_what_it_is(tmp_path, capsys, path, reason):
    from agents.training.train_cli import main

    error = in_process_error(capsys, main, ["--task", "bounce", "--conf-file", path, "--timesteps", 64,
                                            "--out", tmp_path / "b28"], "parkour-train")
    assert error.endswith(f"--conf-file {path}: {reason}")
    assert not (tmp_path / "b28").exists()


@pytest.mark.parametrize("library, command", [
    ("optuna", ["agents.training.tune", "--task", "bounce", "--algo", "ppo", "--trials", 1,
                "--timesteps", 64, "--out", "c12"]),
    ("minari", ["agents.data.datasets", "--env", "ParkourBot-Climb-v1", "--policy", "random",
                "--episodes", 1, "--dataset-id", "test/shadow-v0"]),
])
def test_an_import_file_named_like_an_installed_library_is_refused_at_import(tmp_path, library, command):
    (tmp_path / "shadow").mkdir()
    (tmp_path / "shadow" / f"{library}.py").write_text("open('ran', 'w').close()\n")
    module, *args = command
    prog = {"optuna": "parkour-tune", "minari": "parkour-dataset"}[library]
    proc = python("-m", module, "--import", f"./shadow/{library}.py", *args,
                  cwd=tmp_path, env={"MINARI_DATASETS_PATH": str(tmp_path / "datasets")})
    error = one_line(proc, prog)
    assert (f"--import ./shadow/{library}.py: its module name {library!r} is the installed module "
            f"{library} (") in error and error.endswith("which it would hide; rename the file")
    assert not (tmp_path / "ran").exists() and not (tmp_path / "c12").exists()


def test_a_plugin_calling_sys_exit_at_import_is_a_warning_and_help_still_works(tmp_path):
    site = tmp_path / "site"
    (site / "brokenplug-0.1.dist-info").mkdir(parents=True)
    (site / "brokenplug.py").write_text("import sys\nsys.exit('brokenplug: missing licence file')\n")
    (site / "brokenplug-0.1.dist-info" / "METADATA").write_text("Name: brokenplug\nVersion: 0.1\n")
    (site / "brokenplug-0.1.dist-info" / "entry_points.txt").write_text(
        "[parkour_gym.systems]\nexits = brokenplug\n")
    env = {"PYTHONPATH": f"{ROOT}{os.pathsep}{site}"}
    for args in (["-m", "planners.cli", "--help"], ["-m", "agents.evaluation.evaluate", "--help"],
                 ["-c", "import parkour_gym; print('imported')"]):
        proc = python(*args, cwd=tmp_path, env=env)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip(), args
        assert proc.stderr.strip().splitlines() == [
            "parkour_gym:0: PluginWarning: the parkour_gym.systems plugin 'exits' (brokenplug) failed "
            "to load: it called sys.exit('brokenplug: missing licence file') at import"], proc.stderr
    error = one_line(python("-m", "planners.cli", "--import", site / "brokenplug.py", "--task", "climb",
                            cwd=tmp_path), "parkour-plan")
    assert error.endswith("brokenplug.py: it called sys.exit('brokenplug: missing licence file') at import")


# -- Y3, Y4, R1: YAML and JSON nested past the depth bound -------------------------------------


@pytest.mark.parametrize("text", [
    "x: " + "[" * 50000 + "]" * 50000,                    # Y3: lists, no alias
    "x: " + "{a: " * 20000 + "1" + "}" * 20000,           # Y4: mappings
    "x:\n" + "".join(" " * (i + 1) + "-\n" for i in range(2000)),  # block sequences
])
def test_yaml_nested_past_the_bound_is_a_yaml_error(text):
    bound = safe_yaml.MAX_YAML_DEPTH
    with pytest.raises(safe_yaml.YAMLTooDeep, match=f"deeper than MAX_YAML_DEPTH = {bound}"):
        safe_yaml.load_yaml(text)
    nested = "x: " + "[" * (safe_yaml.MAX_YAML_DEPTH - 1) + "]" * (safe_yaml.MAX_YAML_DEPTH - 1)
    assert safe_yaml.load_yaml(nested)["x"] is not None  # up to the bound still loads


def test_a_deep_config_yaml_is_one_line_of_parkour_eval(run_folder, tmp_path, capsys):
    folder = _copy(run_folder, tmp_path, "fake1")
    (folder / "config.yaml").write_text("task: bounce\nalgo: ppo\nx: " + "[" * 50000 + "]" * 50000)
    error = _eval_error(capsys, folder, tmp_path / "y3a")
    assert error.endswith(f"fake1/config.yaml: not valid YAML (it nests deeper than MAX_YAML_DEPTH = "
                          f"{safe_yaml.MAX_YAML_DEPTH} levels; refused)")


def test_a_deep_conf_file_is_one_line_of_parkour_train(tmp_path, capsys):
    from agents.training.train_cli import main

    (tmp_path / "deep.yml").write_text("x: " + "[" * 50000 + "]" * 50000)
    error = in_process_error(capsys, main, ["--task", "bounce", "--conf-file", tmp_path / "deep.yml",
                                            "--timesteps", 64, "--out", tmp_path / "y3b"], "parkour-train")
    assert "deep.yml: not valid YAML (it nests deeper than MAX_YAML_DEPTH" in error
    assert not (tmp_path / "y3b").exists()


def test_a_deep_summary_json_is_one_line_of_parkour_eval(run_folder, tmp_path, capsys):
    folder = _copy(run_folder, tmp_path, "r1")
    (folder / "summary.json").write_text(json.dumps({"task": "bounce", "algo": "ppo"})[:-1]
                                         + ', "extra": ' + "[" * 200000 + "]" * 200000 + "}")
    error = _eval_error(capsys, folder, tmp_path / "e-r1")
    from parkour_gym.files import MAX_JSON_DEPTH

    assert error.endswith(f"r1/summary.json: not valid JSON (it nests 200001 levels deep, more than "
                          f"MAX_JSON_DEPTH = {MAX_JSON_DEPTH}; refused)")
    # brackets inside strings are not nesting
    (folder / "summary.json").write_text(json.dumps({"task": "bounce", "note": "[" * 500}))
    assert run_files.read_summary(folder)["note"] == "[" * 500


# -- R3, R2: npz bombs and npy headers that lie, refused before anything is allocated ----------


def _bomb(path: Path, arrays: dict, big: str, shape: tuple) -> None:
    """``np.savez``'s layout with the array ``big`` of ``shape`` float64 zeros written in chunks
    (deflated: a 256 MiB array is a file of a few hundred kB), without ever holding it whole."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w") as member:
                np.lib.format.write_array(member, np.asarray(array))
        with archive.open(f"{big}.npy", "w", force_zip64=True) as member:
            np.lib.format.write_array_header_1_0(
                member, {"descr": "<f8", "fortran_order": False, "shape": shape})
            chunk = bytes(2**20)
            for _ in range(int(np.prod(shape)) * 8 // len(chunk)):
                member.write(chunk)


def _lying(path: Path, arrays: dict, name: str, shape: tuple) -> None:
    """An npz whose ``name`` header declares ``shape`` float64 over 8 bytes of data."""
    with zipfile.ZipFile(path, "w") as archive:
        for key, array in arrays.items():
            with archive.open(f"{key}.npy", "w") as member:
                np.lib.format.write_array(member, np.asarray(array))
        with archive.open(f"{name}.npy", "w") as member:
            np.lib.format.write_array_header_1_0(
                member, {"descr": "<f8", "fortran_order": False, "shape": shape})
            member.write(bytes(8))


def _peak(call) -> int:
    """The most bytes Python and numpy held while ``call()`` ran (numpy reports to tracemalloc)."""
    tracemalloc.start()
    try:
        call()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_an_evaluations_npz_bomb_is_refused_before_it_is_read(run_folder, tmp_path, capsys):
    folder = _copy(run_folder, tmp_path, "r3")
    _bomb(folder / "evaluations.npz", {"timesteps": np.arange(2), "ep_lengths": np.ones((2, 2))},
          "results", (2, 2**24))  # 256 MiB uncompressed
    assert (folder / "evaluations.npz").stat().st_size < 2**20

    def refused():
        with pytest.raises(run_files.RunFolderError, match=(
                r"evaluations.npz: not a readable evaluation history \(its arrays hold 2684\d{5} bytes "
                r"uncompressed, more than the 67108864 bytes it can hold here; refused before reading\)$")):
            run_files.load_evaluations(folder)
    assert _peak(refused) < 2**22
    assert run_files.MAX_EVALUATIONS_BYTES == 2**26
    error = _eval_error(capsys, folder, tmp_path / "e-r3")
    assert "r3/evaluations.npz: not a readable evaluation history (its arrays hold" in error


def test_an_npy_header_that_lies_is_one_line(run_folder, tmp_path, capsys):
    folder = _copy(run_folder, tmp_path, "r2")
    _lying(folder / "evaluations.npz", {"timesteps": np.arange(2), "ep_lengths": np.ones((2, 2))},
           "results", (100000, 100000))
    error = _eval_error(capsys, folder, tmp_path / "e-r2")
    assert error.endswith("r2/evaluations.npz: not a readable evaluation history (its array 'results' "
                          "declares shape (100000, 100000) of float64, but its entry holds 8 bytes of "
                          "data; refused)")


class _Buffer:
    """The arrays of an SB3 replay buffer that ``load_replay_buffer`` fills."""

    def __init__(self, size=4):
        self.buffer_size, self.pos, self.full = size, 0, False
        for name in run_files.REPLAY_ARRAYS:
            setattr(self, name, np.zeros((size, 1, 2)))


def test_a_replay_buffer_bomb_or_lie_is_refused_before_it_is_read(tmp_path):
    small = {"pos": np.int64(0), "full": np.bool_(False)}
    small.update({name: np.zeros((0, 1, 2)) for name in run_files.REPLAY_ARRAYS[1:]})
    _bomb(tmp_path / "bomb.npz", small, "observations", (2**22, 1, 2))  # 64 MiB for a 4-row buffer
    buffer = _Buffer()

    def refused():
        with pytest.raises(run_files.RunFolderError, match=r"bomb.npz: not a readable replay buffer "
                           r"\(its arrays hold \d+ bytes uncompressed, more than the \d+ bytes"):
            run_files.load_replay_buffer(buffer, tmp_path / "bomb.npz")
    assert _peak(refused) < 2**22
    _lying(tmp_path / "lie.npz", small, "observations", (10**9, 1, 2))
    with pytest.raises(run_files.RunFolderError, match=r"its array 'observations' declares shape "
                       r"\(1000000000, 1, 2\) of float64, but its entry holds 8 bytes"):
        run_files.load_replay_buffer(buffer, tmp_path / "lie.npz")
    assert buffer.pos == 0 and not buffer.observations.any()


def test_a_bomb_in_the_dataset_work_folder_is_never_read(tmp_path):
    from agents.data import datasets

    _bomb(tmp_path / "episode-000000.npz", {}, "observations", (2**22, 8))  # 256 MiB
    (tmp_path / "episode-000000.json").write_text(json.dumps({"seed": 0, "record": {}}))
    assert _peak(lambda: datasets._kept_episodes(tmp_path, steps=6)) < 2**22
    assert datasets._kept_episodes(tmp_path, steps=6) == []  # flown again, not read


# -- N2: a definition whose equations hold zoo -------------------------------------------------

OWN_SYSTEM = ROOT / "docs" / "examples" / "own_system.py"


def _divzero(tmp_path: Path) -> Path:
    """docs/examples/own_system.py with ``duration = (...)/(g - g)`` (sympy: ``zoo*(...)``)."""
    text = OWN_SYSTEM.read_text()
    for old, new in (("(s.w + sp.sqrt(s.w**2 + 2 * s.g * s.z)) / s.g",
                      "(s.w + sp.sqrt(s.w**2 + 2 * s.g * s.z)) / (s.g - s.g)"),
                     ('"ball-apex"', '"divzero-apex"'), ("BouncingBall-Apex-v0", "Divzero-Apex-v0"),
                     ('name="bouncing-ball"', 'name="divzero"')):
        assert old in text
        text = text.replace(old, new)
    (tmp_path / "divzero.py").write_text(text)
    return tmp_path / "divzero.py"


def test_a_definition_holding_zoo_is_refused_naming_its_place(tmp_path):
    _divzero(tmp_path)
    cache = {"PARKOUR_GYM_CACHE": str(tmp_path / "cache")}
    error = one_line(python("-m", "planners.cli", "--import", "./divzero.py", "--task", "divzero-apex",
                            "--json", cwd=tmp_path, env=cache), "parkour-plan")
    assert error.endswith("system 'divzero': Equations.duration holds complex infinity (zoo: a division "
                          "by zero?): zoo*(w + sqrt(2*g*z + w**2))")
    proc = python("-c", "import gymnasium as gym\nfrom parkour_gym.plugins import import_systems\n"
                  "import_systems(['./divzero.py'])\ngym.make('Divzero-Apex-v0')\n", cwd=tmp_path, env=cache)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1].startswith(
        "ValueError: system 'divzero': Equations.duration holds complex infinity (zoo")
    assert not any((tmp_path / "cache").rglob("*.py"))  # nothing generated


# -- DS2: a dataset whose env spec's entry point is foreign ------------------------------------


def test_a_dataset_with_a_foreign_entry_point_is_one_line_before_any_work(tmp_path, capsys, monkeypatch):
    from types import SimpleNamespace

    from gymnasium.envs.registration import EnvSpec

    from agents.data import imitation

    dataset = SimpleNamespace(id="test/importerr-v0", env_spec=EnvSpec(
        "ParkourBot-Climb-v1", entry_point="nonexistent_xyz_mod:Env", kwargs={"task": "climb"}))
    monkeypatch.setattr(imitation, "load_dataset", lambda name: dataset)
    error = in_process_error(capsys, imitation.main, ["--dataset", "test/importerr-v0", "--algo", "bc",
                                                      "--task", "climb", "--out", tmp_path / "im"],
                             "parkour-imitate")
    import gymnasium as gym

    assert error.endswith("dataset test/importerr-v0: its env spec's entry point 'nonexistent_xyz_mod:Env' "
                          "is not the entry point of ParkourBot-Climb-v1 "
                          f"({gym.spec('ParkourBot-Climb-v1').entry_point!r}); it is never imported "
                          "(see parkour-imitate --help)")
    assert "nonexistent_xyz_mod" not in sys.modules and not (tmp_path / "im").exists()


# -- B7, B9, BE2: the reason given is the real one ---------------------------------------------


def test_env_kwargs_past_the_impact_cap_name_the_cap(run_folder, tmp_path, capsys):
    from agents.evaluation.evaluate import main

    error = in_process_error(capsys, main, [run_folder, "--env-kwargs", "n_impacts=1000000000",
                                            "--out", tmp_path / "b7"], "parkour-eval")
    assert "--env-kwargs n_impacts = 1000000000 exceeds the cap of 100000 impacts" in error
    assert "pass --env-kwargs" not in error and not (tmp_path / "b7").exists()


@pytest.mark.parametrize("dataset_id, why", [
    ("t/x-v0", "its namespace 't' must be at least 2 characters: letters, digits, -, _ and / "
               "(not at either end)"),
    ("test/a b-v0", "its name 'a b' must be letters, digits, - and _ (at least one)"),
    ("test/x-v", "it must end in -vVERSION (a number)"),
])
def test_a_bad_dataset_id_says_which_part_is_wrong(tmp_path, capsys, monkeypatch, dataset_id, why):
    from agents.data import datasets

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    error = in_process_error(capsys, datasets.main, ["--env", "ParkourBot-Climb-v1", "--policy", "random",
                                                     "--episodes", 1, "--dataset-id", dataset_id],
                             "parkour-dataset")
    assert error.endswith(f"bad dataset id {dataset_id!r}: {why}; the form is NAMESPACE/NAME-vVERSION, "
                          "e.g. parkourbot/climb/mpc-v0")
    assert datasets.check_dataset_id("tt/x-v0") == "tt/x-v0"  # what Minari accepts still passes


def test_an_empty_folder_after_a_label_is_refused_not_read_as_the_working_directory(tmp_path, capsys,
                                                                                      monkeypatch):
    from agents.evaluation.evaluate import main

    (tmp_path / "config.yaml").write_text("task: bounce\nalgo: ppo\n")  # would be read as "."
    (tmp_path / "model.zip").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    error = in_process_error(capsys, main, ["lbl=", "--out", "b2"], "parkour-eval")
    assert error.endswith("'lbl=' names no run folder after lbl= (give LABEL=FOLDER, a run folder or one "
                          "of planner, mpc, robust-mpc, adaptive-mpc)")
    assert not (tmp_path / "b2").exists()


# -- A4b: the documented own-system factory takes --controls -----------------------------------


def test_the_documented_own_system_takes_controls(tmp_path):
    proc = python("-m", "planners.cli", "--import", OWN_SYSTEM, "--task", "ball-apex", "--controls",
                  "1,1,1,1", "--evaluate", "--json", cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["controls"] == [1.0, 1.0, 1.0, 1.0] and out["method"] == "evaluate"
