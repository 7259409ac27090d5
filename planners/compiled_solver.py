"""The second-order methods' loops and the plan's feedback law, compiled against one system.

Source, not a module to use: :func:`planners.compiled.compiled_kernels` writes this text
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
dot product; :func:`trust_region_newton` is the same with the
:class:`~planners.second_order.TrustRegion` rule on the exact Hessian's chain (Newton's method,
and Gauss-Newton's after the hand-over). Their stage costs are the tasks' quadratic ones, added in
:meth:`parkour_gym.tasks.Task.stage_cost_batch`'s order. :func:`feedback_exact` and
:func:`feedback_gauss_newton` are ``planners._feedback``'s gains (the exact Hessian's
factorization, :func:`planners.hessian.step_curvature`'s curvature, else the Gauss-Newton
matrix's). :func:`trajectory_cost` is the cost alone. ``tests/test_compiled_solver.py``
compares each with the Python it replaces.
"""

import math

import numpy as np
from numba import njit

from planners.riccati_kernels import costates, factor, gauss_newton_diagonal, quadratic, solve

#: ``nogil``: a long plan's compiled loop lets another thread report its progress (it writes
#: :attr:`planners.objective.Objective.progress` as it goes).
_jit = njit(cache=True, error_model="numpy", nogil=True)

#: :data:`planners.second_order.ACCEPT_RATIO` (a test checks they agree).
ACCEPT_RATIO = 1e-4
#: :attr:`planners.second_order.Damping.collapsed`: ``mu`` above this.
COLLAPSED_MU = 1e16
#: :attr:`planners.second_order.TrustRegion.collapsed`: the radius below this.
COLLAPSED_RADIUS = 1e-14
#: :data:`planners.second_order.POOR_RATIO`, :data:`~planners.second_order.GOOD_RATIO`.
POOR_RATIO, GOOD_RATIO = 0.25, 0.75
#: :data:`planners.second_order.SECULAR_ITERATIONS`.
SECULAR_ITERATIONS = 60
#: The loop's ending: the projected gradient below ``tol``, the damping collapsed, ``maxiter``.
EXHAUSTED, CONVERGED, COLLAPSED = 0, 1, 2


@_jit
def _note(progress, first, it, history):  # pragma: no cover - compiled
    """Iterate ``it``'s history row into ``progress`` (``[iteration, cost, grad_norm]``,
    :attr:`planners.objective.Objective.progress`), its iteration counted from ``first``."""
    progress[1], progress[2] = history[it, 0], history[it, 1]
    progress[0] = first + it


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
def trajectory_cost(x0, tau0, inputs, columns, W, R, TW, TT, P, Qs, z, pairs,
                    timed):  # pragma: no cover - compiled
    """``J(z)`` (``inf`` where an impact fails): :meth:`parkour_gym.tasks.Task.cost`'s value,
    bit for bit (the system's rollout kernel, the same products and sums in the same order)."""
    U = inputs.copy()
    _inputs(U, columns, z)
    return _cost(x0, tau0, U, W, R, TW, TT, P, pairs, timed)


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
def _projected_norm(z, g, lo, hi, pg):  # pragma: no cover - compiled
    """The projected gradient's norm (:func:`planners.bounds.projected_gradient`), ``pg`` the
    workspace."""
    for a in range(z.shape[0]):
        pg[a] = z[a] - min(max(z[a] - g[a], lo[a]), hi[a])
    return _norm(pg)


@_jit
def _free(z, g, lo, hi, free, masked):  # pragma: no cover - compiled
    """The controls a step may move into ``free`` (:func:`planners.bounds.free_variables`) and
    the gradient on them, zero on the held ones, into ``masked``."""
    for a in range(z.shape[0]):
        held = (z[a] <= lo[a] and g[a] > 0.0) or (z[a] >= hi[a] and g[a] < 0.0)
        free[a] = not held
        masked[a] = 0.0 if held else g[a]


@_jit
def _box_step(z, p, shrink, lo, hi, trial, step):  # pragma: no cover - compiled
    """The trial point ``trial = clip(z + shrink p, lo, hi)`` and ``step = trial - z``
    (:func:`planners.second_order.model_minimize`'s)."""
    for a in range(z.shape[0]):
        pa = p[a] if shrink == 1.0 else p[a] * shrink
        trial[a] = min(max(z[a] + pa, lo[a]), hi[a])
        step[a] = trial[a] - z[a]


