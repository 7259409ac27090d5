"""The hostile campaign's runs part: a resumed off-policy run without its replay buffer, SB3's
logger folder in ``$TMPDIR``, a diverging run, absurd episode counts, ``--out`` paths the OS
cannot follow and a ``$MINARI_DATASETS_PATH`` nobody can write in. Each case is one line
(``prog: error: ...``, exit 2), before any work."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pytest

from agents.common import run_folder
from agents.training.train import TrainConfig, TrainingDiverged, train
from parkour_gym import files


def _one_line_error(capsys, main, argv, prog: str) -> str:
    """Run ``main(argv)``; it must exit 2 with one ``prog: error: ...`` line on stderr."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{prog}: error: ") and err.count("\n") == 1, err
    return err


def _tiny(out: Path, algo: str, **overrides) -> TrainConfig:
    hyperparams = {"n_envs": 1, "policy_kwargs": {"net_arch": [8]}}
    if algo == "ppo":
        hyperparams.update(n_steps=32, batch_size=32, n_epochs=1)
    else:
        hyperparams.update(learning_starts=8, batch_size=8, buffer_size=1000)
    hyperparams.update(overrides.pop("hyperparams", {}))
    return TrainConfig(task="bounce", algo=algo, timesteps=overrides.pop("timesteps", 64),
                       eval_freq=0, n_eval_episodes=1, out=str(out), hyperparams=hyperparams,
                       **overrides)


# -- 1. --resume of an off-policy run whose replay buffer is gone --------------------------------


def test_resume_without_the_replay_buffer_is_refused_in_one_line(tmp_path, capsys):
    from agents.training.train_cli import main

    folder = train(_tiny(tmp_path / "sac", "sac", timesteps=32))
    assert (folder / run_folder.REPLAY_BUFFER_FILE).is_file()  # every saved off-policy run has one
    (folder / run_folder.REPLAY_BUFFER_FILE).unlink()
    before = json.loads((folder / run_folder.SUMMARY_FILE).read_text())
    err = _one_line_error(capsys, main, ["--resume", str(folder), "--timesteps", "64"], "parkour-train")
    assert "replay_buffer.npz" in err and "missing" in err
    assert json.loads((folder / run_folder.SUMMARY_FILE).read_text()) == before  # nothing trained


# -- 2. SB3's default logger makes $TMPDIR/SB3-<time> ----------------------------------------------


def test_training_leaves_nothing_in_tmpdir(tmp_path, monkeypatch):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    assert tempfile.gettempdir() == str(tmp)
    train(_tiny(tmp_path / "ppo", "ppo"))
    assert [p.name for p in tmp.iterdir() if p.name.startswith("SB3-")] == []


def test_verbose_training_still_prints_sb3s_table(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    train(_tiny(tmp_path / "ppo", "ppo", verbose=1))
    assert "total_timesteps" in capsys.readouterr().out
    assert not list(tmp_path.glob("SB3-*"))


# -- 3. a diverging run ----------------------------------------------------------------------------


def test_a_diverging_run_is_saved_marked_diverged_and_exits_2(tmp_path, capsys):
    from agents.training.train_cli import main

    out = tmp_path / "div"
    err = _one_line_error(capsys, main, [
        "--task", "bounce", "--algo", "ppo", "--timesteps", "512", "--eval-freq", "0",
        "--n-eval-episodes", "1", "--out", str(out), "--no-progress", "--hyperparams",
        "learning_rate=100000.0", "n_steps=32", "batch_size=32", "n_envs=1"], "parkour-train")
    assert "diverged" in err
    summary = json.loads((out / run_folder.SUMMARY_FILE).read_text())
    assert summary["status"] == "diverged" and run_folder.run_status(out) == "diverged"
    assert (out / run_folder.MODEL_FILE).is_file() and run_folder.read_summary(out)["status"] == "diverged"
    err = _one_line_error(capsys, main, ["--resume", str(out), "--timesteps", "1024"], "parkour-train")
    assert "diverged" in err


def test_train_raises_training_diverged(tmp_path):
    with pytest.raises(TrainingDiverged, match="diverged at"):
        train(_tiny(tmp_path / "div", "ppo", timesteps=512, hyperparams={"learning_rate": 1e5}))
    assert run_folder.run_status(tmp_path / "div") == "diverged"


# -- 4. absurd episode counts ------------------------------------------------------------------------


@pytest.mark.parametrize("count", ["10000000000000", "1000001"])
def test_eval_refuses_an_episode_count_beyond_the_cap(tmp_path, capsys, count):
    from agents.evaluation.episodes import MAX_EPISODES
    from agents.evaluation.evaluate import main

    out = tmp_path / "eval"
    err = _one_line_error(capsys, main, ["planner", "--tasks", "bounce", "--n-episodes", count,
                                         "--out", str(out)], "parkour-eval")
    assert "--n-episodes" in err and str(MAX_EPISODES) in err
    assert not out.exists()


def test_eval_accepts_the_cap_itself_as_a_count():
    from agents.evaluation.episodes import MAX_EPISODES
    from agents.evaluation.evaluate import build_parser

    assert build_parser().parse_args(["planner", "--n-episodes", str(MAX_EPISODES),
                                      "--out", "x"]).n_episodes == MAX_EPISODES


def test_dataset_refuses_an_episode_count_beyond_the_cap(tmp_path, capsys, monkeypatch):
    from agents.data.datasets import main
    from agents.evaluation.episodes import MAX_EPISODES

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "ds"))
    err = _one_line_error(capsys, main, ["--env", "ParkourBot-Bounce-v1", "--policy", "random",
                                         "--episodes", "10000000000000", "--dataset-id", "test/x-v0"],
                          "parkour-dataset")
    assert "--episodes" in err and str(MAX_EPISODES) in err
    assert not tmp_path.joinpath("ds").exists() and list(tmp_path.iterdir()) == []


