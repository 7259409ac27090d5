"""The second slot derivatives of an integrated flight (``Equations.flow``), made on demand.

The flight is ``x(T) = phi_T(x0)`` from the take-off state ``x0`` to the guard's first crossing
``g(x(T), xi) = 0`` (negative in flight), ``tau = tau_prev + T``. Its second derivatives come
from two pieces, both exact up to the integrator's tolerance:

* the second-order variational equation along the flight: with ``Phi = d x / d x0`` and
  ``Psi = d^2 x / d x0^2`` (shape ``(n, n, n)``, ``Psi[i, a, b]``)::

      Phi' = Df Phi,                        Phi(0) = I,
      Psi' = Df Psi + D^2 f (Phi, Phi),     Psi(0) = 0,

  integrated with the state by the compiled DOP853 (:mod:`parkour_gym.codegen.integrator`, the
  step control over every component) to the flight's duration ``T``;
* the implicit function theorem on the guard, twice: over ``s = (x0, xi)`` and with ``G(s, T)
  = g(x(x0, T), xi)``, ``G_T = g_x f`` (the guard's rate at the impact, nonzero at a
  crossing), ``T_s = -G_s / G_T`` and::

      T_ss = -(G_ss + G_sT T_s^T + T_s G_sT^T + G_TT T_s T_s^T) / G_T,

  with ``G_ss = [[Phi^T g_xx Phi + g_x . Psi, Phi^T g_x,xi], [., g_xi,xi]]``, ``G_sT = [Phi^T
  g_xx f + (g_x Df Phi)^T; g_xi,x f]``, ``G_TT = f^T g_xx f + g_x Df f``, everything at the
  impact ``x^- = x(T)``. Then ``x^-(s) = x(x0, T(s))`` has::

      x^-_ss = [[Psi, 0], [0, 0]] + X_s T_s^T + T_s X_s^T + (Df f) T_s T_s^T + f T_ss,

  ``X_s = Df [Phi, 0]`` (the rate of ``d x / d s`` along the flight).

The vector field's Hessian ``D^2 f`` and the guard's ``D^2 g`` over ``(x, xi)`` are derived by
sympy from the same definition as the first-order kernels (:mod:`~parkour_gym.codegen.
integrated`). :func:`flow_hessian_source` prints them, the right-hand side over ``y = [x, Phi,
Psi]`` (only the nonzero entries of ``Df`` and ``D^2 f``), a copy of the integrator and the
batched ``flight_hessian(X, U, T, P) -> (B, n+1, n+1+m, n+1+m)`` over ``(x0, tau_prev, xi)``
(:meth:`~parkour_gym.system.HybridImpactSystem.flight_second_derivatives`'s layout). The module
is its own (:func:`parkour_gym.codegen.load_flow_hessian`), generated and compiled only when a
second-order method first asks for it, so the environments and the first-order planners
neither derive nor compile it.
"""

from __future__ import annotations

import sys
import types

#: The module's head: ``_jit`` is numba's (``compiled``) or the identity (the same source run
#: by Python, where the numpy kernels are used).
_HEAD = {True: '''import math

import numpy
from numba import njit

_jit = njit(cache=True, error_model="numpy")
''', False: '''import math

import numpy


def _jit(function):
    return function
'''}


def flow_hessian_source(spec, controls: tuple[str, ...], compiled: bool = True) -> str:
    """The source of the second-order module of an integrated ``spec`` with ``controls``.

    Its functions (``n`` states, ``M`` inputs of which ``m`` are the controls, ``p``
    parameters in the specification's order): the scalar ``flow``, ``flow_jacobian`` (row-major
    ``n * n``), ``flow_hessian`` (``n^3``, ``[i, j, k] = d^2 f_i / d x_j d x_k``),
    ``guard_gradient`` (``n + m``) and ``guard_hessian`` (``(n + m)^2``, over ``(x, xi)``);
    ``_rhs``/``_event`` and the integrator; and ``flight_hessian`` (see the module's docstring).
    ``compiled``: under numba's ``@njit`` (else plain Python, the same operations).
    """
    import sympy as sp

    from parkour_gym.codegen.derivation import built_equations
    from parkour_gym.codegen.integrator import integrator_source
    from parkour_gym.codegen.printers import Writer

    symbols, eqs = built_equations(spec)
    x, u, params = list(symbols.state), list(symbols.inputs), list(symbols.params)
    xi = [u[spec.input_names.index(c)] for c in controls]
    n, m, M, p = len(x), len(xi), len(u), len(params)
    flow = sp.Matrix(eqs.flow)
    guard = sp.sympify(eqs.guard)
    jacobian = flow.jacobian(x)
    hessian = [[[sp.diff(flow[i], x[j], x[k]) for k in range(n)] for j in range(n)]
               for i in range(n)]
    v = x + xi
    gen = Writer(sp, list(eqs.constants.items()))
    xs, us, ps = ([str(s) for s in group] for group in (x, u, params))
    out = [_HEAD[compiled]]

    def scalar(name, args, exprs, tail="return _out"):
        lines = ["@_jit", f"def {name}({', '.join(args)}):"]
        gen.scalar_stage([("output", None, exprs)], "_s", lines, "0.0", as_float=True)
        lines.append(f"    {tail}")
        out.append("\n".join(lines))

    scalar("flow", xs + ps, list(flow))
    scalar("flow_jacobian", xs + ps, list(jacobian))
    scalar("flow_hessian", xs + ps, [hessian[i][j][k] for i in range(n) for j in range(n)
                                     for k in range(n)])
    scalar("guard", xs + us + ps, [guard], "return _out[0]")
    scalar("guard_gradient", xs + us + ps, [sp.diff(guard, a) for a in v])
    scalar("guard_hessian", xs + us + ps, [sp.diff(guard, a, b) for a in v for b in v])
    jac_nonzero = [[not jacobian[i, k].is_zero for k in range(n)] for i in range(n)]
    hess_nonzero = [(i, j, k) for i in range(n) for j in range(n) for k in range(n)
                    if not hessian[i][j][k].is_zero]
    out += [_rhs_source(n, M, p, jac_nonzero, hess_nonzero), integrator_source("@_jit")]
    out.append(_flight_hessian_source(n, m, M, p))
    return "\n\n\n".join(out) + "\n"


