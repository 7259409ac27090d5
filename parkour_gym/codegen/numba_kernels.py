"""The numba backend: the numpy backend's expressions as scalar code compiled with ``@njit``.

The same stages as :mod:`~parkour_gym.codegen.numpy_kernels` (a failure returns zeros, not
None, so numba's tuple types unify), the batched derivatives as loops over the rows, and the
whole jobs that are hot: ``step_batch``, the planner's ``linearize`` and ``gradient`` (rollout,
slot derivatives, ``C_k``, ``Gamma_k``, ``Upsilon_k^k`` and the adjoint sweep in one call) and the
vector environment's fused ``vector_step``. A guard-only flight's impact time is the compiled
:func:`parkour_gym.codegen.roots.first_crossing` inside ``flight``, so closed-form and guard-only
systems share every kernel signature.
"""

from __future__ import annotations

from parkour_gym.codegen import feasible_source
from parkour_gym.codegen.numpy_kernels import guard_search_source

PREAMBLE = '''import math

import numpy
from numba import float64, njit
from numba.types import UniTuple

# IEEE semantics as numpy's (a division by zero gives inf or NaN, which the checks catch), no
# fast-math reassociation: the same operations in the same order as the numpy kernels.
_jit = njit(cache=True, error_model="numpy")


def _scalar(count):
    """Compiled at import (or loaded from the cache) for ``count`` float64 arguments, so that
    int arguments are converted, not compiled again."""
    return njit((float64,) * count, cache=True, error_model="numpy")
'''


def compiled_step_batch(x, u, params) -> str:
    """The compiled ``step_batch``: the scalar ``flight`` and ``impact`` of each row (failed rows
    hold the row's input state and duration 0; the caller makes them finite)."""
    n = len(x)
    xs = ", ".join(f"X[_r, {i}]" for i in range(n))
    us = ", ".join(f"U[_r, {i}]" for i in range(len(u)))
    ps = ", ".join(f"P[{i}]" for i in range(len(params)))
    signature = f"(float64[:, ::1], float64[:, ::1], UniTuple(float64, {len(params)}))"
    lines = [f"@njit({signature}, cache=True, error_model='numpy')",
             "def step_batch(X, U, P):",
             "    B = X.shape[0]",
             "    T = numpy.zeros(B)",
             f"    X_minus = numpy.empty((B, {n}))",
             f"    X_plus = numpy.empty((B, {n}))",
             "    code = numpy.zeros(B, dtype=numpy.int64)",
             "    for _r in range(B):",
             f"        _c, _t, _m = flight({xs}, {us}, {ps})",
             "        if _c == 0:",
             f"            _c, _, _p = impact({', '.join(f'_m[{i}]' for i in range(n))}, {us}, {ps})",
             "        if _c == 0:",
             "            T[_r] = _t"]
    lines += [f"            X_minus[_r, {i}] = _m[{i}]\n            X_plus[_r, {i}] = _p[{i}]"
              for i in range(n)]
    lines += ["        else:", "            code[_r] = _c"]
    lines += [f"            X_minus[_r, {i}] = X[_r, {i}]\n            X_plus[_r, {i}] = X[_r, {i}]"
              for i in range(n)]
    lines.append("    return T, X_minus, X_plus, code")
    # warm_up: compile (or load from numba's cache) the step's kernels once, on zeros.
    args = ", ".join(["0.0"] * (n + len(u) + len(params)))
    warm = ["def warm_up():",
            '    """Compile, or load from the cache, the kernels of a step (raises if one fails)."""',
            f"    flight({args})",
            f"    impact({', '.join(['0.0'] * (n + len(u) + len(params)))})",
            f"    start_state({', '.join(['0.0'] * (n + len(params)))})",
            f"    step_batch(numpy.zeros((1, {n})), numpy.zeros((1, {len(u)})), "
            f"({', '.join(['0.0'] * len(params))},))"]
    return "\n".join(lines) + "\n\n\n" + "\n".join(warm)


