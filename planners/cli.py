"""``parkour-plan``: optimize (or evaluate) the impact controls of a task from the shell.

Examples::

    parkour-plan --task climb
    parkour-plan --task bounce --n-impacts 10 --json
    parkour-plan --task bounce --angles 0.7,2.4,0.8,2.3 --evaluate
    parkour-plan --task climb --method newton --energy-as-control
    parkour-plan --task bounce --drag 0.05 --energy-as-control
    parkour-plan --task juggle-walk --json
    parkour-plan --task juggle --controls 0,0.5,0,0.5,0,0.5,0,0.5,0,0.5,0,0.5 --evaluate

Infeasible or malformed input exits with status 2 and the model's message on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import TASK_IDS, make_task
from planners import DEFAULT_METHOD, DEFAULT_TOL, METHODS, plan
from planners.objective import GRADIENTS, Objective


def _float_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    bad = [i + 1 for i, v in enumerate(values) if not math.isfinite(v)]
    if bad:
        raise argparse.ArgumentTypeError(f"value {bad[0]} of {text!r} is not finite")
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="parkour-plan",
        description="Optimal impact controls for the tasks of any system of the class (the "
        "ParkourBot of Long, Murphey and Lynch, the bat juggler, the hopper), by the paper's "
        "explicit gradient.",
    )
    parser.add_argument("--task", required=True, choices=TASK_IDS, help="the objective")
    parser.add_argument("--method", default=DEFAULT_METHOD, choices=METHODS,
                        help=f"optimization method (default {DEFAULT_METHOD}, the fastest that "
                        "solved every case of parkour-bench-plan)")
    parser.add_argument("--drag", type=float, default=0.0,
                        help="ParkourBot: quadratic air drag per unit mass (default 0: the "
                        "closed-form flight); > 0 integrates each flight numerically")
    parser.add_argument("--energy-as-control", action="store_true",
                        help="ParkourBot: optimize the energy inputs E_k too (xi_k = (theta_k, "
                        "E_k), E_k within the model's energy_bounds); needs a bounded method")
    parser.add_argument("--n-impacts", type=int, default=None,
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
    parser.add_argument("--h", type=float, default=None,
                        help="climb: step per impact (0.15); juggler: the paddle height (0)")
    parser.add_argument("--x0", type=_float_list, default=None,
                        help="start state, comma-separated (default the task's: the "
                        "ParkourBot's -1,-0.5,1,1)")
    parser.add_argument("--tol", type=float, default=DEFAULT_TOL,
                        help=f"stop when the gradient norm is below this (default {DEFAULT_TOL:g})")
    parser.add_argument("--maxiter", type=int, default=20000, help="most iterations")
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
    m = make_task(args.task, **{**kwargs, "n_impacts": 1}).system.control_dim
    per_impact = m if args.controls is not None else 1
    flag = "--controls" if args.controls is not None else "--angles"
    if len(given) % per_impact:
        parser.error(f"{flag} has {len(given)} values, not a multiple of the {m} controls per impact")
    n = len(given) // per_impact
    if args.n_impacts is not None and args.n_impacts != n:
        parser.error(f"--n-impacts {args.n_impacts} but {flag} gives {n} impacts")
    kwargs["n_impacts"] = n
    guess = make_task(args.task, **kwargs).initial_guess.copy()
    if args.controls is not None:
        guess = np.asarray(given, dtype=float).reshape(n, m)
    else:
        guess[:, 0] = given
    return make_task(args.task, initial_guess=guess, **kwargs)


def _print_human(out: dict) -> None:
    width = max(len(k) for k in out)
    for key, value in out.items():
        if isinstance(value, list):
            value = "[" + ", ".join(f"{v:.6g}" for v in value) + "]"
        elif isinstance(value, float):
            value = f"{value:.6g}"
        print(f"{key:<{width}}  {value}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        task = _task_from_args(args, parser)
        if args.evaluate:
            start = time.perf_counter()
            objective = Objective(task, args.gradient)
            z = task.initial_guess.ravel()
            cost = objective.value(z)
            if not math.isfinite(cost):
                task.cost(task.initial_guess)  # raises the impact's own error
            grad = objective.gradient(z)
            x = task.initial_guess
            out = {
                "task": task.name, "method": "evaluate", "controls": x.ravel().tolist(),
                **{key: x[:, j].tolist() for j, key in enumerate(task.system.result_keys) if key},
                "cost": cost, "initial_cost": cost, "grad_norm": float(np.linalg.norm(grad)),
                "iterations": 0, "seconds": time.perf_counter() - start, "gradient": grad.tolist(),
            }
        else:
            out = plan(task, args.method, tol=args.tol, maxiter=args.maxiter,
                       gradient=args.gradient).to_dict()
    except (ImpactError, ValueError, NotImplementedError) as exc:
        print(f"parkour-plan: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out))
    else:
        _print_human(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
