"""RL Baselines3 Zoo's PPO, run as its own command::

    python -m rl_zoo3.train --algo ppo --env ENV_ID --gym-packages parkour_gym -n STEPS \\
        --seed SEED --log-folder TMP

No ``--conf-file``: RL Zoo reads its own ``hyperparams/ppo.yml``, which has no entry for the
project's ids and gives its ``default`` (``{n_timesteps: 1e6, policy: MlpPolicy}``: SB3's
defaults; ``-n`` sets the budget). The final model is read back from the run folder by
:func:`agents.training.zoo.load_zoo_run` (weights only, never unpickled).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agents.clients import not_installed

NAME = "zoo"


def missing() -> str | None:
    return not_installed("rl_zoo3", "stable_baselines3", install="pip install -e '.[agents,zoo]'")


def command(env_id: str, steps: int, seed: int, log_folder: str | Path) -> list[str]:
    """The ``rl_zoo3.train`` command line of a run."""
    return [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", env_id,
            "--gym-packages", "parkour_gym", "-n", str(steps), "--seed", str(seed),
            "--log-folder", str(log_folder)]


def run(env_id: str, steps: int, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """RL Zoo's ``default`` PPO entry trained ``steps`` steps; the final model's deterministic
    ``predict``. RL Zoo's own output is kept back.

    Raises:
        RuntimeError: if ``rl_zoo3.train`` exits non-zero (its last line of output named).
    """
    from agents.training.zoo import load_zoo_run

    with tempfile.TemporaryDirectory() as logs:
        done = subprocess.run(command(env_id, steps, seed, logs), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
        if done.returncode != 0:
            last = (done.stdout.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"rl_zoo3.train exited with {done.returncode}: {last}")
        (folder,) = Path(logs, "ppo").glob(f"{env_id}_*")
        model = load_zoo_run(folder)[0]
    return lambda obs: model.predict(obs, deterministic=True)[0]