def _rhs_source(n: int, M: int, p: int, jac_nonzero, hess_nonzero) -> str:
    """``_rhs(y, P, out)`` over ``y = [x, Phi, Psi]`` (row-major; ``Df`` and ``D^2 f`` only
    where not identically zero) and ``_event`` (the guard; the integrator's, not called by a
    fixed-time integration)."""
    nn = n * n
    ys = ", ".join(f"y[{i}]" for i in range(n))
    Us = ", ".join(f"U[{i}]" for i in range(M))
    Ps = ", ".join(f"P[{i}]" for i in range(p))
    first, second = [], []
    for i in range(n):
        terms = [f"_J[{n * i + k}] * y[{n + n * k} + a]" for k in range(n) if jac_nonzero[i][k]]
        first.append(f"            out[{n + n * i} + a] = {' + '.join(terms) or '0.0'}")
        terms = [f"_J[{n * i + k}] * y[{n + nn + nn * k} + {n} * a + b]" for k in range(n)
                 if jac_nonzero[i][k]]
        terms += [f"_H[{nn * i + n * j + k}] * y[{n + n * j} + a] * y[{n + n * k} + b]"
                  for (row, j, k) in hess_nonzero if row == i]
        second.append(f"                out[{n + nn + nn * i} + {n} * a + b] = "
                      f"{' + '.join(terms) or '0.0'}")
    return f'''@_jit
def _rhs(y, P, out):
    """The flow ``f(x)`` at ``x = y[:{n}]`` into ``out[:{n}]``; with ``Phi = y[{n}:{n + nn}]``
    also ``Df Phi``, and with ``Psi = y[{n + nn}:]`` also ``Df Psi + D^2 f (Phi, Phi)``."""
    _f = flow({ys}, {Ps})
    for i in range({n}):
        out[i] = _f[i]
    if y.shape[0] > {n}:
        _J = flow_jacobian({ys}, {Ps})
        for a in range({n}):
{chr(10).join(first)}
    if y.shape[0] > {n + nn}:
        _H = flow_hessian({ys}, {Ps})
        for a in range({n}):
            for b in range({n}):
{chr(10).join(second)}


@_jit
def _event(y, U, P):
    """The guard at the state ``y[:{n}]`` and the inputs ``U``."""
    return guard({ys}, {Us}, {Ps})'''


