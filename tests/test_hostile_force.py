"""The third hostile review (issue 34): ``--force`` never deletes an input of its command nor a
live run inside its target; two writers of one folder, the loser refused before its work; a
refusal leaves no folder behind; ``parkour-compare --noise-levels`` capped, and a folder of other
settings refused. Each case is the review's reproduction, small."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from parkour_gym.cli import ArgumentParser
from parkour_gym.files import LOCK_FILE, RunExistsError, check_output, new_folder, note_argument_inputs

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
TINY = ["--task", "bounce", "--timesteps", "64", "--n-envs", "1", "--eval-freq", "0",
        "--hyperparams", "n_steps=64", "batch_size=64", "policy_kwargs=dict(net_arch=[8])"]


@pytest.fixture(autouse=True)
def _no_inputs_left():
    """The inputs a test's command line names go with it (as with the process of a command)."""
    yield
    note_argument_inputs([])


def run(module: str, *args, env=None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=ROOT,
                          env=env or ENV, capture_output=True, text=True, timeout=timeout)


def one_line_error(done, prog: str, *needles: str) -> None:
    assert done.returncode == 2, (done.returncode, done.stderr[-3000:])
    assert done.stderr.startswith(f"{prog}: error: ") and done.stderr.count("\n") == 1, done.stderr
    for needle in needles:
        assert needle in done.stderr, done.stderr


def plan_folder(folder: Path) -> Path:
    """A folder as ``parkour-plan --out`` leaves it (a marker and result.json)."""
    new_folder(folder, kind="plan")
    (folder / "result.json").write_text("{}\n")
    return folder


def hold(folder: Path) -> subprocess.Popen:
    """A live process holding ``folder``'s lock, as a running training does."""
    proc = subprocess.Popen(
        [sys.executable, "-c", "import time\nfrom parkour_gym.files import folder_lock\n"
         f"with folder_lock({str(folder)!r}, 'parkour-train'):\n    print('held', flush=True)\n"
         "    time.sleep(600)\n"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


# -- E3: --force and the --import module's own folder ---------------------------------------------


@pytest.mark.parametrize("how", ["file", "dotted"])
def test_force_refuses_a_target_holding_the_import_module_and_its_data(tmp_path, how):
    out = plan_folder(tmp_path / "out3")
    module = out / "mysys_e3.py"  # reads a data file beside it at import, as sysdef.py does
    module.write_text("from pathlib import Path\n"
                      "GAIN = float((Path(__file__).parent / 'gain.txt').read_text())\n")
    (out / "gain.txt").write_text("1.0\n")
    env = ENV if how == "file" else {**ENV, "PYTHONPATH": f"{ROOT}{os.pathsep}{out}"}
    done = run("planners.cli", "--import", module if how == "file" else "mysys_e3",
               "--task", "climb", "--out", out, "--force", env=env)
    one_line_error(done, "parkour-plan", "is, contains or lies inside the input", "mysys_e3.py")
    assert sorted(p.name for p in out.iterdir()) == [".parkour-gym.json", "gain.txt", "mysys_e3.py",
                                                     "result.json"]
    assert (out / "result.json").read_text() == "{}\n"  # nothing planned, nothing replaced


# -- E4: --force and the --conf-file it reads -------------------------------------------------------


def test_train_force_refuses_a_target_holding_its_conf_file(tmp_path):
    out = plan_folder(tmp_path / "out4")
    conf = out / "my-ppo.yml"
    conf.write_text((ROOT / "agents" / "hyperparams" / "ppo.yml").read_text())
    done = run("agents.training.train_cli", *TINY, "--conf-file", conf, "--out", out, "--force")
    one_line_error(done, "parkour-train", "is, contains or lies inside the input", "my-ppo.yml")
    assert conf.read_text() == (ROOT / "agents" / "hyperparams" / "ppo.yml").read_text()
    assert not (out / "model.zip").exists()


def test_every_path_a_command_line_names_is_an_input_whatever_its_option(tmp_path):
    """The one place: an option added tomorrow (here ``--table``, and a ``KEY=FILE`` value) is an
    input without a word of its own; the outputs (``--out``, ``--force``'s) are not."""
    out = plan_folder(tmp_path / "out")
    (out / "table.csv").write_text("a,b\n")
    parser = ArgumentParser(prog="demo")
    parser.add_argument("--table")
    parser.add_argument("--pairs", nargs="*")
    parser.add_argument("--out")
    parser.add_force_option()
    for argv in (["--table", str(out / "table.csv")], ["--pairs", f"x={out / 'table.csv'}"]):
        parser.parse_args([*argv, "--out", str(out), "--force"])
        with pytest.raises(RunExistsError, match="lies inside the input"):
            check_output(out, force=True)
    parser.parse_args(["--table", str(tmp_path / "elsewhere.csv"), "--out", str(out), "--force"])
    check_output(out, force=True)  # nothing of the command line inside: --force may replace it


def test_dataset_force_refuses_a_dataset_holding_an_input(tmp_path, monkeypatch):
    from agents.data import datasets

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "ds"))
    path = datasets.dataset_path("tests/x-v0")
    (path / "run").mkdir(parents=True)
    monkeypatch.setattr(datasets, "written_here", lambda folder: True)
    note_argument_inputs([path / "run"])  # as --policy PATH/run would
    with pytest.raises(datasets.DatasetError, match="lies inside the input"):
        datasets.check_target("tests/x-v0", force=True)
    assert (path / "run").is_dir()


# -- E5: --force and a live run inside its target ---------------------------------------------------


