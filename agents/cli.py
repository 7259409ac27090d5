"""The agents' console scripts: each imports its command lazily, so that a missing extra is one
line naming the extra to install, never a traceback.

``parkour-train``, ``parkour-eval``, ``parkour-compare``, ``parkour-imitate``,
``parkour-dataset``, ``parkour-tune`` and ``parkour-bench-train`` point here (``pyproject.toml``'s
``[project.scripts]``): the commands' one door, whatever folder their module lives in;
``python -m agents.<part>.<module>`` runs a command without this guard.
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


def run(prog: str, module: str, exit_code: bool = True) -> None:
    """Import ``agents.<module>`` (``training.train_cli``, ...) and run its ``main``; a missing
    extra, met on import or later (a command that imports an extra only when it needs it), exits
    2 with one line. ``exit_code=False``: ``main`` returns something else than an exit status."""
    try:
        code = console(importlib.import_module(f"agents.{module}").main)()
    except ModuleNotFoundError as exc:
        top = (exc.name or "").split(".")[0]
        if top not in EXTRAS:
            raise
        print(f"{prog}: error: needs the '{EXTRAS[top]}' extra (module {top!r} is missing): "
              f"pip install \"parkour-gym[{EXTRAS[top]}]\"", file=sys.stderr)
        raise SystemExit(2) from None
    sys.exit(code if exit_code else 0)


def train() -> None:
    run("parkour-train", "training.train_cli")


def evaluate() -> None:
    run("parkour-eval", "evaluation.evaluate")


def compare() -> None:
    run("parkour-compare", "evaluation.compare")


def imitate() -> None:
    run("parkour-imitate", "data.imitation")


def dataset() -> None:
    run("parkour-dataset", "data.datasets")


def tune() -> None:
    run("parkour-tune", "training.tune")


def bench_train() -> None:
    """``parkour-bench-train``: its ``main`` returns the result it wrote, not an exit code."""
    run("parkour-bench-train", "training.bench_train", exit_code=False)
