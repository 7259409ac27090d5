"""``parkour-bench-plan``: iterations, evaluations and times of every method, and gradient costs.

Prints, from one run on this machine:

1. For each of the paper's three cases and each method of :func:`planners.plan`: iterations,
   cost / gradient / Hessian evaluations and the median wall time to ``||grad|| < 1e-5``, with
   the speed-up over our steepest descent in the same run and the paper's own steepest-descent
   iteration count (1006, 65, 39) beside them.
2. The time of one gradient of the bounce cost at ``N = 6, 60, 600`` impacts (from the paper's
   guess) by the paper-form recursion (eqs. 11-12), the adjoint, central finite differences,
   torch autograd through the same rollout written in torch, and JAX ``jit(grad)`` over
   ``lax.scan`` twice: of the generated ``step_jax`` kernel (numpy in and out) and of the
   ParkourBot written by hand in ``jax.numpy``, its input on the device
   (:mod:`planners.bench.jax_peer`), each with its ratio to the adjoint and its largest
   difference from it; ``Objective.gradient`` and the hand-written JAX gradient are also timed
   in turns for the aim.
3. Climbs of many impacts (default 100 and 1000) solved once each by Gauss-Newton and
   L-BFGS-B: iterations, evaluations, cost, wall time.
4. CasADi + IPOPT on the multiple-shooting formulation of the same tasks
   (:mod:`planners.bench.casadi_peer`) against the project's Gauss-Newton, in the same process: the
   paper's cases and climbs of ``--peer-sizes`` impacts (default 100, 1000, 10000).
5. Crocoddyl's ``SolverFDDP`` and ``SolverBoxFDDP`` on the climb as a shooting problem of
   action models written in Python on the project's kernels
   (:mod:`planners.bench.crocoddyl_peer`) against the project's Gauss-Newton, in the same
   process, at ``--peer-sizes`` impacts.
6. Whether the issue's aims are met.

BLAS and torch run on one thread (for matrices this small, thread start-up dominates and a
loaded machine makes it erratic); the command re-executes itself with ``OPENBLAS_NUM_THREADS=1``
when that is not set. torch is optional (``pip install -e .[agents]``); without it that column
says so; without casadi or crocoddyl (``pip install -e .[bench]``) section 4 or 5 says so,
without jax the JAX rows. Times are medians
over repeats (at least 3, at most ``--repeats``, within a budget of about two seconds per
entry).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import platform
import statistics
import sys
import time

import numpy as np

from parkour_gym.cli import ArgumentParser, console
from parkour_gym.tasks import Task, make_task
from planners import DEFAULT_METHOD, DEFAULT_TOL, METHODS, check_memory, plan
from planners.bench.casadi_peer import DEFAULT_TOL as PEER_TOL
from planners.bench.casadi_peer import MultipleShooting  # casadi is imported on use
from planners.bench.twins import twin_rows, twins_table
from planners.checks import finite_difference_gradient
from planners.derivatives import adjoint_gradient, linearize, paper_gradient
from planners.objective import Objective
from planners.paper import PAPER_RESULTS, PAPER_TASKS

#: Wall-time budget per timed entry (seconds) before the repeats stop.
TIME_BUDGET_S = 2.0
#: The peer's climbs up to this many impacts are timed as medians (a first solve of a few
#: milliseconds varies by 2x with the machine's state), longer ones by one solve each.
PEER_MEDIAN_MAX_N = 100
#: The issue's aims.
AIM_ITERATIONS, AIM_SOLVE_S = 10, 5e-3
AIM_TORCH_RATIO, AIM_FD_RATIO, AIM_GROWTH = 20.0, 5.0, 150.0
#: The project's gradient every other is compared with.
ADJOINT = "adjoint (compiled)"
#: JAX ``jit(grad)`` over ``lax.scan``: of the generated ``step_jax`` kernel (numpy in and out,
#: :func:`jax_gradient`), and of the ParkourBot written by hand in ``jax.numpy``, its input
#: already on the device (:mod:`planners.bench.jax_peer`).
JAX_GENERATED, JAX_HAND_WRITTEN = ("JAX generated step_jax (host copies)",
                                   "JAX hand-written (on device)")
#: The gradients timed, in the table's order.
GRADIENT_FORMS = (ADJOINT, "adjoint (numpy assembly)", "paper (eqs. 11-12)", "central FD",
                  "torch autograd", JAX_GENERATED, JAX_HAND_WRITTEN)
#: The issue's aim against the hand-written JAX gradient: ``Objective.gradient``'s time over
#: its time at most this, at every N of :data:`AIM_JAX_SIZES` (timed interleaved).
AIM_JAX_RATIO, AIM_JAX_SIZES = 0.5, (6, 60, 600)
#: Gauss-Newton on each paper case, and on the 1000-impact climb (seconds).
AIM_GN_CASE_S, AIM_GN_LONG_S = 0.5e-3, 0.5
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: The issue's aims against CasADi + IPOPT: Gauss-Newton's cost at most IPOPT's (within this
#: relative margin) in at most this fraction of IPOPT's time, on the climbs of these sizes; and
#: Gauss-Newton's time per iteration at N = 10000 within this factor of N = 1000's.
AIM_PEER_COST_REL, AIM_PEER_TIME_RATIO, AIM_PEER_SIZES = 1e-9, 0.05, (100, 1000, 10000)
AIM_PEER_PER_ITERATION = 15.0
#: The message of section 4 without casadi.
NO_CASADI = "CasADi not installed (pip install -e .[bench])"
#: The issue's aim against Crocoddyl: Gauss-Newton's cost at most FDDP's and box-FDDP's (within
#: :data:`AIM_PEER_COST_REL`) in at most this fraction of their time, at :data:`AIM_PEER_SIZES`.
AIM_CROCODDYL_TIME_RATIO = 0.5
#: The message of section 5 without crocoddyl.
NO_CROCODDYL = "Crocoddyl not installed (pip install -e .[bench])"


def median_time(fn, repeats: int, budget_s: float = TIME_BUDGET_S) -> float:
    """Median wall time of ``fn()`` (seconds) after one warm-up call."""
    def timed() -> float:
        start = time.perf_counter()
        fn()
        return time.perf_counter() - start

    return median_seconds(timed, repeats, budget_s)


def interleaved_seconds(fns, repeats: int, budget_s: float = TIME_BUDGET_S) -> list[float]:
    """The best seconds per call of each of ``fns``, timed in turns: blocks of calls about a
    millisecond long, one block of each function per round, at least 5 rounds, then more up
    to ``repeats`` while the whole takes under ``budget_s`` (a load that comes and goes then
    meets every function alike)."""
    sizes = []
    for fn in fns:  # the warm-up call sets the block's length
        start = time.perf_counter()
        fn()
        sizes.append(max(1, min(1000, int(1e-3 / max(time.perf_counter() - start, 1e-7)))))
    best = [math.inf] * len(fns)
    rounds, begin = 0, time.perf_counter()
    while rounds < 5 or (rounds < repeats and time.perf_counter() - begin < budget_s):
        for i, (fn, size) in enumerate(zip(fns, sizes, strict=True)):
            start = time.perf_counter()
            for _ in range(size):
                fn()
            best[i] = min(best[i], (time.perf_counter() - start) / size)
        rounds += 1
    return best


def median_seconds(fn, repeats: int, budget_s: float) -> float:
    """Median of the seconds ``fn()`` reports, after one warm-up call: at least 3 calls, then
    more up to ``repeats`` while their seconds sum to under ``budget_s``."""
    fn()
    times: list[float] = []
    while len(times) < 3 or (len(times) < repeats and sum(times) < budget_s):
        times.append(fn())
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


def jax_gradient(task: Task):
    """``z -> D J(z)`` by JAX: ``jit(grad)`` of the cost rolled out with ``lax.scan`` over the
    impacts, each the system's generated ``step_jax`` kernel (the same equations), float64.

    Raises:
        ImportError: without jax (the ``bench`` extra).
        NotImplementedError: for a system without a generated JAX step.
    """
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    system = task.system
    if not hasattr(system, "jax_step"):
        raise NotImplementedError(f"{type(system).__name__} has no JAX step")
    N, m = task.initial_guess.shape
    k = np.arange(1, N + 1)
    fixed = jnp.asarray(system.impact_inputs_batch(k, np.zeros((N, m))))
    control_index = jnp.asarray([system.input_names.index(c) for c in system.controls])
    per_impact = (jnp.asarray(task.weights), jnp.asarray(task.targets),
                  jnp.asarray(task.time_weights), jnp.asarray(task.time_targets))

    def cost(z):
        U = fixed.at[:, control_index].set(z.reshape(N, m))

        def impact(carry, row):
            x, tau = carry
            u, W, r, w, t = row
            duration, x_plus = system.jax_step(list(x), list(u))
            x_plus = jnp.stack(x_plus)
            tau = tau + duration
            e = x_plus - r
            return (x_plus, tau), 0.5 * e @ W @ e + 0.5 * w * (tau - t) ** 2

        start = (jnp.asarray(task.x0, dtype=jnp.float64), jnp.asarray(task.tau0, dtype=jnp.float64))
        return jax.lax.scan(impact, start, (U, *per_impact))[1].sum()

    gradient = jax.jit(jax.grad(cost))

    def call(z):
        return np.asarray(gradient(jnp.asarray(z)).block_until_ready())

    return call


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


_FIRST_CALL = """
import time
start = time.perf_counter()
from parkour_gym.tasks import make_task
from planners.objective import Objective
task = make_task("bounce", n_impacts=7)
ready = time.perf_counter()
Objective(task).gradient(task.initial_guess.ravel())
print(ready - start, time.perf_counter() - ready)
"""


def first_call_line() -> str:
    """The first compiled gradient in a fresh process: with numba's cache as it is here (the
    kernels cached), and with the generated sources only (numba compiles)."""
    import shutil
    import subprocess
    import tempfile

    from parkour_gym.codegen import cache_folder

    make_task("bounce").system  # noqa: B018 (the sources exist in this process's cache)
    out = []
    for state in ("cached", "compile"):
        env = dict(os.environ)
        with tempfile.TemporaryDirectory() as folder:
            if state == "compile":
                env["PARKOUR_GYM_CACHE"] = folder
                for path in cache_folder().glob("parkour_gym_kernels_parkourbot_*.py"):
                    shutil.copy(path, folder)
            run = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True,
                                 text=True, check=True).stdout.split()
        out.append(f"{state}: import + make_task {float(run[0]):.2f} s, first gradient "
                   f"{float(run[1]):.2f} s")
    return ("First compiled gradient in a fresh process (" + "; ".join(out)
            + "; compile: numba compiles the planner's kernels)\n")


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
    """The ways to one gradient at the task's guess, as callables returning ``(N m,)`` (the
    hand-written JAX one a device array, waited for).

    The torch entry is ``None`` without torch, the JAX ones without jax.
    """
    z = task.initial_guess.ravel()
    controls = task.initial_guess
    objective = Objective(task)
    # The compiled gradient (Objective.gradient, one compiled call) with its input changed
    # between calls, as the JAX peer's: no cache of either can answer.
    nudges = itertools.cycle(z + 1e-12 * np.arange(7)[:, None])
    forms = {
        "adjoint (compiled)": lambda: objective.gradient(next(nudges)),
        "adjoint (numpy assembly)": lambda: adjoint_gradient(linearize(task, controls)).ravel(),
        "paper (eqs. 11-12)": lambda: paper_gradient(linearize(task, controls))[0].ravel(),
        "central FD": lambda: finite_difference_gradient(task, z),
        "torch autograd": None,
        JAX_GENERATED: None,
        JAX_HAND_WRITTEN: None,
    }
    for form, make in (("torch autograd", torch_gradient), (JAX_GENERATED, jax_gradient)):
        try:
            gradient = make(task)
        except ImportError:
            continue
        forms[form] = lambda gradient=gradient: gradient(next(nudges))
    try:
        import jax.numpy as jnp

        from planners.bench.jax_peer import hand_written_gradient

        gradient = hand_written_gradient(task)
    except ImportError:
        return forms
    on_device = itertools.cycle([jnp.asarray(v) for v in z + 1e-12 * np.arange(7)[:, None]])
    forms[JAX_HAND_WRITTEN] = lambda: gradient(next(on_device)).block_until_ready()
    return forms


def bench_gradients(sizes, repeats: int, task_name: str = "bounce") -> list[dict]:
    """One row per (N, form): median time of one gradient at the paper's guess; the hand-written
    JAX row also ``paired``, the best seconds of ``Objective.gradient`` and of it timed in turns
    (:func:`interleaved_seconds`), the aim's figures."""
    rows = []
    for N in sizes:
        forms = gradient_forms(make_task(task_name, n_impacts=N))
        reference = forms[ADJOINT]()
        scale = max(1.0, float(np.abs(reference).max()))
        for form, fn in forms.items():
            if fn is None:
                rows.append(dict(N=N, form=form, seconds=None, difference=None))
                continue
            rows.append(dict(N=N, form=form, seconds=median_time(fn, repeats),
                             difference=float(np.abs(np.asarray(fn()) - reference).max()) / scale))
            if form == JAX_HAND_WRITTEN:
                rows[-1]["paired"] = interleaved_seconds([forms[ADJOINT], fn], repeats)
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
            extra = "agents" if r["form"].startswith("torch") else "bench"
            lines.append(f"| {r['N']} | {r['form']} | not installed (the {extra} extra) | | | |")
            continue
        adjoint = next(a for a in rows if a["N"] == r["N"] and a["form"] == ADJOINT)
        lines.append(f"| {r['N']} | {r['form']} | {1e3 * r['seconds']:.3f} | "
                     f"{1e6 * r['seconds'] / r['N']:.1f} | "
                     f"{r['seconds'] / adjoint['seconds']:.1f} | {r['difference']:.1e} |")
    return "\n".join(lines)


