"""``parkour-plan``: optimize (or evaluate) the impact controls of a task from the shell.

Examples::

    parkour-plan --task climb
    parkour-plan --task bounce --n-impacts 10 --json
    parkour-plan --task bounce --angles 0.7,2.4,0.8,2.3 --evaluate
    parkour-plan --task climb --method newton --energy-as-control
    parkour-plan --task bounce --drag 0.05 --energy-as-control
    parkour-plan --task juggle-walk --json
    parkour-plan --task juggle --controls 0,0.5,0,0.5,0,0.5,0,0.5,0,0.5,0,0.5 --evaluate
    parkour-plan --task juggle --controls -0.1,0.5,0.1,0.5 --evaluate
    parkour-plan --import ./my_system.py --task my-task --json
    parkour-plan --task climb --method newton --options initial_trust_radius=0.1
    parkour-plan --task climb --json --out runs/climb-plan

A plan that takes longer than a second prints a progress line every second on stderr
(``parkour-plan: iteration I, J = ..., |DJ| = ..., S s``; stdout keeps the result), and with
``--out`` the lines go into the folder's ``progress.log`` too.

Every input is checked before any work; infeasible or malformed input exits with status 2 and
one line ``parkour-plan: error: ...`` on stderr (the model's message for an infeasible guess),
and nothing is written.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from parkour_gym.cli import (
    PROGRESS_LOG,
    ArgumentParser,
    console,
    fail,
    progress_line,
    task_id,
    tasks_help,
)
from parkour_gym.errors import ImpactError
from parkour_gym.files import atomic_write, check_output, folder_lock, new_folder
from parkour_gym.tasks import make_task
from planners import DEFAULT_METHOD, DEFAULT_TOL, METHODS, REGISTRY, plan
from planners.objective import GRADIENTS, Objective
from planners.result import history_records


def _float_list(text: str) -> list[float]:
    """Comma-separated finite numbers; an empty item (``1,,2``, a trailing comma) is an error."""
    items = [v.strip() for v in text.split(",")]
    values = []
    for i, item in enumerate(items):
        if not item:
            raise argparse.ArgumentTypeError(f"value {i + 1} of {text!r} is empty")
        try:
            values.append(float(item))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"value {i + 1} of {text!r} is not a number: "
                                             f"{item!r}") from exc
        if not math.isfinite(values[-1]):
            raise argparse.ArgumentTypeError(f"value {i + 1} of {text!r} is not finite")
    return values


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from exc
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _positive_finite(text: str) -> float:
    value = _finite(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _count(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


def _option(text: str) -> tuple[str, int | float]:
    """``key=value`` with a number (an integer literal stays an int)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"expected key=value, got {text!r}")
    try:
        number = int(value)
    except ValueError:
        try:
            number = float(value)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"option {key.strip()}: expected a number, got "
                                             f"{value!r}") from exc
    return key.strip(), number


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="parkour-plan",
        description="Optimal impact controls for the tasks of any system of the class (the "
        "ParkourBot of Long, Murphey and Lynch, the bat juggler, the hopper), by the paper's "
        "explicit gradient.",
    )
    parser.add_import_option()
    parser.add_argument("--task", required=True, type=task_id, metavar="TASK",
                        help=f"the objective: {tasks_help()}")
    parser.add_argument("--method", default=DEFAULT_METHOD, choices=METHODS,
                        help=f"optimization method (default {DEFAULT_METHOD}, the fastest that "
                        "solved every case of parkour-bench-plan)")
    parser.add_argument("--drag", type=_finite, default=0.0,
                        help="ParkourBot: quadratic air drag per unit mass (default 0: the "
                        "closed-form flight); > 0 integrates each flight numerically")
    parser.add_argument("--energy-as-control", action="store_true",
                        help="ParkourBot: optimize the energy inputs E_k too (xi_k = (theta_k, "
                        "E_k), E_k within the model's energy_bounds)")
    parser.add_argument("--n-impacts", type=_count(1), default=None,
                        help="number of impacts N (default 6, or as many as --angles/--controls)")
    parser.add_argument("--controls", type=_float_list, default=None,
                        help="comma-separated impact controls, impact-major (xi_1, xi_2, ...: "
                        "for the juggler phi_1,u_1,phi_2,u_2,...): the initial guess, or with "
                        "--evaluate the point to evaluate (default: the task's guess)")
    parser.add_argument("--angles", type=_float_list, default=None,
                        help="comma-separated first controls (the ParkourBot's leg angles, "
                        "radians), the other controls at the task's guess: the initial guess, "
                        "or with --evaluate the point to evaluate (default [pi/5, 4pi/5, ...])")
    parser.add_argument("--evaluate", action="store_true",
                        help="print the cost and gradient at --angles without optimizing")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--h", type=_finite, default=None,
                        help="climb: step per impact (0.15); juggler: the paddle height (0)")
    parser.add_argument("--x0", type=_float_list, default=None,
                        help="start state, comma-separated (default the task's: the "
                        "ParkourBot's -1,-0.5,1,1)")
    parser.add_argument("--tol", type=_positive_finite, default=DEFAULT_TOL,
                        help="stop when the projected gradient norm is below this (default "
                        f"{DEFAULT_TOL:g})")
    parser.add_argument("--maxiter", type=_count(0), default=20000, help="most iterations")
    parser.add_argument("--options", type=_option, nargs="+", action="extend", default=[],
                        metavar="KEY=VALUE",
                        help="the method's settings, e.g. max_step=0.1 newton_after=5 (each "
                        "method's options and defaults: docs/planners.md)")
    parser.add_argument("--out", type=Path, default=None,
                        help="also write result.json into this new folder")
    parser.add_force_option()
    parser.add_argument("--check", action="store_true",
                        help="also check the derivatives at the result's controls against central "
                        "finite differences: the gradient (largest absolute error) and each "
                        "impact's parameter Jacobian (largest relative error; planners.checks)")
    parser.add_argument("--gradient", choices=GRADIENTS, default="adjoint",
                        help="form of the exact gradient: O(N) adjoint or the paper's eq. 11-12")
    return parser


