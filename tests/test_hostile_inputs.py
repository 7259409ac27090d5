"""The hostile campaign of issue 18, the inputs' part: bombs (YAML aliases, oversized zip
entries), a storage that never answers, memory estimated before anything is allocated, and
files of the wrong types or shapes. Each case fails before any work, in one line."""

from __future__ import annotations

import json
import socket
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.common import envs, models, safe_yaml
from agents.common import run_folder as run_files

#: Nine levels of nine aliases: 9**9 nodes when expanded.
ALIAS_BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{b}: &{b} [{', '.join([f'*{a}'] * 9)}]\n" for a, b in zip("abcdefgh", "bcdefghi", strict=True))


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


def _copy(run_folder: Path, tmp_path: Path) -> Path:
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(run_folder, out)
    return out


# -- 1. bombs ----------------------------------------------------------------------------------


def test_a_yaml_alias_bomb_is_refused_at_once():
    start = time.perf_counter()
    with pytest.raises(safe_yaml.YAMLAliasBomb, match="expand past"):
        safe_yaml.load_yaml(ALIAS_BOMB)
    with pytest.raises(safe_yaml.YAMLAliasBomb, match="inside the node it names"):
        safe_yaml.load_yaml("a: &a [1, *a]\n")
    assert time.perf_counter() - start < 2
    # a few aliases, as yaml.safe_dump writes for a shared object, still load
    shared = {"p": 1}
    assert safe_yaml.load_yaml(yaml.safe_dump({"a": shared, "b": shared})) == {"a": shared, "b": shared}


def test_an_alias_bomb_under_policy_kwargs_is_one_line_of_parkour_eval(run_folder, tmp_path):
    folder = _copy(run_folder, tmp_path)
    config = (folder / "config.yaml").read_text()
    bomb = "\n".join("  " + line for line in ALIAS_BOMB.splitlines())
    (folder / "config.yaml").write_text(config + "bomb:\n" + bomb + "\n")
    with pytest.raises(run_files.RunFolderError, match=r"config.yaml: not valid YAML \(its aliases expand"):
        models.load_run(folder)


def test_junk_entries_of_a_model_zip_are_never_read(run_folder, tmp_path, monkeypatch):
    folder = _copy(run_folder, tmp_path)
    with zipfile.ZipFile(folder / "model.zip", "a", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("junk1.pth", b"\0" * (8 * 2**20))
    opened = []
    real = zipfile.ZipFile.open

    def spy(self, name, *args, **kwargs):
        opened.append(getattr(name, "filename", name))
        return real(self, name, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "open", spy)
    model, _, _ = models.load_run(folder)
    assert opened == ["policy.pth", "pytorch_variables.pth"]
    assert model.policy is not None


def test_an_oversized_policy_entry_is_refused_from_the_zip_directory(run_folder, tmp_path):
    folder = _copy(run_folder, tmp_path)
    path = folder / "model.zip"
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist() if name != "policy.pth"}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
        archive.writestr("policy.pth", b"\0" * (16 * 2**20))  # 16 MiB, 16 kB compressed
    with pytest.raises(run_files.RunFolderError, match=r"policy.pth holds 16777216 bytes, more than"):
        models.load_run(folder)


# -- 2. a storage that does not answer ---------------------------------------------------------