@_jit
def _trial_ratio(x0, tau0, trial_inputs, columns, W, R, TW, TT, P, pairs, timed, trial, last,
                 last_value, f, predicted):  # pragma: no cover - compiled
    """``(J(trial), evaluated, rho)``: the trial's cost, the last point evaluated and its value
    remembered as :meth:`planners.objective.Objective.value` does (``last`` updated), and the
    ratio of the actual to the ``predicted`` decrease from ``J = f`` (``-inf`` where the trial
    is infeasible)."""
    same = True
    for a in range(trial.shape[0]):
        same = same and trial[a] == last[a]
    evaluated = not same
    if evaluated:
        _inputs(trial_inputs, columns, trial)
        last[:] = trial
        last_value = _cost(x0, tau0, trial_inputs, W, R, TW, TT, P, pairs, timed)
    rho = (f - last_value) / predicted if math.isfinite(last_value) else -math.inf
    return last_value, evaluated, rho


@_jit
def _loop_arrays(inputs, columns, z0, maxiter, n1):  # pragma: no cover - compiled
    """What both loops hold: the inputs at ``z`` and at the trial point, ``z``, the gradient
    ``(N, m)``, the history, the Riccati factors ``K, L, Quy``, the free mask, the masked
    gradient and the step (flat, ``(N m,)``), an ``(N, m)`` work array, the box step, the
    trial point, the projected gradient and the last point evaluated."""
    N, m = inputs.shape[0], columns.shape[0]
    U = inputs.copy()
    z = z0.copy()
    _inputs(U, columns, z)
    return (U, inputs.copy(), z, np.zeros((N, m)), np.empty((maxiter + 1, 2)),
            np.zeros((N, m, n1)), np.zeros((N, m, m)), np.zeros((N, m, n1)),
            np.empty(N * m, dtype=np.bool_), np.empty(N * m), np.empty(N * m), np.empty((N, m)),
            np.empty(N * m), np.empty(N * m), np.empty(N * m), z0.copy())


@_jit
def _predicted(chain, Gamma, Upsilon, Qs, curvature, scale, g, step):  # pragma: no cover
    """``(predicted decrease, |step|)``: ``-(g.s + s.H.s / 2)`` on the chain's model (the
    scaled identity ``scale I`` where the chain is not finite) and the step's norm."""
    N, m = Upsilon.shape[0], Upsilon.shape[2]
    gs = 0.0
    for a in range(N * m):
        gs += g[a] * step[a]
    curve = (quadratic(Gamma, Upsilon, Qs, curvature, step.reshape((N, m))) if chain
             else scale * (step @ step))
    return -(gs + 0.5 * curve), _norm(step)


