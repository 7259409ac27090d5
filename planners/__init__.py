"""Planners for hybrid systems with impacts: the paper's explicit gradient and its optimizers.

One entry point, :func:`plan`, dispatches through :data:`REGISTRY` (a method name -> solver
table, as :func:`scipy.optimize.minimize`'s ``method=``); each :class:`Method` declares its
options and their defaults, which ``plan(..., options={...})`` overrides.

>>> from parkour_gym.tasks import make_task
>>> from planners import plan
>>> result = plan(make_task("bounce"))  # Gauss-Newton; method="newton", "bfgs", ...
>>> result.success, result.fun < 1e-10, result.nit == result.iterations
(True, True, True)
>>> plan(make_task("bounce"), "newton", options={"initial_trust_radius": 0.1}).success
True
"""

from __future__ import annotations

import contextlib
import functools
import math
import numbers
import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from parkour_gym.errors import ImpactError
from parkour_gym.rollout import as_controls
from parkour_gym.tasks import Task
from parkour_gym.threads import blas_threads, limited_blas
from planners.bounds import check_within, control_bounds, free_variables
from planners.compiled import compiled_feedback, solver_choice
from planners.hessian import has_second_derivatives
from planners.ilqr import RELATIVE_MU, ilqr
from planners.least_squares import gauss_newton
from planners.newton import newton_trust_region
from planners.objective import GRADIENTS, Objective
from planners.result import PlanResult
from planners.riccati import feedback_law
from planners.scipy_methods import scipy_minimize
from planners.steepest import steepest_descent

#: The fastest method that solved every benchmark case (``parkour-bench-plan``).
DEFAULT_METHOD = "gauss-newton"
#: The paper's stopping test: ``||D J|| < 1e-5``.
DEFAULT_TOL = 1e-5
#: :func:`plan` reports a solve's progress after this many seconds, and again after every such
#: interval (seconds).
PROGRESS_SECONDS = 1.0


@dataclass(frozen=True)
class Option:
    """One setting of a method: its default and its valid range.

    Attributes:
        default: the value used unless ``plan(..., options=...)`` gives another.
        low, high: the valid range: ``low < value < high`` for a real option, ``low <= value <=
            high`` for an integer one.
        doc: what it sets, with its unit.
    """

    default: float | int
    low: float
    high: float
    doc: str

    @property
    def integer(self) -> bool:
        return isinstance(self.default, int)

    def problem(self, name: str, value) -> str | None:
        """Why ``value`` is not valid for this option (``None``: it is)."""
        if self.integer:
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                return f"option {name} must be an integer, got {value!r}"
            if not self.low <= value <= self.high:
                return f"option {name} must be in [{self.low:g}, {self.high:g}], got {value!r}"
            return None
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            return f"option {name} must be a finite number, got {value!r}"
        if not self.low < value < self.high:
            return f"option {name} must be in ({self.low:g}, {self.high:g}), got {value!r}"
        return None


#: ``(hessians, jacobians, vectors, curvatures)``: how many dense ``(N m, N m)`` matrices,
#: dense ``(N (n+1), N m)`` Jacobians, extra ``(N m,)`` vectors and per-impact second
#: derivatives ``(N, n+1+m, n+1+m, n+1+m)`` (the exact Hessian's step curvature) a method holds
#: at its peak.
MemoryModel = Callable[[dict], tuple[float, float, float, float]]

#: Bytes per impact of a rollout, its linearization and the O(N) bookkeeping around them, per
#: ``(n + 1 + m)^2`` (measured with :mod:`tracemalloc`: ``tests/test_planner_memory.py``).
LINEAR_BYTES = 8 * 12.0


