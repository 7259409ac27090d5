"""Every installed client on the ``-v2`` ids, each trained policy's ``J`` beside the planner's
and a uniform random policy's median (``python -m agents.clients``).

* :func:`references`: the two yardsticks of an id, each computed where the project computes it:
  the open-loop planner's nominal episode (:class:`~agents.evaluation.planner_policy.PlannerPolicy`
  flown by :func:`~agents.evaluation.episodes.run_episode`) and the median ``J`` of 1000 uniform
  random episodes that do not crash (:func:`agents.evaluation.crash_rates.random_episodes`);
* :func:`evaluate`: a client's policy on the id's nominal episode, deterministic, by the same
  :func:`~agents.evaluation.episodes.run_episode` (``J = -return / reward_scale``);
* :func:`train_and_evaluate`: one client, one id, one seed: ``run`` then :func:`evaluate`, a
  client's exception recorded as its outcome (a diverged client is a result, not a crash of
  the table).

``J`` is the nominal episode's cost, ``gym.make(env_id)`` with the id's own defaults and
``reset(seed=0)`` (the start state ``x0``, no noise).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents import clients
from parkour_gym.cli import ArgumentParser, fail, progress_line
from parkour_gym.files import atomic_write

#: The ids every client is run on.
ENV_IDS = ("ParkourBot-Climb-v2", "ParkourBot-Bounce-v2")
#: The default budget (env steps, impacts) per run: small, for a table in minutes.
DEFAULT_STEPS = 20000
#: Uniform random episodes behind the random policy's median ``J``.
RANDOM_EPISODES = 1000
#: The largest budget one run takes (a typo such as ``2e10`` is refused before any work).
MAX_STEPS = 10**8


class FunctionPolicy:
    """A client's policy (a callable ``obs -> action``) with SB3's ``predict``, for
    :func:`~agents.evaluation.episodes.run_episode`."""

    def __init__(self, policy: Callable[[np.ndarray], np.ndarray]):
        self.policy = policy

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return np.asarray(self.policy(obs), dtype=np.float32), state


def references(env_id: str) -> dict[str, float]:
    """``{"planner_J", "random_median_J"}`` of ``env_id`` (see the module's docstring)."""
    import gymnasium as gym

    from agents.evaluation.crash_rates import random_episodes
    from agents.evaluation.episodes import run_episode
    from agents.evaluation.planner_policy import PlannerPolicy

    env = gym.make(env_id)
    planner = run_episode(env, PlannerPolicy(env, mode="open_loop"), seed=0)
    env.close()
    return {"planner_J": planner["cost"],
            "random_median_J": random_episodes(env_id, RANDOM_EPISODES)["median_J"]}


def evaluate(env_id: str, policy: Callable[[np.ndarray], np.ndarray]) -> dict[str, Any]:
    """``{"J", "failure"}``: ``policy`` on ``env_id``'s nominal episode (``failure``: the reason
    the episode ended early, or ``None``)."""
    import gymnasium as gym

    from agents.evaluation.episodes import run_episode

    env = gym.make(env_id)
    try:
        record = run_episode(env, FunctionPolicy(policy), seed=0)
    finally:
        env.close()
    return {"J": record["cost"], "failure": record["failure"]}


def train_and_evaluate(client: str, env_id: str, steps: int, seed: int) -> dict[str, Any]:
    """Client ``client`` trained on ``env_id`` for ``steps`` steps with ``seed``, evaluated.

    Returns:
        ``{"client", "env_id", "seed", "steps", "train_s", "J", "failure", "error"}``:
        ``train_s`` the seconds of training and the episode; ``J`` ``None`` and ``error`` the
        exception's type and first line where either raised (a policy gone NaN, whose action
        the env refuses).
    """
    module = clients.load(client)
    row: dict[str, Any] = {"client": client, "env_id": env_id, "seed": seed, "steps": steps,
                           "J": None, "failure": None, "error": None}
    start = time.perf_counter()
    try:
        row.update(evaluate(env_id, module.run(env_id, steps, seed)))
    except Exception as exc:  # noqa: BLE001  (a client's own failure is its result)
        lines = str(exc).strip().splitlines() or [""]
        row["error"] = f"{type(exc).__name__}: {lines[0]}"
    row["train_s"] = time.perf_counter() - start
    return row


def _steps(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"--steps: {text!r} is not an integer") from None
    if not 0 < value <= MAX_STEPS:
        raise ValueError(f"--steps must be in 1..{MAX_STEPS}, got {value}")
    return value


def _ratio(value: float | None, reference: float) -> str:
    return "-" if value is None or reference == 0 else f"{value / reference:.3g}x"


def table(rows: list[dict], refs: dict[str, dict]) -> list[str]:
    """The markdown table of ``rows`` against ``refs`` (env id -> :func:`references`)."""
    lines = ["| client | env id | seed | steps | J | J / planner's | J / random median | train s |",
             "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        ref = refs[row["env_id"]]
        shown = row["error"] or (f"{row['J']:.3g}" + (f" ({row['failure']})" if row["failure"] else ""))
        lines.append(f"| {row['client']} | {row['env_id']} | {row['seed']} | {row['steps']} | {shown} | "
                     f"{_ratio(row['J'], ref['planner_J'])} | {_ratio(row['J'], ref['random_median_J'])} | "
                     f"{row['train_s']:.0f} |")
    return lines


def main(argv: list[str] | None = None) -> None:
    prog = "python -m agents.clients"
    parser = ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", default=None,
                        help=f"comma list of {', '.join(clients.CLIENTS)} (default: every installed one)")
    parser.add_argument("--steps", default=str(DEFAULT_STEPS), help="env steps (impacts) per run")
    parser.add_argument("--seeds", default="0-2", help="seeds, e.g. 0-2 or 0,3")
    parser.add_argument("--out", default=None, help="also write the results as JSON to this file")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    args = parser.parse_args(argv)
    try:
        from agents.training.jax_ppo import parse_seeds

        steps, seeds = _steps(args.steps), parse_seeds([args.seeds])
        if args.clients is None:
            names = [name for name in clients.CLIENTS if clients.missing(name) is None]
            skipped = {name: clients.missing(name) for name in clients.CLIENTS if name not in names}
        else:
            names = clients.check_clients([n.strip() for n in args.clients.split(",") if n.strip()])
            if not names:
                raise ValueError("--clients: give at least one client")
            for name in names:
                if clients.missing(name) is not None:
                    raise ValueError(f"client {name} cannot run: {clients.missing(name)}")
            skipped = {}
        if args.out is not None:
            out = Path(args.out)
            if out.exists() and not args.force:
                raise ValueError(f"--out {out} exists; pass --force to replace it")
            if not out.parent.is_dir():
                raise ValueError(f"--out {out}: {out.parent} is not a folder")
    except ValueError as exc:
        fail(prog, str(exc))
    for name, reason in skipped.items():
        progress_line(f"skipped {name}: {reason}")
    if not names:
        fail(prog, "no client is installed (see --help)")
    refs = {}
    for env_id in ENV_IDS:
        refs[env_id] = references(env_id)
        progress_line(f"{env_id}: planner J {refs[env_id]['planner_J']:.4g}, uniform random median J "
                      f"{refs[env_id]['random_median_J']:.4g}")
    rows = []
    for name in names:
        for env_id in ENV_IDS:
            for seed in seeds:
                row = train_and_evaluate(name, env_id, steps, seed)
                rows.append(row)
                progress_line(f"{name} {env_id} seed {seed}: "
                              f"{row['error'] or format(row['J'], '.4g')} ({row['train_s']:.0f} s)")
    print("\n".join(table(rows, refs)))
    if args.out is not None:
        result = {"steps": steps, "seeds": seeds, "references": refs, "runs": rows, "skipped": skipped}
        atomic_write(args.out, json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.out}", file=sys.stderr)
