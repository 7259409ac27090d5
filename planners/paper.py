"""``parkour-paper``: reproduce the three cases of the paper's Section VI.

Solves bounce-terminal (VI-A), bounce (VI-B) and climb (VI-C) from the paper's initial guess
with the paper's method (steepest descent, Armijo, ``||grad|| < 1e-5``), prints the paper's
table beside ours as Markdown and writes one configuration plot per case (initial and optimal
angles, impacts numbered, as Figs. 3 and 4) into ``--out``::

    parkour-paper --out docs/paper

The folder must not exist yet unless ``--force`` is given: nothing a user wrote is overwritten.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from parkour_gym.cli import ArgumentParser, console, fail
from parkour_gym.files import atomic_write, check_output, new_folder
from parkour_gym.tasks import make_task
from planners import METHODS, plan
from planners.result import PlanResult

#: The paper's three cases (Section VI-A, B, C), by task id.
PAPER_TASKS = ("bounce-terminal", "bounce", "climb")

#: What the paper reports in Section VI (its text; no result of ours).
PAPER_RESULTS = {
    "bounce-terminal": dict(initial_cost=0.0026, cost=1.52e-9, grad_norm=9.96e-6, iterations=1006,
                            angles=[0.677, 2.484, 0.571, 2.484, 0.676, 2.356]),
    "bounce": dict(initial_cost=0.286, cost=8.6e-12, grad_norm=8.5e-6, iterations=65,
                   angles=[0.785, 2.356, 0.785, 2.356, 0.785, 2.356]),
    "climb": dict(initial_cost=0.0404, cost=0.000157, grad_norm=6.3e-6, iterations=39,
                  angles=[0.697, 2.572, 0.554, 2.588, 0.556, 2.509]),
}

SECTIONS = {"bounce-terminal": "VI-A", "bounce": "VI-B", "climb": "VI-C"}


def solve_paper_cases(method: str = "steepest") -> dict[str, PlanResult]:
    """Solve the three cases with the paper's defaults."""
    return {name: plan(make_task(name), method) for name in PAPER_TASKS}


def markdown_table(results: dict[str, PlanResult]) -> str:
    """The paper's figures beside ours, one row per case and source."""
    rows = [
        "| case | source | initial cost | final cost | grad norm | iterations | angles |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, res in results.items():
        paper = PAPER_RESULTS[name]
        for source, vals in (
            ("paper", paper),
            (f"ours ({res.method})", dict(initial_cost=res.initial_cost, cost=res.cost,
                                          grad_norm=res.grad_norm, iterations=res.iterations,
                                          angles=res.angles.tolist())),
        ):
            angles = ", ".join(f"{a:.3f}" for a in vals["angles"])
            rows.append(
                f"| {name} ({SECTIONS[name]}) | {source} | {vals['initial_cost']:.3g} | "
                f"{vals['cost']:.3g} | {vals['grad_norm']:.3g} | {vals['iterations']} | "
                f"[{angles}] |"
            )
    return "\n".join(rows)


def plot_case(name: str, result: PlanResult, path: Path) -> None:
    """Initial and optimal configurations of one case side by side (Figs. 3 and 4)."""
    from parkour_gym.plotting import draw_trajectory, require_matplotlib, save_figure

    plt = require_matplotlib()
    task = make_task(name)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5), sharey=True)
    for ax, controls, title, color in (
        (axes[0], task.initial_guess, "initial angles", "C3"),
        (axes[1], result.x, "optimal angles", "C0"),
    ):
        draw_trajectory(ax, task.system, task.rollout(controls), color=color,
                        targets=task.targets if name != "bounce-terminal" else task.targets[-1:])
        ax.set_title(f"{name}: {title}, J = {task.cost(controls):.3g}")
    fig.tight_layout()
    save_figure(fig, path)


@console
def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="parkour-paper", description=__doc__.split("\n")[0])
    parser.add_import_option()
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for table.md, results.json and the figures (new)")
    parser.add_force_option()
    parser.add_argument("--method", default="steepest", choices=METHODS,
                        help="optimization method (default steepest, the paper's)")
    args = parser.parse_args(argv)
    if args.force and args.out is None:
        fail(parser.prog, "--force needs --out")
    if args.out is not None:
        try:
            check_output(args.out, args.force)
        except FileExistsError as exc:
            fail(parser.prog, str(exc))
    if args.out is not None:  # the figures need matplotlib: say so before any work
        from gymnasium.error import DependencyNotInstalled

        from parkour_gym.plotting import require_matplotlib

        try:
            require_matplotlib()
        except DependencyNotInstalled as exc:
            print(f"parkour-paper: error: the figures of --out need matplotlib: {exc}",
                  file=sys.stderr)
            return 2
    results = solve_paper_cases(args.method)
    table = markdown_table(results)
    print(table)
    if args.out is not None:
        new_folder(args.out, args.force, kind="paper")
        atomic_write(args.out / "table.md", table + "\n")
        atomic_write(args.out / "results.json",
                     json.dumps({k: r.to_dict() for k, r in results.items()}, indent=2) + "\n")
        for name, res in results.items():
            plot_case(name, res, args.out / f"{name}.png")
        print(f"wrote {args.out}/table.md, results.json and {len(results)} figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
