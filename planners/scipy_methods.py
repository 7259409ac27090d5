"""The planners through :func:`scipy.optimize.minimize`, with the project's exact derivatives.

``bfgs`` and ``l-bfgs-b`` get the exact gradient (adjoint, O(N)); ``trust-exact`` the exact
Hessian too (:func:`planners.hessian.hessian`). ``l-bfgs-b`` keeps the controls in the bounds of
:mod:`planners.bounds`. (scipy's ``trust-constr`` is not offered: its interior-point iterates
approach an active bound only asymptotically, so they never pass the projected-gradient test.)
Every method stops on the project's test, the projected gradient norm below ``tol`` (checked
after each iteration by a callback that ends the run), so their iteration counts compare with
the others'.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import Bounds, minimize

from parkour_gym.errors import ImpactError
from planners.bounds import projected_gradient
from planners.objective import Objective

#: Our method names and scipy's.
SCIPY_METHODS = {"bfgs": "BFGS", "l-bfgs-b": "L-BFGS-B", "trust-exact": "trust-exact"}
#: An infeasible trial point reports ``1 + BARRIER_FACTOR * (largest |J| seen)`` to scipy.
BARRIER_FACTOR = 10.0
#: The methods that take bounds.
BOUNDED = ("l-bfgs-b",)


def scipy_minimize(objective: Objective, z0, lo, hi, tol: float, maxiter: int, method: str,
                   callback=None):
    """Minimize ``objective`` with ``scipy.optimize.minimize(method=SCIPY_METHODS[method])``.

    Args:
        objective: the cost and its exact derivatives.
        z0: start, shape ``(N m,)``.
        lo, hi: bounds (used by the methods in :data:`BOUNDED`).
        tol: stop when the projected gradient norm is below ``tol``.
        maxiter: most iterations.
        method: a key of :data:`SCIPY_METHODS`.
        callback: ``callback(iteration, z, cost, gradient)`` after every iteration.

    Returns:
        ``(z, f, g, iterations, success, message, history)``.
    """
    last: dict = {}
    highest = [0.0]

    def fun(z):
        # scipy's line searches cannot backtrack from +inf: an infeasible trial point reports a
        # cost above every cost seen (an extreme barrier), which every method rejects.
        f = objective.value(z)
        if np.isfinite(f):
            highest[0] = max(highest[0], abs(f))
            return f
        return 1.0 + BARRIER_FACTOR * highest[0]

    def jac(z):
        # scipy asks for derivatives at trial points it rejects on their infinite cost too
        # (trust-exact factors the Hessian first); those get zeros, which no method uses.
        try:
            g = objective.gradient(z)
        except ImpactError:
            return np.zeros_like(z)
        last["z"], last["g"] = np.array(z), g
        return g

    def hess(z):
        try:
            return objective.hessian(z)
        except ImpactError:
            return np.zeros((len(z), len(z)))

    def gradient_at(z):
        return last["g"] if "z" in last and np.array_equal(last["z"], z) else jac(z)

    z0 = np.asarray(z0, dtype=float)
    g0 = gradient_at(z0)
    history = [(fun(z0), float(np.linalg.norm(g0)))]
    if np.linalg.norm(projected_gradient(z0, g0, lo, hi)) < tol:
        return z0, history[0][0], g0, 0, True, f"gradient norm below {tol:g}", history

    def on_iteration(intermediate_result):
        z = intermediate_result.x
        g = gradient_at(z)
        history.append((float(intermediate_result.fun), float(np.linalg.norm(g))))
        if callback is not None:
            callback(len(history) - 1, z, history[-1][0], g)
        if np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol:
            raise StopIteration

    options = {"maxiter": maxiter}
    kwargs = {}
    if method == "bfgs":
        options.update(gtol=tol, norm=2)
    elif method == "l-bfgs-b":
        options.update(gtol=0.0, ftol=0.0)
    elif method == "trust-exact":
        options.update(gtol=tol)
        kwargs["hess"] = hess
    if method in BOUNDED:
        kwargs["bounds"] = Bounds(lo, hi)
    res = minimize(fun, z0, jac=jac, method=SCIPY_METHODS[method],
                   callback=on_iteration, options=options, **kwargs)
    z = np.asarray(res.x, dtype=float)
    f = objective.value(z)
    g = gradient_at(z)
    success = bool(np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol)
    message = f"gradient norm below {tol:g}" if success else f"scipy: {res.message}"
    return z, f, g, len(history) - 1, success, message, history