@_jit
def levenberg_marquardt(x0, tau0, inputs, columns, W, R, TW, TT, P, Qs, z0, pairs, timed, f0,
                        lo, hi, tol, maxiter, relative_mu, max_step, progress,
                        first):  # pragma: no cover
    """Minimize ``J`` from ``z0`` (feasible, in ``[lo, hi]``, cost ``f0``) within the box.

    Args:
        x0, tau0: the task's start; ``inputs`` ``(N, M)`` its impact inputs with the controls
            zero, ``columns`` ``(m,)`` where the controls go; ``P`` the system's parameters.
        W, R, TW, TT: the stage costs (``(N, n, n)``, ``(N, n)``, ``(N,)``, ``(N,)``);
            ``pairs`` ``(T, 2)`` the ``(i, j)`` of their terms in order, ``timed`` whether some
            ``TW`` is nonzero, ``Qs`` ``(N, n1, n1)`` their Hessians ``blockdiag(W_k, TW_k)``.
        tol, maxiter, relative_mu, max_step: as :func:`planners.second_order.model_minimize`
            and :class:`planners.second_order.Damping`.
        progress, first: every iterate's history row goes into ``progress`` (:func:`_note`).

    Returns:
        ``(z, f, g, iterations, ending, history (iterations + 1, 2), nfev, njev, nhev, mu,
        nu)``: ``ending`` one of :data:`EXHAUSTED`, :data:`CONVERGED`, :data:`COLLAPSED`;
        ``mu`` (negative where no step was proposed) and ``nu`` the damping's state; ``last``
        and ``last_value`` the point last evaluated and its ``J`` (``Objective.value``'s memo).
    """
    N, m = inputs.shape[0], columns.shape[0]
    n1 = Qs.shape[1]
    (U, trial_inputs, z, g2, history, K, L, Quy, free_flat, masked_flat, p_flat, ff, step, trial,
     pg, last) = _loop_arrays(inputs, columns, z0, maxiter, n1)
    free, masked, p = free_flat.reshape((N, m)), masked_flat.reshape((N, m)), p_flat.reshape((N, m))
    f, last_value = f0, f0
    Gamma, Upsilon = _derivatives(x0, tau0, U, W, R, TW, TT, P, g2)
    g = g2.ravel()
    history[0, 0], history[0, 1] = f, _norm(g)
    _note(progress, first, 0, history)
    nfev, njev, nhev = 0, 1, 0
    mu, nu = -1.0, 2.0  # mu < 0: not yet set (Damping.mu is None)
    have_model, chain, scale = False, True, 0.0
    curvature = np.zeros((0, n1 + m, n1 + m))
    for it in range(1, maxiter + 1):
        if _projected_norm(z, g, lo, hi, pg) < tol:
            return z, f, g, it - 1, CONVERGED, history[:it], nfev, njev, nhev, mu, nu, last, last_value
        if mu > COLLAPSED_MU:
            return z, f, g, it - 1, COLLAPSED, history[:it], nfev, njev, nhev, mu, nu, last, last_value
        if not have_model:
            nhev += 1
            have_model = True
            chain = _all_finite(Gamma) and _all_finite(Upsilon) and _all_finite(Qs)
            scale = 0.0 if chain else max(_norm(g), 1.0)
        _free(z, g, lo, hi, free_flat, masked_flat)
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
        _box_step(z, p_flat, 1.0 if largest <= max_step else max_step / largest, lo, hi, trial,
                  step)
        predicted, step_norm = _predicted(chain, Gamma, Upsilon, Qs, curvature, scale, g, step)
        if not predicted > 0.0 or step_norm == 0.0:
            mu *= nu
            nu *= 2.0
            history[it, 0], history[it, 1] = history[it - 1, 0], history[it - 1, 1]
            _note(progress, first, it, history)
            continue
        last_value, evaluated, rho = _trial_ratio(x0, tau0, trial_inputs, columns, W, R, TW, TT,
                                                  P, pairs, timed, trial, last, last_value, f,
                                                  predicted)
        nfev += evaluated
        if rho > ACCEPT_RATIO:
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3.0)
            nu = 2.0
            z[:] = trial
            f = last_value
            _inputs(U, columns, z)
            Gamma, Upsilon = _derivatives(x0, tau0, U, W, R, TW, TT, P, g2)
            njev += 1
            have_model = False
        else:
            mu *= nu
            nu *= 2.0
        history[it, 0], history[it, 1] = f, _norm(g)
        _note(progress, first, it, history)
    ending = CONVERGED if _projected_norm(z, g, lo, hi, pg) < tol else EXHAUSTED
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
def _curvature(U, P, X_prev, tau_prev, taus, X_minus, C, Gamma, d_state,
               FJ):  # pragma: no cover - compiled
    """The exact Hessian's curvature ``M_k = lambda_k . D^2 F_k`` over ``w_k = (y_{k-1},
    xi_k)``, shape ``(N, n1 + m, n1 + m)``, from the system's assembled pieces at the inputs
    ``U``: :func:`planners.hessian.step_curvature`'s ``Du^T (lambda_x . D^2 Delta_k) Du + nu .
    D^2 G_k`` with ``u = (x_k^-, xi_k)`` and ``nu = (lambda_x D1 Delta_k, lambda_tau)``."""
    N, n1 = C.shape
    n = n1 - 1
    m = FJ.shape[2] - n1
    q = n1 + m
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
    return M


@_jit
def _exact_derivatives(x0, tau0, U, W, R, TW, TT, P, grad):  # pragma: no cover - compiled
    """The gradient into ``grad`` (shape ``(N, m)``) and the exact Hessian's chain ``(Gamma,
    Upsilon, M)`` (:func:`_curvature`) at feasible inputs ``U``, from one rollout."""
    _, _, X_prev, tau_prev, taus, X_minus, X_plus = system_rollout(x0, tau0, U, P)  # noqa: F821
    parts = system_assemble(U, W, R, TW, TT, P, X_prev, tau_prev, taus, X_minus,  # noqa: F821
                            X_plus)
    system_adjoint(parts[0], parts[1], parts[2], grad)  # noqa: F821
    M = _curvature(U, P, X_prev, tau_prev, taus, X_minus, parts[0], parts[1], parts[8], parts[10])
    return parts[1], parts[2], M


@_jit
def feedback_exact(x0, tau0, inputs, columns, W, R, TW, TT, P, Qs, z,
                   free):  # pragma: no cover - compiled
    """The exact Hessian's gains at the feasible controls ``z`` (:func:`_curvature`), else the
    Gauss-Newton matrix's, else empty."""
    U = inputs.copy()
    _inputs(U, columns, z)
    Gamma, Upsilon, M = _exact_derivatives(x0, tau0, U, W, R, TW, TT, P,
                                           np.empty((U.shape[0], columns.shape[0])))
    K = _factored_gains(Gamma, Upsilon, Qs, M, free)
    if K.shape[0] == Upsilon.shape[0]:
        return K
    return _factored_gains(Gamma, Upsilon, Qs, np.zeros((0, M.shape[1], M.shape[2])), free)