def compiled_step_row(x, u, params, inline_stages: bool = False) -> str:
    """The compiled ``step_row(X, U, P, r, XP) -> code``: the scalar ``flight`` and ``impact`` of
    row ``r``, writing the post-impact state to ``XP[r]`` when it flies (no allocation: the
    feasible-action search calls it per action, inlined: numba's ``inline="always"``).
    ``inline_stages``: ``flight`` and ``impact`` inlined into it too (closed-form and guard-only
    flights, a few dozen operations each: their common terms, such as the angle's cosine, are
    then computed once; an integrated flight stays a call)."""
    n = len(x)
    xs = ", ".join(f"X[r, {i}]" for i in range(n))
    us = ", ".join(f"U[r, {i}]" for i in range(len(u)))
    ps = ", ".join(f"P[{i}]" for i in range(len(params)))
    flight, impact = ("_flight_inline", "_impact_inline") if inline_stages else ("flight", "impact")
    lines = []
    if inline_stages:
        lines += ["_inline = njit(cache=True, error_model='numpy', inline='always')",
                  "_flight_inline = _inline(flight.py_func)",
                  "_impact_inline = _inline(impact.py_func)", "", ""]
    lines += ["@njit(cache=True, error_model='numpy', inline='always')",
              "def step_row(X, U, P, r, XP):",
              f"    _c, _t, _m = {flight}({xs}, {us}, {ps})",
              "    if _c != 0:", "        return _c",
              f"    _c, _, _p = {impact}({', '.join(f'_m[{i}]' for i in range(n))}, {us}, {ps})",
              "    if _c == 0:"]
    lines += [f"        XP[r, {i}] = _p[{i}]" for i in range(n)]
    lines.append("    return _c")
    return "\n".join(lines)


