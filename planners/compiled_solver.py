"""Gauss-Newton's Levenberg-Marquardt loop and the plan's feedback law, compiled against one
system.

Source, not a module to use: :func:`planners.least_squares.compiled_kernels` writes this text
into a module of its own for each system, after lines that bind the parts of the system's
compiled planner kernels (:meth:`~parkour_gym.system.HybridImpactSystem.compiled_planner_layout`)
as ``system_rollout``, ``system_assemble``, ``system_adjoint`` and, where the system has second
slot derivatives, ``system_flight_hessian`` and ``system_impact_hessian``, and keeps it in the
kernel cache (:func:`parkour_gym.codegen.load_generated`) under a name that keys this file, the
Riccati sweeps' file and the system's kernels. numba caches a function only when the functions
it calls are globals, not arguments (an argument's type names the function object, so every
new process would miss the cache): hence one module per system.

:func:`levenberg_marquardt` is :func:`planners.second_order.model_minimize` with the
:class:`~planners.second_order.Damping` rule, operation for operation: the same trial points,
ratios, ``mu`` updates, counts and history, so the same iterates to the rounding of a norm or a
dot product. Its stage costs are the tasks' quadratic ones, added in
:meth:`parkour_gym.tasks.Task.stage_cost_batch`'s order. :func:`feedback_exact` and
:func:`feedback_gauss_newton` are ``planners._feedback``'s gains (the exact Hessian's
factorization, :func:`planners.hessian.step_curvature`'s curvature, else the Gauss-Newton
matrix's). ``tests/test_compiled_solver.py`` compares each with the Python it replaces.
"""

import math

import numpy as np
from numba import njit

from planners.riccati_kernels import costates, factor, gauss_newton_diagonal, quadratic, solve

_jit = njit(cache=True, error_model="numpy")

#: :data:`planners.second_order.ACCEPT_RATIO` (a test checks they agree).
ACCEPT_RATIO = 1e-4
#: :attr:`planners.second_order.Damping.collapsed`: ``mu`` above this.
COLLAPSED_MU = 1e16
#: The loop's ending: the projected gradient below ``tol``, the damping collapsed, ``maxiter``.
EXHAUSTED, CONVERGED, COLLAPSED = 0, 1, 2


@_jit
def _inputs(U, columns, z):  # pragma: no cover - compiled
    """The controls ``z`` (flat ``(N m,)``) written into their columns of the inputs ``U``."""
    m = columns.shape[0]
    for k in range(U.shape[0]):
        for j in range(m):
            U[k, columns[j]] = z[k * m + j]


@_jit
def _cost(x0, tau0, U, W, R, TW, TT, P, pairs, timed):  # pragma: no cover - compiled
    """``J`` of the inputs ``U``, or ``inf`` where an impact fails: each ``L_k`` as
    :meth:`~parkour_gym.tasks.Task.stage_cost_batch` computes it, summed in impact order."""
    code, _, _, _, taus, _, X_plus = system_rollout(x0, tau0, U, P)  # noqa: F821
    if code != 0:
        return math.inf
    total = 0.0
    for k in range(U.shape[0]):
        quad = 0.0
        for t in range(pairs.shape[0]):
            i, j = pairs[t, 0], pairs[t, 1]
            quad += W[k, i, j] * (X_plus[k, i] - R[k, i]) * (X_plus[k, j] - R[k, j])
        if timed:
            dt = taus[k] - TT[k]
            total += 0.5 * quad + 0.5 * TW[k] * dt * dt
        else:
            total += 0.5 * quad
    return total


@_jit
def _derivatives(x0, tau0, U, W, R, TW, TT, P, grad):  # pragma: no cover - compiled
    """The gradient into ``grad`` (shape ``(N, m)``) and the chain's ``(Gamma, Upsilon)`` at
    feasible inputs ``U``: the system's ``gradient`` and ``linearize`` in one rollout."""
    _, _, X_prev, tau_prev, taus, X_minus, X_plus = system_rollout(x0, tau0, U, P)  # noqa: F821
    parts = system_assemble(U, W, R, TW, TT, P, X_prev, tau_prev, taus, X_minus,  # noqa: F821
                            X_plus)
    system_adjoint(parts[0], parts[1], parts[2], grad)  # noqa: F821
    return parts[1], parts[2]