@_jit
def _shifted_factor(chain, Gamma, Upsilon, Qs, M, s, scale, free, K, L,
                    Quy):  # pragma: no cover - compiled
    """Whether ``H + s I`` over ``free`` is positive definite, its factors into ``K, L, Quy``:
    the chain's (:func:`planners.riccati_kernels.factor`) or, without ``chain``, ``scale I``'s
    (:class:`planners.second_order.ScaledIdentity`)."""
    if chain:
        return factor(Gamma, Upsilon, Qs, M, s, free, K, L, Quy) == 0
    return scale + s > 0.0


@_jit
def _shifted_solve(chain, Gamma, Upsilon, K, L, Quy, s, scale, free, rhs, out,
                   ff):  # pragma: no cover - compiled
    """``out = -(H_ff + s I)^{-1} rhs``, zero on the held controls (all ``(N, m)``), from
    :func:`_shifted_factor`'s factors."""
    if chain:
        solve(Gamma, Upsilon, K, L, Quy, free, rhs, out, ff)
        return
    for k in range(rhs.shape[0]):
        for i in range(rhs.shape[1]):
            out[k, i] = -(rhs[k, i] / (scale + s)) if free[k, i] else 0.0


@_jit
def _trust_step(chain, Gamma, Upsilon, Qs, M, scale, free, g, r, K, L, Quy, p, best, negative,
                w, ff):  # pragma: no cover - compiled
    """:meth:`planners.second_order.TrustRegion.propose` into ``p``: the step within radius
    ``r`` for the gradient ``g`` (zero on the held controls), by Moré and Sorensen's iteration
    on the shift; ``best``, ``negative``, ``w`` and ``ff`` workspaces; all ``(N, m)``."""
    have = _shifted_factor(chain, Gamma, Upsilon, Qs, M, 0.0, scale, free, K, L, Quy)
    if have:
        _shifted_solve(chain, Gamma, Upsilon, K, L, Quy, 0.0, scale, free, g, p, ff)
        if _norm(p.ravel()) <= r:
            return
    s_lo, s_hi, s = 0.0, math.inf, 0.0
    if not have:
        p[:] = 0.0
        diagonal = gauss_newton_diagonal(Gamma, Upsilon, Qs).max() if chain else scale
        s = max(_norm(g.ravel()) / r, 1e-12 * max(diagonal, 1.0))
    found, norm_p = False, 0.0
    for _ in range(SECULAR_ITERATIONS):
        if s > 0.0 or not have:
            have = _shifted_factor(chain, Gamma, Upsilon, Qs, M, s, scale, free, K, L, Quy)
        if not have:  # indefinite at s: the root lies to the right
            s_lo = s
            s = 2.0 * s if s_hi == math.inf else 0.5 * (s_lo + s_hi)
            continue
        _shifted_solve(chain, Gamma, Upsilon, K, L, Quy, s, scale, free, g, p, ff)
        norm_p = _norm(p.ravel())
        if norm_p <= r:
            best[:] = p
            found, s_hi = True, s
        else:
            s_lo = s
        if abs(norm_p - r) <= 1e-6 * r:
            return
        for k in range(p.shape[0]):
            for i in range(p.shape[1]):
                negative[k, i] = -p[k, i]
        # w = (H + s I)^{-1} p: |q|^2 = p.w with q = L^{-1} p
        _shifted_solve(chain, Gamma, Upsilon, K, L, Quy, s, scale, free, negative, w, ff)
        q2 = 0.0
        for k in range(p.shape[0]):
            for i in range(p.shape[1]):
                q2 += p[k, i] * w[k, i]
        step = norm_p**2 / q2 * (norm_p - r) / r if q2 > 0.0 else math.inf
        s_new = s + step
        if not (s_lo < s_new < s_hi) or not math.isfinite(s_new):
            s_new = 0.5 * (s_lo + s_hi) if s_hi < math.inf else 2.0 * max(s, s_lo, 1e-12)
        s = s_new
    if not found:  # only long steps found: the last, cut to the radius
        shrink = r / max(norm_p, 1e-300)
        for k in range(p.shape[0]):
            for i in range(p.shape[1]):
                p[k, i] *= shrink
        return
    p[:] = best