def test_force_refuses_a_target_holding_a_live_locked_run(tmp_path):
    out = plan_folder(tmp_path / "E5")
    live = out / "live"
    live.mkdir()
    (live / "evaluations.npz").write_bytes(b"keep me")
    proc = hold(live)
    try:
        done = run("planners.cli", "--task", "climb", "--out", out, "--force")
        one_line_error(done, "parkour-plan", "live inside it is in use by another process",
                       f"pid {proc.pid}")
        assert (live / "evaluations.npz").read_bytes() == b"keep me"
        assert (out / "result.json").read_text() == "{}\n"
    finally:
        proc.kill()
        proc.wait()
    # the holder is dead: its lock file is stale, and --force replaces the folder
    assert (live / LOCK_FILE).exists()
    check_output(out, force=True)


# -- F2: two parkour-plan --out F2 in the same second -------------------------------------------------


def test_two_plans_of_one_folder_at_once_one_writes_the_other_is_refused_in_one_line(tmp_path):
    out = tmp_path / "F2"
    command = [sys.executable, "-m", "planners.cli", "--task", "climb", "--out", str(out)]
    procs = [subprocess.Popen(command, cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(proc.wait(timeout=300), *proc.communicate()) for proc in procs]
    codes = sorted(code for code, _, _ in results)
    assert codes == [0, 2], [(code, err[-2000:]) for code, _, err in results]
    code, _, err = next(r for r in results if r[0] == 2)
    assert err.startswith("parkour-plan: error: ") and err.count("\n") == 1, err
    assert "in use by another process (pid" in err or "already exists" in err, err
    assert json.loads((out / "result.json").read_text())["task"] == "climb"


# -- m1, m2, im-*: a failure after the folder was taken leaves nothing behind --------------------------


def test_a_training_that_fails_building_its_model_leaves_no_folder(tmp_path, monkeypatch):
    """m1/m2: the rollout buffer or the network cannot be allocated (here: raised for it)."""
    from agents.training import train, train_cli

    def no_memory(*args, **kwargs):
        raise MemoryError("Unable to allocate 36.0 GiB for an array with shape (1048576, 1024, 9)")

    monkeypatch.setattr(train, "_model", no_memory)
    with pytest.raises(MemoryError):
        train_cli.main([*TINY, "--out", str(tmp_path / "m1")])
    assert not (tmp_path / "m1").exists()


def test_an_imitation_that_fails_after_taking_its_folder_leaves_no_folder(tmp_path, monkeypatch):
    """im-*: the dataset (or anything else) refused after the run folder was made."""
    from agents.data import imitation

    def refuse(*args, **kwargs):
        raise ValueError("dataset test/importerr-v0: its env spec's entry point is not ...")

    monkeypatch.setattr(imitation, "dagger", refuse)
    with pytest.raises(ValueError, match="entry point"):
        imitation.main(["--task", "bounce", "--episodes", "1", "--iterations", "1",
                        "--gradient-steps", "1", "--out", str(tmp_path / "im-x")])
    assert not (tmp_path / "im-x").exists()


def test_a_plan_that_fails_after_taking_its_folder_leaves_no_folder(tmp_path, capsys, monkeypatch):
    from planners import cli

    def fails(*args, **kwargs):
        assert (tmp_path / "p").is_dir()  # taken before the work
        raise ValueError("the planner refuses this")

    monkeypatch.setattr(cli, "plan", fails)
    assert cli.main(["--task", "climb", "--out", str(tmp_path / "p")]) == 2
    assert "the planner refuses this" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


# -- K3: parkour-compare --backend jax --noise-levels ---------------------------------------------------


def test_compare_caps_the_number_of_noise_levels_before_any_work(tmp_path):
    from agents.evaluation.crossover import MAX_NOISE_LEVELS

    levels = ",".join(f"{i / 1000:g}" for i in range(MAX_NOISE_LEVELS + 1))
    start = time.perf_counter()
    done = run("agents.evaluation.compare", "--backend", "jax", "--tasks", "bounce", "--seeds", "0-1",
               f"--noise-levels={levels}", "--n-episodes", "2", "--out", tmp_path / "cx1", timeout=120)
    one_line_error(done, "parkour-compare", f"at most {MAX_NOISE_LEVELS} levels",
                   f"got {MAX_NOISE_LEVELS + 1}")
    assert time.perf_counter() - start < 60
    assert not (tmp_path / "cx1").exists()


def test_compare_refuses_to_continue_a_folder_of_other_noise_levels(tmp_path, capsys):
    from agents.evaluation import compare, crossover

    out = tmp_path / "cx1"
    settings = {"tasks": ["bounce"], "seeds": [0, 1], "noise_levels": [0.0, 0.01],
                "timesteps": None, "n_episodes": 2, "start_noise": 0.0}
    new_folder(out, kind="crossover")
    (out / crossover.SETTINGS_FILE).write_text(json.dumps(settings))
    (out / "evaluation.json").write_text("the results of levels 0 and 0.01\n")
    with pytest.raises(SystemExit) as stop:
        compare.main(["--backend", "jax", "--tasks", "bounce", "--seeds", "0-1",
                      "--noise-levels=0,0.5,1", "--n-episodes", "2", "--out", str(out)])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("parkour-compare: error: ") and err.count("\n") == 1, err
    assert "noise_levels: [0.0, 0.01] there, [0.0, 0.5, 1.0] now" in err and "--force" in err
    assert (out / "evaluation.json").read_text() == "the results of levels 0 and 0.01\n"
    assert sorted(p.name for p in out.iterdir()) == [".parkour-gym.json", crossover.SETTINGS_FILE,
                                                     "evaluation.json"]