def compiled_planner(n: int, m: int, M: int, p: int) -> str:
    """The planner's kernels, compiled (every flight): ``rollout``, ``linearize`` and
    ``gradient``.

    ``rollout(x0 (n,), tau0, U (N, M), P) -> (code, k, taus, X_minus, X_plus)``: the rollout
    alone (the scalar ``flight`` and ``impact``, as the Python rollout steps them).

    ``linearize(x0 (n,), tau0, U (N, M), W (N, n, n), R (N, n), TW (N,), TT (N,), P) -> (code,
    k, taus, X_minus, X_plus, C, Gamma, Upsilon, d_tau_d_state, d_tau_d_control, phi, f_start,
    f_end, d_state, d_control)``: the rollout (the scalar ``flight`` and
    ``impact``), the slot derivatives of every impact (the batched kernels) and the per-impact
    quantities of :mod:`planners.derivatives` (``C_k``, ``Gamma_k``, ``Upsilon_k^k``) for the
    stage cost ``L_k = 1/2 (x - R_k)^T W_k (x - R_k) + 1/2 TW_k (tau - TT_k)^2``. ``code`` is 0,
    or the failure code of impact ``k`` (the arrays are then empty). ``gradient(...) -> (code,
    k, D J (N, m))`` adds the adjoint sweep and returns only the gradient.

    ``_linearize`` (the rollout with each flight's start), ``_assemble`` (``C_k``, ``Gamma_k``,
    ``Upsilon_k^k`` and the slot derivatives) and ``_adjoint`` (the sweep) are the parts; the
    compiled Levenberg-Marquardt loop (:mod:`planners.compiled_solver`) calls them.
    """
    xs = ", ".join(f"x[{i}]" for i in range(n))
    us = ", ".join(f"U[k, {i}]" for i in range(M))
    ps = ", ".join(f"P[{i}]" for i in range(p))
    ms = ", ".join(f"_m[{i}]" for i in range(n))
    return f'''@_jit
def _linearize(x0, tau0, U, P):
    N = U.shape[0]
    X_prev = numpy.empty((N, {n}))
    tau_prev = numpy.empty(N)
    taus = numpy.empty(N)
    X_minus = numpy.empty((N, {n}))
    X_plus = numpy.empty((N, {n}))
    x = x0.copy()
    tau = tau0
    for k in range(N):
        X_prev[k] = x
        tau_prev[k] = tau
        _c, _t, _m = flight({xs}, {us}, {ps})
        if _c == 0:
            _c, _, _p = impact({ms}, {us}, {ps})
        if _c != 0:
            return _c, k + 1, X_prev, tau_prev, taus, X_minus, X_plus
        tau = tau + _t
        taus[k] = tau
        for i in range({n}):
            X_minus[k, i] = _m[i]
            X_plus[k, i] = _p[i]
            x[i] = _p[i]
    return 0, 0, X_prev, tau_prev, taus, X_minus, X_plus


@_jit
def _assemble(U, W, R, TW, TT, P, X_prev, tau_prev, taus, X_minus, X_plus):
    """C, Gamma, Upsilon (planners.derivatives.linearize) from the slot derivatives; the
    flight Jacobians (planners.derivatives.flight_jacobian) last."""
    N = U.shape[0]
    d_ts, d_tc, phi, f_start, f_end = flight_jacobian(X_prev, U, taus - tau_prev, P)
    d_state, d_control = impact_jacobian(X_minus, U, P)
    C = numpy.zeros((N, {n + 1}))
    Gamma = numpy.zeros((N, {n + 1}, {n + 1}))
    Upsilon = numpy.zeros((N, {n + 1}, {m}))
    FJ = numpy.empty((N, {n + 1}, {n + 1 + m}))
    for k in range(N):
        G = FJ[k]
        # the flight's Jacobian [[alpha, beta, f D1 tau], [D2 tau, 1, D1 tau]] (eqs. 11, 22, 25)
        for j in range({n}):
            G[{n}, j] = d_ts[k, j]
        G[{n}, {n}] = 1.0
        for j in range({m}):
            G[{n}, {n + 1} + j] = d_tc[k, j]
        for i in range({n}):
            for j in range({n + 1 + m}):
                G[i, j] = f_end[k, i] * G[{n}, j]
            for j in range({n}):
                G[i, j] += phi[k, i, j]
            s = 0.0
            for j in range({n}):
                s += phi[k, i, j] * f_start[k, j]
            G[i, {n}] -= s
        # the step: D1 Delta times the flight's state rows, plus D2 Delta in the controls
        for i in range({n}):
            for j in range({n + 1 + m}):
                s = 0.0
                for a in range({n}):
                    s += d_state[k, i, a] * G[a, j]
                if j < {n + 1}:
                    Gamma[k, i, j] = s
                else:
                    Upsilon[k, i, j - {n + 1}] = s + d_control[k, i, j - {n + 1}]
        for j in range({n + 1}):
            Gamma[k, {n}, j] = G[{n}, j]
        for j in range({m}):
            Upsilon[k, {n}, j] = G[{n}, {n + 1} + j]
        for i in range({n}):
            s = 0.0
            for j in range({n}):
                s += W[k, i, j] * (X_plus[k, j] - R[k, j])
            C[k, i] = s
        C[k, {n}] = TW[k] * (taus[k] - TT[k])
    return C, Gamma, Upsilon, d_ts, d_tc, phi, f_start, f_end, d_state, d_control, FJ


@_jit
def rollout(x0, tau0, U, P):
    code, k, X_prev, tau_prev, taus, X_minus, X_plus = _linearize(x0, tau0, U, P)
    return code, k, taus, X_minus, X_plus


@_jit
def linearize(x0, tau0, U, W, R, TW, TT, P):
    code, k, X_prev, tau_prev, taus, X_minus, X_plus = _linearize(x0, tau0, U, P)
    if code != 0:
        N = 0
        e1, e2 = numpy.zeros((N, {n + 1})), numpy.zeros((N, {n + 1}, {n + 1}))
        e3 = numpy.zeros((N, {n + 1}, {m}))
        return (code, k, taus, X_minus, X_plus, e1, e2, e3, numpy.zeros((N, {n})),
                numpy.zeros((N, {m})),
                numpy.zeros((N, {n}, {n})), numpy.zeros((N, {n})), numpy.zeros((N, {n})),
                numpy.zeros((N, {n}, {n})), numpy.zeros((N, {n}, {m})))
    C, Gamma, Upsilon, d_ts, d_tc, phi, f_start, f_end, d_state, d_control = _assemble(
        U, W, R, TW, TT, P, X_prev, tau_prev, taus, X_minus, X_plus)[:10]
    return (0, 0, taus, X_minus, X_plus, C, Gamma, Upsilon, d_ts, d_tc, phi, f_start, f_end,
            d_state, d_control)


@_jit
def gradient(x0, tau0, U, W, R, TW, TT, P):
    code, k, X_prev, tau_prev, taus, X_minus, X_plus = _linearize(x0, tau0, U, P)
    N = U.shape[0]
    grad = numpy.zeros((N, {m}))
    if code != 0:
        return code, k, grad
    C, Gamma, Upsilon = _assemble(U, W, R, TW, TT, P, X_prev, tau_prev, taus, X_minus, X_plus)[:3]
    _adjoint(C, Gamma, Upsilon, grad)
    return 0, 0, grad


@_jit
def _adjoint(C, Gamma, Upsilon, grad):
    """D J into grad (N, m) by the adjoint sweep: lambda_N = C_N, lambda_k = C_k +
    lambda_(k+1) Gamma_(k+1); D_xi_k J = lambda_k Upsilon_k."""
    N = C.shape[0]
    lam = C[N - 1].copy()
    for k in range(N - 1, -1, -1):
        if k < N - 1:
            nxt = C[k].copy()
            for j in range({n + 1}):
                s = 0.0
                for i in range({n + 1}):
                    s += lam[i] * Gamma[k + 1, i, j]
                nxt[j] += s
            lam = nxt
        for j in range({m}):
            s = 0.0
            for i in range({n + 1}):
                s += lam[i] * Upsilon[k, i, j]
            grad[k, j] = s
'''


