"""Configuration plots in the style of the paper's Figs. 3 and 4.

One drawing routine, :func:`draw_configuration`, serves the paper figures, the planner's and
agents' trajectory plots and the environments' ``render``. matplotlib is imported lazily; it
comes with the ``plot`` extra (``pip install "parkour-gym[plot]"``).
"""

from __future__ import annotations

import numpy as np

from parkour_gym.parkourbot import ParkourBot
from parkour_gym.rollout import Trajectory


def require_matplotlib():
    """Import matplotlib with the Agg backend, or raise ``DependencyNotInstalled``."""
    try:
        import matplotlib

        if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - exercised only without matplotlib
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            'matplotlib is not installed; run `pip install "parkour-gym[plot]"`'
        ) from exc
    return plt


def draw_configuration(
    ax,
    system: ParkourBot,
    x0: np.ndarray,
    tau0: float,
    taus,
    x_minus,
    x_plus,
    angles,
    *,
    color: str = "C0",
    label: str | None = None,
    number_impacts: bool = True,
    show_legs: bool = True,
    targets: np.ndarray | None = None,
) -> None:
    """Draw walls, ballistic arcs, legs at impact and impact numbers on ``ax``.

    Args:
        ax: a matplotlib Axes.
        system: the ParkourBot (for the wall distance, leg length and flight arcs).
        x0, tau0: start state and time.
        taus, x_minus, x_plus, angles: the first ``K`` impacts' times ``(K,)``, pre- and
            post-impact states ``(K, 4)`` and leg angles ``(K,)`` (``K`` may be 0).
        color: colour of the arcs.
        label: legend label of the arcs.
        number_impacts: write ``1, 2, ...`` at the impact points.
        show_legs: draw the leg at each impact.
        targets: optional target positions ``(N, >=2)`` drawn as crosses.
    """
    p = system.params
    state, tau = np.asarray(x0, dtype=float), float(tau0)
    ax.plot(state[0], state[1], "o", color=color, ms=4)
    for k in range(len(taus)):
        arc = system.sample_flight(state, tau, float(taus[k]), 40)
        ax.plot(arc[:, 0], arc[:, 1], "-", color=color, lw=1.5, label=label if k == 0 else None)
        hip = x_minus[k][:2]
        if show_legs:
            foot = hip + p.l * np.array([np.cos(angles[k]), -np.sin(angles[k])])
            ax.plot([hip[0], foot[0]], [hip[1], foot[1]], "-", color="k", lw=2)
        if number_impacts:
            ax.annotate(str(k + 1), hip, textcoords="offset points", xytext=(-12 if hip[0] > 0 else 6, 4),
                        fontsize=9, color=color)
        state, tau = np.asarray(x_plus[k], dtype=float), float(taus[k])
    if targets is not None:
        t = np.asarray(targets)
        ax.plot(t[:, 0], t[:, 1], "x", color="0.4", ms=6, label="targets")
    ax.axvline(-p.d, color="0.3", lw=3)
    ax.axvline(p.d, color="0.3", lw=3)
    ax.set_xlim(-p.d - 0.15, p.d + 0.15)
    ax.set_xlabel("horizontal position $q_1$")
    ax.set_ylabel("vertical position $q_2$")


def draw_trajectory(ax, system: ParkourBot, trajectory: Trajectory, **kwargs) -> None:
    """:func:`draw_configuration` for a whole :class:`~parkour_gym.rollout.Trajectory`."""
    draw_configuration(
        ax, system, trajectory.x0, trajectory.tau0, trajectory.taus, trajectory.x_minus,
        trajectory.x_plus, trajectory.controls[:, 0], **kwargs,
    )
