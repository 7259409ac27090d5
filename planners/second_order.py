"""The iteration shared by the second-order methods: a quadratic model, a safeguarded step.

At ``z`` with gradient ``g`` and model matrix ``H`` (the exact Hessian for Newton's method, the
Gauss-Newton matrix for Levenberg-Marquardt), a *step rule* proposes ``p`` on the controls not
held at a bound, the trial point is ``clip(z + p, lo, hi)`` (a bound it reaches, it reaches
exactly, so the next iteration holds that control) and the ratio ``rho = (J(z) -
J(trial)) / (predicted decrease)`` decides: accept when ``rho > ACCEPT_RATIO``, and the rule
widens or narrows its next step. An infeasible trial has ``J = +inf``, so ``rho = -inf``: the
step is rejected and narrowed; the method never stops on an error or a NaN. Every loop counts as
one iteration, rejected or not. Stops when the projected gradient norm is below ``tol``
(:func:`planners.bounds.projected_gradient`).

Two step rules: :class:`TrustRegion` (the trust-region subproblem, for an indefinite Hessian)
and :class:`Damping` (Levenberg-Marquardt). Both only factor the model ``H + mu I`` and solve
with it, so the model is the chain of impacts (:mod:`planners.riccati`, O(N) per solve), never
a dense ``(N m, N m)`` matrix.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from planners.bounds import free_variables, projected_gradient
from planners.objective import Objective

#: Accept a step whose actual decrease is at least this fraction of the predicted one.
ACCEPT_RATIO = 1e-4
#: Below this ratio the step rule narrows; above ``GOOD_RATIO`` (at full length) it widens.
POOR_RATIO, GOOD_RATIO = 0.25, 0.75
#: Most shifts the trust-region subproblem tries.
SECULAR_ITERATIONS = 60


class ScaledIdentity:
    """The model ``H = scale I`` over ``size`` controls (a gradient step where the system's
    slot derivatives are not finite), with :class:`planners.riccati.StageModel`'s interface."""

    def __init__(self, scale: float, size: int):
        self.scale, self.size = float(scale), int(size)

    def finite(self) -> bool:
        return True

    def factor(self, mu: float, free=None):
        return _Diagonal(self.scale + mu, free) if self.scale + mu > 0.0 else None

    def quadratic(self, p: np.ndarray) -> float:
        return self.scale * float(p @ p)

    def max_diagonal(self) -> float:
        return self.scale


class _Diagonal:
    def __init__(self, d: float, free):
        self.d, self.free = d, free

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        out = np.asarray(rhs, dtype=float) / self.d
        return out if self.free is None else np.where(self.free, out, 0.0)