@dataclass(frozen=True)
class Method:
    """A planning method: its solver, its options and what it holds in memory.

    Attributes:
        name: the name :func:`plan` takes.
        solve: ``solve(objective, z0, lo, hi, tol, maxiter, callback, **options) -> (z, f, g,
            iterations, success, message, history)``, keeping every iterate in ``[lo, hi]``.
        options: option name -> :class:`Option`.
        memory: ``options -> (hessians, jacobians, vectors)`` (:data:`MemoryModel`).
        summary: one line for the docs and ``--help``.
        consistent: ``options -> problem or None``, for constraints between options.
    """

    name: str
    solve: Callable
    options: Mapping[str, Option]
    memory: MemoryModel
    summary: str
    consistent: Callable[[dict], str | None] = lambda options: None

    def resolve(self, options: Mapping | None) -> dict:
        """The defaults updated by ``options``.

        Raises:
            ValueError: naming an unknown key (with the valid ones) or an invalid value.
        """
        if not options:
            return dict(self._defaults)
        options = dict(options)
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            raise ValueError(f"unknown option {unknown[0]!r} for method {self.name!r}; its options "
                             f"are {', '.join(self.options) or '(none)'}")
        for key, value in options.items():
            problem = self.options[key].problem(key, value)
            if problem:
                raise ValueError(f"method {self.name!r}: {problem}")
        return self._consistent({key: opt.default for key, opt in self.options.items()} | options)

    @functools.cached_property
    def _defaults(self) -> dict:
        """The default options, checked once (every plan call without options resolves them)."""
        return self._consistent({key: opt.default for key, opt in self.options.items()})

    def _consistent(self, resolved: dict) -> dict:
        """``resolved``, or a ValueError naming the problem between its options."""
        problem = self.consistent(resolved)
        if problem:
            raise ValueError(f"method {self.name!r}: {problem}")
        return resolved


_ARMIJO = {
    "c1": Option(1e-4, 0.0, 1.0, "Armijo sufficient-decrease constant"),
    "shrink": Option(0.5, 0.0, 1.0, "backtracking factor after a rejected trial step"),
    "grow": Option(2.0, 0.0, math.inf, "first trial step over the last accepted one"),
    "first_step": Option(1.0, 0.0, math.inf, "first trial step of the first iteration"),
    "min_step": Option(1e-16, 0.0, math.inf, "smallest trial step before the search gives up"),
}
_TRUST = {
    "initial_trust_radius": Option(0.25, 0.0, math.inf, "first trust radius (rad for angles)"),
    "max_trust_radius": Option(10.0, 0.0, math.inf, "largest trust radius"),
}
_DAMPING = {
    "newton_after": Option(10, 0, 2**62, "Levenberg-Marquardt iterations before an unconverged "
                           "solve continues with newton (the hand-over)"),
    "relative_mu": Option(1e-3, 0.0, math.inf, "first damping mu over the largest diagonal entry"
                          " of R^T R"),
    "max_step": Option(0.075, 0.0, math.inf, "largest change of one control in a step (rad for angles)"),
}
_BARRIER = {"barrier_factor": Option(10.0, 0.0, math.inf, "an infeasible trial point costs 1 + "
                                     "this times the largest |J| seen")}


def _radii_ordered(o: dict) -> str | None:
    if o["initial_trust_radius"] > o["max_trust_radius"]:
        return (f"initial_trust_radius {o['initial_trust_radius']:g} exceeds max_trust_radius "
                f"{o['max_trust_radius']:g}")
    return None


def _wolfe_ordered(o: dict) -> str | None:
    return None if o["c1"] < o["c2"] else f"needs c1 < c2, got c1 = {o['c1']:g}, c2 = {o['c2']:g}"