def _task_from_args(args, parser):
    if args.angles is not None and args.controls is not None:
        parser.error("give --angles or --controls, not both")
    kwargs = {} if args.n_impacts is None else {"n_impacts": args.n_impacts}
    if args.h is not None:
        kwargs["h"] = args.h
    if args.x0 is not None:
        kwargs["x0"] = args.x0
    if args.energy_as_control:
        kwargs["energy_as_control"] = True
    if not (math.isfinite(args.drag) and args.drag >= 0.0):
        parser.error(f"--drag must be a finite number >= 0, got {args.drag!r}")
    if args.drag:
        kwargs["drag"] = args.drag
    given = args.controls if args.controls is not None else args.angles
    if given is None:
        return make_task(args.task, **kwargs)
    # the controls per impact of the task as the user asks for it (a task may need N >= 2)
    m = make_task(args.task, **kwargs).system.control_dim
    per_impact = m if args.controls is not None else 1
    flag = "--controls" if args.controls is not None else "--angles"
    if len(given) % per_impact:
        parser.error(f"{flag} has {len(given)} values, not a multiple of the {m} controls per impact")
    n = len(given) // per_impact
    if args.n_impacts is not None and args.n_impacts != n:
        parser.error(f"--n-impacts {args.n_impacts} but {flag} gives {n} impacts")
    kwargs["n_impacts"] = n
    task = make_task(args.task, **kwargs)
    guess = task.initial_guess.copy()
    if args.controls is not None:
        guess = np.asarray(given, dtype=float).reshape(n, m)
    else:
        guess[:, 0] = given
    # in place of the task's own guess: no task factory needs an initial_guess keyword (a
    # system's own, as docs/examples/own_system.py's, has none)
    return dataclasses.replace(task, initial_guess=guess)


