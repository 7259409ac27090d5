"""``parkour-bench-plan``: iterations, evaluations and times of every method, and gradient costs.

Prints, from one run on this machine:

1. For each of the paper's three cases and each method of :func:`planners.plan`: iterations,
   cost / gradient / Hessian evaluations and the median wall time to ``||grad|| < 1e-5``, with
   the speed-up over our steepest descent in the same run and the paper's own steepest-descent
   iteration count (1006, 65, 39) beside them.
2. The time of one gradient of the bounce cost at ``N = 6, 60, 600`` impacts (from the paper's
   guess) by the paper-form recursion (eqs. 11-12), the adjoint, central finite differences and
   torch autograd through the same rollout written in torch, each with its ratio to the adjoint
   and its largest difference from it.
3. Climbs of many impacts (default 100 and 1000) solved once each by Gauss-Newton and
   L-BFGS-B: iterations, evaluations, cost, wall time.
4. Whether the issue's aims are met.

BLAS and torch run on one thread (for matrices this small, thread start-up dominates and a
loaded machine makes it erratic); the command re-executes itself with ``OPENBLAS_NUM_THREADS=1``
when that is not set. torch is optional (``pip install -e .[agents]``); without it that column
says so. Times are medians over repeats (at least 3, at most ``--repeats``, within a budget of
about two seconds per entry).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

from parkour_gym.tasks import Task, make_task
from planners import DEFAULT_METHOD, DEFAULT_TOL, METHODS, plan
from planners.checks import finite_difference_gradient
from planners.derivatives import adjoint_gradient, linearize, paper_gradient
from planners.paper import PAPER_RESULTS, PAPER_TASKS

#: Wall-time budget per timed entry (seconds) before the repeats stop.
TIME_BUDGET_S = 2.0
#: The issue's aims.
AIM_ITERATIONS, AIM_SOLVE_S = 10, 5e-3
AIM_TORCH_RATIO, AIM_FD_RATIO, AIM_GROWTH = 20.0, 5.0, 150.0
GRADIENT_FORMS = ("adjoint", "paper (eqs. 11-12)", "central FD", "torch autograd")
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def median_time(fn, repeats: int, budget_s: float = TIME_BUDGET_S) -> float:
    """Median wall time of ``fn()`` (seconds) after one warm-up call."""
    fn()
    times: list[float] = []
    while len(times) < 3 or (len(times) < repeats and sum(times) < budget_s):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


# -- the rollout in torch (the autograd baseline) -----------------------------------------------


def torch_cost(task: Task):
    """``z -> J(z)`` in torch: the system's generated ``step_torch`` kernel (the same equations
    as the project's kernels, printed for torch), rolled out and costed in torch.

    Returns:
        A function of a float64 tensor of shape ``(N m,)`` returning the scalar cost tensor.

    Raises:
        ImportError: without torch.
        NotImplementedError: for a system without a generated torch step.
    """
    import torch

    system = task.system
    if not hasattr(system, "torch_step"):
        raise NotImplementedError(f"{type(system).__name__} has no torch step")
    m, names = system.control_dim, system.input_names
    weights = torch.as_tensor(task.weights)
    targets = torch.as_tensor(task.targets)

    def cost(z):
        x = [torch.as_tensor(float(v), dtype=torch.float64) for v in task.x0]
        tau = torch.as_tensor(task.tau0, dtype=torch.float64)
        total = torch.zeros((), dtype=torch.float64)
        for k in range(task.n_impacts):
            u = [z[k * m + system.controls.index(name)] if name in system.controls
                 else system.scheduled_value(name, k + 1) for name in names]
            duration, x = system.torch_step(x, u)
            tau = tau + duration
            e = torch.stack(x) - targets[k]
            dt = tau - float(task.time_targets[k])
            total = total + 0.5 * e @ weights[k] @ e + 0.5 * float(task.time_weights[k]) * dt**2
        return total

    return cost


def torch_gradient(task: Task):
    """``z -> D J(z)`` (numpy in, numpy out) by torch autograd through :func:`torch_cost`."""
    import torch

    torch.set_num_threads(1)
    cost = torch_cost(task)

    def gradient(z):
        zt = torch.tensor(z, dtype=torch.float64, requires_grad=True)
        cost(zt).backward()
        return zt.grad.numpy()

    return gradient


# -- the two benchmarks -------------------------------------------------------------------------


def bench_methods(methods, repeats: int) -> list[dict]:
    """One row per (paper case, method): counts from one solve, the median time of several."""
    rows = []
    for name in PAPER_TASKS:
        task = make_task(name)
        for method in methods:
            result = plan(task, method, tol=DEFAULT_TOL)
            rows.append(dict(case=name, method=method, iterations=result.iterations,
                             nfev=result.nfev, njev=result.njev, nhev=result.nhev,
                             seconds=median_time(lambda t=task, m=method: plan(t, m), repeats),
                             cost=result.cost, success=result.success))
    return rows


def gradient_forms(task: Task) -> dict:
    """The four ways to one gradient at the task's guess, as callables returning ``(N m,)``.

    The torch entry is ``None`` without torch.
    """
    z = task.initial_guess.ravel()
    controls = task.initial_guess
    forms = {
        "adjoint": lambda: adjoint_gradient(linearize(task, controls)).ravel(),
        "paper (eqs. 11-12)": lambda: paper_gradient(linearize(task, controls))[0].ravel(),
        "central FD": lambda: finite_difference_gradient(task, z),
        "torch autograd": None,
    }
    try:
        gradient = torch_gradient(task)
        forms["torch autograd"] = lambda: gradient(z)
    except ImportError:
        pass
    return forms


def bench_gradients(sizes, repeats: int, task_name: str = "bounce") -> list[dict]:
    """One row per (N, form): median time of one gradient at the paper's guess."""
    rows = []
    for N in sizes:
        forms = gradient_forms(make_task(task_name, n_impacts=N))
        reference = forms["adjoint"]()
        scale = max(1.0, float(np.abs(reference).max()))
        for form, fn in forms.items():
            if fn is None:
                rows.append(dict(N=N, form=form, seconds=None, difference=None))
                continue
            rows.append(dict(N=N, form=form, seconds=median_time(fn, repeats),
                             difference=float(np.abs(fn() - reference).max()) / scale))
    return rows