LONG_METHODS = ("gauss-newton", "l-bfgs-b")


def long_climbs(sizes) -> list[dict]:
    """One solve of the climb per size and method of :data:`LONG_METHODS`."""
    rows = []
    for N in sizes:
        task = make_task("climb", n_impacts=N)
        for method in LONG_METHODS:
            rows.append(dict(N=N, method=method, result=plan(task, method)))
    return rows


def long_climbs_table(rows: list[dict]) -> str:
    lines = ["| N | method | iterations | nfev | njev | nhev | seconds | initial cost | "
             "final cost | grad norm |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        r = row["result"]
        fail = "" if r.success else f" ({r.message})"
        lines.append(f"| {row['N']} | {row['method']}{fail} | {r.iterations} | {r.nfev} | "
                     f"{r.njev} | {r.nhev} | {r.seconds:.2f} | {r.initial_cost:.3g} | "
                     f"{r.cost:.4g} | {r.grad_norm:.1e} |")
    return "\n".join(lines)


# -- the CasADi + IPOPT peer (multiple shooting) ----------------------------------------------


def _gauss_newton_row(task: Task, repeats: int | None) -> dict:
    """Gauss-Newton through :func:`planners.plan`: iterations, wall seconds of the call (a
    median with ``repeats``, else one call), the cost by ``task.cost``; a ``ValueError``
    (the memory refusal) as the row's message."""
    def timed():
        start = time.perf_counter()
        result = plan(task, "gauss-newton")
        return time.perf_counter() - start, result

    try:
        seconds, result = timed()
        if repeats is not None:
            seconds = median_seconds(lambda: timed()[0], repeats, TIME_BUDGET_S)
    except ValueError as exc:
        return dict(message=str(exc))
    return dict(iterations=result.iterations, seconds=seconds, cost=float(task.cost(result.x)),
                success=result.success, message="" if result.success else result.message)


def _ipopt_row(task: Task, repeats: int | None) -> dict:
    """IPOPT on the multiple-shooting NLP: iterations, seconds of the solver call (a median with
    ``repeats``), build seconds, the cost by ``task.cost`` at its controls; a failure as the
    row's message."""
    try:
        problem = MultipleShooting(task, tol=PEER_TOL)
        out = problem.solve()
        seconds = out["seconds"]
        if repeats is not None:
            seconds = median_seconds(lambda: problem.solve()["seconds"], repeats, TIME_BUDGET_S)
    except (ValueError, RuntimeError) as exc:
        return dict(message=str(exc).splitlines()[0])
    return dict(iterations=out["iterations"], seconds=seconds, build=out["build_seconds"],
                cost=out["cost"], success=out["success"], status=out["status"],
                message=out.get("error", ""))


def peer_rows(sizes, repeats: int) -> list[dict] | None:
    """One row per case: the paper's three and the climbs of ``sizes`` impacts (median times up
    to :data:`PEER_MEDIAN_MAX_N` impacts, one solve each above), Gauss-Newton then IPOPT in this
    process; ``None`` without casadi."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return None
    cases = [(name, make_task(name), repeats) for name in PAPER_TASKS]
    cases += [(f"climb N = {N}", make_task("climb", n_impacts=N),
               repeats if N <= PEER_MEDIAN_MAX_N else None) for N in sizes]
    rows = []
    for case, task, reps in cases:
        rows.append(dict(case=case, N=task.n_impacts, gn=_gauss_newton_row(task, reps),
                         ipopt=_ipopt_row(task, reps)))
    return rows


def _against_peer(gn: dict, peer: dict, time_aim: float) -> tuple[bool, str]:
    """Whether Gauss-Newton's row ``gn`` meets an aim against a peer's row (its cost at most
    :data:`AIM_PEER_COST_REL` relatively above the peer's, in at most ``time_aim`` times its
    time), and the figures that say so."""
    ratio = gn["seconds"] / peer["seconds"]
    ok = (gn["cost"] <= peer["cost"] + AIM_PEER_COST_REL * abs(peer["cost"])
          and ratio <= time_aim)
    return ok, (f"cost {_cost_difference(gn['cost'], peer['cost']):+.1e} rel., time {ratio:.3g}x "
                f"({gn['seconds']:.3g} s vs {peer['seconds']:.3g} s)")


def _cost_difference(gn: float, ipopt: float) -> float:
    """``(GN - IPOPT) / max(|GN|, |IPOPT|)`` (0 when both are 0; NaN when one is NaN)."""
    scale = max(abs(gn), abs(ipopt))
    return 0.0 if scale == 0.0 else (gn - ipopt) / scale


def peer_table(rows: list[dict] | None) -> str:
    if rows is None:
        return NO_CASADI
    lines = ["| case | N | GN iterations | GN seconds | GN final cost | IPOPT iterations | "
             "IPOPT seconds | IPOPT build s | IPOPT final cost | IPOPT status | "
             "time GN / IPOPT | (GN - IPOPT) / max cost |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        gn, ip = row["gn"], row["ipopt"]
        left = (f"{gn['iterations']} | {gn['seconds']:.4g} | {gn['cost']:.10g}"
                + (f" ({gn['message']})" if gn["message"] else "")
                if "cost" in gn else f"{gn['message']} | |")
        right = (f"{ip['iterations']} | {ip['seconds']:.4g} | {ip['build']:.3g} | "
                 f"{ip['cost']:.10g}" + (f" ({ip['message']})" if ip["message"] else "")
                 + f" | {ip['status']}"
                 if "cost" in ip else f"{ip['message']} | | | |")
        both = "cost" in gn and "cost" in ip
        ratio = f"{gn['seconds'] / ip['seconds']:.3g}" if both else ""
        diff = f"{_cost_difference(gn['cost'], ip['cost']):+.2e}" if both else ""
        lines.append(f"| {row['case']} | {row['N']} | {left} | {right} | {ratio} | {diff} |")
    return "\n".join(lines)


def peer_aims(rows: list[dict] | None) -> list[str]:
    """The aims against CasADi + IPOPT, with the measured figures."""
    if rows is None:
        return [f"UNKNOWN against CasADi + IPOPT: {NO_CASADI}"]
    climbs = {row["N"]: row for row in rows if row["case"].startswith("climb N = ")}
    figures, met = [], True
    for N in AIM_PEER_SIZES:
        row = climbs.get(N)
        if row is None or "cost" not in row["gn"] or "cost" not in row["ipopt"]:
            why = "not run" if row is None else (row["gn"].get("message") or
                                                 row["ipopt"].get("message"))
            figures.append(f"N = {N} not measured ({why})")
            met = False
            continue
        ok, figure = _against_peer(row["gn"], row["ipopt"], AIM_PEER_TIME_RATIO)
        met = met and ok
        figures.append(f"N = {N}: {figure}")
    sizes = ", ".join(map(str, AIM_PEER_SIZES))
    out = [f"{verdict(met)} GN cost <= IPOPT cost ({AIM_PEER_COST_REL:g} rel) in <= "
           f"{AIM_PEER_TIME_RATIO:g}x IPOPT's time at N = {sizes}: " + "; ".join(figures)]

    def per_iteration(N):
        gn = climbs.get(N, {}).get("gn", {})
        return gn["seconds"] / gn["iterations"] if gn.get("iterations") else None

    small, large = per_iteration(1000), per_iteration(10000)
    label = (f"GN per-iteration time N=10000 / N=1000 within {AIM_PEER_PER_ITERATION:g}x")
    if small is None or large is None:
        missing = [str(N) for N, t in ((1000, small), (10000, large)) if t is None]
        out.append(f"{verdict(False)} {label}: N = {', '.join(missing)} not measured")
    else:
        growth = large / small
        out.append(f"{verdict(growth <= AIM_PEER_PER_ITERATION)} {label}: {growth:.1f}x "
                   f"({1e3 * large:.3g} ms vs {1e3 * small:.3g} ms per iteration)")
    return out


# -- the Crocoddyl peer (FDDP and box-FDDP on Python action models) -----------------------------


def _crocoddyl_row(peer, solver: str, repeats: int | None) -> dict:
    """Crocoddyl's ``solver`` on the shooting problem ``peer``
    (:class:`planners.bench.crocoddyl_peer.ShootingPeer`): iterations, seconds of the ``solve``
    call (a median with ``repeats``), the cost by ``task.cost``; from the first solve, the
    Python action models' ``calc`` and ``calcDiff`` calls, their microseconds per call and their
    share of the solve's seconds."""
    out = peer.solve(solver)
    seconds = out["seconds"]
    if repeats is not None:
        seconds = median_seconds(lambda: peer.solve(solver)["seconds"], repeats, TIME_BUDGET_S)
    return dict(iterations=out["iterations"], seconds=seconds, cost=out["cost"],
                success=out["success"], callbacks=out["callbacks"],
                us_per_call=tuple(1e6 * t / max(c, 1) for c, t in zip(
                    out["callbacks"], out["callback_seconds"], strict=True)),
                share=sum(out["callback_seconds"]) / out["seconds"], message=out.get("error", ""))


def crocoddyl_rows(sizes, repeats: int) -> list[dict] | None:
    """One row per climb of ``sizes`` impacts: Gauss-Newton, then each of Crocoddyl's
    :data:`~planners.bench.crocoddyl_peer.SOLVERS` on the same task in this process (median
    times up to :data:`PEER_MEDIAN_MAX_N` impacts, one solve each above), and the seconds of one
    the problem's build; ``None`` without crocoddyl."""
    try:
        from planners.bench import crocoddyl_peer
    except ImportError:
        return None
    rows = []
    for N in sizes:
        task = make_task("climb", n_impacts=N)
        reps = repeats if N <= PEER_MEDIAN_MAX_N else None
        peer = crocoddyl_peer.ShootingPeer(task)
        rows.append(dict(N=N, gn=_gauss_newton_row(task, reps), build=peer.build_seconds,
                         solvers={name: _crocoddyl_row(peer, name, reps)
                                  for name in crocoddyl_peer.SOLVERS}))
    return rows


def crocoddyl_table(rows: list[dict] | None) -> str:
    if rows is None:
        return NO_CROCODDYL
    from planners.bench.crocoddyl_peer import TH_STOP

    lines = [f"Crocoddyl's th_stop {TH_STOP:g} (its expected cost reduction).", "",
             "| N | planner | iterations | seconds | ms per iteration | final cost | "
             "calc, calcDiff calls | Python models' share | time GN / it | "
             "(GN - it) / max cost |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        gn = row["gn"]
        if "cost" not in gn:
            lines.append(f"| {row['N']} | Gauss-Newton | {gn['message']} | | | | | | | |")
        else:
            fail = f" ({gn['message']})" if gn["message"] else ""
            lines.append(f"| {row['N']} | Gauss-Newton{fail} | {gn['iterations']} | "
                         f"{gn['seconds']:.4g} | {1e3 * gn['seconds'] / gn['iterations']:.3g} | "
                         f"{gn['cost']:.10g} | | | | |")
        for name, it in row["solvers"].items():
            fail = f" ({it['message']})" if it["message"] else ("" if it["success"]
                                                                 else " (not converged)")
            both = "cost" in gn and math.isfinite(it["cost"])
            ratio = f"{gn['seconds'] / it['seconds']:.3g}" if both else ""
            diff = f"{_cost_difference(gn['cost'], it['cost']):+.2e}" if both else ""
            lines.append(f"| {row['N']} | Crocoddyl {name}{fail} | {it['iterations']} | "
                         f"{it['seconds']:.4g} | "
                         f"{1e3 * it['seconds'] / max(it['iterations'], 1):.3g} | "
                         f"{it['cost']:.10g} | {it['callbacks'][0]}, {it['callbacks'][1]} | "
                         f"{it['share']:.0%} | {ratio} | {diff} |")
    lines.append("")
    lines.append("Per call of the Python action models (calc, calcDiff; over every call of the "
                 "solves above), and the problem's build: " + "; ".join(
                     f"N = {row['N']} {name}: "
                     + ", ".join(f"{t:.1f}" for t in it["us_per_call"])
                     + " us" for row in rows for name, it in row["solvers"].items())
                 + "; build " + ", ".join(f"{row['build']:.3g} s (N = {row['N']})"
                                          for row in rows))
    return "\n".join(lines)


def crocoddyl_aims(rows: list[dict] | None) -> list[str]:
    """The aim against Crocoddyl's FDDP and box-FDDP, with the measured figures and what bounds
    each side."""
    if rows is None:
        return [f"UNKNOWN against Crocoddyl: {NO_CROCODDYL}"]
    by_n = {row["N"]: row for row in rows}
    figures, bounds, met = [], [], True
    for N in AIM_PEER_SIZES:
        row = by_n.get(N)
        if row is None or "cost" not in row["gn"]:
            figures.append(f"N = {N} not measured ("
                           + ("not run" if row is None else row["gn"]["message"]) + ")")
            met = False
            continue
        gn = row["gn"]
        parts = []
        for name, it in row["solvers"].items():
            if not math.isfinite(it["cost"]):
                parts.append(f"{name} infeasible ({it['message']})")
                met = False
                continue
            ok, figure = _against_peer(gn, it, AIM_CROCODDYL_TIME_RATIO)
            met = met and ok
            parts.append(f"{name} {figure}")
            # Outside the callbacks' bodies: its sweeps, line search and the calls into Python.
            rest = it["seconds"] * (1.0 - it["share"])
            bounds.append(f"N = {N} {name} {1e3 * it['seconds'] / max(it['iterations'], 1):.3g} "
                          f"ms per iteration, {it['share']:.0%} in its Python calc/calcDiff "
                          f"(the rest, its C++ and the calls into Python, {rest:.3g} s: GN "
                          f"{gn['seconds'] / rest:.2g}x that)")
        figures.append(f"N = {N}: " + ", ".join(parts))
        bounds.append(f"N = {N} GN {1e3 * gn['seconds'] / gn['iterations']:.3g} ms per "
                      "iteration (compiled)")
    sizes = ", ".join(map(str, AIM_PEER_SIZES))
    return [f"{verdict(met)} GN cost <= Crocoddyl FDDP's and BoxFDDP's ({AIM_PEER_COST_REL:g} "
            f"rel) in <= {AIM_CROCODDYL_TIME_RATIO:g}x their time at N = {sizes}: "
            + "; ".join(figures),
            "        what bounds each: " + "; ".join(bounds)]


def jax_aims(gradient_rows: list[dict]) -> list[str]:
    """The aim against the hand-written JAX gradient at :data:`AIM_JAX_SIZES`, from the
    interleaved timing (``paired``) of :func:`bench_gradients`."""
    figures, met = [], True
    for N in AIM_JAX_SIZES:
        row = next((r for r in gradient_rows if r["N"] == N and r["form"] == JAX_HAND_WRITTEN),
                   None)
        if row is None or row["seconds"] is None:
            figures.append(f"N = {N} not measured ("
                           + ("not in --sizes" if row is None else "jax is not installed, "
                              "pip install -e .[bench]") + ")")
            met = False
            continue
        ours, theirs = row["paired"]
        met = met and ours / theirs <= AIM_JAX_RATIO
        figures.append(f"N = {N}: {ours / theirs:.2f}x ({1e6 * ours:.1f} us vs "
                       f"{1e6 * theirs:.1f} us)")
    sizes = ", ".join(map(str, AIM_JAX_SIZES))
    return [f"{verdict(met)} Objective.gradient takes <= {AIM_JAX_RATIO:g}x the hand-written JAX "
            f"jit(grad)'s time (on device, timed in turns, best of each) at N = {sizes}: "
            + "; ".join(figures)]


def verdict(met: bool) -> str:
    return "MET    " if met else "NOT MET"


def aims(method_rows: list[dict], gradient_rows: list[dict], long_rows: list[dict]) -> list[str]:
    """One line per aim of the issues: the measured figure and whether it is met."""
    out = []
    for method in dict.fromkeys(r["method"] for r in method_rows):
        rows = [r for r in method_rows if r["method"] == method]
        it = max(r["iterations"] for r in rows)
        worst = max(r["seconds"] for r in rows)
        ok = all(r["success"] for r in rows) and it <= AIM_ITERATIONS and worst < AIM_SOLVE_S
        default = " (default)" if method == DEFAULT_METHOD else ""
        out.append(f"{verdict(ok)} {method}{default}: every paper case in "
                   f"<= {AIM_ITERATIONS} iterations and < {1e3 * AIM_SOLVE_S:.0f} ms: at most "
                   f"{it} iterations, slowest {1e3 * worst:.2f} ms")
    for r in method_rows:
        if r["method"] == "gauss-newton":
            out.append(f"{verdict(r['success'] and r['seconds'] < AIM_GN_CASE_S)} Gauss-Newton on "
                       f"{r['case']} under {1e3 * AIM_GN_CASE_S:.1f} ms: {1e3 * r['seconds']:.3f} ms")
    for row in long_rows:
        if row["method"] == "gauss-newton" and row["N"] == 1000:
            r = row["result"]
            out.append(f"{verdict(r.success and r.seconds < AIM_GN_LONG_S)} Gauss-Newton on the "
                       f"1000-impact climb under {AIM_GN_LONG_S:g} s: {r.seconds:.3f} s")

    def seconds(N, form):
        return next((r["seconds"] for r in gradient_rows if r["N"] == N and r["form"] == form),
                    None)

    sizes = sorted({r["N"] for r in gradient_rows})
    small, large = sizes[0], sizes[-1]
    adjoint = seconds(small, ADJOINT)
    out += jax_aims(gradient_rows)
    for form, aim in (("torch autograd", AIM_TORCH_RATIO), ("central FD", AIM_FD_RATIO)):
        other = seconds(small, form)
        if other is None:
            out.append(f"UNKNOWN at N = {small}: {form} not measured")
            continue
        ratio = other / adjoint
        out.append(f"{verdict(ratio >= aim)} at N = {small} the exact "
                   f"(adjoint) gradient is >= {aim:.0f}x faster than {form}: {ratio:.1f}x")
    growth = seconds(large, ADJOINT) / adjoint
    out.append(f"{verdict(growth <= AIM_GROWTH)} the adjoint at N = {large} "
               f"within {AIM_GROWTH:.0f}x its N = {small} time: {growth:.1f}x "
               f"({large / small:.0f}x the impacts)")
    out.append("NOT MEASURED here: the mpc decision per impact (parkour-compare's climb episodes)")
    return out


def _single_threaded(argv: list[str] | None) -> None:
    """Re-execute with one BLAS thread unless the caller chose the thread count."""
    if os.environ.get("OPENBLAS_NUM_THREADS") is None:
        env = dict(os.environ, **{name: "1" for name in THREAD_VARIABLES})
        args = sys.argv[1:] if argv is None else argv
        os.execve(sys.executable, [sys.executable, "-m", "planners.bench.plan", *args], env)


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="parkour-bench-plan", description=__doc__.split("\n")[0])
    parser.add_import_option()
    parser.add_argument("--repeats", type=int, default=101, help="most timed repeats per entry")
    parser.add_argument("--sizes", default="6,60,600",
                        help="comma-separated N for the gradient timings (default 6,60,600)")
    parser.add_argument("--long", default="100,1000",
                        help="comma-separated N of the long climbs (default 100,1000; '' skips)")
    parser.add_argument("--peer-sizes", default="100,1000,10000",
                        help="comma-separated N of the climbs solved by CasADi + IPOPT and "
                             "Gauss-Newton (default 100,1000,10000; '' runs only the paper's "
                             "cases)")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help=f"comma-separated methods (default all: {','.join(METHODS)})")
    parser.add_argument("--twins", action="store_true",
                        help="time only the guard-only and integrated-flight gradients and "
                             "rollouts against the closed form of the same system (N = 8)")
    return parser