def compiled_vector_step(n: int, M: int, p: int) -> str:
    """The vector environment's whole step in one compiled pass over the rows (closed-form
    flights): the action to inputs (clipped, mirrored by the side), the impact noise, the
    flight and impact (the scalar kernels the single environment steps), the failure code, the
    stage cost (the task's terms in :meth:`~parkour_gym.tasks.Task.stage_cost`'s order), the
    reward, the autoreset of the rows whose episode ended at the previous step, and the
    observation. ``parkour_gym.envs.impact.ImpactVectorEnv._fused_step`` documents the
    arguments; the noise draws come in (the environment draws them from its streams)."""
    us = ", ".join(f"u[{i}]" for i in range(M))
    ps = ", ".join(f"P[{i}]" for i in range(p))
    xs = ", ".join(f"X[r, {i}]" for i in range(n))
    ms = ", ".join(f"_m[{i}]" for i in range(n))
    return f'''@_jit
def vector_step(X, K, TAU, PREV, A, BASE, LIN, LO, HI, MIRROR, MSIDE, NOISY, DU, NOISE_INDEX,
                X0, DX0, TAU0, N, PENALTY, TI, TJ, TQ, TARGETS, TW, TT, OBS_ROWS, SIDE, P,
                X_OUT, X_MINUS, U_OUT, K_OUT, TAU_OUT, DURATION, STAGE, REWARD, TERMINATED,
                SIDES, FAILURE, OBS):
    B = X.shape[0]
    u = numpy.empty({M})
    for r in range(B):
        if PREV[r]:  # the autoreset: the start, reward 0, the action ignored
            for i in range({n}):
                X_OUT[r, i] = X0[i] + DX0[r, i]
                X_MINUS[r, i] = X_OUT[r, i]
            for i in range({M}):
                U_OUT[r, i] = numpy.nan
            K_OUT[r] = 0
            TAU_OUT[r] = TAU0
            DURATION[r] = 0.0
            STAGE[r] = 0.0
            REWARD[r] = 0.0
            TERMINATED[r] = False
            SIDES[r] = 0
            FAILURE[r] = 0
        else:
            k = K[r] + 1
            for i in range({M}):
                u[i] = BASE[K[r], i]
            for j in range(LIN.shape[0]):
                a = A[r, j]
                a = LO[j] if a < LO[j] else HI[j] if a > HI[j] else a
                if not numpy.isnan(MIRROR[j]) and not X[r, MSIDE[j]] > 0:
                    a = MIRROR[j] - a
                u[LIN[j]] = a
            if NOISY[r]:
                u[NOISE_INDEX] += DU[r]
            for i in range({M}):
                U_OUT[r, i] = u[i]
            SIDES[r] = (1 if X[r, SIDE] > 0 else -1) if SIDE >= 0 else 0
            _c, _t, _m = flight({xs}, {us}, {ps})
            if _c == 0:
                _c, _, _p = impact({ms}, {us}, {ps})
            FAILURE[r] = _c
            TERMINATED[r] = True
            if _c != 0:
                for i in range({n}):
                    X_OUT[r, i] = X[r, i]
                    X_MINUS[r, i] = X[r, i]
                K_OUT[r] = K[r]
                TAU_OUT[r] = TAU[r]
                DURATION[r] = 0.0
                STAGE[r] = 0.0
                REWARD[r] = -(PENALTY * (N - K[r]))
            else:
                for i in range({n}):
                    X_OUT[r, i] = _p[i]
                    X_MINUS[r, i] = _m[i]
                tau = TAU[r] + _t
                K_OUT[r] = k
                TAU_OUT[r] = tau
                DURATION[r] = _t
                quad = 0.0
                for t in range(TI.shape[0]):
                    i, j = TI[t], TJ[t]
                    quad += TQ[k - 1, t] * (_p[i] - TARGETS[k - 1, i]) * (_p[j] - TARGETS[k - 1, j])
                dt = tau - TT[k - 1]
                stage = 0.5 * quad + 0.5 * TW[k - 1] * dt * dt
                STAGE[r] = stage
                REWARD[r] = -stage
                TERMINATED[r] = k == N
        for i in range(OBS.shape[1]):
            OBS[r, i] = OBS_ROWS[K_OUT[r], i]
        for i in range({n}):
            OBS[r, i] = X_OUT[r, i]
'''