# -- output -----------------------------------------------------------------------------------


def methods_table(rows: list[dict]) -> str:
    lines = [
        "| case | method | iterations | nfev | njev | nhev | median ms | final cost | "
        "speed-up vs steepest |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in PAPER_TASKS:
        case = [r for r in rows if r["case"] == name]
        steepest = next((r for r in case if r["method"] == "steepest"), None)
        lines.append(f"| {name} | paper: steepest (Mathematica) | "
                     f"{PAPER_RESULTS[name]['iterations']} | | | | | "
                     f"{PAPER_RESULTS[name]['cost']:.3g} | |")
        for r in case:
            speedup = (f"{steepest['seconds'] / r['seconds']:.0f}x" if steepest else "")
            fail = "" if r["success"] else " (not converged)"
            lines.append(
                f"| {name} | {r['method']}{fail} | {r['iterations']} | {r['nfev']} | "
                f"{r['njev']} | {r['nhev']} | {1e3 * r['seconds']:.2f} | {r['cost']:.3g} | "
                f"{speedup} |"
            )
    return "\n".join(lines)


def gradients_table(rows: list[dict]) -> str:
    lines = ["| N | gradient | median ms | us per impact | time / adjoint | "
             "max rel. difference from adjoint |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        if r["seconds"] is None:
            lines.append(f"| {r['N']} | {r['form']} | torch not installed | | | |")
            continue
        adjoint = next(a for a in rows if a["N"] == r["N"] and a["form"] == "adjoint")
        lines.append(f"| {r['N']} | {r['form']} | {1e3 * r['seconds']:.3f} | "
                     f"{1e6 * r['seconds'] / r['N']:.1f} | "
                     f"{r['seconds'] / adjoint['seconds']:.1f} | {r['difference']:.1e} |")
    return "\n".join(lines)


LONG_METHODS = ("gauss-newton", "l-bfgs-b")


def long_climbs_table(sizes) -> str:
    """One solve of the climb per size and method of :data:`LONG_METHODS`."""
    lines = ["| N | method | iterations | nfev | njev | nhev | seconds | initial cost | "
             "final cost | grad norm |", "|---|---|---|---|---|---|---|---|---|---|"]
    for N in sizes:
        task = make_task("climb", n_impacts=N)
        for method in LONG_METHODS:
            r = plan(task, method)
            fail = "" if r.success else f" ({r.message})"
            lines.append(f"| {N} | {method}{fail} | {r.iterations} | {r.nfev} | {r.njev} | "
                         f"{r.nhev} | {r.seconds:.2f} | {r.initial_cost:.3g} | {r.cost:.4g} | "
                         f"{r.grad_norm:.1e} |")
    return "\n".join(lines)


def aims(method_rows: list[dict], gradient_rows: list[dict]) -> list[str]:
    """One line per aim of the issue: the measured figure and whether it is met."""
    out = []
    for method in dict.fromkeys(r["method"] for r in method_rows):
        rows = [r for r in method_rows if r["method"] == method]
        it = max(r["iterations"] for r in rows)
        worst = max(r["seconds"] for r in rows)
        ok = all(r["success"] for r in rows) and it <= AIM_ITERATIONS and worst < AIM_SOLVE_S
        default = " (default)" if method == DEFAULT_METHOD else ""
        out.append(f"{'MET    ' if ok else 'NOT MET'} {method}{default}: every paper case in "
                   f"<= {AIM_ITERATIONS} iterations and < {1e3 * AIM_SOLVE_S:.0f} ms: at most "
                   f"{it} iterations, slowest {1e3 * worst:.2f} ms")

    def seconds(N, form):
        return next((r["seconds"] for r in gradient_rows if r["N"] == N and r["form"] == form),
                    None)

    sizes = sorted({r["N"] for r in gradient_rows})
    small, large = sizes[0], sizes[-1]
    adjoint = seconds(small, "adjoint")
    for form, aim in (("torch autograd", AIM_TORCH_RATIO), ("central FD", AIM_FD_RATIO)):
        other = seconds(small, form)
        if other is None:
            out.append(f"UNKNOWN at N = {small}: {form} not measured")
            continue
        ratio = other / adjoint
        out.append(f"{'MET    ' if ratio >= aim else 'NOT MET'} at N = {small} the exact "
                   f"(adjoint) gradient is >= {aim:.0f}x faster than {form}: {ratio:.1f}x")
    growth = seconds(large, "adjoint") / adjoint
    out.append(f"{'MET    ' if growth <= AIM_GROWTH else 'NOT MET'} the adjoint at N = {large} "
               f"within {AIM_GROWTH:.0f}x its N = {small} time: {growth:.1f}x "
               f"({large / small:.0f}x the impacts)")
    return out


def _single_threaded(argv: list[str] | None) -> None:
    """Re-execute with one BLAS thread unless the caller chose the thread count."""
    if os.environ.get("OPENBLAS_NUM_THREADS") is None:
        env = dict(os.environ, **{name: "1" for name in THREAD_VARIABLES})
        args = sys.argv[1:] if argv is None else argv
        os.execve(sys.executable, [sys.executable, "-m", "planners.bench", *args], env)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="parkour-bench-plan", description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=101, help="most timed repeats per entry")
    parser.add_argument("--sizes", default="6,60,600",
                        help="comma-separated N for the gradient timings (default 6,60,600)")
    parser.add_argument("--long", default="100,1000",
                        help="comma-separated N of the long climbs (default 100,1000; '' skips)")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help=f"comma-separated methods (default all: {','.join(METHODS)})")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        parser.error(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
    try:
        sizes = sorted({int(v) for v in args.sizes.split(",") if v})
        long_sizes = sorted({int(v) for v in args.long.split(",") if v})
    except ValueError:
        parser.error(f"--sizes and --long must be comma-separated integers, got "
                     f"{args.sizes!r} and {args.long!r}")
    if not sizes or min(sizes + long_sizes) < 1:
        parser.error("--sizes needs at least one N, and every N must be >= 1")
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    _single_threaded(argv)
    try:
        import torch

        torch_version = torch.__version__
    except ImportError:
        torch_version = "not installed"
    threads = ", ".join(f"{v}={os.environ.get(v)}" for v in THREAD_VARIABLES)
    print(f"# parkour-bench-plan: Python {platform.python_version()}, numpy {np.__version__}, "
          f"torch {torch_version}, {os.cpu_count()} CPUs, {threads}")
    print(f"\n## The paper's cases to ||grad|| < {DEFAULT_TOL:g}\n")
    method_rows = bench_methods(methods, args.repeats)
    print(methods_table(method_rows))
    print("\n## One gradient of the bounce cost (paper's guess)\n")
    gradient_rows = bench_gradients(sizes, args.repeats)
    print(gradients_table(gradient_rows))
    if long_sizes:
        print(f"\n## Long climbs (h = 0.15, the paper's guess) to ||grad|| < {DEFAULT_TOL:g}\n")
        print(long_climbs_table(long_sizes))
    print("\n## Aims\n")
    for line in aims(method_rows, gradient_rows):
        print(f"    {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