@_jit
def _new_radius(radius, max_radius, rho, step_norm):  # pragma: no cover - compiled
    """:meth:`planners.second_order.TrustRegion.update`: the next trust radius."""
    if rho < POOR_RATIO:
        return 0.25 * min(radius, step_norm)
    if rho > GOOD_RATIO and step_norm >= 0.99 * radius:
        return min(2.0 * radius, max_radius)
    return radius


@_jit
def trust_region_newton(x0, tau0, inputs, columns, W, R, TW, TT, P, Qs, z0, pairs, timed, f0,
                        lo, hi, tol, maxiter, radius, max_radius, progress,
                        first):  # pragma: no cover
    """Minimize ``J`` from ``z0`` (feasible, in ``[lo, hi]``, cost ``f0``) by trust-region Newton
    on the exact Hessian's chain: :func:`planners.second_order.model_minimize` with the
    :class:`~planners.second_order.TrustRegion` rule, operation for operation. A loop of its
    own beside :func:`levenberg_marquardt` (their shared steps are functions both call), not a
    flag of it: numba compiles both branches of a flag, and a system without second slot
    derivatives must compile Levenberg-Marquardt without the Hessian kernels it lacks.

    Args:
        as :func:`levenberg_marquardt`; ``radius`` the first trust radius, ``max_radius`` the
        largest.

    Returns:
        ``(z, f, g, iterations, ending, history, nfev, njev, nhev, radius, last,
        last_value)``, as :func:`levenberg_marquardt` with the trust radius in place of the
        damping's state.
    """
    N, m = inputs.shape[0], columns.shape[0]
    n1 = Qs.shape[1]
    (U, trial_inputs, z, g2, history, K, L, Quy, free_flat, masked_flat, p_flat, ff, step, trial,
     pg, last) = _loop_arrays(inputs, columns, z0, maxiter, n1)
    free, masked, p = free_flat.reshape((N, m)), masked_flat.reshape((N, m)), p_flat.reshape((N, m))
    best, negative, w = np.empty((N, m)), np.empty((N, m)), np.empty((N, m))
    f, last_value = f0, f0
    Gamma, Upsilon, M = _exact_derivatives(x0, tau0, U, W, R, TW, TT, P, g2)
    g = g2.ravel()
    history[0, 0], history[0, 1] = f, _norm(g)
    _note(progress, first, 0, history)
    nfev, njev, nhev = 0, 1, 0
    have_model, chain, scale = False, True, 0.0
    for it in range(1, maxiter + 1):
        if _projected_norm(z, g, lo, hi, pg) < tol:
            return z, f, g, it - 1, CONVERGED, history[:it], nfev, njev, nhev, radius, last, last_value
        if radius < COLLAPSED_RADIUS:
            return z, f, g, it - 1, COLLAPSED, history[:it], nfev, njev, nhev, radius, last, last_value
        if not have_model:
            nhev += 1
            have_model = True
            chain = _all_finite(Gamma) and _all_finite(Upsilon) and _all_finite(Qs) and _all_finite(M)
            scale = 0.0 if chain else max(_norm(g), 1.0)
        _free(z, g, lo, hi, free_flat, masked_flat)
        _trust_step(chain, Gamma, Upsilon, Qs, M, scale, free, masked, radius, K, L, Quy, p, best,
                    negative, w, ff)
        _box_step(z, p_flat, 1.0, lo, hi, trial, step)
        predicted, step_norm = _predicted(chain, Gamma, Upsilon, Qs, M, scale, g, step)
        if not predicted > 0.0 or step_norm == 0.0:
            radius = _new_radius(radius, max_radius, -math.inf, max(step_norm, 1e-300))
            history[it, 0], history[it, 1] = history[it - 1, 0], history[it - 1, 1]
            _note(progress, first, it, history)
            continue
        last_value, evaluated, rho = _trial_ratio(x0, tau0, trial_inputs, columns, W, R, TW, TT,
                                                  P, pairs, timed, trial, last, last_value, f,
                                                  predicted)
        nfev += evaluated
        radius = _new_radius(radius, max_radius, rho, step_norm)
        if rho > ACCEPT_RATIO:
            z[:] = trial
            f = last_value
            _inputs(U, columns, z)
            Gamma, Upsilon, M = _exact_derivatives(x0, tau0, U, W, R, TW, TT, P, g2)
            njev += 1
            have_model = False
        history[it, 0], history[it, 1] = f, _norm(g)
        _note(progress, first, it, history)
    ending = CONVERGED if _projected_norm(z, g, lo, hi, pg) < tol else EXHAUSTED
    return z, f, g, maxiter, ending, history, nfev, njev, nhev, radius, last, last_value