class TrustRegion:
    """Steps that minimize the model within a ball: ``min g.p + p.H.p / 2, |p| <= r``.

    The subproblem is solved by Moré and Sorensen's iteration on the shift ``s >= 0`` with
    ``(H + s I) p = -g`` positive definite and ``|p| = r`` (or ``s = 0`` and ``|p| <= r``), each
    solve one factorization of the model (:meth:`planners.riccati.StageModel.factor`, O(N)):
    Newton's method on the secular equation ``1/r - 1/|p(s)|``, safeguarded by bisection on
    ``[s_lo, s_hi]``, ``s_lo`` the largest shift found indefinite. It stops at ``|p|`` within
    ``1e-6 r`` of ``r``; in the hard case (``g`` orthogonal to the lowest eigenvector) it ends
    after :data:`SECULAR_ITERATIONS` with a shorter descent step, which the ratio test judges.

    Args:
        radius: first trust radius (radians for leg angles).
        max_radius: largest radius.
    """

    name = "trust region"

    def __init__(self, radius: float, max_radius: float):
        self.radius, self.max_radius = float(radius), float(max_radius)

    def propose(self, g: np.ndarray, model, free: np.ndarray) -> np.ndarray:
        r = self.radius
        g = np.where(free, g, 0.0)
        g_norm = math.sqrt(float(g @ g))
        factor = model.factor(0.0, free)
        if factor is not None:
            p = -factor.solve(g)
            if math.sqrt(float(p @ p)) <= r:
                return p
        s_lo, s_hi = 0.0, math.inf
        s = max(g_norm / r, 1e-12 * max(model.max_diagonal(), 1.0)) if factor is None else 0.0
        best = None
        for _ in range(SECULAR_ITERATIONS):
            factor = model.factor(s, free) if s > 0.0 or factor is None else factor
            if factor is None:  # indefinite at s: the root lies to the right
                s_lo = s
                s = 2.0 * s if s_hi == math.inf else 0.5 * (s_lo + s_hi)
                continue
            p = -factor.solve(g)
            norm_p = math.sqrt(float(p @ p))
            if norm_p <= r:
                best, s_hi = p, s
            else:
                s_lo = s
            if abs(norm_p - r) <= 1e-6 * r:
                return p
            w = factor.solve(p)  # (H + s I)^{-1} p: |q|^2 = p.w with q = L^{-1} p
            q2 = float(p @ w)
            step = norm_p**2 / q2 * (norm_p - r) / r if q2 > 0.0 else math.inf
            s_new = s + step
            if not (s_lo < s_new < s_hi) or not math.isfinite(s_new):
                s_new = 0.5 * (s_lo + s_hi) if s_hi < math.inf else 2.0 * max(s, s_lo, 1e-12)
            s = s_new
        if best is None:  # only long steps found: the last, cut to the radius
            return p * (r / max(norm_p, 1e-300))
        return best

    def update(self, rho: float, step_norm: float) -> None:
        if rho < POOR_RATIO:
            self.radius = 0.25 * min(self.radius, step_norm)
        elif rho > GOOD_RATIO and step_norm >= 0.99 * self.radius:
            self.radius = min(2.0 * self.radius, self.max_radius)

    @property
    def collapsed(self) -> bool:
        return self.radius < 1e-14


class Damping:
    """Levenberg-Marquardt steps ``p = -(H + mu I)^{-1} g`` (Nielsen's update of ``mu``).

    A step that changes some control by more than ``max_step`` is scaled down until its largest
    change is ``max_step``: over several bounces the post-impact states are strongly nonlinear
    in the angles, and a long Gauss-Newton step is mostly rejected (on the climb, steps of 0.4
    rad had ``rho`` of -300 and worse). The cap is on each control, not on the Euclidean norm
    over all of them, so it does not tighten as the horizon grows (a Euclidean cap of 0.15 took
    27 iterations on a 1000-impact climb, this cap 8; docs/planners.md).

    Args:
        relative_mu: the first ``mu`` is this times the largest diagonal entry of ``H``.
        max_step: largest change of any one control in a step (radians for angles).
    """

    name = "damping"

    def __init__(self, relative_mu: float, max_step: float):
        self.relative_mu, self.max_step = relative_mu, max_step
        self.mu: float | None = None
        self.nu = 2.0

    def propose(self, g: np.ndarray, model, free: np.ndarray) -> np.ndarray:
        if self.mu is None:
            self.mu = self.relative_mu * max(model.max_diagonal(), 1e-12)
        factor = model.factor(self.mu, free)
        while factor is None and not self.collapsed:  # rounding below a tiny mu: raise it
            self.mu *= self.nu
            factor = model.factor(self.mu, free)
        if factor is None:
            return np.zeros_like(g)
        p = -factor.solve(np.where(free, g, 0.0))
        largest = float(np.max(np.abs(p), initial=0.0))
        return p if largest <= self.max_step else p * (self.max_step / largest)

    def update(self, rho: float, step_norm: float) -> None:
        if rho > ACCEPT_RATIO:
            self.mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            self.nu = 2.0
        else:
            self.mu *= self.nu
            self.nu *= 2.0

    @property
    def collapsed(self) -> bool:
        return self.mu is not None and self.mu > 1e16


