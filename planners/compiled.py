"""A system's compiled solver: its generated module and the calls into it.

:mod:`planners.compiled_solver` is the source; :func:`compiled_kernels` writes it into one
module per system (the kernel cache, :func:`parkour_gym.codegen.load_generated`), and the
functions here run its loops and gains on a task's arrays: :func:`compiled_cost` (the cost),
:func:`compiled_minimize` (Levenberg-Marquardt), :func:`compiled_newton` (trust-region Newton)
and :func:`compiled_feedback` (the plan's gains). Each returns ``None`` (or says not done) where the
system has no compiled planner kernels or the solver does not compile, and the caller runs the
Python it replaces.
"""

from __future__ import annotations

import hashlib
import warnings
import weakref
from pathlib import Path

import numpy as np

from planners.objective import Objective
from planners.second_order import Damping, TrustRegion, stop_message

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


def _compiled_call(task, job: str, z, *args, cost_arguments: bool = False):
    """``job`` of the task's compiled solver on the task's arrays, the controls ``z`` (and with
    ``cost_arguments`` the task's weight pairs and impact-time flag) and ``args``, or ``None``
    where the system has no compiled planner kernels or the solver does not compile (warned
    about once; the caller runs the Python it replaces)."""
    found = _arguments(task)
    if found is None or _SOLVERS.get(found[1]) is None:
        return None
    from numba.core.errors import NumbaError

    module, name, arguments, costs = found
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
    out = _compiled_call(task, "trajectory_cost", z, cost_arguments=True)
    return None if out is None else float(out)


def compiled_minimize(objective: Objective, z0, lo, hi, tol: float, maxiter: int, rule: Damping):
    """:func:`planners.second_order.model_minimize` on the Gauss-Newton model with ``rule``, in
    one compiled call (:func:`planners.compiled_solver.levenberg_marquardt`), with the same
    result and counts; ``None`` where the system has no compiled planner kernels (the caller
    then runs the Python loop). ``z0`` must be the point of ``objective``'s last evaluation
    (:meth:`Objective.start`)."""
    if objective.gradient_form != "adjoint" or rule.mu is not None:
        return None
    out = _loop(objective, "levenberg_marquardt", z0, lo, hi, tol, maxiter,
                float(rule.relative_mu), float(rule.max_step))
    if out is None:
        return None
    z, f, g, nit, ending, history, nfev, njev, nhev, rule.mu, rule.nu, last, last_value = out
    if rule.mu < 0.0:  # no step was proposed
        rule.mu = None
    return _finish(objective, rule, tol, maxiter, z, f, g, nit, ending, history, nfev, njev, nhev,
                   last, last_value)


def compiled_newton(objective: Objective, z0, lo, hi, tol: float, maxiter: int, rule: TrustRegion):
    """:func:`planners.second_order.model_minimize` on the exact Hessian with ``rule``, in one
    compiled call (:func:`planners.compiled_solver.trust_region_newton`), with the same result
    and counts; ``None`` where the system has no compiled planner kernels. ``z0`` feasible."""
    if objective.gradient_form != "adjoint":
        return None
    out = _loop(objective, "trust_region_newton", z0, lo, hi, tol, maxiter, float(rule.radius),
                float(rule.max_radius))
    if out is None:
        return None
    z, f, g, nit, ending, history, nfev, njev, nhev, rule.radius, last, last_value = out
    return _finish(objective, rule, tol, maxiter, z, f, g, nit, ending, history, nfev, njev, nhev,
                   last, last_value)


def _loop(objective: Objective, job: str, z0, lo, hi, tol: float, maxiter: int, *settings):
    """The compiled loop ``job`` from ``z0`` in ``[lo, hi]`` with the rule's ``settings``."""
    task, c = objective.task, np.ascontiguousarray
    return _compiled_call(task, job, z0, float(objective.value(z0)), c(lo, dtype=float),
                          c(hi, dtype=float), float(tol), int(maxiter), *settings,
                          cost_arguments=True)


def _finish(objective, rule, tol, maxiter, z, f, g, nit, ending, history, nfev, njev, nhev, last,
            last_value):
    """A compiled loop's outputs as :func:`planners.second_order.model_minimize`'s result, its
    counts and last evaluation added to ``objective``'s."""
    objective.remember(last, float(last_value))
    objective.nfev += int(nfev)
    objective.njev += int(njev)
    objective.nhev += int(nhev)
    ending = ("exhausted", "converged", "collapsed")[int(ending)]
    return (z, float(f), g, int(nit), ending == "converged", stop_message(ending, tol, maxiter, rule),
            list(map(tuple, history.tolist())))


def compiled_feedback(task, z: np.ndarray, free: np.ndarray, exact: bool):
    """``(True, gains)``: the plan's feedback gains at ``z`` (``planners._feedback``'s, shape
    ``(N, m, n+1)``, ``None`` where no model is positive definite) in one compiled call: the
    exact Hessian's (else the Gauss-Newton matrix's) with ``exact``, else the Gauss-Newton
    matrix's; ``(False, None)`` where the system has no compiled planner kernels."""
    free = np.ascontiguousarray(np.reshape(free, task.initial_guess.shape), dtype=np.bool_)
    out = _compiled_call(task, "feedback_exact" if exact else "feedback_gauss_newton", z, free)
    return (False, None) if out is None else (True, out if len(out) else None)