@_jit
def _norm(v):  # pragma: no cover - compiled
    s = 0.0
    for a in v:
        s += a * a
    return math.sqrt(s)


@_jit
def _all_finite(a):  # pragma: no cover - compiled
    for v in a.ravel():
        if not math.isfinite(v):
            return False
    return True


@_jit
def levenberg_marquardt(x0, tau0, inputs, columns, W, R, TW, TT, P, Qs, z0, pairs, timed, f0,
                        lo, hi, tol, maxiter, relative_mu, max_step):  # pragma: no cover
    """Minimize ``J`` from ``z0`` (feasible, in ``[lo, hi]``, cost ``f0``) within the box.

    Args:
        x0, tau0: the task's start; ``inputs`` ``(N, M)`` its impact inputs with the controls
            zero, ``columns`` ``(m,)`` where the controls go; ``P`` the system's parameters.
        W, R, TW, TT: the stage costs (``(N, n, n)``, ``(N, n)``, ``(N,)``, ``(N,)``);
            ``pairs`` ``(T, 2)`` the ``(i, j)`` of their terms in order, ``timed`` whether some
            ``TW`` is nonzero, ``Qs`` ``(N, n1, n1)`` their Hessians ``blockdiag(W_k, TW_k)``.
        tol, maxiter, relative_mu, max_step: as :func:`planners.second_order.model_minimize`
            and :class:`planners.second_order.Damping`.

    Returns:
        ``(z, f, g, iterations, ending, history (iterations + 1, 2), nfev, njev, nhev, mu,
        nu)``: ``ending`` one of :data:`EXHAUSTED`, :data:`CONVERGED`, :data:`COLLAPSED`;
        ``mu`` (negative where no step was proposed) and ``nu`` the damping's state; ``last``
        and ``last_value`` the point last evaluated and its ``J`` (``Objective.value``'s memo).
    """
    N, m = inputs.shape[0], columns.shape[0]
    n1 = Qs.shape[1]
    U = inputs.copy()
    trial_inputs = inputs.copy()
    z = z0.copy()
    f = f0
    g2 = np.zeros((N, m))
    _inputs(U, columns, z)
    Gamma, Upsilon = _derivatives(x0, tau0, U, W, R, TW, TT, P, g2)
    g = g2.ravel()
    history = np.empty((maxiter + 1, 2))
    history[0, 0], history[0, 1] = f, _norm(g)
    nfev, njev, nhev = 0, 1, 0
    mu, nu = -1.0, 2.0  # mu < 0: not yet set (Damping.mu is None)
    have_model, chain, scale = False, True, 0.0
    curvature = np.zeros((0, n1 + m, n1 + m))
    K, L, Quy = np.zeros((N, m, n1)), np.zeros((N, m, m)), np.zeros((N, m, n1))
    free_flat, masked_flat, p_flat = np.empty(N * m, dtype=np.bool_), np.empty(N * m), np.empty(N * m)
    free, masked, p = free_flat.reshape((N, m)), masked_flat.reshape((N, m)), p_flat.reshape((N, m))
    ff = np.empty((N, m))
    step, trial = np.empty(N * m), np.empty(N * m)
    pg = np.empty(N * m)
    last, last_value = z0.copy(), f0
    for it in range(1, maxiter + 1):
        for a in range(N * m):
            c = z[a] - g[a]
            pg[a] = z[a] - min(max(c, lo[a]), hi[a])
        if _norm(pg) < tol:
            return z, f, g, it - 1, CONVERGED, history[:it], nfev, njev, nhev, mu, nu, last, last_value
        if mu > COLLAPSED_MU:
            return z, f, g, it - 1, COLLAPSED, history[:it], nfev, njev, nhev, mu, nu, last, last_value
        if not have_model:
            nhev += 1
            have_model = True
            chain = _all_finite(Gamma) and _all_finite(Upsilon) and _all_finite(Qs)
            scale = 0.0 if chain else max(_norm(g), 1.0)
        for a in range(N * m):
            held = (z[a] <= lo[a] and g[a] > 0.0) or (z[a] >= hi[a] and g[a] < 0.0)
            free_flat[a] = not held
            masked_flat[a] = 0.0 if held else g[a]
        # Damping.propose
        if mu < 0.0:
            largest_diagonal = gauss_newton_diagonal(Gamma, Upsilon, Qs).max() if chain else scale
            mu = relative_mu * max(largest_diagonal, 1e-12)
        ok = (factor(Gamma, Upsilon, Qs, curvature, mu, free, K, L, Quy) == 0 if chain
              else scale + mu > 0.0)
        while not ok and not mu > COLLAPSED_MU:
            mu *= nu
            ok = (factor(Gamma, Upsilon, Qs, curvature, mu, free, K, L, Quy) == 0 if chain
                  else scale + mu > 0.0)
        if not ok:
            p_flat[:] = 0.0
        elif chain:
            solve(Gamma, Upsilon, K, L, Quy, free, masked, p, ff)
        else:
            for a in range(N * m):
                p_flat[a] = -(masked_flat[a] / (scale + mu)) if free_flat[a] else 0.0
        largest = 0.0
        for a in range(N * m):
            largest = max(largest, abs(p_flat[a]))
        shrink = 1.0 if largest <= max_step else max_step / largest
        for a in range(N * m):
            pa = p_flat[a] if shrink == 1.0 else p_flat[a] * shrink
            step[a] = min(max(z[a] + pa, lo[a]), hi[a]) - z[a]
        gs = 0.0
        for a in range(N * m):
            gs += g[a] * step[a]
        curve = (quadratic(Gamma, Upsilon, Qs, curvature, step.reshape((N, m))) if chain
                 else scale * (step @ step))
        predicted = -(gs + 0.5 * curve)
        step_norm = _norm(step)
        if not predicted > 0.0 or step_norm == 0.0:
            mu *= nu
            nu *= 2.0
            history[it, 0], history[it, 1] = history[it - 1, 0], history[it - 1, 1]
            continue
        same = True
        for a in range(N * m):
            trial[a] = z[a] + step[a]
            same = same and trial[a] == last[a]
        if not same:  # Objective.value remembers its last point
            _inputs(trial_inputs, columns, trial)
            nfev += 1
            last[:] = trial
            last_value = _cost(x0, tau0, trial_inputs, W, R, TW, TT, P, pairs, timed)
        f_new = last_value
        rho = (f - f_new) / predicted if math.isfinite(f_new) else -math.inf
        if rho > ACCEPT_RATIO:
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3.0)
            nu = 2.0
            z[:] = trial
            f = f_new
            _inputs(U, columns, z)
            Gamma, Upsilon = _derivatives(x0, tau0, U, W, R, TW, TT, P, g2)
            njev += 1
            have_model = False
        else:
            mu *= nu
            nu *= 2.0
        history[it, 0], history[it, 1] = f, _norm(g)
    for a in range(N * m):
        pg[a] = z[a] - min(max(z[a] - g[a], lo[a]), hi[a])
    ending = CONVERGED if _norm(pg) < tol else EXHAUSTED
    return z, f, g, maxiter, ending, history, nfev, njev, nhev, mu, nu, last, last_value