def _print_human(out: dict) -> None:
    width = max(len(k) for k in out)
    for key, value in out.items():
        if key == "history":  # records: the JSON has them; here their count
            value = f"{len(value)} records (iteration, cost, grad_norm): --json"
        elif isinstance(value, list):
            value = "[" + ", ".join(f"{v:.6g}" for v in value) + "]"
        elif isinstance(value, float):
            value = f"{value:.6g}"
        print(f"{key:<{width}}  {value}")


def _result(task, args, options, log: list[str]) -> dict:
    """The plan of ``task`` (or its initial guess's cost and gradient, ``--evaluate``), with
    ``--check`` the derivative checks at its controls; the progress lines into ``log``."""
    out = _planned(task, args, options, log)
    if args.check:
        out.update(_checks(task, np.reshape(out["controls"], task.initial_guess.shape)))
    return out


def _checks(task, controls) -> dict:
    """``gradient_check`` (largest absolute error) and ``parameter_jacobian_check`` (largest
    relative error; ``None`` where the system has no parameter derivatives) at ``controls``."""
    from planners.checks import check_gradient, check_parameter_jacobian

    try:
        parameters = check_parameter_jacobian(task, controls)
    except NotImplementedError:
        parameters = None
    return {"gradient_check": check_gradient(task, controls),
            "parameter_jacobian_check": parameters}


def _planned(task, args, options, log: list[str]) -> dict:
    if not args.evaluate:
        def progress(iteration: int, cost: float, grad_norm: float, seconds: float) -> None:
            line = (f"parkour-plan: iteration {iteration}, J = {cost:.6g}, |DJ| = {grad_norm:.3g}, "
                    f"{seconds:.0f} s")
            progress_line(line)
            log.append(line)

        return plan(task, args.method, tol=args.tol, maxiter=args.maxiter,
                    gradient=args.gradient, options=options, progress=progress).to_dict()
    start = time.perf_counter()
    objective = Objective(task, args.gradient)
    z = task.initial_guess.ravel()
    cost = objective.value(z)
    if not math.isfinite(cost):
        task.cost(task.initial_guess)  # raises the impact's own error
    grad = objective.gradient(z)
    x = task.initial_guess
    return {
        "task": task.name, "method": "evaluate", "controls": x.ravel().tolist(),
        **{key: x[:, j].tolist() for j, key in enumerate(task.system.result_keys) if key},
        "cost": cost, "initial_cost": cost, "grad_norm": float(np.linalg.norm(grad)),
        "iterations": 0, "seconds": time.perf_counter() - start, "gradient": grad.tolist(),
        "history": history_records([(cost, float(np.linalg.norm(grad)))]),
    }


@console
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # Every input is checked before any work: options, the output folder, then the task; then
    # --out is taken (made and locked) before the work, so a second writer is refused at once.
    with contextlib.ExitStack() as held:
        try:
            options = REGISTRY[args.method].resolve(dict(args.options))
            if args.force and args.out is None:
                raise ValueError("--force needs --out")
            if args.out is not None:
                check_output(args.out, args.force)
            task = _task_from_args(args, parser)
            if args.out is not None:
                held.enter_context(folder_lock(args.out, "parkour-plan"))
                check_output(args.out, args.force)  # again: another may have written it meanwhile
            log: list[str] = []
            out = _result(task, args, options, log)
        except (ImpactError, ValueError, NotImplementedError, FileExistsError) as exc:
            try:
                fail(parser.prog, str(exc))
            except SystemExit as stop:  # in-process callers get the status as a return value
                return stop.code
        if args.out is not None:
            new_folder(args.out, args.force, kind="plan")
            atomic_write(args.out / "result.json", json.dumps(out, indent=2) + "\n")
            if log:  # written with the result: the folder is made new after the work
                atomic_write(args.out / PROGRESS_LOG, "".join(line + "\n" for line in log))
    if args.json:
        print(json.dumps(out))
    else:
        _print_human(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
