"""The iteration shared by the second-order methods: a quadratic model, a safeguarded step.

At ``z`` with gradient ``g`` and model matrix ``H`` (the exact Hessian for Newton's method, the
Gauss-Newton matrix for Levenberg-Marquardt), a *step rule* proposes ``p`` on the controls not
held at a bound, the trial point is ``clip(z + p, lo, hi)`` and the ratio ``rho = (J(z) -
J(trial)) / (predicted decrease)`` decides: accept when ``rho > ACCEPT_RATIO``, and the rule
widens or narrows its next step. An infeasible trial has ``J = +inf``, so ``rho = -inf``: the
step is rejected and narrowed; the method never stops on an error or a NaN. Every loop counts as
one iteration, rejected or not. Stops when the projected gradient norm is below ``tol``
(:func:`planners.bounds.projected_gradient`).

Two step rules: :class:`TrustRegion` (the exact trust-region subproblem, by an eigen
decomposition, for an indefinite Hessian) and :class:`Damping` (Levenberg-Marquardt).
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


class TrustRegion:
    """Steps that minimize the model exactly within a ball: ``min g.p + p.H.p / 2, |p| <= r``.

    Args:
        radius: first trust radius (radians for leg angles).
        max_radius: largest radius.
    """

    name = "trust region"

    def __init__(self, radius: float, max_radius: float):
        self.radius, self.max_radius = float(radius), float(max_radius)

    def propose(self, g: np.ndarray, H: np.ndarray) -> np.ndarray:
        lam, V = np.linalg.eigh(H)
        a = V.T @ g
        shift_lo = max(0.0, -lam[0])
        if lam[0] > 0.0:
            p = -(V @ (a / lam))
            if np.linalg.norm(p) <= self.radius:
                return p
        # Find shift s > shift_lo with |p(s)| = radius, p(s) = -(H + s I)^{-1} g: Newton's method
        # on the secular equation 1/r - 1/|p(s)|, started left of the root (More and Sorensen).
        nonsingular = np.abs(lam + shift_lo) > 1e-12 * max(1.0, abs(lam[-1]))
        rest = np.linalg.norm(a[nonsingular] / (lam[nonsingular] + shift_lo))
        if rest <= self.radius and np.abs(a[~nonsingular]).max(initial=0.0) < 1e-12:
            # Hard case: the ball is reached by moving along the lowest eigenvector.
            p = -(V[:, nonsingular] @ (a[nonsingular] / (lam[nonsingular] + shift_lo)))
            return p + math.sqrt(max(self.radius**2 - rest**2, 0.0)) * V[:, 0]
        s = shift_lo + 1e-12 * max(1.0, abs(lam[-1]))
        for _ in range(100):
            d = lam + s
            norm_p = math.sqrt(float(np.sum((a / d) ** 2)))
            if abs(norm_p - self.radius) <= 1e-6 * self.radius:
                break
            with np.errstate(over="ignore"):
                q = float(np.sum(a * a / d**3))
            if not (q > 0.0 and math.isfinite(q)):  # |p(s)| flat at this s (d^3 overflowed)
                break
            s = max(s + norm_p**2 / q * (norm_p - self.radius) / self.radius,
                    0.5 * (s + shift_lo))
        return -(V @ (a / (lam + s)))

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

    A step longer than ``max_step`` is shortened to it: over several bounces the post-impact
    states are strongly nonlinear in the angles, and a long Gauss-Newton step is mostly
    rejected (on the climb, steps of 0.4 rad had ``rho`` of -300 and worse).

    Args:
        relative_mu: the first ``mu`` is this times the largest diagonal entry of ``H``.
        max_step: longest step (Euclidean norm over the controls; radians for angles).
    """

    name = "damping"

    def __init__(self, relative_mu: float, max_step: float):
        self.relative_mu, self.max_step = relative_mu, max_step
        self.mu: float | None = None
        self.nu = 2.0

    def propose(self, g: np.ndarray, H: np.ndarray) -> np.ndarray:
        if self.mu is None:
            self.mu = self.relative_mu * max(float(np.max(np.diag(H))), 1e-12)
        damped = H.copy()
        damped.flat[:: len(g) + 1] += self.mu
        p = -np.linalg.solve(damped, g)
        norm = math.sqrt(float(p @ p))
        return p if norm <= self.max_step else p * (self.max_step / norm)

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
        model: ``z -> H``, the model matrix, shape ``(N m, N m)``.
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
            return z, f, g, it - 1, True, f"gradient norm below {tol:g}", history
        if rule.collapsed:
            return z, f, g, it - 1, False, f"{rule.name} collapsed without decrease", history
        if H is None:
            H = model(z)
            if not np.isfinite(H).all():  # a degenerate impact: fall back to a gradient model
                H = np.eye(len(z)) * max(float(np.linalg.norm(g)), 1.0)
        free = free_variables(z, g, lo, hi)
        if free.all():
            p = rule.propose(g, H)
        else:
            p = np.zeros_like(z)
            p[free] = rule.propose(g[free], H[np.ix_(free, free)])
        step = np.clip(z + p, lo, hi) - z
        predicted = -(g @ step + 0.5 * step @ H @ step)
        step_norm = float(np.linalg.norm(step))
        if not predicted > 0.0 or step_norm == 0.0:
            rule.update(-math.inf, max(step_norm, 1e-300))
            history.append(history[-1])
            continue
        f_new = objective.value(z + step)
        rho = (f - f_new) / predicted if math.isfinite(f_new) else -math.inf
        rule.update(rho, step_norm)
        if rho > ACCEPT_RATIO:
            z, f = z + step, f_new
            g = objective.gradient(z)
            H = None
        history.append((f, float(np.linalg.norm(g))))
        if callback is not None:
            callback(it, z, f, g)
    success = bool(np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol)
    msg = f"gradient norm below {tol:g}" if success else f"maximum iterations ({maxiter}) reached"
    return z, f, g, maxiter, success, msg, history