def numba_source(d, gen) -> str:
    """The compiled (numba) kernel module of the :class:`Derivation` ``d``."""
    x, u, params, n, m = d.x, d.u, d.params, d.n, d.m
    nf = d.code_of["non_finite_input"]
    out = [PREAMBLE + f"\nN_STATE, N_INPUT, N_PARAM = {n}, {len(u)}, {len(params)}\n"
           f"GUARD_ONLY = {d.guard_only!r}\n"]
    if d.guard_only:
        out.append(guard_search_source(d, gen, "@_jit"))
    fail = "0.0, (" + "0.0, " * n + ")"
    args = [str(v) for v in x + u + params]
    lines = gen.flight_head("flight", args, [str(v) for v in x + u], nf, fail, compiled=True)
    gen.scalar_stage(d.flight_items(), "_f", lines, fail, as_float=True)
    lines.append("    return 0, T, _out")
    out.append("\n".join(lines))
    lines = [f"@_scalar({len(args)})", f"def impact({', '.join(args)}):"]
    gen.scalar_stage(d.impact_items(), "_i", lines, fail, as_float=True)
    lines.append("    return 0, 0.0, _out")
    out.append("\n".join(lines))
    out.append(gen.start_state(d.eqs, x, params, d.code_of, compiled=True))
    for name, (xs, us, ps), kwargs in d.derivative_functions():
        out.append(gen.loop_function(name, xs, us, ps, **kwargs))
    out.append(compiled_step_batch(x, u, params))
    out.append(compiled_planner(n, m, len(u), len(params)))
    out.append(compiled_vector_step(n, len(u), len(params)))
    out.append(compiled_step_row(x, u, params, inline_stages=True))
    out.append(feasible_source.compiled_source())
    return "\n\n\n".join(out) + "\n"