#: Every method :func:`plan` accepts, by name.
REGISTRY: dict[str, Method] = {m.name: m for m in (
    Method("steepest", steepest_descent, _ARMIJO, lambda o: (0, 0, 4, 0),
           "the paper's: projected steepest descent with Armijo backtracking"),
    Method("gauss-newton", gauss_newton, _DAMPING | _TRUST, lambda o: (0, 0, 12, 2),
           "Levenberg-Marquardt on the residuals, then newton after newton_after iterations "
           "(Riccati recursion, memory O(N))", _radii_ordered),
    Method("ilqr", ilqr, {
        "relative_mu": Option(RELATIVE_MU, 0.0, math.inf, "first damping mu over the smallest diagonal "
                              "entry of R^T R on the free controls"),
        "newton_after": _DAMPING["newton_after"]} | _TRUST, lambda o: (0, 0, 12, 2),
        "iterative LQR: Gauss-Newton's Riccati step flown with its feedback law (long horizons), "
        "then newton after newton_after iterations (memory O(N))", _radii_ordered),
    Method("newton", newton_trust_region, _TRUST, lambda o: (0, 0, 12, 2),
           "trust-region Newton on the exact Hessian (Riccati recursion, memory O(N))",
           _radii_ordered),
    Method("bfgs", functools.partial(scipy_minimize, method="bfgs"), {
        "c1": Option(1e-4, 0.0, 1.0, "Wolfe sufficient-decrease constant of scipy's line search"),
        "c2": Option(0.9, 0.0, 1.0, "Wolfe curvature constant of scipy's line search"),
        **_BARRIER}, lambda o: (8, 0, 12, 0),
        "scipy's BFGS (dense inverse Hessian) on the box map", _wolfe_ordered),
    Method("l-bfgs-b", functools.partial(scipy_minimize, method="l-bfgs-b"), {
        "maxcor": Option(10, 1, 1000, "correction pairs kept (scipy's maxcor)"),
        "maxls": Option(20, 1, 1000, "line search steps per iteration (scipy's maxls)"),
        **_BARRIER}, lambda o: (0, 0, 4 * o["maxcor"] + 16, 0),
        "scipy's L-BFGS-B with the box as its bounds (memory O(N))"),
    Method("trust-exact", functools.partial(scipy_minimize, method="trust-exact"), {
        "initial_trust_radius": Option(1.0, 0.0, math.inf, "first trust radius (scipy's)"),
        "max_trust_radius": Option(1000.0, 0.0, math.inf, "largest trust radius (scipy's)"),
        "eta": Option(0.15, 0.0, 0.25, "accept a step whose actual decrease is at least this "
                      "fraction of the predicted"),
        **_BARRIER}, lambda o: (8, 3, 12, 2),
        "scipy's trust-exact on the exact Hessian, on the box map", _radii_ordered),
)}
#: Methods :func:`plan` accepts.
METHODS = tuple(REGISTRY)


def memory_estimate(task: Task, method: str = DEFAULT_METHOD, options: Mapping | None = None,
                    gradient: str = "adjoint") -> int:
    """Bytes ``plan(task, method, ...)`` needs at its peak, estimated from the problem's size.

    ``8 (a (N m)^2 + b N (n+1) N m + c N m + d N p^3) + LINEAR_BYTES N p^2`` (``p = n+1+m``)
    with the method's ``(a, b, c, d)`` (:attr:`Method.memory`): the dense Hessians, the dense
    state Jacobians (``b += 2`` for the O(N^2) paper-form gradient), the vectors and the step
    curvatures it holds (``d >= 2`` for every method: the feedback law of the result), plus the
    rollout, the linearization and the Riccati factors, O(N).

    Raises:
        ValueError: for an unknown method or option.
    """
    spec = _method(method)
    return _estimate(task, spec, spec.resolve(options), gradient)


def _estimate(task: Task, spec: Method, resolved: dict, gradient: str) -> int:
    """:func:`memory_estimate` with the method's options already resolved."""
    N, n1, m = task.n_impacts, task.system.state_dim + 1, task.system.control_dim
    hessians, jacobians, vectors, curvatures = spec.memory(resolved)
    if gradient == "paper":
        jacobians += 2
    curvatures = max(curvatures, 2)  # the plan's feedback law: one exact-Hessian model at the end
    nm = N * m
    dense = (hessians * nm * nm + jacobians * N * n1 * nm + vectors * nm
             + curvatures * N * (n1 + m) ** 3)
    return int(8 * dense + LINEAR_BYTES * N * (n1 + m) ** 2)


#: :func:`check_memory` leaves estimates below this unchecked: reading ``/proc/meminfo`` took
#: longer than a receding-horizon tail's setup, and no machine that runs Python lacks 64 MiB.
UNCHECKED_BYTES = 64 * 2**20