def stop_message(ending: str, tol: float, maxiter: int, rule) -> str:
    """Why :func:`model_minimize` stopped: ``"converged"``, ``"collapsed"`` or ``"exhausted"``."""
    return {"converged": f"gradient norm below {tol:g}",
            "collapsed": f"{rule.name} collapsed without decrease",
            "exhausted": f"maximum iterations ({maxiter}) reached"}[ending]


def model_minimize(
    objective: Objective,
    z0: np.ndarray,
    model: Callable[[np.ndarray], np.ndarray],
    rule: TrustRegion | Damping,
    lo: np.ndarray,
    hi: np.ndarray,
    tol: float,
    maxiter: int,
    callback=None,
):
    """Minimize ``objective`` from ``z0`` (inside ``[lo, hi]``) with ``model`` and ``rule``.

    Args:
        objective: the cost and gradient.
        z0: start, shape ``(N m,)``, feasible and within the bounds.
        model: ``z -> H``, the model: a :class:`planners.riccati.StageModel` (the chain of
            impacts, O(N) per factorization) or anything with its interface (``finite``,
            ``factor``, ``quadratic``, ``max_diagonal``).
        rule: the step rule.
        lo, hi: bounds, each shape ``(N m,)`` (``-inf``/``inf`` where none).
        tol: stop when the projected gradient norm is below ``tol``.
        maxiter: most iterations.
        callback: ``callback(iteration, z, cost, gradient)`` after every iteration.

    Returns:
        ``(z, f, g, iterations, success, message, history)``, as
        :func:`planners.steepest.steepest_descent`.
    """
    z = np.asarray(z0, dtype=float)
    f = objective.value(z)
    g = objective.gradient(z)
    history = [(f, float(np.linalg.norm(g)))]
    H = None
    for it in range(1, maxiter + 1):
        if np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol:
            return z, f, g, it - 1, True, stop_message("converged", tol, maxiter, rule), history
        if rule.collapsed:
            return z, f, g, it - 1, False, stop_message("collapsed", tol, maxiter, rule), history
        if H is None:
            H = model(z)
            if not H.finite():  # a degenerate impact: fall back to a gradient model
                H = ScaledIdentity(max(float(np.linalg.norm(g)), 1.0), len(z))
        p = rule.propose(g, H, free_variables(z, g, lo, hi))
        trial = np.clip(z + p, lo, hi)  # a bound reached is reached exactly: then held
        step = trial - z
        predicted = -(g @ step + 0.5 * H.quadratic(step))
        step_norm = float(np.linalg.norm(step))
        if not predicted > 0.0 or step_norm == 0.0:
            rule.update(-math.inf, max(step_norm, 1e-300))
            history.append(history[-1])
            objective.note(it, *history[-1])
            continue
        f_new = objective.value(trial)
        rho = (f - f_new) / predicted if math.isfinite(f_new) else -math.inf
        rule.update(rho, step_norm)
        if rho > ACCEPT_RATIO:
            z, f = trial, f_new
            g = objective.gradient(z)
            H = None
        history.append((f, float(np.linalg.norm(g))))
        objective.note(it, *history[-1])
        if callback is not None:
            callback(it, z, f, g)
    success = bool(np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol)
    msg = stop_message("converged" if success else "exhausted", tol, maxiter, rule)
    return z, f, g, maxiter, success, msg, history


def continue_with(objective: Objective, z, nit: int, history, maxiter: int, callback, rest):
    """Continue an unconverged solve from ``z`` with another loop, ``rest(z, iterations,
    callback) -> (z, f, g, iterations, success, message, history)`` (a hand-over), after ``nit``
    iterations whose ``history`` the loop so far made. Iterations, evaluations and history run
    on across the switch (the callback sees one count).

    Returns:
        ``(z, f, g, iterations, success, message, history)`` of the whole solve.
    """
    def shifted(it, *args):
        callback(nit + it, *args)

    objective.first_iteration += nit
    z, f, g, more, success, message, tail = rest(z, maxiter - nit, callback and shifted)
    objective.first_iteration -= nit
    return z, f, g, nit + more, success, message, history + tail[1:]
