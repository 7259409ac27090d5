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
(:mod:`planners.least_squares_loop`, :func:`compiled_minimize`), the same iterates as the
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
from planners.second_order import Damping, model_minimize

#: The compiled loop's source and the Riccati sweeps it calls (:mod:`planners.least_squares_loop`),
#: read once: a process keeps the key of the code it runs.
_LOOP_SOURCE = Path(__file__).with_name("least_squares_loop.py").read_text()
_LOOP_DIGEST = hashlib.sha256(
    (_LOOP_SOURCE + Path(__file__).with_name("riccati_kernels.py").read_text()).encode()
).hexdigest()[:16]
#: The loop's names for the parts of the system's kernels (:mod:`planners.least_squares_loop`).
_LOOP_NAMES = {"system_rollout": "_linearize", "system_assemble": "_assemble",
               "system_adjoint": "_adjoint"}
#: The compiled loop by kernel module name, ``None`` where it did not compile.
_LOOPS: dict = {}
#: Why the compiled loop of a module is not used, by module name (warned about once).
LOOP_FAILURES: dict[str, str] = {}


def compiled_loop(system_module: str):
    """The compiled Levenberg-Marquardt loop against the generated kernel module named
    ``system_module`` (:mod:`planners.least_squares_loop`), generated into the kernel cache on
    first use; ``None`` where it does not compile (warned about once)."""
    if system_module in _LOOPS:
        return _LOOPS[system_module]
    name = f"{system_module}_lm_{_LOOP_DIGEST}"
    from parkour_gym.codegen import load_generated

    def source() -> str:  # the module by its name as a literal: any name is only data here
        head = ["import sys", "", f"_kernels = sys.modules[{system_module!r}]"]
        head += [f"{ours} = _kernels.{theirs}" for ours, theirs in _LOOP_NAMES.items()]
        return "\n".join(head) + "\n\n" + _LOOP_SOURCE

    try:
        loop = load_generated(name, source).levenberg_marquardt
    except Exception as err:  # numba's typing and lowering errors have no common base
        LOOP_FAILURES[name] = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        warnings.warn(f"the compiled Gauss-Newton loop failed ({LOOP_FAILURES[name]}); using the "
                      "Python loop", RuntimeWarning, stacklevel=3)
        loop = None
    _LOOPS[system_module] = loop
    return loop


def compiled_minimize(objective: Objective, z0, lo, hi, tol: float, maxiter: int, rule: Damping):
    """:func:`planners.second_order.model_minimize` on the Gauss-Newton model with ``rule``, in
    one compiled call (:mod:`planners.least_squares_loop`), with the same result and counts;
    ``None`` where the system has no compiled planner kernels (the caller then runs the Python
    loop). ``z0`` must be the point of ``objective``'s last evaluation (:meth:`Objective.start`)."""
    task = objective.task
    if objective.gradient_form != "adjoint" or rule.mu is not None:
        return None
    layout = task.system.compiled_planner_layout(task.n_impacts)
    loop = None if layout is None else compiled_loop(layout[0])
    if loop is None:
        return None
    _, inputs, columns, params = layout
    f0 = objective.value(z0)  # remembered from the start: costs nothing
    pairs = np.argwhere((task.weights != 0).any(axis=0)).astype(np.int64).reshape(-1, 2)
    c = np.ascontiguousarray
    z, f, g, nit, ending, history, nfev, njev, nhev, rule.mu, rule.nu, last, last_value = loop(
        c(task.x0, dtype=float), float(task.tau0), inputs, columns, c(task.weights, dtype=float),
        c(task.targets, dtype=float), c(task.time_weights, dtype=float),
        c(task.time_targets, dtype=float), params, pairs, bool(task.time_weights.any()),
        c(task.stage_cost_hessians()), c(z0, dtype=float), float(f0), c(lo, dtype=float),
        c(hi, dtype=float), float(tol), int(maxiter), float(rule.relative_mu), float(rule.max_step))
    if rule.mu < 0.0:  # no step was proposed
        rule.mu = None
    objective.remember(last, float(last_value))
    objective.nfev += int(nfev)
    objective.njev += int(njev)
    objective.nhev += int(nhev)
    message = (f"maximum iterations ({maxiter}) reached", f"gradient norm below {tol:g}",
               f"{rule.name} collapsed without decrease")[int(ending)]
    return (z, float(f), g, int(nit), int(ending) == 1, message,
            [(float(a), float(b)) for a, b in history])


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