@console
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
    try:
        peer_sizes = sorted({int(v) for v in args.peer_sizes.split(",") if v})
    except ValueError:
        parser.error(f"--peer-sizes must be comma-separated integers, got {args.peer_sizes!r}")
    if peer_sizes and min(peer_sizes) < 1:
        parser.error("every N of --peer-sizes must be >= 1")
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    for N in long_sizes:  # before any timing: a climb the memory cannot hold is refused now
        for method in LONG_METHODS:
            try:
                check_memory(make_task("climb", n_impacts=N), method)
            except ValueError as exc:
                parser.error(f"--long {N}: {exc}")
    _single_threaded(argv)
    try:
        import torch

        torch_version = torch.__version__
    except ImportError:
        torch_version = "not installed"
    threads = ", ".join(f"{v}={os.environ.get(v)}" for v in THREAD_VARIABLES)
    print(f"# parkour-bench-plan: Python {platform.python_version()}, numpy {np.__version__}, "
          f"torch {torch_version}, {os.cpu_count()} CPUs, {threads}")
    if args.twins:
        print("\n## Each path against the closed form of the same system (Objective.gradient, "
              "task.rollout; the two take turns)\n")
        print(twins_table(twin_rows()))
        return 0
    print(f"\n## The paper's cases to ||grad|| < {DEFAULT_TOL:g}\n")
    method_rows = bench_methods(methods, args.repeats)
    print(methods_table(method_rows))
    print("\n## One gradient of the bounce cost (paper's guess)\n")
    print(first_call_line())
    gradient_rows = bench_gradients(sizes, args.repeats)
    print(gradients_table(gradient_rows))
    long_rows = long_climbs(long_sizes)
    if long_sizes:
        print(f"\n## Long climbs (h = 0.15, the paper's guess) to ||grad|| < {DEFAULT_TOL:g}\n")
        print(long_climbs_table(long_rows))
    print("\n## CasADi + IPOPT (multiple shooting) against the project's Gauss-Newton, same "
          "process\n")
    print(f"Paper cases and climbs up to N = {PEER_MEDIAN_MAX_N}: median seconds; longer climbs: "
          f"one solve each. GN: plan(task, 'gauss-newton') "
          f"to ||grad|| < {DEFAULT_TOL:g}, seconds of the call; IPOPT: planners.bench.casadi_peer "
          f"(tol {PEER_TOL:g}, exact Hessian, MUMPS), seconds of the solver call, the NLP's "
          "build apart; both final costs by task.cost.\n")
    peer = peer_rows(peer_sizes, args.repeats)
    print(peer_table(peer))
    print("\n## Crocoddyl (FDDP, box-FDDP on Python action models) against the project's "
          "Gauss-Newton, same process\n")
    print(f"Climbs up to N = {PEER_MEDIAN_MAX_N}: median seconds; longer: one solve each. "
          "Crocoddyl: planners.bench.crocoddyl_peer (one node per impact on the project's step "
          "and slot-derivative kernels, its th_stop, the guess rolled out), seconds of solve(); "
          "BoxFDDP's box the planners' control bounds; final costs by task.cost.\n")
    croc = crocoddyl_rows(peer_sizes, args.repeats)
    print(crocoddyl_table(croc))
    print("\n## Aims\n")
    for line in aims(method_rows, gradient_rows, long_rows) + peer_aims(peer) + crocoddyl_aims(croc):
        print(f"    {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