@pytest.fixture
def silent_server():
    """A TCP server on localhost that accepts every connection and never replies."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held, stop = [], threading.Event()

    def accept():
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield server.getsockname()[1]
    stop.set()
    thread.join()
    for connection in held:
        connection.close()
    server.close()


def test_parkour_tune_against_a_silent_storage_fails_in_one_line(silent_server, tmp_path,
                                                                 monkeypatch, capsys):
    from agents.training import tune

    monkeypatch.setenv("PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT", "2")
    start = time.perf_counter()
    with pytest.raises(SystemExit) as exit_:
        tune.main(["--task", "bounce", "--algo", "ppo", "--trials", "1", "--timesteps", "64",
                   "--storage", f"postgresql://u@127.0.0.1:{silent_server}/db",
                   "--out", str(tmp_path / "tune")])
    assert exit_.value.code == 2
    assert time.perf_counter() - start < 15
    err = capsys.readouterr().err.strip()
    assert err.startswith("parkour-tune: error: cannot open the storage") and "\n" not in err
    assert "timeout" in err
    assert not (tmp_path / "tune").exists()


def test_storage_timeouts_are_documented_defaults_and_overridable(monkeypatch):
    from agents.training import tune

    assert tune.storage_timeouts() == (tune.CONNECT_TIMEOUT, tune.STATEMENT_TIMEOUT)
    monkeypatch.setenv("PARKOUR_GYM_STORAGE_STATEMENT_TIMEOUT", "5")
    args = tune.engine_kwargs("postgresql+psycopg://u@h/db")["connect_args"]
    assert args["options"] == "-c statement_timeout=5000"
    assert args["connect_timeout"] == tune.CONNECT_TIMEOUT
    monkeypatch.setenv("PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT", "never")
    with pytest.raises(ValueError, match="PARKOUR_GYM_STORAGE_CONNECT_TIMEOUT='never'"):
        tune.engine_kwargs("postgresql+psycopg://u@h/db")


# -- 3. memory estimated before anything is allocated ------------------------------------------


@pytest.mark.parametrize("n_impacts", [10**6, 10**7, 10**8])
def test_a_huge_horizon_is_refused_from_the_argument_on_every_path(n_impacts):
    import gymnasium as gym

    from parkour_gym.tasks import make_task

    start = time.perf_counter()
    message = rf"n_impacts = {n_impacts} exceeds the cap of 100000 impacts \(its task alone would take about"
    with pytest.raises(ValueError, match=message):
        make_task("bounce", n_impacts=n_impacts)
    with pytest.raises(ValueError, match=message):
        gym.make("ParkourBot-Bounce-v1", n_impacts=n_impacts)
    with pytest.raises(ValueError, match=message):
        envs.make_env("climb", {"n_impacts": n_impacts})
    assert time.perf_counter() - start < 5


def test_the_horizon_cap_is_overridable(monkeypatch):
    from parkour_gym.tasks import check_count

    monkeypatch.setenv("PARKOUR_GYM_MAX_IMPACTS", "10")
    assert check_count(10) == 10
    with pytest.raises(ValueError, match="cap of 10 impacts"):
        check_count(11)
    monkeypatch.setenv("PARKOUR_GYM_MAX_IMPACTS", "-3")
    with pytest.raises(ValueError, match="PARKOUR_GYM_MAX_IMPACTS='-3'"):
        check_count(1)


def test_parkour_plan_refuses_a_huge_horizon_in_one_line():
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "planners.cli", "--task", "bounce", "--n-impacts",
                           "100000000"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert "n_impacts = 100000000 exceeds the cap" in done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_a_billion_sub_environments_are_refused_before_anything_is_made():
    import gymnasium as gym

    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"num_envs = 1000000000 exceeds the cap of \d+ sub-environments "
                                         r"\(they would take about"):
        gym.make_vec("ParkourBot-Bounce-v1", num_envs=10**9, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="num_envs must be a positive integer, got 1000000000.0"):
        gym.make_vec("ParkourBot-Bounce-v1", num_envs=1e9, vectorization_mode="vector_entry_point")
    assert time.perf_counter() - start < 5


@pytest.mark.parametrize("key, value", [("n_envs", 10**9), ("timesteps", 10**13), ("seed", -1),
                                        ("n_envs", "8"), ("timesteps", 1.5)])
def test_integer_settings_of_a_config_are_checked_on_reading(run_folder, tmp_path, key, value):
    folder = _copy(run_folder, tmp_path)
    config = yaml.safe_load((folder / "config.yaml").read_text())
    (folder / "config.yaml").write_text(yaml.safe_dump({**config, key: value}))
    with pytest.raises(run_files.RunFolderError, match=rf"config.yaml: {key} must be an integer in"):
        run_files.read_config(folder)


def test_a_huge_horizon_in_a_config_is_refused_on_reading(run_folder, tmp_path):
    folder = _copy(run_folder, tmp_path)
    config = yaml.safe_load((folder / "config.yaml").read_text())
    (folder / "config.yaml").write_text(yaml.safe_dump({**config, "env_kwargs": {"n_impacts": 10**7}}))
    with pytest.raises(run_files.RunFolderError, match=r"config.yaml: env_kwargs.n_impacts = 10000000 "
                                                  "exceeds the cap"):
        run_files.read_config(folder)


# -- 4. wrong types or shapes -------------------------------------------------------------------


@pytest.mark.parametrize("key, value, message", [
    ("env_steps", "many", "env_steps must be an integer"),
    ("final_eval_cost", [1], "final_eval_cost must be a number"),
    ("status", "done", "status must be one of"),
    ("task", 3, "task must be a string"),
])
def test_summary_fields_of_the_wrong_type_are_named(run_folder, tmp_path, key, value, message):
    folder = _copy(run_folder, tmp_path)
    summary = json.loads((folder / "summary.json").read_text())
    (folder / "summary.json").write_text(json.dumps({**summary, key: value}))
    with pytest.raises(run_files.RunFolderError, match=rf"summary.json: {message}"):
        run_files.read_summary(folder)


@pytest.mark.parametrize("arrays, message", [
    ({"timesteps": np.array(["a"]), "results": np.zeros((1, 2)), "ep_lengths": np.zeros((1, 2))},
     "timesteps must hold numbers"),
    ({"timesteps": np.arange(3), "results": np.zeros((2, 2)), "ep_lengths": np.zeros((2, 2))},
     r"timesteps must have shape \(E,\) and results \(E, episodes\)"),
    ({"timesteps": np.arange(2), "results": np.zeros((2, 2)), "ep_lengths": np.zeros((2, 3))},
     "ep_lengths has shape"),
])
def test_an_evaluation_history_of_the_wrong_shape_is_named(tmp_path, arrays, message):
    np.savez(tmp_path / "evaluations.npz", **arrays)
    with pytest.raises(run_files.RunFolderError, match=rf"evaluations.npz: {message}"):
        run_files.load_evaluations(tmp_path)
    assert run_files.load_evaluations(tmp_path / "none") is None


class _Buffer:
    """The arrays of an SB3 replay buffer that :func:`agents.common.run_folder.load_replay_buffer` fills."""

    def __init__(self, size=4):
        self.buffer_size, self.pos, self.full = size, 0, False
        for name in run_files.REPLAY_ARRAYS:
            setattr(self, name, np.zeros((size, 1, 2)))


@pytest.mark.parametrize("pos, full, rows, message", [
    (7, False, 3, r"pos must be an integer in \[0, 4\), got 7"),
    (-1, False, 3, r"pos must be an integer in \[0, 4\)"),
    (1, "yes", 3, "full must be a boolean"),
    (3, False, 2, r"observations has shape \(2, 1, 2\); pos 3 and full False .* need 3 rows"),
])
def test_a_replay_buffer_out_of_range_is_refused(tmp_path, pos, full, rows, message):
    path = tmp_path / "replay_buffer.npz"
    np.savez(path, pos=np.int64(pos), full=np.array(full),
             **{name: np.ones((rows, 1, 2)) for name in run_files.REPLAY_ARRAYS})
    buffer = _Buffer()
    with pytest.raises(run_files.RunFolderError, match=rf"replay_buffer.npz: {message}"):
        run_files.load_replay_buffer(buffer, path)
    assert buffer.pos == 0 and not buffer.observations.any()  # nothing half-filled


def test_a_good_replay_buffer_loads_and_a_missing_one_is_said(tmp_path):
    path = tmp_path / "replay_buffer.npz"
    np.savez(path, pos=np.int64(3), full=np.bool_(False),
             **{name: np.ones((3, 1, 2)) for name in run_files.REPLAY_ARRAYS})
    buffer = _Buffer()
    run_files.load_replay_buffer(buffer, path)
    assert buffer.pos == 3 and buffer.observations[:3].all() and not buffer.observations[3].any()
    with pytest.raises(run_files.RunFolderError, match="replay buffer is missing"):
        run_files.load_replay_buffer(_Buffer(), tmp_path / "none.npz")


@pytest.mark.parametrize("seed", [-1, "abc", [0, "x", 2], True])
def test_vector_env_seeds_must_be_non_negative_integers(seed):
    import gymnasium as gym

    envs = gym.make_vec("ParkourBot-Bounce-v1", num_envs=3, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="seed") as info:
        envs.reset(seed=seed)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("key, value", [("n_steps", 10**9), ("buffer_size", 10**12)])
def test_sb3_arguments_it_would_allocate_at_once_are_bounded_first(key, value):
    from agents.training.hyperparameters import check_sb3_kwargs

    algo = "ppo" if key == "n_steps" else "sac"
    with pytest.raises(ValueError, match=rf"{key} must be in \[1, \d+\], got {value}"):
        check_sb3_kwargs(algo, {key: value})


def test_an_alias_bomb_in_a_search_space_is_one_line(tmp_path):
    from agents.training.tune import load_search_space

    path = tmp_path / "space.yml"
    path.write_text(ALIAS_BOMB)
    with pytest.raises(ValueError, match=r"space.yml: its aliases expand past") as info:
        load_search_space(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text, message", [("{not json", "not valid JSON"),
                                           ("[1, 2]", "expected a JSON object of settings")])
def test_a_corrupt_tune_json_is_named_in_one_line(tmp_path, text, message):
    from agents.training.tune import FOLDER_KIND, SETTINGS_FILE, check_folder, make_folder

    out = make_folder(tmp_path / "tune", FOLDER_KIND, SETTINGS_FILE, {"task": "bounce"})
    (out / SETTINGS_FILE).write_text(text)
    with pytest.raises(ValueError, match=rf"{SETTINGS_FILE}: {message}") as info:
        check_folder(out, FOLDER_KIND, SETTINGS_FILE, {"task": "bounce"})
    assert "\n" not in str(info.value)