def _flight_hessian_source(n: int, m: int, M: int, p: int) -> str:
    """The batched ``flight_hessian`` (the module's docstring's formulas)."""
    nn, q, s = n * n, n + m, n + m
    ends = ", ".join(f"y[{i}]" for i in range(n))
    Ur = ", ".join(f"U[_r, {i}]" for i in range(M))
    Ps = ", ".join(f"P[{i}]" for i in range(p))
    return f'''@_jit
def flight_hessian(X, U, T_, P):
    """The flight's second slot derivatives of each row, shape ``(B, {n + 1}, {n + 1 + m}, {n + 1 + m})``
    over the outputs ``(x^-, tau)`` and the inputs ``(x0, tau_prev, xi)``, for take-off states
    ``X`` (B, {n}), inputs ``U`` (B, {M}) and durations ``T_`` (B,); symmetric in the last two axes.
    A row whose integration fails holds NaN."""
    B = X.shape[0]
    H = numpy.zeros((B, {n + 1}, {n + 1 + m}, {n + 1 + m}))
    y0 = numpy.zeros({n + nn + nn * n})
    f = numpy.empty({s})  # (f(x^-), 0): the rate of (x, xi) along the flight
    J = numpy.empty(({n}, {n}))
    g = numpy.empty({s})
    gh = numpy.empty(({s}, {s}))
    E = numpy.zeros(({s}, {q}))  # d (x^-, xi) / d s at a fixed duration: [[Phi, 0], [0, I]]
    Xs = numpy.zeros(({n}, {q}))  # Df [Phi, 0]
    Jf = numpy.empty({n})
    Gs = numpy.empty({q})
    GsT = numpy.empty({q})
    Gss = numpy.empty(({q}, {q}))
    Ts = numpy.empty({q})
    Tss = numpy.empty(({q}, {q}))
    out = numpy.empty(({n + 1}, {q}, {q}))
    w = numpy.empty({q}, dtype=numpy.int64)  # s's index in (x0, tau_prev, xi)
    for a in range({q}):
        w[a] = a if a < {n} else a + 1
    for i in range({m}):
        E[{n} + i, {n} + i] = 1.0
    for _r in range(B):
        for i in range(y0.shape[0]):
            y0[i] = 0.0
        for i in range({n}):
            y0[i] = X[_r, i]
            y0[{n} + {n + 1} * i] = 1.0
        _status, _t, y = integrate(y0, T_[_r], {n}, U[_r], P, False)
        if _status != 0:
            H[_r] = numpy.nan
            continue
        _f = flow({ends}, {Ps})
        _J = flow_jacobian({ends}, {Ps})
        _g = guard_gradient({ends}, {Ur}, {Ps})
        _gh = guard_hessian({ends}, {Ur}, {Ps})
        for a in range({s}):
            f[a] = _f[a] if a < {n} else 0.0
            g[a] = _g[a]
            for b in range({s}):
                gh[a, b] = _gh[{s} * a + b]
        for i in range({n}):
            for j in range({n}):
                J[i, j] = _J[{n} * i + j]
                E[i, j] = y[{n} + {n} * i + j]
        rate = 0.0
        for i in range({n}):
            rate += g[i] * f[i]
            acc = 0.0
            for j in range({n}):
                acc += J[i, j] * f[j]
            Jf[i] = acc
            for a in range({n}):
                acc = 0.0
                for j in range({n}):
                    acc += J[i, j] * E[j, a]
                Xs[i, a] = acc
        # G(s, T) = g(x(x0, T), xi): its first and second derivatives.
        GTT = 0.0
        for c in range({s}):
            for d in range({s}):
                GTT += f[c] * gh[c, d] * f[d]
        for i in range({n}):
            GTT += g[i] * Jf[i]
        for a in range({q}):
            acc = 0.0
            for c in range({s}):
                acc += g[c] * E[c, a]
            Gs[a] = acc
            acc = 0.0
            for c in range({s}):
                for d in range({s}):
                    acc += E[c, a] * gh[c, d] * f[d]
            for i in range({n}):
                acc += g[i] * Xs[i, a]
            GsT[a] = acc
            for b in range({q}):
                acc = 0.0
                for c in range({s}):
                    for d in range({s}):
                        acc += E[c, a] * gh[c, d] * E[d, b]
                if a < {n} and b < {n}:
                    for i in range({n}):
                        acc += g[i] * y[{n + nn} + {nn} * i + {n} * a + b]
                Gss[a, b] = acc
        for a in range({q}):
            Ts[a] = -Gs[a] / rate
        for a in range({q}):
            for b in range({q}):
                Tss[a, b] = -(Gss[a, b] + GsT[a] * Ts[b] + Ts[a] * GsT[b]
                              + GTT * Ts[a] * Ts[b]) / rate
        for a in range({q}):
            for b in range({q}):
                out[{n}, a, b] = Tss[a, b]
                for i in range({n}):
                    psi = y[{n + nn} + {nn} * i + {n} * a + b] if a < {n} and b < {n} else 0.0
                    out[i, a, b] = (psi + Xs[i, a] * Ts[b] + Ts[a] * Xs[i, b]
                                    + Jf[i] * Ts[a] * Ts[b] + f[i] * Tss[a, b])
        for i in range({n + 1}):
            for a in range({q}):
                for b in range({q}):
                    H[_r, i, w[a], w[b]] = 0.5 * (out[i, a, b] + out[i, b, a])
    return H'''


def load_flow_hessian(spec, controls: tuple[str, ...], kernel_module: str, compiled: bool):
    """The second-order module of an integrated ``spec`` (:func:`flow_hessian_source`): with
    ``compiled``, numba's, under the name ``<kernel_module>_hessian`` in the kernel cache
    (:func:`~parkour_gym.codegen.cache.load_generated`; ``kernel_module``, the first-order
    module's name, keys the definition, the controls and this generator's source); else the
    plain Python source run from memory, once a process."""
    name = f"{kernel_module}_hessian" + ("" if compiled else "_python")
    if name in sys.modules:
        return sys.modules[name]
    if compiled:
        from parkour_gym.codegen.cache import load_generated

        return load_generated(name, lambda: flow_hessian_source(spec, controls, compiled=True))
    module = types.ModuleType(name)
    filename = f"<parkour-gym kernels {name}>"
    exec(compile(flow_hessian_source(spec, controls, compiled=False), filename, "exec",
                 dont_inherit=True), module.__dict__)
    sys.modules[name] = module
    return module