# -- 5. --out paths the OS cannot follow ---------------------------------------------------------------


def _loop(tmp_path: Path) -> Path:
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    return tmp_path / "a"


@pytest.mark.parametrize("make", ["loop", "self", "inside-loop", "long", "long-parent"])
def test_new_folder_refuses_a_path_the_os_cannot_follow(tmp_path, make):
    if make == "self":
        (tmp_path / "me").symlink_to("me")
        path, why = tmp_path / "me", "loop of symbolic links"
    elif make in ("loop", "inside-loop"):
        path = _loop(tmp_path) / ("sub" if make == "inside-loop" else "")
        why = "loop of symbolic links"
    else:
        path = tmp_path / ("x" * 300) / ("sub" if make == "long-parent" else "")
        why = "longer than the file system allows"
    with pytest.raises(files.RunExistsError, match=why) as info:
        files.check_output(path)
    assert "\n" not in str(info.value)
    with pytest.raises(files.RunExistsError, match=why):
        files.new_folder(path)


def test_a_dangling_link_as_out_is_refused(tmp_path):
    (tmp_path / "gone").symlink_to(tmp_path / "nowhere")
    with pytest.raises(files.RunExistsError, match="symbolic link to a missing"):
        files.new_folder(tmp_path / "gone")
    assert not (tmp_path / "nowhere").exists()


def test_eval_refuses_a_looping_or_overlong_out_in_one_line(tmp_path, capsys):
    from agents.evaluation.evaluate import main

    for out, why in ((_loop(tmp_path), "loop"), (tmp_path / ("y" * 300), "longer than")):
        err = _one_line_error(capsys, main, ["planner", "--tasks", "bounce", "--n-episodes", "1",
                                             "--out", str(out)], "parkour-eval")
        assert why in err


# -- 6. a $MINARI_DATASETS_PATH nobody can write in --------------------------------------------------


def _dataset_argv() -> list[str]:
    return ["--env", "ParkourBot-Bounce-v1", "--policy", "random", "--episodes", "1",
            "--dataset-id", "test/x-v0", "--quiet"]


def _flown(monkeypatch) -> list:
    """Make flying an episode a recorded failure of the test."""
    from agents.data import datasets

    flown = []
    monkeypatch.setattr(datasets, "collect", lambda *a, **k: flown.append(a) or pytest.fail("flew"))
    return flown


@pytest.mark.parametrize("where", ["file", "under-file", "proc", "proc-sub", "empty", "blank", "loop"])
def test_dataset_refuses_an_unwritable_datasets_path_before_flying(tmp_path, capsys, monkeypatch, where):
    from agents.data.datasets import main

    (tmp_path / "afile").write_text("x")
    value = {"file": str(tmp_path / "afile"), "under-file": str(tmp_path / "afile" / "ds"),
             "proc": "/proc", "proc-sub": "/proc/datasets", "empty": "", "blank": "  ",
             "loop": str(_loop(tmp_path) if where == "loop" else "")}[where]
    monkeypatch.setenv("MINARI_DATASETS_PATH", value)
    flown = _flown(monkeypatch)
    err = _one_line_error(capsys, main, _dataset_argv(), "parkour-dataset")
    assert "MINARI_DATASETS_PATH" in err
    assert flown == []


def test_dataset_refuses_a_read_only_datasets_path(tmp_path, capsys, monkeypatch):
    from agents.data.datasets import main

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "ro"))
    (tmp_path / "ro").mkdir()

    def read_only(*args, **kwargs):  # (root writes through chmod 555: the refusal, simulated)
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    flown = _flown(monkeypatch)
    err = _one_line_error(capsys, main, _dataset_argv(), "parkour-dataset")
    assert "Read-only file system" in err and flown == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in a chmod 555 folder")
def test_dataset_refuses_a_chmod_read_only_datasets_path(tmp_path, capsys, monkeypatch):
    from agents.data.datasets import main

    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "ro"))
    try:
        err = _one_line_error(capsys, main, _dataset_argv(), "parkour-dataset")
    finally:
        (tmp_path / "ro").chmod(0o755)
    assert "cannot write" in err


def test_a_writable_datasets_path_passes_the_check(tmp_path, monkeypatch):
    from agents.data.datasets import check_datasets_root

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "new" / "ds"))
    assert check_datasets_root() == tmp_path / "new" / "ds"
    assert list(tmp_path.iterdir()) == []  # nothing left behind, nothing created
