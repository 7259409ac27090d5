"""The third hostile review (issue 34), the JAX training cases: the ``--out`` lock of a live
``--backend jax`` run (J6), seed folders reported saved only once checked whole (J6), the seeds'
cap over all ranges and the progress lines (J2), SIGTERM and ``--resume`` of a JAX run (J3), the
``--resume`` of one JAX seed folder (J5b), a full disk in SB3 and JAX training (DF1, DF2).

Real subprocesses with this checkout on ``PYTHONPATH``; a full disk is an ``OSError(ENOSPC)``
raised by the model's writer at the chosen call (and, where a tmpfs can be mounted, a real one).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")
pytest.importorskip("stable_baselines3")

from parkour_gym.threads import JAX_DEVICES_VARIABLE  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), JAX_DEVICES_VARIABLE: "2"}
TRAIN = [sys.executable, "-m", "agents.training.train_cli"]
#: A tiny PPO on bounce: one 64-step rollout per update, an 8-unit net, one evaluation episode.
TINY = ["--task", "bounce", "--n-envs", "1", "--n-eval-episodes", "1", "--hyperparams", "n_steps=64",
        "batch_size=64", "policy_kwargs=dict(net_arch=[8])"]
#: The live run of J6/J3: 4000 updates, 20 chunks of 200 (a few seconds each).
LIVE_STEPS = 256_000


def run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([*args], cwd=ROOT, env=ENV, capture_output=True, text=True,
                          timeout=timeout)


def patched(code: str, *argv: str) -> subprocess.CompletedProcess:
    """``parkour-train argv`` in a child whose ``code`` ran first (a patched writer)."""
    program = (f"import errno, sys\n{code}\nfrom agents.training.train_cli import main\n"
               f"sys.argv = ['parkour-train']\nmain({list(argv)!r})\n")
    return run(sys.executable, "-c", program)


def error_line(done: subprocess.CompletedProcess, *needles: str) -> str:
    """The one ``parkour-train: error:`` line of a command that failed with status 2."""
    assert done.returncode == 2, done.stderr[-3000:]
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    lines = [line for line in done.stderr.splitlines() if line.startswith("parkour-train: error:")]
    assert len(lines) == 1, done.stderr[-3000:]
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def test_j2_the_seeds_cap_counts_every_range_before_any_work(tmp_path):
    for backend in ("jax", "sb3"):
        out = tmp_path / f"jxs-{backend}"
        done = run(*TRAIN, "--task", "bounce", "--backend", backend, "--seeds", "0-4095",
                   "4096-8191", "8192-12287", "--timesteps", "512", "--out", str(out), timeout=60)
        error_line(done, "12288 seeds in all", "at most 4096")
        assert done.stderr.count("\n") == 1 and not out.exists(), done.stderr
    from agents.training.jax_ppo import parse_seeds

    assert len(parse_seeds(["0-4095", "0-4095", "100"])) == 4096  # the same seeds twice: 4096


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """A 2-seed ``--backend jax`` run, once it logged its first env steps."""
    out = tmp_path_factory.mktemp("j6") / "jx3"
    proc = subprocess.Popen([*TRAIN, *TINY, "--backend", "jax", "--seeds", "0-1", "--timesteps",
                             str(LIVE_STEPS), "--out", str(out)], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 400
    log = out / "train.log"
    while not (log.is_file() and "env steps per seed" in log.read_text()):
        if proc.poll() is not None:
            pytest.fail(f"the run ended ({proc.returncode}): {proc.communicate()[1][-3000:]}")
        assert time.monotonic() < deadline, "no progress line in 400 s"
        time.sleep(0.1)
    yield out, proc
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


def test_j6_a_live_jax_run_holds_its_out_lock(live):
    out, proc = live
    log = (out / "train.log").read_text()
    plan = run(sys.executable, "-m", "planners.cli", "--task", "climb", "--out", str(out), "--force",
               timeout=300)
    assert plan.returncode == 2 and "Traceback" not in plan.stderr, plan.stderr
    assert plan.stderr.count("\n") == 1 and f"pid {proc.pid}" in plan.stderr, plan.stderr
    second = run(*TRAIN, "--task", "bounce", "--backend", "jax", "--seeds", "0", "--timesteps", "64",
                 "--out", str(out), "--force", timeout=300)
    error_line(second, "in use by another process", f"pid {proc.pid}")
    assert proc.poll() is None, "the live run must still be training"
    assert (out / "train.log").read_text().startswith(log)  # its folder was not replaced
    assert json.loads((out / ".parkour-gym.json").read_text())["kind"] == "seeds"


@pytest.fixture(scope="module")
def stopped(live):
    """The live run after SIGTERM: ``(out, returncode, stdout, stderr)``."""
    out, proc = live
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=300)
    return out, proc.returncode, stdout, stderr


def test_j3_sigterm_saves_every_seed_and_says_how_to_resume(stopped):
    out, code, _, stderr = stopped
    assert code == 143 and "Traceback" not in stderr, stderr[-3000:]
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("parkour-train: SIGTERM: training stopped at "), stderr[-3000:]
    assert f"continue with parkour-train --resume {out}" in last, last
    steps = int(last.split("stopped at ")[1].split()[0])
    assert 0 <= steps < LIVE_STEPS and steps % 64 == 0
    for seed in (0, 1):
        folder = out / f"seed-{seed}"
        assert summary(folder)["status"] == "interrupted" and summary(folder)["env_steps"] == steps
        assert (folder / "jax_state.npz").is_file() and (folder / "model.zip").is_file()
        assert f"saved {folder}: status interrupted" in stderr


def test_j2_progress_lines_on_stderr_and_in_train_log(stopped):
    out, _, _, stderr = stopped
    log = (out / "train.log").read_text()
    for phase in ("settings of 2 seeds resolved", "building the SB3 model", "compiling the updates",
                  "env steps per seed", "SIGTERM: stopping at", "saving 2 seeds (status interrupted)",
                  f"saved {out / 'seed-1'}"):
        assert phase in stderr and phase in log, phase


def test_j5b_one_jax_seed_folder_is_not_resumed_by_sb3(stopped):
    out = stopped[0]
    folder = out / "seed-0"
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    done = run(*TRAIN, "--resume", str(folder), "--timesteps", "1024", timeout=300)
    error_line(done, f"--resume {folder}: it was trained by the JAX backend",
               f"parkour-train --resume {out}")
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()} == before


def test_j3_resume_continues_every_seed_to_the_configured_timesteps(stopped):
    out = stopped[0]
    steps = summary(out / "seed-0")["env_steps"]
    done = run(*TRAIN, "--resume", str(out), timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"resuming at update {steps // 64}/4000" in done.stderr, done.stderr[-3000:]
    for seed in (0, 1):
        folder = out / f"seed-{seed}"
        result = summary(folder)
        assert result["status"] == "complete" and result["env_steps"] == LIVE_STEPS
        assert result["resumed"] == [{"from_env_steps": steps}]
        assert np.isfinite(result["final_eval_cost"])
        with np.load(folder / "learning_curve.npz") as data:
            assert data["mean_training_return"].shape == (LIVE_STEPS // 64,)
    again = run(*TRAIN, "--resume", str(out), timeout=300)
    error_line(again, f"{LIVE_STEPS} env steps already", "--timesteps")


def test_j6_a_seed_folder_is_reported_saved_only_once_checked_whole(tmp_path):
    """A seed folder that is not whole after its save (here: its model.zip taken away, as a
    later --force of another command did) is one line, never "saved"."""
    out = tmp_path / "jx"
    done = patched(
        "from agents.training import jax_ppo\n"
        "save = jax_ppo._save_seed\n"
        "def broken(folder, *args, **kwargs):\n"
        "    cost = save(folder, *args, **kwargs)\n"
        "    if folder.name == 'seed-1':\n"
        "        (folder / 'model.zip').unlink()\n"
        "    return cost\n"
        "jax_ppo._save_seed = broken\n",
        *TINY, "--backend", "jax", "--seeds", "0-1", "--timesteps", "128", "--out", str(out))
    error_line(done, f"{out / 'seed-1'} was not saved whole: it lacks model.zip")
    assert f"saved {out / 'seed-0'}" in done.stderr and f"saved {out / 'seed-1'}" not in done.stderr
    assert "seed-1" not in done.stdout


#: The model's writer, failing with ENOSPC from its ``n``-th call on.
FULL_AT = ("import stable_baselines3\n"
           "from stable_baselines3.common.base_class import BaseAlgorithm\n"
           "save, calls = BaseAlgorithm.save, []\n"
           "def full(self, path, *args, **kwargs):\n"
           "    calls.append(path)\n"
           "    if len(calls) >= {n}:\n"
           "        open(path, 'wb').write(b'PK half')\n"
           "        raise OSError(errno.ENOSPC, 'No space left on device')\n"
           "    return save(self, path, *args, **kwargs)\n"
           "BaseAlgorithm.save = full\n")


def test_df2_a_full_disk_keeps_the_whole_jax_seeds_and_removes_the_half_written(tmp_path):
    out = tmp_path / "jx"
    done = patched(FULL_AT.format(n=2), *TINY, "--backend", "jax", "--seeds", "0-3",
                   "--timesteps", "128", "--out", str(out))
    error_line(done, f"no space left on device while saving {out / 'seed-1'}",
               "kept 1 whole seed folder (seed-0)", "removed the half-written seed-1",
               "seed-2, seed-3 not saved")
    assert summary(out / "seed-0")["status"] == "complete"
    assert sorted(p.name for p in out.iterdir()) == [".parkour-gym.json", "seed-0", "train.log"]
    assert not list(out.rglob("*.tmp*"))


def test_df1_a_full_disk_in_sb3_training_keeps_its_last_checkpoint(tmp_path):
    from agents.common import run_folder

    out = tmp_path / "run"
    done = patched(FULL_AT.format(n=2), *TINY, "--timesteps", "192", "--eval-freq", "64",
                   "--checkpoint-every", "1", "--out", str(out))
    error_line(done, f"no space left on device while writing {out}: the run is not saved whole",
               "it keeps its last checkpoint (status checkpoint, 64 env steps)",
               f"parkour-train --resume {out}")
    assert run_folder.run_status(out) == "checkpoint" and summary(out)["env_steps"] == 64
    assert not list(out.rglob("*.tmp*"))


def test_df1_a_real_full_disk_is_one_line(tmp_path):
    """The review's reproduction on a 160 KiB tmpfs (root only)."""
    full = tmp_path / "full"
    full.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(full)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.strip() or 'not root'})")
    try:
        done = run(*TRAIN, "--task", "bounce", "--timesteps", "512", "--hyperparams", "n_steps=64",
                   "batch_size=64", "--n-envs", "1", "--out", str(full / "run"), timeout=600)
        error_line(done, f"no space left on device while writing {full / 'run'}")
        assert not list(full.rglob("*.tmp*"))
    finally:
        subprocess.run(["umount", str(full)], check=True)