def available_memory() -> int | None:
    """Bytes of memory available now: ``MemAvailable`` of ``/proc/meminfo``, else the free
    physical pages (``os.sysconf``); ``None`` where neither is known."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(task: Task, method: str = DEFAULT_METHOD, options: Mapping | None = None,
                 gradient: str = "adjoint") -> None:
    """Raise a one-line ValueError if :func:`memory_estimate` exceeds :func:`available_memory`
    (estimates under :data:`UNCHECKED_BYTES` are not checked)."""
    spec = _method(method)
    _check_estimate(task, spec, spec.resolve(options), gradient)


def _check_estimate(task: Task, spec: Method, resolved: dict, gradient: str) -> None:
    """:func:`check_memory` with the method's options already resolved."""
    method = spec.name
    need = _estimate(task, spec, resolved, gradient)
    if need < UNCHECKED_BYTES:
        return
    have = available_memory()
    if have is not None and need > have:
        bounded = [name for name, m in REGISTRY.items() if m.memory(m.resolve(None))[:2] == (0, 0)]
        raise ValueError(
            f"method {method!r} needs about {need / 2**30:.3g} GiB for {task.n_impacts} impacts "
            f"({task.n_impacts * task.system.control_dim} controls), more than the "
            f"{have / 2**30:.3g} GiB of memory available; use "
            f"{'the adjoint gradient and ' if gradient == 'paper' else ''}a method whose memory "
            f"is O(N) ({', '.join(bounded)}) or fewer impacts"
        )


def _method(method: str) -> Method:
    if method not in REGISTRY:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return REGISTRY[method]


def plan(
    task: Task,
    method: str = DEFAULT_METHOD,
    initial_guess=None,
    tol: float = DEFAULT_TOL,
    maxiter: int = 20000,
    gradient: str = "adjoint",
    callback=None,
    options: Mapping | None = None,
    feedback: bool = True,
    progress=None,
) -> PlanResult:
    """Find locally optimal impact controls for ``task`` within its feasible box.

    Every method keeps every iterate in the box of :func:`planners.bounds.control_bounds` (the
    system's bounds and the environments' ranges) and reports ``success`` exactly when the
    projected gradient norm at the point it returns is below ``tol``, its stopping test.

    Args:
        task: the task (system, start, costs).
        method: a key of :data:`REGISTRY`: ``"steepest"`` (the paper's), ``"gauss-newton"``
            (Levenberg-Marquardt on the residuals), ``"newton"`` (trust region, exact
            Hessian), or scipy's ``"bfgs"``, ``"l-bfgs-b"``, ``"trust-exact"`` with the exact
            derivatives.
        initial_guess: starting controls, shape ``(N, m)`` or ``(N,)``; default the task's.
        tol: stop when the projected gradient norm is below ``tol`` (> 0).
        maxiter: most iterations (>= 0).
        gradient: ``"adjoint"`` or ``"paper"`` form of the exact gradient.
        callback: ``callback(iteration, z, cost, gradient)`` after every iteration.
        options: the method's settings (:attr:`Method.options`), e.g. ``{"max_step": 0.1}``.
        feedback: compute the plan's feedback gains (:attr:`PlanResult.gains`; one more
            linearization and Riccati factorization, O(N)); ``False`` leaves them ``None``.
        progress: ``progress(iteration, cost, grad_norm, seconds)`` every
            :data:`PROGRESS_SECONDS` of a solve that lasts longer (none for a shorter one), from
            another thread, with the latest iterate's entry of :attr:`PlanResult.history` and the
            seconds since the solve started; it does not change the solve (the compiled loops
            write :attr:`~planners.objective.Objective.progress` as they go).

    Raises:
        ImpactError: if the initial guess is infeasible (naming the impact and the reason).
        ValueError: for an unknown method or option, an invalid option value, a malformed
            guess, a guess outside the bounds, or a problem whose estimated memory
            (:func:`memory_estimate`) exceeds the memory available. All before any work.
        NotImplementedError: for ``newton`` or ``trust-exact`` on a system without second slot
            derivatives (every :class:`~parkour_gym.symbolic.SymbolicSystem` has them).
    """
    spec = _method(method)
    resolved = spec.resolve(options)
    if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not (0.0 < tol < math.inf):
        raise ValueError(f"tol must be > 0 and finite, got {tol!r}")
    if isinstance(maxiter, bool) or not isinstance(maxiter, numbers.Integral) or maxiter < 0:
        raise ValueError(f"maxiter must be a non-negative integer, got {maxiter!r}")
    if gradient not in GRADIENTS:
        raise ValueError(f"gradient must be one of {GRADIENTS}, got {gradient!r}")
    _check_estimate(task, spec, resolved, gradient)
    blas_threads()  # a malformed PARKOUR_GYM_BLAS_THREADS is named before any work
    shape = task.initial_guess.shape
    guess = task.initial_guess if initial_guess is None else initial_guess
    z0 = as_controls(guess, task.n_impacts, task.system.control_dim).ravel()
    lo, hi = control_bounds(task)
    objective = Objective(task, gradient)
    start = time.perf_counter()
    with solver_choice(task):  # the compiled solver where it costs less than the Python loop
        initial_cost = objective.start(z0)  # raises if infeasible, naming the impact
        check_within(task, z0, lo, hi)
        objective.note(0, initial_cost, math.nan)
        with limited_blas():
            with _reporting(objective, progress, start):
                z, f, g, nit, success, message, history = spec.solve(
                    objective, z0, lo, hi, tol, int(maxiter), callback, **resolved)
            seconds = time.perf_counter() - start
            gains = _feedback(objective, z, g, lo, hi) if feedback else None
    return PlanResult(
        task=task.name, method=method, x=z.reshape(shape), cost=float(f),
        initial_cost=float(initial_cost), gradient=g.reshape(shape),
        grad_norm=float(np.linalg.norm(g)), iterations=nit, nfev=objective.nfev,
        njev=objective.njev, nhev=objective.nhev, seconds=seconds, success=success,
        message=message, history=history, result_keys=task.system.result_keys,
        gains=None if gains is None else gains[:, :, :-1],
        time_gains=None if gains is None else gains[:, :, -1],
    )