@_jit
def _factored_gains(Gamma, Upsilon, Qs, M, free):  # pragma: no cover - compiled
    """The gains ``K`` (shape ``(N, m, n1)``) of the model at ``mu = 0`` over ``free``, or an
    empty array where a piece is not finite or the model is not positive definite
    (:func:`planners.riccati.feedback_law`)."""
    N, n1, m = Upsilon.shape
    if not (_all_finite(Gamma) and _all_finite(Upsilon) and _all_finite(Qs) and _all_finite(M)):
        return np.zeros((0, m, n1))
    K, L, Quy = np.zeros((N, m, n1)), np.zeros((N, m, m)), np.zeros((N, m, n1))
    if factor(Gamma, Upsilon, Qs, M, 0.0, free, K, L, Quy) != 0:
        return np.zeros((0, m, n1))
    return K


@_jit
def feedback_gauss_newton(x0, tau0, inputs, columns, W, R, TW, TT, P, Qs, z,
                          free):  # pragma: no cover - compiled
    """The Gauss-Newton matrix's gains at the feasible controls ``z`` (empty where it is not
    positive definite); ``free`` ``(N, m)`` the controls not held at a bound."""
    U = inputs.copy()
    _inputs(U, columns, z)
    _, _, X_prev, tau_prev, taus, X_minus, X_plus = system_rollout(x0, tau0, U, P)  # noqa: F821
    parts = system_assemble(U, W, R, TW, TT, P, X_prev, tau_prev, taus, X_minus,  # noqa: F821
                            X_plus)
    n1, m = parts[2].shape[1], parts[2].shape[2]
    return _factored_gains(parts[1], parts[2], Qs, np.zeros((0, n1 + m, n1 + m)), free)


