"""The agents' console scripts: each imports its command lazily, so that a missing extra is one
line naming the extra to install, never a traceback.

``parkour-train``, ``parkour-eval``, ``parkour-compare``, ``parkour-imitate``,
``parkour-dataset`` and ``parkour-tune`` point here; ``python -m agents.<module>`` runs a command
without this guard.
"""

from __future__ import annotations

import importlib
import sys

from parkour_gym.cli import console

#: Top-level module -> the extra that installs it.
EXTRAS = {
    "yaml": "agents", "torch": "agents", "stable_baselines3": "agents", "tqdm": "agents",
    "rich": "agents", "matplotlib": "agents", "rl_zoo3": "zoo", "minari": "datasets",
    "h5py": "datasets", "optuna": "sweeps", "psycopg": "sweeps",
}


def run(prog: str, module: str) -> None:
    """Import ``agents.<module>`` and run its ``main``; a missing extra, met on import or later
    (a command that imports an extra only when it needs it), exits 2 with one line."""
    try:
        code = console(importlib.import_module(f"agents.{module}").main)()
    except ModuleNotFoundError as exc:
        top = (exc.name or "").split(".")[0]
        if top not in EXTRAS:
            raise
        print(f"{prog}: error: needs the '{EXTRAS[top]}' extra (module {top!r} is missing): "
              f"pip install \"parkour-gym[{EXTRAS[top]}]\"", file=sys.stderr)
        raise SystemExit(2) from None
    sys.exit(code)


def train() -> None:
    run("parkour-train", "train_cli")


def evaluate() -> None:
    run("parkour-eval", "evaluate")


def compare() -> None:
    run("parkour-compare", "compare")


def imitate() -> None:
    run("parkour-imitate", "imitation")


def dataset() -> None:
    run("parkour-dataset", "datasets")


def tune() -> None:
    run("parkour-tune", "tune")