@contextlib.contextmanager
def _reporting(objective: Objective, progress, start: float):
    """While the block runs, ``progress(iteration, cost, grad_norm, seconds)`` from a thread
    every :data:`PROGRESS_SECONDS` with ``objective.progress`` (nothing when ``progress`` is
    ``None``)."""
    if progress is None:
        yield
        return
    done = threading.Event()

    def report():
        while not done.wait(PROGRESS_SECONDS):
            iteration, cost, grad_norm = objective.progress.tolist()
            progress(int(iteration), cost, grad_norm, time.perf_counter() - start)

    thread = threading.Thread(target=report, name="plan-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


def _feedback(objective: Objective, z, g, lo, hi) -> np.ndarray | None:
    """The plan's Riccati gains ``(N, m, n+1)`` (:func:`planners.riccati.feedback_law`): the
    exact Hessian's where the system has second slot derivatives and it is positive definite
    at ``z``, else the Gauss-Newton matrix's; ``None`` if neither is. Second slot derivatives
    made on demand (an integrated flight's, ``system.second_order_on_demand``) are used only
    after a method that made an exact Hessian, so a first-order method never pays for them."""
    free = free_variables(z, g, lo, hi)
    system = objective.task.system
    exact = has_second_derivatives(system) and (
        not getattr(system, "second_order_on_demand", False) or objective.exact_hessians > 0)
    done, gains = compiled_feedback(objective.task, z, free, exact)  # where the system has one
    if done:
        return gains
    try:
        if exact:
            gains = feedback_law(objective.model(z, exact=True, count=False), free)
            if gains is not None:
                return gains
        return feedback_law(objective.model(z, exact=False, count=False), free)
    except ImpactError:  # a degenerate impact at the plan: no derivatives
        return None