@_jit
def feedback_exact(x0, tau0, inputs, columns, W, R, TW, TT, P, Qs, z,
                   free):  # pragma: no cover - compiled
    """The exact Hessian's gains at the feasible controls ``z``, else the Gauss-Newton
    matrix's, else empty. The curvature ``M_k = lambda_k . D^2 F_k`` over ``w_k = (y_{k-1},
    xi_k)`` is :func:`planners.hessian.step_curvature`'s: ``Du^T (lambda_x . D^2 Delta_k) Du +
    nu . D^2 G_k`` with ``u = (x_k^-, xi_k)`` and ``nu = (lambda_x D1 Delta_k, lambda_tau)``."""
    U = inputs.copy()
    _inputs(U, columns, z)
    _, _, X_prev, tau_prev, taus, X_minus, X_plus = system_rollout(x0, tau0, U, P)  # noqa: F821
    parts = system_assemble(U, W, R, TW, TT, P, X_prev, tau_prev, taus, X_minus,  # noqa: F821
                            X_plus)
    C, Gamma, Upsilon, d_state, FJ = parts[0], parts[1], parts[2], parts[8], parts[10]
    N, n1, m = Upsilon.shape
    n, q = n1 - 1, n1 + m
    lam = np.empty((N, n1))
    costates(C, Gamma, lam)
    flight_h = system_flight_hessian(X_prev, U, taus - tau_prev, P)  # noqa: F821
    impact_h = system_impact_hessian(X_minus, U, P)  # noqa: F821
    du = np.zeros((n + m, q))  # d(x_k^-, xi_k) / d w_k
    weighted = np.empty((n + m, n + m))
    nu = np.empty(n1)
    M = np.zeros((N, q, q))
    for k in range(N):
        for i in range(n):
            for j in range(q):
                du[i, j] = FJ[k, i, j]
        for i in range(m):
            du[n + i, n1 + i] = 1.0
        for a in range(n + m):
            for b in range(n + m):
                acc = 0.0
                for i in range(n):
                    acc += lam[k, i] * impact_h[k, i, a, b]
                weighted[a, b] = acc
        for a in range(q):
            for b in range(q):
                acc = 0.0
                for c in range(n + m):
                    inner = 0.0
                    for e in range(n + m):
                        inner += weighted[c, e] * du[e, b]
                    acc += du[c, a] * inner
                M[k, a, b] = acc
        for j in range(n):
            acc = 0.0
            for i in range(n):
                acc += lam[k, i] * d_state[k, i, j]
            nu[j] = acc
        nu[n] = lam[k, n]
        for a in range(q):
            for b in range(q):
                acc = 0.0
                for i in range(n1):
                    acc += nu[i] * flight_h[k, i, a, b]
                M[k, a, b] += acc
    K = _factored_gains(Gamma, Upsilon, Qs, M, free)
    if K.shape[0] == N:
        return K
    return _factored_gains(Gamma, Upsilon, Qs, np.zeros((0, q, q)), free)
