"""A system's compiled solver: its generated module and the calls into it.

:mod:`planners.compiled_solver` is the source; :func:`compiled_kernels` writes it into one
module per system (the kernel cache, :func:`parkour_gym.codegen.load_generated`), and the
functions here run it on a task's arrays: :func:`compiled_cost` (the cost) and
:func:`compiled_feedback` (the plan's gains); :mod:`planners.compiled_loops` runs its
second-order loops through :func:`compiled_call`. Each returns ``None`` (or says not done) where
the system has no compiled planner kernels or the solver does not compile, and the caller runs
the Python it replaces. This module knows tasks and arrays only, so
:class:`planners.objective.Objective` can take its cost from here.

A :func:`planners.plan` runs the compiled solver only where it costs less than the Python it
replaces (:func:`solver_choice`): compiling it for a new system takes 10-20 s of CPU, more than
a plan's whole Python loop (a 2-state ball's first plan 5.8 s of CPU instead of 18.9, a cached
climb's at N = 100 / 10000 0.5 / 0.7 s against the compiled 0.7 / 0.8 s), and what it wins is
the Python around each of many small plans (a receding-horizon episode's). The iterates are the
same either way (``tests/test_compiled_solver.py``), so the choice changes no result, only its
time.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import os
import time
import warnings
import weakref
from pathlib import Path

import numpy as np

#: The compiled solver's source and the Riccati sweeps it calls (:mod:`planners.compiled_solver`),
#: read once: a process keeps the key of the code it runs.
_SOLVER_SOURCE = Path(__file__).with_name("compiled_solver.py").read_text()
_SOLVER_DIGEST = hashlib.sha256(
    (_SOLVER_SOURCE + Path(__file__).with_name("riccati_kernels.py").read_text()).encode()
).hexdigest()[:16]
#: The solver's names for the parts of the system's kernels; the second slot derivatives only
#: where the system has them (:mod:`planners.compiled_solver`).
_SOLVER_NAMES = {"system_rollout": "_linearize", "system_assemble": "_assemble",
                 "system_adjoint": "_adjoint", "system_flight_hessian": "flight_hessian",
                 "system_impact_hessian": "impact_hessian"}
#: The solver's jobs that call the system's second slot derivatives: not run (``None``: the caller
#: runs the Python they replace) where the system's compiled kernels have none (an integrated
#: flight's are a module of their own, made on demand, which the Python model reaches:
#: :mod:`parkour_gym.codegen.flow_hessian`).
_EXACT_JOBS = frozenset({"trust_region_newton", "feedback_exact"})
#: The compiled solver module by kernel module name, ``None`` where it did not compile.
_SOLVERS: dict = {}
#: Why the compiled solver of a kernel module is not used, by its name (warned about once).
SOLVER_FAILURES: dict[str, str] = {}


def compiled_kernels(system_module: str):
    """The compiled solver (:mod:`planners.compiled_solver`) against the generated kernel module
    named ``system_module``, generated into the kernel cache on first use; ``None`` where it
    does not load or one of its functions did not compile (warned about once)."""
    if system_module in _SOLVERS:
        return _SOLVERS[system_module]
    from parkour_gym.codegen import load_generated

    def source() -> str:  # the module by its name as a literal: any name is only data here
        head = ["import sys", "", f"_kernels = sys.modules[{system_module!r}]"]
        head += [f"{ours} = getattr(_kernels, {theirs!r}, None)"
                 for ours, theirs in _SOLVER_NAMES.items()]
        return "\n".join(head) + "\n\n" + _SOLVER_SOURCE

    try:
        module = load_generated(f"{system_module}_lm_{_SOLVER_DIGEST}", source)
    except Exception as err:  # whatever running a generated module raises
        _failed(system_module, err)
        return None
    _SOLVERS[system_module] = module
    return module


def _failed(system_module: str, err: BaseException) -> None:
    SOLVER_FAILURES[system_module] = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
    _SOLVERS[system_module] = None
    warnings.warn(f"the compiled solver failed ({SOLVER_FAILURES[system_module]}); "
                  "using the Python loop", RuntimeWarning, stacklevel=4)


#: Per task: its compiled solver module and the arrays every call passes it, or ``None``
#: (a task's arrays are not modified after construction; a receding-horizon decision makes a
#: new tail task and evaluates it several times).
_ARGUMENTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _arguments(task):
    """``(module, kernel module name, arguments, cost arguments)`` of the task's compiled solver
    calls (the cost arguments: its weight pairs and whether it has an impact-time cost), or
    ``None`` where the system has no compiled planner kernels or the solver does not compile."""
    out = _ARGUMENTS.get(task, _MISSING)
    if out is not _MISSING:
        return out
    layout = task.system.compiled_planner_layout(task.n_impacts)
    module = None if layout is None else compiled_kernels(layout[0])
    out = None
    if module is not None:
        _, inputs, columns, params = layout
        c = np.ascontiguousarray
        out = (module, layout[0], (
            c(task.x0, dtype=float), float(task.tau0), inputs, columns,
            c(task.weights, dtype=float), c(task.targets, dtype=float),
            c(task.time_weights, dtype=float), c(task.time_targets, dtype=float), params,
            c(task.stage_cost_hessians())), (task.weight_pairs, bool(task.time_weights.any())))
    _ARGUMENTS[task] = out
    return out


_MISSING = object()


#: Once this process's plans of a system have spent this many CPU seconds in the Python loop,
#: the next one compiles its solver (a ski-rental rule: below the compiling's own 10-20 s, so a
#: job of many plans, a receding-horizon episode's, waits at most this much longer than if it
#: had compiled at once, and a job of a few plans never compiles).
COMPILE_AFTER_SECONDS = 5.0
#: The jobs a plan runs first: where numba's cache holds one, the solver was compiled before.
_PLAN_JOBS = ("levenberg_marquardt", "trajectory_cost")
#: CPU seconds (of the planning thread) the plans of each kernel module spent in the Python loop
#: in this process.
_PYTHON_SECONDS: dict[str, float] = {}
#: The kernel modules whose compiled solver the running plan (this thread's) leaves alone.
_PYTHON_ONLY: contextvars.ContextVar[frozenset] = contextvars.ContextVar("python_only",
                                                                         default=frozenset())


def solver_compiled(module) -> bool:
    """Whether the compiled solver ``module`` is compiled already: in this process, or in
    numba's cache beside it (then loading it takes a fraction of a second)."""
    for job in _PLAN_JOBS:
        dispatcher = getattr(module, job, None)
        if dispatcher is None:
            continue
        if dispatcher.signatures:
            return True
        try:
            if os.path.exists(dispatcher._cache._cache_file._index_path):  # numba's own index
                return True
        except AttributeError:  # another numba's layout: take it as not cached
            pass
    return False


