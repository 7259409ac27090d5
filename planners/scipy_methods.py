"""The planners through :func:`scipy.optimize.minimize`, with the project's exact derivatives.

``bfgs`` and ``l-bfgs-b`` get the exact gradient (adjoint, O(N)); ``trust-exact`` the exact
Hessian too (:func:`planners.hessian.hessian`). Every iterate stays in the box of
:mod:`planners.bounds`: ``l-bfgs-b`` takes it as scipy's ``bounds``; scipy's ``BFGS`` and
``trust-exact`` take no bounds, so they minimize ``J(z(y))`` over unconstrained ``y`` with
``z(y)`` the smooth map onto the box :class:`planners.bounds.BoxMap` (its Jacobian and
curvature enter the gradient and Hessian they see). (scipy's ``trust-constr`` is not offered:
its interior-point iterates approach an active bound only asymptotically, so they never pass
the projected-gradient test.)

Every method stops on the project's test, the projected gradient norm of ``z`` below ``tol``
(checked after each iteration by a callback that ends the run; scipy's own gradient tests are
set to zero so that they never stop a run first), and reports success exactly when that test
holds at the point it returns; so their iteration counts compare with the others'.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.errors import ImpactError
from planners.bounds import BoxMap, projected_gradient
from planners.objective import Objective

#: Our method names and scipy's.
SCIPY_METHODS = {"bfgs": "BFGS", "l-bfgs-b": "L-BFGS-B", "trust-exact": "trust-exact"}
#: The methods scipy gives ``bounds`` to; the others run on :class:`~planners.bounds.BoxMap`.
NATIVE_BOUNDS = ("l-bfgs-b",)
#: scipy's options that make its own gradient tests never stop a run first.
_NO_OWN_TEST = {"bfgs": {"gtol": 0.0, "norm": 2}, "l-bfgs-b": {"gtol": 0.0, "ftol": 0.0},
                "trust-exact": {"gtol": 0.0}}


def scipy_minimize(objective: Objective, z0, lo, hi, tol: float, maxiter: int, callback=None, *,
                   method: str, barrier_factor: float, **scipy_options):
    """Minimize ``objective`` within ``[lo, hi]`` with ``scipy.optimize.minimize``.

    Args:
        objective: the cost and its exact derivatives.
        z0: start, shape ``(N m,)``, within the bounds.
        lo, hi: bounds, each shape ``(N m,)`` (``-inf``/``inf`` where none).
        tol: stop when the projected gradient norm is below ``tol``.
        maxiter: most iterations.
        callback: ``callback(iteration, z, cost, gradient)`` after every iteration.
        method: a key of :data:`SCIPY_METHODS`.
        barrier_factor: an infeasible trial point reports ``1 + barrier_factor * (largest |J|
            seen)`` to scipy, whose line searches cannot backtrack from ``+inf``.
        **scipy_options: passed to scipy's method (``c1``, ``c2`` of BFGS's Wolfe line search;
            ``maxcor``, ``maxls`` of L-BFGS-B; ``initial_trust_radius``, ``max_trust_radius``,
            ``eta`` of trust-exact).

    Returns:
        ``(z, f, g, iterations, success, message, history)``.
    """
    from scipy.optimize import Bounds, minimize  # here: scipy.optimize costs ~0.5 s to import

    box = None if method in NATIVE_BOUNDS else BoxMap(lo, hi)
    to_z = (lambda v: np.asarray(v, dtype=float)) if box is None else box.to_box
    highest = [0.0]
    gradients: dict[bytes, np.ndarray] = {}

    def gradient_z(z):
        """The gradient in ``z`` (cached for the last few points), or ``None`` if infeasible."""
        key = z.tobytes()
        if key not in gradients:
            try:
                g = objective.gradient(z)
            except ImpactError:
                g = None
            if len(gradients) > 4:
                gradients.pop(next(iter(gradients)))
            gradients[key] = g
        return gradients[key]

    def fun(v):
        # An infeasible trial point reports a cost above every cost seen (an extreme barrier),
        # which every method rejects.
        f = objective.value(to_z(v))
        if np.isfinite(f):
            highest[0] = max(highest[0], abs(f))
            return f
        return 1.0 + barrier_factor * highest[0]

    def jac(v):
        # scipy asks for derivatives at trial points it rejects on their barrier cost too
        # (trust-exact factors the Hessian first); those get zeros, which no method uses.
        g = gradient_z(to_z(v))
        if g is None:
            return np.zeros(len(v))
        return g if box is None else box.gradient(v, g)

    def hess(v):
        z = to_z(v)
        try:
            H = objective.hessian(z)
        except ImpactError:
            return np.zeros((len(v), len(v)))
        g = gradient_z(z)
        if not np.isfinite(H).all():  # a degenerate impact: a gradient-sized model instead
            return np.eye(len(v)) * max(float(np.linalg.norm(g)), 1.0)
        return box.hessian(v, g, H)

    def converged(z, g):
        return g is not None and bool(np.linalg.norm(projected_gradient(z, g, lo, hi)) < tol)

    z0 = np.asarray(z0, dtype=float)
    g0 = gradient_z(z0)
    history = [(fun(z0 if box is None else box.from_box(z0)), float(np.linalg.norm(g0)))]
    if converged(z0, g0):
        return z0, history[0][0], g0, 0, True, f"gradient norm below {tol:g}", history

    def on_iteration(intermediate_result):
        z = to_z(intermediate_result.x)
        g = gradient_z(z)
        history.append((float(intermediate_result.fun), float(np.linalg.norm(g))))
        objective.note(len(history) - 1, *history[-1])
        if callback is not None:
            callback(len(history) - 1, z, history[-1][0], g)
        if converged(z, g):
            raise StopIteration

    options = {"maxiter": maxiter, **_NO_OWN_TEST[method], **scipy_options}
    kwargs = {"bounds": Bounds(lo, hi)} if box is None else {}
    if method == "trust-exact":
        kwargs["hess"] = hess
    start = z0 if box is None else box.from_box(z0)
    res = minimize(fun, start, jac=jac, method=SCIPY_METHODS[method], callback=on_iteration,
                   options=options, **kwargs)
    z = to_z(res.x)
    f = objective.value(z)
    g = gradient_z(z)
    if converged(z, g):
        return z, f, g, len(history) - 1, True, f"gradient norm below {tol:g}", history
    norm = float(np.linalg.norm(projected_gradient(z, g, lo, hi)))
    message = f"scipy: {res.message}"
    if res.success:  # scipy's own test passed where the project's does not
        message += f", but the projected gradient norm {norm:.3g} is not below {tol:g}"
    return z, f, g, len(history) - 1, False, message, history
