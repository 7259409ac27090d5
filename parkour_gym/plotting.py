"""Configuration plots in the style of the paper's Figs. 3 and 4, for any system.

One drawing routine, :func:`draw_configuration`, serves the paper figures, the planner's and
agents' trajectory plots and the environments' ``render``: the system's scene
(``system.draw(ax)``), its flights (``system.sample_flight``), the system at each impact
(``system.draw(ax, x_minus, u)``) and the impact numbers. matplotlib is imported lazily; it
comes with the ``plot`` extra (``pip install "parkour-gym[plot]"``).
"""

from __future__ import annotations

import numpy as np

from parkour_gym.files import atomic_path
from parkour_gym.rollout import Trajectory
from parkour_gym.system import HybridImpactSystem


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


def save_figure(fig, path) -> None:
    """Save ``fig`` to ``path`` (format from its suffix, 110 dpi) atomically, and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def draw_configuration(
    ax,
    system: HybridImpactSystem,
    x0: np.ndarray,
    tau0: float,
    taus,
    x_minus,
    x_plus,
    inputs,
    *,
    color: str = "C0",
    label: str | None = None,
    number_impacts: bool = True,
    show_impacts: bool = True,
    targets: np.ndarray | None = None,
) -> None:
    """Draw the scene, the flights, the system at each impact and the impact numbers on ``ax``.

    Args:
        ax: a matplotlib Axes.
        system: the system (its ``draw`` and ``sample_flight``).
        x0, tau0: start state and time.
        taus, x_minus, x_plus, inputs: the first ``K`` impacts' times ``(K,)``, pre- and
            post-impact states ``(K, n)`` and full inputs ``(K, M)`` (``K`` may be 0).
        color: colour of the flights.
        label: legend label of the flights.
        number_impacts: write ``1, 2, ...`` at the impact points.
        show_impacts: draw the system at each impact (the ParkourBot's leg).
        targets: optional target positions ``(N, >=2)`` drawn as crosses.
    """
    state, tau = np.asarray(x0, dtype=float), float(tau0)
    ax.plot(state[0], state[1], "o", color=color, ms=4)
    for k in range(len(taus)):
        arc = system.sample_flight(state, tau, float(taus[k]), 40)
        ax.plot(arc[:, 0], arc[:, 1], "-", color=color, lw=1.5, label=label if k == 0 else None)
        at = np.asarray(x_minus[k], dtype=float)
        if show_impacts:
            system.draw(ax, at, inputs[k])
        if number_impacts:
            ax.annotate(str(k + 1), at[:2], textcoords="offset points",
                        xytext=(-12 if at[0] > 0 else 6, 4), fontsize=9, color=color)
        state, tau = np.asarray(x_plus[k], dtype=float), float(taus[k])
    if targets is not None:
        t = np.asarray(targets)
        ax.plot(t[:, 0], t[:, 1], "x", color="0.4", ms=6, label="targets")
    system.draw(ax)


def trajectory_inputs(system: HybridImpactSystem, trajectory: Trajectory) -> np.ndarray:
    """The full inputs ``u_k`` of a trajectory's impacts, shape ``(N, M)``."""
    k = np.arange(1, trajectory.n_impacts + 1)
    return system.impact_inputs_batch(k, trajectory.controls)


def draw_trajectory(ax, system: HybridImpactSystem, trajectory: Trajectory, **kwargs) -> None:
    """:func:`draw_configuration` for a whole :class:`~parkour_gym.rollout.Trajectory`."""
    draw_configuration(
        ax, system, trajectory.x0, trajectory.tau0, trajectory.taus, trajectory.x_minus,
        trajectory.x_plus, trajectory_inputs(system, trajectory), **kwargs,
    )
