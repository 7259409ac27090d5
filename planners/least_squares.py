"""Gauss-Newton (Levenberg-Marquardt) for the least-squares costs of the paper.

Every stage cost of :class:`~parkour_gym.tasks.Task` is a sum of squares: ``J = |r|^2 / 2``
with residuals, per impact ``k``,::

    r_k = [Q_k^{1/2} (x_k^+ - x_{k,d});  sqrt(w_k) (tau_k - tau_{k,d})]      (n + 1,)

whose Jacobian is ``blockdiag(Q_k^{1/2}, sqrt(w_k))`` times the Jacobian of the post-impact
states and impact times that the explicit derivative already yields (eq. 11). The Gauss-Newton
matrix ``R^T R = sum_k S_k^T D^2 L_k S_k`` needs no second derivative of the system and is never
formed: it is the chain of impacts of :mod:`planners.riccati` without curvature, and each step
``(R^T R + mu I) p = -g`` is one Riccati recursion, O(N) (``tests/dense_models.py`` keeps the
dense ``R`` as the cross-check). The steps are damped (:class:`planners.second_order.Damping`),
so a rank-deficient problem (the terminal-cost case has 4 residuals for 6 angles) is solved too.
Where the system has compiled planner kernels the whole loop is one compiled call
(:mod:`planners.compiled_solver`, :func:`compiled_minimize`), the same iterates as the
Python loop (:func:`planners.second_order.model_minimize`), which runs with a ``callback``.

Gauss-Newton converges quadratically only where the residual vanishes at the optimum. Where it
does not (a climb from a perturbed start: ``J`` of 1e-2 at the optimum) it converges linearly,
in hundreds of iterations; so a solve that has not converged after ``newton_after``
iterations continues from where it is with trust-region Newton on the exact Hessian
(:func:`planners.newton.newton_trust_region`), when the system has second slot derivatives.
"""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

import numpy as np

from planners.hessian import has_second_derivatives
from planners.newton import newton_trust_region
from planners.objective import Objective
from planners.second_order import Damping, model_minimize, stop_message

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
    warnings.warn(f"the compiled Gauss-Newton solver failed ({SOLVER_FAILURES[system_module]}); "
                  "using the Python loop", RuntimeWarning, stacklevel=4)


def _compiled_call(task, job: str, z, *args):
    """``job`` of the task's compiled solver on the task's arrays, the controls ``z`` and
    ``args``, or ``None`` where the system has no compiled planner kernels or the solver does
    not compile (warned about once; the caller runs the Python it replaces)."""
    layout = task.system.compiled_planner_layout(task.n_impacts)
    module = None if layout is None else compiled_kernels(layout[0])
    if module is None:
        return None
    from numba.core.errors import NumbaError

    _, inputs, columns, params = layout
    c = np.ascontiguousarray
    try:
        return getattr(module, job)(
            c(task.x0, dtype=float), float(task.tau0), inputs, columns, c(task.weights, dtype=float),
            c(task.targets, dtype=float), c(task.time_weights, dtype=float),
            c(task.time_targets, dtype=float), params, c(task.stage_cost_hessians()),
            c(z, dtype=float), *args)
    except NumbaError as err:  # typing or lowering: this system's kernels do not fit the solver
        _failed(layout[0], err)
        return None


def compiled_minimize(objective: Objective, z0, lo, hi, tol: float, maxiter: int, rule: Damping):
    """:func:`planners.second_order.model_minimize` on the Gauss-Newton model with ``rule``, in
    one compiled call (:func:`planners.compiled_solver.levenberg_marquardt`), with the same
    result and counts; ``None`` where the system has no compiled planner kernels (the caller
    then runs the Python loop). ``z0`` must be the point of ``objective``'s last evaluation
    (:meth:`Objective.start`)."""
    task = objective.task
    if objective.gradient_form != "adjoint" or rule.mu is not None:
        return None
    c = np.ascontiguousarray
    out = _compiled_call(
        task, "levenberg_marquardt", z0, task.weight_pairs, bool(task.time_weights.any()),
        float(objective.value(z0)), c(lo, dtype=float), c(hi, dtype=float), float(tol),
        int(maxiter), float(rule.relative_mu), float(rule.max_step))
    if out is None:
        return None
    z, f, g, nit, ending, history, nfev, njev, nhev, rule.mu, rule.nu, last, last_value = out
    if rule.mu < 0.0:  # no step was proposed
        rule.mu = None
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


def gauss_newton(objective: Objective, z0, lo, hi, tol: float, maxiter: int, callback=None, *,
                 newton_after: int, relative_mu: float, max_step: float,
                 initial_trust_radius: float, max_trust_radius: float):
    """Minimize ``objective`` by Levenberg-Marquardt on ``R^T R`` from ``z0`` within ``[lo, hi]``.

    Args:
        newton_after: Levenberg-Marquardt iterations before an unconverged solve hands over.
        relative_mu, max_step: the damping (:class:`planners.second_order.Damping`).
        initial_trust_radius, max_trust_radius: Newton's after the hand-over
            (:func:`planners.newton.newton_trust_region`).

    After ``newton_after`` iterations without convergence the solve continues with
    trust-region Newton if the system has second slot derivatives (else with more
    Levenberg-Marquardt); iterations, evaluations and history run on across the switch. Each
    evaluation of ``R^T R`` or of the Hessian counts as one Hessian evaluation
    (``objective.nhev``).

    Returns:
        ``(z, f, g, iterations, success, message, history)``.
    """

    def model(z: np.ndarray):
        return objective.model(z, exact=False)

    rule = Damping(relative_mu, max_step)
    z0 = np.asarray(z0, dtype=float)
    out = None if callback is not None else compiled_minimize(
        objective, z0, lo, hi, tol, min(maxiter, newton_after), rule)
    z, f, g, nit, success, message, history = out or model_minimize(
        objective, z0, model, rule, lo, hi, tol, min(maxiter, newton_after), callback)
    if success or nit < min(maxiter, newton_after) or nit == maxiter:
        return z, f, g, nit, success, message, history

    def shifted(it, *args):  # the callback sees one iteration count across the switch
        callback(nit + it, *args)

    rest = maxiter - nit
    if has_second_derivatives(objective.task.system):
        out = newton_trust_region(objective, z, lo, hi, tol, rest, callback and shifted,
                                  initial_trust_radius=initial_trust_radius,
                                  max_trust_radius=max_trust_radius)
    else:
        out = model_minimize(objective, z, model, rule, lo, hi, tol, rest, callback and shifted)
    z, f, g, more, success, message, tail = out
    return z, f, g, nit + more, success, message, history + tail[1:]