@contextlib.contextmanager
def solver_choice(task):
    """The block (one :func:`planners.plan`) runs the task's compiled solver where it is
    compiled already (:func:`solver_compiled`) or this process's plans of the system have spent
    :data:`COMPILE_AFTER_SECONDS` in Python; else the Python loop (which calls the system's
    compiled kernels on whole arrays), its CPU seconds counted toward that rule."""
    found = _arguments(task)
    if found is None or _SOLVERS.get(found[1]) is None:
        yield
        return
    module, name = found[0], found[1]
    if _PYTHON_SECONDS.get(name, 0.0) >= COMPILE_AFTER_SECONDS or solver_compiled(module):
        yield
        return
    token = _PYTHON_ONLY.set(_PYTHON_ONLY.get() | {name})
    start = time.thread_time()
    try:
        yield
    finally:
        _PYTHON_ONLY.reset(token)
        _PYTHON_SECONDS[name] = _PYTHON_SECONDS.get(name, 0.0) + time.thread_time() - start


def compiled_call(task, job: str, z, *args, cost_arguments: bool = False):
    """``job`` of the task's compiled solver on the task's arrays, the controls ``z`` (and with
    ``cost_arguments`` the task's weight pairs and impact-time flag) and ``args``, or ``None``
    where the system has no compiled planner kernels or the solver does not compile (warned
    about once; the caller runs the Python it replaces), in a plan that runs the Python loop
    (:func:`solver_choice`), or for a job of :data:`_EXACT_JOBS` where the system's compiled
    kernels have no second slot derivatives."""
    found = _arguments(task)
    if found is None or _SOLVERS.get(found[1]) is None or found[1] in _PYTHON_ONLY.get():
        return None
    from numba.core.errors import NumbaError

    module, name, arguments, costs = found
    if job in _EXACT_JOBS and module.system_flight_hessian is None:
        return None
    if cost_arguments:
        args = costs + args
    try:
        return getattr(module, job)(*arguments, np.ascontiguousarray(z, dtype=float), *args)
    except NumbaError as err:  # typing or lowering: this system's kernels do not fit the solver
        _failed(name, err)
        return None


def compiled_cost(task, z) -> float | None:
    """``J(z)`` of the flat controls ``z`` in one compiled call
    (:func:`planners.compiled_solver.trajectory_cost`): :meth:`Task.cost
    <parkour_gym.tasks.Task.cost>`'s value exactly, ``inf`` where an impact fails (without
    saying which); ``None`` where the system has no compiled planner kernels."""
    out = compiled_call(task, "trajectory_cost", z, cost_arguments=True)
    return None if out is None else float(out)


def compiled_feedback(task, z: np.ndarray, free: np.ndarray, exact: bool):
    """``(True, gains)``: the plan's feedback gains at ``z`` (``planners._feedback``'s, shape
    ``(N, m, n+1)``, ``None`` where no model is positive definite) in one compiled call: the
    exact Hessian's (else the Gauss-Newton matrix's) with ``exact``, else the Gauss-Newton
    matrix's; ``(False, None)`` where the system has no compiled planner kernels."""
    free = np.ascontiguousarray(np.reshape(free, task.initial_guess.shape), dtype=np.bool_)
    out = compiled_call(task, "feedback_exact" if exact else "feedback_gauss_newton", z, free)
    return (False, None) if out is None else (True, out if len(out) else None)
