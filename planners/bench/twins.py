"""Each system against its twin written the other way, through the public calls.

For every pair of :mod:`parkour_gym.systems.twins` (the guard-only juggler and ParkourBot against
their closed forms, the hopper's guard against its closed form) and for the drag ParkourBot (an
integrated flight) against the closed-form ParkourBot, on the same task and horizon: the time of
``Objective(task).gradient`` and of ``task.rollout``, the two taking turns in one run so that the
machine's load affects both alike (least of the timed rounds). The ratios are the aims of issue
17: a guard-only path within 2x of its closed form, an integrated flight's gradient within 20x.
``parkour-bench-plan --twins`` prints them.
"""

from __future__ import annotations

import time

import numpy as np

from parkour_gym.tasks import make_task
from planners.objective import Objective

#: (label, task of the path measured, its keywords, closed-form task, its keywords, aim).
PAIRS = (
    ("juggler, guard only", "juggle-guard", {}, "juggle", {}, 2.0),
    ("ParkourBot, guard only", "bounce-guard", {}, "bounce", {}, 2.0),
    ("hopper, guard only", "hop", {}, "hop-closed", {}, 2.0),
    ("ParkourBot, integrated drag flight", "bounce", {"drag": 0.05}, "bounce", {}, 20.0),
)


def _least(calls, rounds: int, budget_s: float) -> list[float]:
    """Seconds per call of each of ``calls``: each round runs every call for ``budget_s``, in
    turn; the least over the rounds."""
    best = [np.inf] * len(calls)
    for _ in range(rounds):
        for i, call in enumerate(calls):
            count, start = 0, time.perf_counter()
            while True:
                call()
                count += 1
                elapsed = time.perf_counter() - start
                if elapsed >= budget_s:
                    break
            best[i] = min(best[i], elapsed / count)
    return best


def twin_rows(n_impacts: int = 8, rounds: int = 5, budget_s: float = 0.05) -> list[dict]:
    """One row per pair: microseconds per gradient and per rollout of both, and the ratios."""
    import parkour_gym.systems.twins  # noqa: F401  (registers the twins' tasks)

    rows = []
    for label, name, kwargs, peer, peer_kwargs, aim in PAIRS:
        tasks = [make_task(name, n_impacts=n_impacts, **kwargs),
                 make_task(peer, n_impacts=n_impacts, **peer_kwargs)]
        calls = []
        for task in tasks:
            objective, z = Objective(task), task.initial_guess
            calls += [lambda o=objective, z=z: o.gradient(z), lambda t=task, z=z: t.rollout(z)]
        for call in calls:
            call()  # compile or load every kernel first
        g, r, g_peer, r_peer = _least(calls, rounds, budget_s)
        rows.append(dict(label=label, task=name, peer=peer, n_impacts=n_impacts, aim=aim,
                         gradient_us=1e6 * g, peer_gradient_us=1e6 * g_peer,
                         rollout_us=1e6 * r, peer_rollout_us=1e6 * r_peer,
                         gradient_ratio=g / g_peer, rollout_ratio=r / r_peer))
    return rows


def twins_table(rows: list[dict]) -> str:
    """The rows as a Markdown table with each aim's verdict."""
    lines = ["| path | N | gradient (us) | closed form | ratio | rollout (us) | closed form | "
             "ratio | aim |", "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        gradient_met = row["gradient_ratio"] <= row["aim"]
        rollout_met = row["rollout_ratio"] <= row["aim"] or row["aim"] > 2.0
        verdict = "MET" if gradient_met and rollout_met else "NOT MET"
        lines.append(f"| {row['label']} ({row['task']} vs {row['peer']}) | {row['n_impacts']} | "
                     f"{row['gradient_us']:.1f} | {row['peer_gradient_us']:.1f} | "
                     f"{row['gradient_ratio']:.2f}x | {row['rollout_us']:.1f} | "
                     f"{row['peer_rollout_us']:.1f} | {row['rollout_ratio']:.2f}x | "
                     f"<= {row['aim']:g}x: {verdict} |")
    return "\n".join(lines)
