"""From a system's equations (sympy) to plain Python kernels, generated once and cached.

:mod:`parkour_gym.symbolic` states a system as expressions; this module derives every slot
derivative the planners use from them (sympy differentiation, the implicit function theorem for
an impact time given only by its guard) and prints each kernel as Python source with common
subexpressions eliminated (``sympy.cse``):

* scalar kernels on Python floats with :mod:`math` (one environment step, one rollout), which
  check the feasibility conditions in order and compute each quantity only once the conditions
  before it hold;
* batched kernels on numpy columns (the vector environment, the linearization of a whole
  trajectory), which compute every row and then take the first failing condition per row.

The source is written to a cache folder (``$PARKOUR_GYM_CACHE``, else
``$XDG_CACHE_HOME/parkour-gym`` or ``~/.cache/parkour-gym``; a temporary folder if that is not
writable) under a name keyed by the source of the module that defines the system, this module's
own source and the choice of controls, so a changed definition regenerates and an unchanged one
is imported without sympy. The files are ordinary, readable Python
(:attr:`parkour_gym.symbolic.SymbolicSystem.kernel_path` names the file).

Kernel signatures (``n`` states, ``M`` impact inputs of which ``m`` are controls, ``p`` the
parameters in the order of the specification; batched arguments are ``(B, n)`` / ``(B, M)``
arrays, scalars are Python floats):

* ``flight(x_1..x_n, u_1..u_M, p_1..) -> (code, T, (x_minus...))``; ``code`` 0 or the 1-based
  index of the first failed condition in ``FAILURE_REASONS``;
* ``impact(x_1..x_n, u_1..u_M, p_1..) -> (code, (x_plus...))``;
* ``start_state(x_1..x_n, p_1..) -> (code, 0.0, None)``: the flight conditions in the state
  and the parameters alone (a start that fails one fails whatever the inputs);
* ``step_batch(X, U, P) -> (T, X_minus, X_plus, code)``;
* ``flight_jacobian(X, U, T, P) -> (dT/dx (B, n), dT/dxi (B, m), Phi (B, n, n), f(x) (B, n),
  f(x_minus) (B, n))``;
* ``impact_jacobian(X_minus, U, P) -> (D1 Delta (B, n, n), D2 Delta (B, n, m))``;
* ``flight_hessian(X, U, T, P) -> (B, n+1, n+1+m, n+1+m)`` over ``(x, tau, xi)``;
* ``impact_hessian(X_minus, U, P) -> (B, n, n+m, n+m)`` over ``(x_minus, xi)``;
* ``flight_at(X, t, P) -> (B, n)``: the state ``t`` after take-off (plots);
* guard-only systems also ``guard(X, U, t, P)`` and ``guard_rate(X, U, t, P)`` along the flight;
* closed-form systems also ``step_torch(x..., u..., p...) -> (T, [x_plus...])`` on torch
  tensors and ``step_jax`` on JAX arrays, without the checks (the autograd peers of
  ``parkour-bench-plan``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
from pathlib import Path

#: Bump when the generated code's conventions change (it is part of the cache key too).
FORMAT_VERSION = 2

_NUMPY_PREAMBLE = '''import math

import numpy

_TEMPLATES = {}


_LAYOUTS = []


def _filled(B, layout):
    """A fresh ``(B, *shape)`` array of zeros with the constant entries of ``_LAYOUTS[layout]``
    set (templates cached per ``B``)."""
    key = (B, layout)
    template = _TEMPLATES.get(key)
    if template is None:
        shape, constants = _LAYOUTS[layout]
        template = numpy.zeros((B, *shape))
        for *index, value in constants:
            template[(slice(None), *index)] = value
        if len(_TEMPLATES) > 512:
            _TEMPLATES.clear()
        _TEMPLATES[key] = template
    return template.copy()
'''


_COMPILED_PREAMBLE = '''import math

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


#: This module's source as imported (read once: a process keeps the key of the code it runs
#: even if the file changes on disk meanwhile).
_OWN_SOURCE = Path(__file__).read_bytes()


def cache_folder() -> Path:
    """Where generated kernels are kept (created if needed)."""
    root = os.environ.get("PARKOUR_GYM_CACHE")
    if root:
        folder = Path(root)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        folder = Path(base) / "parkour-gym"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError:
        folder = Path(tempfile.gettempdir()) / f"parkour-gym-{os.getuid()}"
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def cache_key(spec, controls: tuple[str, ...]) -> str:
    """A digest of everything the generated kernels depend on."""
    digest = hashlib.sha256()
    digest.update(inspect.getsource(sys.modules[spec.equations.__module__]).encode())
    digest.update(_OWN_SOURCE)
    digest.update(repr((FORMAT_VERSION, spec.name, controls)).encode())
    return digest.hexdigest()[:16]


def _module_name(spec, controls: tuple[str, ...]) -> str:
    return f"parkour_gym_kernels_{spec.name.replace('-', '_')}_{cache_key(spec, controls)}"


def _import(name: str, path: Path):
    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # before running it: numba's cache finds the module by name
    try:
        module_spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _generated(spec, controls: tuple[str, ...]) -> Path:
    """The numpy kernels' file, with the compiled kernels' file beside it, generated on a miss."""
    name = _module_name(spec, controls)
    path = cache_folder() / f"{name}.py"
    compiled = path.with_name(f"{name}_compiled.py")
    if not path.exists() or not compiled.exists():
        sources = generate_sources(spec, controls)
        for target, source in ((compiled, sources[1]), (path, sources[0])):
            tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
            tmp.write_text(source)
            os.replace(tmp, target)  # atomic: concurrent generators write the same text
    return path


def load_kernels(spec, controls: tuple[str, ...]):
    """The generated numpy kernel module of ``spec`` with ``controls``, generating it on a miss."""
    name = _module_name(spec, controls)
    if name in sys.modules:
        return sys.modules[name]
    return _import(name, _generated(spec, controls))


#: Set to a non-empty value to use the numpy kernels even where numba is installed.
NO_NUMBA_VARIABLE = "PARKOUR_GYM_NO_NUMBA"

#: Why the compiled kernels of a module name are not used (``load_compiled`` returned None).
COMPILE_FAILURES: dict[str, str] = {}


def load_compiled(spec, controls: tuple[str, ...]):
    """The numba-compiled kernels of ``spec`` with ``controls`` (``@njit(cache=True)``), or
    ``None`` where they cannot be used: numba missing, ``$PARKOUR_GYM_NO_NUMBA`` set, a flight
    integrated at run time (its flight is scipy's), or a kernel that does not compile (the
    reason is kept in :data:`COMPILE_FAILURES` and warned about once). The callers then use
    :func:`load_kernels`' numpy kernels, generated from the same expressions.

    The step's kernels (``flight``, ``impact``, ``start_state``, ``step_batch``) are compiled,
    or loaded from numba's cache beside the source, here; the derivatives on first use.
    """
    name = _module_name(spec, controls) + "_compiled"
    if name in sys.modules or name in COMPILE_FAILURES:
        return sys.modules.get(name)
    if os.environ.get(NO_NUMBA_VARIABLE):
        return None
    kernels = load_kernels(spec, controls)
    if kernels.INTEGRATED or importlib.util.find_spec("numba") is None:
        return None
    path = _generated(spec, controls).with_name(f"{name}.py")
    try:
        module = _import(name, path)
        module.warm_up()
    except Exception as err:  # numba's typing and lowering errors have no common base
        sys.modules.pop(name, None)
        COMPILE_FAILURES[name] = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        import warnings

        warnings.warn(f"{spec.name}: the compiled kernels failed ({COMPILE_FAILURES[name]}); "
                      "using the numpy kernels", RuntimeWarning, stacklevel=2)
        return None
    return module


# -- generation (imports sympy) -----------------------------------------------------------------


def generate_source(spec, controls: tuple[str, ...]) -> str:
    """The Python source of the numpy kernel module of ``spec`` with ``controls`` (sympy needed)."""
    return generate_sources(spec, controls)[0]


def generate_sources(spec, controls: tuple[str, ...]) -> tuple[str, str]:
    """The sources of the numpy kernel module and of the compiled (numba) one, from one
    derivation: the same common subexpressions, printed as numpy columns and as scalar
    :mod:`math` code in loops over the rows (sympy needed)."""
    import sympy as sp

    from parkour_gym.symbolic import Symbols

    symbols = Symbols(spec)
    eqs = spec.equations(symbols)
    x, u, t, T = list(symbols.state), list(symbols.inputs), symbols.t, symbols.T
    n = len(x)
    control_index = [spec.input_names.index(c) for c in controls]
    xi = [u[i] for i in control_index]
    m = len(xi)
    params = list(symbols.params)
    constants = list(eqs.constants.items())
    if eqs.flow is not None:
        return (_integrated_source(sp, eqs, symbols, controls, xi),
                "# An integrated flight (scipy's solve_ivp): no compiled kernels.\n")
    flight_conditions = list(eqs.flight_conditions) + [
        (r, sp.sympify(c).subs(dict(zip(x, sp.Matrix(eqs.flight).subs(t, T), strict=True)),
                               simultaneous=True), msg) for r, c, msg in eqs.landing_conditions]
    eqs = dataclasses.replace(eqs, flight_conditions=flight_conditions, landing_conditions=())

    flight = sp.Matrix(eqs.flight)
    x_minus = flight.subs(t, T)
    flow_end = flight.diff(t).subs(t, T)
    flow_start = flight.diff(t).subs(t, 0)
    delta = sp.Matrix(eqs.impact_map)

    # The impact time T(w) of w = (x, xi): closed form, or the implicit function theorem on the
    # guard G(w, T) = guard(flight(x, T), u) = 0. D(e)_i = d e/d w_i + d e/d T dT_i is the total
    # derivative along T(w).
    w = x + xi
    if eqs.duration is not None:
        duration = sp.sympify(eqs.duration)
        d_T = [sp.diff(duration, v) for v in w]
    else:
        G = sp.sympify(eqs.guard).subs(dict(zip(x, flight.subs(t, T), strict=True)),
                                       simultaneous=True)
        G_T = sp.diff(G, T)
        d_T = [-sp.diff(G, v) / G_T for v in w]

    def total(e):
        return [sp.diff(e, v) + sp.diff(e, T) * d_T[i] for i, v in enumerate(w)]

    d2_T = [total(d) for d in d_T]
    d_xm = [total(e) for e in x_minus]  # [out][w]
    d2_xm = [[total(d) for d in row] for row in d_xm]  # [out][w][w]

    guard_only = eqs.duration is None
    reasons = ["non_finite_input", *([eqs.no_impact_reason] if guard_only else []),
               *(c[0] for c in eqs.flight_conditions),
               *(c[0] for c in eqs.impact_conditions)]
    seen = []
    for r in reasons:
        if r not in seen:
            seen.append(r)
    reasons = seen
    code_of = {r: i + 1 for i, r in enumerate(reasons)}

    gen = _Writer(sp, constants)
    out = [_NUMPY_PREAMBLE]
    out.append(f"FAILURE_REASONS = {tuple(reasons)!r}\n")
    out.append(f"FLIGHT_MESSAGES = {tuple((r, msg) for r, _, msg in eqs.flight_conditions)!r}\n")
    out.append(f"IMPACT_MESSAGES = {tuple((r, msg) for r, _, msg in eqs.impact_conditions)!r}\n")
    out.append(f"CONTROLS = {tuple(controls)!r}\nHAS_DURATION = {eqs.duration is not None!r}\n"
               f"INTEGRATED = False\nNO_IMPACT = {code_of.get(eqs.no_impact_reason, 0)}\n")
    if guard_only:
        out.append(f"MISS_MESSAGE = ({eqs.no_impact_reason!r}, "
                   "'the guard is not crossed within max_flight_time')\n")

    nf = code_of["non_finite_input"]
    flight_items = ([("define", T, duration)] if not guard_only else [])
    flight_items += [("check", code_of[r], c) for r, c, _ in eqs.flight_conditions]
    flight_items.append(("finite", nf, list(x_minus)))
    impact_items = [("check", code_of[r], c) for r, c, _ in eqs.impact_conditions]
    impact_items.append(("finite", nf, list(delta)))

    # Scalar kernels: the stages with early returns.
    scalar_args = [str(v) for v in x + u + params] + (["T"] if guard_only else [])
    # A sum is finite only if every term is; only then can it overflow with finite terms, so
    # the terms are checked one by one where it is not (as the batched kernel checks them).
    lines = [f"def flight({', '.join(scalar_args)}):",
             f"    if not math.isfinite({' + '.join(str(v) for v in x + u)}):",
             f"        if not ({' and '.join(f'math.isfinite({v})' for v in x + u)}):",
             f"            return {nf}, 0.0, None"]
    gen.scalar_stage(flight_items, "_f", lines, "0.0, None")
    lines.append("    return 0, T, _out")
    out.append("\n".join(lines))
    lines = [f"def impact({', '.join(str(v) for v in x + u + params)}):"]
    gen.scalar_stage(impact_items, "_i", lines, "0.0, None")
    lines.append("    return 0, 0.0, _out")
    out.append("\n".join(lines))
    out.append(_start_state_source(sp, gen, eqs, x, params, code_of))

    # The compiled kernels: the same scalar stages (a failure returns zeros, not None, so the
    # tuple types unify), and the batched functions as loops over the rows.
    cout = [_COMPILED_PREAMBLE + f"\nN_STATE, N_INPUT, N_PARAM = {n}, {len(u)}, {len(params)}\n"
            f"GUARD_ONLY = {guard_only!r}\n"]
    fail = "0.0, (" + "0.0, " * n + ")"
    lines = [f"@_scalar({len(scalar_args)})", f"def flight({', '.join(scalar_args)}):",
             f"    if not math.isfinite({' + '.join(str(v) for v in x + u)}):",
             f"        if not ({' and '.join(f'math.isfinite({v})' for v in x + u)}):",
             f"            return {nf}, {fail}"]
    gen.scalar_stage(flight_items, "_f", lines, fail, as_float=True)
    lines.append("    return 0, T, _out")
    cout.append("\n".join(lines))
    lines = [f"@_scalar({n + len(u) + len(params)})",
             f"def impact({', '.join(str(v) for v in x + u + params)}):"]
    gen.scalar_stage(impact_items, "_i", lines, fail, as_float=True)
    lines.append("    return 0, 0.0, _out")
    cout.append("\n".join(lines))
    cout.append(_start_state_source(sp, gen, eqs, x, params, code_of, compiled=True))

    def both(name, *args, **kwargs):
        out.append(gen.batch_function(name, *args, **kwargs))
        cout.append(gen.loop_function(name, *args, **kwargs))


    # Batched step: the same stages on columns; the impact stage rebinds the state's names to
    # the pre-impact columns.
    lines = [f"def step_batch(X, U, {'T_, ' if guard_only else ''}P):", "    B = len(X)",
             "    _zero = numpy.zeros(B)"]
    lines += gen._columns(x, u, params, with_T=guard_only, time_arg=False)
    lines.append("    _in = numpy.isfinite(X).all(axis=1) & numpy.isfinite(U).all(axis=1)")
    checks = [(nf, "_in")]
    xm = gen.batch_stage(flight_items, "_f", lines, checks)
    lines += [f"    _m{i} = {e}" for i, e in enumerate(xm)]
    lines += [f"    {v} = _m{i}" for i, v in enumerate(x)]
    xp = gen.batch_stage(impact_items, "_i", lines, checks)
    lines += [f"    _p{i} = {e}" for i, e in enumerate(xp)]
    lines.append("    X_minus = numpy.array((" + ", ".join(f"_m{i}" for i in range(n)) + ",)).T")
    lines.append("    X_plus = numpy.array((" + ", ".join(f"_p{i}" for i in range(n)) + ",)).T")
    lines.append("    _ok = " + " & ".join(name for _, name in checks))
    lines.append("    code = numpy.zeros(B, dtype=numpy.int64)")
    lines.append("    if not _ok.all():")
    for c, name in reversed(checks):
        lines.append(f"        code[~{name}] = {c}")
    lines.append("    return T + _zero, X_minus, X_plus, code")
    out.append("\n".join(lines))

    # The same step in torch and in JAX, without the checks (the autograd peers of
    # parkour-bench-plan).
    if not guard_only:
        args = [str(v) for v in x + u + params]
        items = [("define", T, duration), ("output", None, list(delta.subs(
            dict(zip(x, x_minus, strict=True)), simultaneous=True)))]
        pending, reduced = gen._stage(items, "_t")
        for library, pr in (("torch", gen.torch_printer), ("jax", gen.jax_printer)):
            lines = [f"def step_{library}({', '.join(args)}):",
                     f"    import {'jax.numpy' if library == 'jax' else library}", ""]
            lines += [f"    {sym} = {pr.doprint(value)}" for sym, value in pending]
            lines.append(f"    return T, [{', '.join(pr.doprint(e) for e in reduced[0][2])}]")
            out.append("\n".join(lines))

    # Derivatives.
    phi = flight.jacobian(x).subs(t, T)
    both("flight_jacobian", x, u, params, with_T=True,
        outputs=[("d_tau_d_state", (n,), {(i,): d_T[i] for i in range(n)}),
                 ("d_tau_d_control", (m,), {(j,): d_T[n + j] for j in range(m)}),
                 ("phi", (n, n), {(i, j): phi[i, j] for i in range(n) for j in range(n)}),
                 ("f_start", (n,), {(i,): flow_start[i] for i in range(n)}),
                 ("f_end", (n,), {(i,): flow_end[i] for i in range(n)})])
    d_delta_x = delta.jacobian(x)
    d_delta_c = delta.jacobian(xi)
    both("impact_jacobian", x, u, params, with_T=False,
        outputs=[("d_state", (n, n), {(i, j): d_delta_x[i, j] for i in range(n) for j in range(n)}),
                 ("d_control", (n, m), {(i, j): d_delta_c[i, j] for i in range(n) for j in range(m)})])
    # Flight Hessian over (x, tau, xi): tau enters linearly, so its rows and columns are zero.
    P = n + 1 + m
    pos = list(range(n)) + list(range(n + 1, P))  # index of w_a among (x, tau, xi)
    entries = {}
    for i in range(n):
        for a in range(n + m):
            for b in range(n + m):
                entries[(i, pos[a], pos[b])] = d2_xm[i][a][b]
    for a in range(n + m):
        for b in range(n + m):
            entries[(n, pos[a], pos[b])] = d2_T[a][b]
    both("flight_hessian", x, u, params, with_T=True,
         outputs=[("H", (n + 1, P, P), entries)], symmetric=True)
    v = x + xi
    entries = {(i, a, b): sp.diff(delta[i], v[a], v[b])
               for i in range(n) for a in range(n + m) for b in range(n + m)}
    both("impact_hessian", x, u, params, with_T=False,
         outputs=[("H", (n, n + m, n + m), entries)], symmetric=True)
    both("flight_at", x, [], params, with_T=False, time_arg=True,
         outputs=[("X", (n,), {(i,): flight[i] for i in range(n)})])
    if eqs.duration is None:
        G_t = sp.sympify(eqs.guard).subs(dict(zip(x, flight, strict=True)), simultaneous=True)
        both("guard", x, u, params, with_T=False, time_arg=True,
         outputs=[("g", (), {(): G_t})])
        both("guard_rate", x, u, params, with_T=False, time_arg=True,
         outputs=[("g", (), {(): sp.diff(G_t, t)})])
    cout.append(_compiled_step_batch(x, u, params, guard_only))
    if not guard_only:
        cout.append(_compiled_planner(n, m, len(u), len(params)))
        cout.append(_compiled_vector_step(n, len(u), len(params)))
    return "\n\n".join(out) + "\n", "\n\n\n".join(cout) + "\n"


def _compiled_step_batch(x, u, params, guard_only: bool) -> str:
    """The compiled ``step_batch``: the scalar ``flight`` and ``impact`` of each row (failed rows
    hold the row's input state and duration 0; the caller makes them finite)."""
    n = len(x)
    xs = ", ".join(f"X[_r, {i}]" for i in range(n))
    us = ", ".join(f"U[_r, {i}]" for i in range(len(u)))
    ps = ", ".join(f"P[{i}]" for i in range(len(params)))
    signature = (f"(float64[:, ::1], float64[:, ::1], {'float64[::1], ' if guard_only else ''}"
                 f"UniTuple(float64, {len(params)}))")
    lines = [f"@njit({signature}, cache=True, error_model='numpy')",
             f"def step_batch(X, U, {'T_, ' if guard_only else ''}P):",
             "    B = X.shape[0]",
             "    T = numpy.zeros(B)",
             f"    X_minus = numpy.empty((B, {n}))",
             f"    X_plus = numpy.empty((B, {n}))",
             "    code = numpy.zeros(B, dtype=numpy.int64)",
             "    for _r in range(B):",
             f"        _c, _t, _m = flight({xs}, {us}, {ps}{', T_[_r]' if guard_only else ''})",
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
    args = ", ".join(["0.0"] * (n + len(u) + len(params) + (1 if guard_only else 0)))
    warm = ["def warm_up():",
            '    """Compile, or load from the cache, the kernels of a step (raises if one fails)."""',
            f"    flight({args})",
            f"    impact({', '.join(['0.0'] * (n + len(u) + len(params)))})",
            f"    start_state({', '.join(['0.0'] * (n + len(params)))})",
            f"    step_batch(numpy.zeros((1, {n})), numpy.zeros((1, {len(u)})), "
            f"{'numpy.zeros(1), ' if guard_only else ''}({', '.join(['0.0'] * len(params))},))"]
    return "\n".join(lines) + "\n\n\n" + "\n".join(warm)


def _compiled_planner(n: int, m: int, M: int, p: int) -> str:
    """The planner's kernels, compiled (closed-form flights): ``linearize`` and ``gradient``.

    ``linearize(x0 (n,), tau0, U (N, M), W (N, n, n), R (N, n), TW (N,), TT (N,), P) -> (code,
    k, taus, X_minus, X_plus, C, Gamma, Upsilon, d_tau_d_state, d_tau_d_control, phi, f_start,
    f_end, d_state, d_control)``: the rollout (the scalar ``flight`` and
    ``impact``), the slot derivatives of every impact (the batched kernels) and the per-impact
    quantities of :mod:`planners.derivatives` (``C_k``, ``Gamma_k``, ``Upsilon_k^k``) for the
    stage cost ``L_k = 1/2 (x - R_k)^T W_k (x - R_k) + 1/2 TW_k (tau - TT_k)^2``. ``code`` is 0,
    or the failure code of impact ``k`` (the arrays are then empty). ``gradient(...) -> (code,
    k, D J (N, m))`` adds the adjoint sweep and returns only the gradient.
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
    """C, Gamma, Upsilon (planners.derivatives.linearize) from the slot derivatives."""
    N = U.shape[0]
    d_ts, d_tc, phi, f_start, f_end = flight_jacobian(X_prev, U, taus - tau_prev, P)
    d_state, d_control = impact_jacobian(X_minus, U, P)
    C = numpy.zeros((N, {n + 1}))
    Gamma = numpy.zeros((N, {n + 1}, {n + 1}))
    Upsilon = numpy.zeros((N, {n + 1}, {m}))
    G = numpy.empty(({n + 1}, {n + 1 + m}))
    for k in range(N):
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
    return C, Gamma, Upsilon, d_ts, d_tc, phi, f_start, f_end, d_state, d_control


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
        U, W, R, TW, TT, P, X_prev, tau_prev, taus, X_minus, X_plus)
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
    # lambda_N = C_N, lambda_k = C_k + lambda_(k+1) Gamma_(k+1); D_xi_k J = lambda_k Upsilon_k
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
    return 0, 0, grad
'''


def _compiled_vector_step(n: int, M: int, p: int) -> str:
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


def _start_state_source(sp, gen, eqs, x, params, code_of, compiled: bool = False) -> str:
    """``start_state(x_1..x_n, p_1..) -> (code, 0.0, None)``: the flight conditions that depend
    on the state and the parameters alone (no input, no flight time), in check order.

    A state that fails one of them fails the next impact whatever the inputs (the ParkourBot's
    ``q1dot = 0``); the environments refuse it as a start. Constants count as the state's when
    their own expressions are.
    """
    allowed = set(x) | set(params)
    allowed |= {c for c, value in eqs.constants.items() if sp.sympify(value).free_symbols <= allowed}
    items = [("check", code_of[r], c) for r, c, _ in eqs.flight_conditions
             if sp.sympify(c).free_symbols <= allowed]
    lines = [f"@_scalar({len(x) + len(params)})"] if compiled else []
    lines.append(f"def start_state({', '.join(str(v) for v in x + params)}):")
    result = "0.0" if compiled else "0.0, None"
    gen.scalar_stage(items, "_z", lines, result)
    lines.append(f"    return 0, {result}")
    return "\n".join(lines)


def _dedup(names):
    out = []
    for name in names:
        if name not in out:
            out.append(name)
    return out


def _integrated_source(sp, eqs, symbols, controls, xi) -> str:
    """The kernels of a flight given by its vector field ``f(x)`` (integrated at run time).

    Scalar kernels on Python floats: ``takeoff`` (the flight conditions, in the take-off
    state and the inputs), ``landing`` (the landing conditions, in the pre-impact state, the
    inputs and ``T``), ``impact``, the flow ``f`` and its Jacobian for the integrator and its
    variational equation, the guard and its gradient for the event and the implicit function
    theorem; batched ``impact_jacobian`` and ``impact_hessian``.
    """
    x, u = list(symbols.state), list(symbols.inputs)
    n, m = len(x), len(xi)
    params = list(symbols.params)
    flow = sp.Matrix(eqs.flow)
    guard = sp.sympify(eqs.guard)
    delta = sp.Matrix(eqs.impact_map)
    miss = eqs.no_impact_reason
    reasons = _dedup(["non_finite_input", *(c[0] for c in eqs.flight_conditions), miss,
                      *(c[0] for c in eqs.landing_conditions), *(c[0] for c in eqs.impact_conditions)])
    code_of = {r: i + 1 for i, r in enumerate(reasons)}
    nf = code_of["non_finite_input"]
    flight_messages = (*((r, msg) for r, _, msg in eqs.flight_conditions),
                       (miss, "the guard is not crossed within max_flight_time"),
                       *((r, msg) for r, _, msg in eqs.landing_conditions))
    gen = _Writer(sp, list(eqs.constants.items()))
    out = [_NUMPY_PREAMBLE, f"FAILURE_REASONS = {tuple(reasons)!r}\n",
           f"FLIGHT_MESSAGES = {flight_messages!r}\n",
           f"IMPACT_MESSAGES = {tuple((r, msg) for r, _, msg in eqs.impact_conditions)!r}\n",
           f"CONTROLS = {tuple(controls)!r}\nHAS_DURATION = False\nINTEGRATED = True\n"
           f"NO_IMPACT = {code_of[miss]}\n"]
    xs, us, ps = ([str(v) for v in group] for group in (x, u, params))

    def scalar(name, args, items, tail, finite_inputs=()):
        lines = [f"def {name}({', '.join(args)}):"]
        if finite_inputs:
            lines += [f"    if not math.isfinite({' + '.join(finite_inputs)}):",
                      f"        if not ({' and '.join(f'math.isfinite({v})' for v in finite_inputs)}):",
                      f"            return {nf}, 0.0, None"]
        gen.scalar_stage(items, "_s", lines, "0.0, None")
        lines.append(f"    {tail}")
        out.append("\n".join(lines))

    checks = [("check", code_of[r], c) for r, c, _ in eqs.flight_conditions]
    scalar("takeoff", xs + us + ps, checks, "return 0, 0.0, None", xs + us)
    out.append(_start_state_source(sp, gen, eqs, x, params, code_of))
    checks = [("check", code_of[r], c) for r, c, _ in eqs.landing_conditions]
    scalar("landing", xs + us + ps + ["T"], checks + [("finite", nf, list(x))], "return 0, 0.0, None")
    checks = [("check", code_of[r], c) for r, c, _ in eqs.impact_conditions]
    scalar("impact", xs + us + ps, checks + [("finite", nf, list(delta))], "return 0, 0.0, _out")
    scalar("flow", xs + ps, [("output", None, list(flow))], "return _out")
    scalar("flow_jacobian", xs + ps, [("output", None, list(flow.jacobian(x)))], "return _out")
    scalar("guard", xs + us + ps, [("output", None, [guard])], "return _out[0]")
    gradient = [sp.diff(guard, v) for v in x + xi]
    scalar("guard_gradient", xs + us + ps, [("output", None, gradient)],
           f"return _out[:{n}], _out[{n}:]")
    d_x, d_c = delta.jacobian(x), delta.jacobian(xi)
    out.append(gen.batch_function(
        "impact_jacobian", x, u, params, with_T=False,
        outputs=[("d_state", (n, n), {(i, j): d_x[i, j] for i in range(n) for j in range(n)}),
                 ("d_control", (n, m), {(i, j): d_c[i, j] for i in range(n) for j in range(m)})]))
    v = x + xi
    entries = {(i, a, b): sp.diff(delta[i], v[a], v[b])
               for i in range(n) for a in range(n + m) for b in range(n + m)}
    out.append(gen.batch_function("impact_hessian", x, u, params, with_T=False,
         outputs=[("H", (n, n + m, n + m), entries)], symmetric=True))
    return "\n\n".join(out) + "\n"


class _Writer:
    """Prints expressions as scalar (:mod:`math`) or batched (numpy) Python source.

    A *stage* is an ordered list of items: ``("define", name, expr)`` (computed only when a later
    item needs it), ``("check", code, condition)``, ``("finite", code, exprs)`` (the outputs,
    checked together) and ``("output", None, exprs)``. One ``sympy.cse`` over a stage's
    expressions serves both printers, and both print powers as products, so the scalar and
    the batched kernels do the same floating-point operations in the same order.
    """

    def __init__(self, sp, constants):
        from sympy.printing.numpy import NumPyPrinter
        from sympy.printing.precedence import PRECEDENCE
        from sympy.printing.pycode import PythonCodePrinter

        def print_pow(printer, expr, sqrt):
            base, exp = expr.base, expr.exp
            b = printer.parenthesize(base, PRECEDENCE["Mul"])
            if exp.is_Integer and 0 < abs(int(exp)) <= 4:
                product = "*".join([b] * abs(int(exp)))
                return f"({product})" if exp > 0 else f"(1/({product}))"
            if exp == sp.Rational(1, 2):
                return f"{sqrt}({printer.doprint(base)})"
            if exp == -sp.Rational(1, 2):
                return f"(1/{sqrt}({printer.doprint(base)}))"
            if exp.is_Rational and exp.q == 2 and 0 < exp.p <= 7:
                return "(" + "*".join([b] * (exp.p // 2) + [f"{sqrt}({printer.doprint(base)})"]) + ")"
            power = sp.Float(exp) if exp.is_Rational else exp
            return f"{b}**{printer.parenthesize(power, PRECEDENCE['Pow'])}"

        class Py(PythonCodePrinter):
            def _print_Pow(self, expr, rational=False):
                return print_pow(self, expr, "math.sqrt")

        class Np(NumPyPrinter):
            def _print_Pow(self, expr, rational=False):
                return print_pow(self, expr, "numpy.sqrt")

        from sympy.printing.pytorch import TorchPrinter

        class Torch(TorchPrinter):
            def _print_Pow(self, expr, rational=False):
                return print_pow(self, expr, "torch.sqrt")

        self.torch_printer = Torch()

        from sympy.printing.numpy import JaxPrinter

        class Jax(JaxPrinter):
            def _print_Pow(self, expr, rational=False):
                return print_pow(self, expr, "jax.numpy.sqrt")

        self.jax_printer = Jax({"fully_qualified_modules": True})

        self.sp = sp
        self.constants = constants
        self.np_printer = Np({"fully_qualified_modules": True})
        self.py_printer = Py({"fully_qualified_modules": True})

    def _stage(self, items, tag):
        """``(pending, reduced items)``: the stage's common subexpressions and its items
        rewritten in them; the constants the stage uses come first among ``pending``."""
        sp = self.sp
        exprs = []
        for kind, _, e in items:
            exprs += list(e) if kind in ("finite", "output") else [e]
        exprs = [sp.sympify(e) for e in exprs]
        free = set().union(*(e.free_symbols for e in exprs)) if exprs else set()
        constants = [(c, v) for c, v in self.constants if c in free]
        replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols(tag),
                                       optimizations="basic")
        it = iter(reduced)
        out = []
        pending = list(constants) + list(replacements)
        for kind, label, e in items:
            if kind in ("finite", "output"):
                out.append((kind, label, [next(it) for _ in e]))
            elif kind == "define":
                pending.append((label, next(it)))
            else:
                out.append((kind, label, next(it)))
        return _dependency_order(pending), out

    # -- scalar --------------------------------------------------------------------------

    def scalar_stage(self, items, tag, lines, result: str, as_float: bool = False) -> None:
        """Append the lines of a stage that returns ``(code, ...)`` at the first failed check.

        Each intermediate is computed just before the first item that needs it, so nothing is
        evaluated (no division, no square root) before the conditions listed ahead of it hold.
        ``result`` is the tuple returned on failure after the code; ``as_float`` makes each
        output a float (an integer constant too: numba's tuples then have one type).
        """
        sp, pr = self.sp, self.py_printer
        pending, items = self._stage(items, tag)
        names = {sym for sym, _ in pending}
        done: set = set()

        def emit(expr):
            needed = set(sp.sympify(expr).free_symbols) & names
            for sym, value in reversed(pending):
                if sym in needed:
                    needed |= sp.sympify(value).free_symbols & names
            for sym, value in pending:
                if sym in needed and sym not in done:
                    lines.append(f"    {sym} = {pr.doprint(value)}")
                    done.add(sym)

        for kind, label, e in items:
            if kind == "check":
                emit(e)
                lines.append(f"    if not {pr.doprint(e)}:")
                lines.append(f"        return {label}, {result}")
            else:
                for item in e:
                    emit(item)
                printed = [pr.doprint(item) for item in e]
                if as_float:
                    printed = [f"float({p})" for p in printed]
                lines.append(f"    _out = ({', '.join(printed)},)")
                if kind == "finite":
                    # Finite outputs whose sum overflows are finite: check those one by one.
                    total = " + ".join(f"_out[{i}]" for i in range(len(e)))
                    each = " and ".join(f"math.isfinite(_out[{i}])" for i in range(len(e)))
                    lines.append(f"    if not math.isfinite({total}):")
                    lines.append(f"        if not ({each}):")
                    lines.append(f"            return {label}, {result}")

    def batch_stage(self, items, tag, lines, checks: list) -> list[str]:
        """Append a stage's lines computing every row; each check's mask is appended to
        ``checks`` as ``(code, name)``. Returns the printed outputs of the stage."""
        pr = self.np_printer
        pending, items = self._stage(items, tag)
        lines += [f"    {sym} = {pr.doprint(value)}" for sym, value in pending]
        outputs = []
        for kind, label, e in items:
            if kind == "check":
                name = f"_c{len(checks)}"
                lines.append(f"    {name} = {pr.doprint(e)}")
                checks.append((label, name))
            else:
                outputs = [f"{tag}_out{i}" for i in range(len(e))]
                lines += [f"    {name} = ({pr.doprint(item)}) + _zero"
                          for name, item in zip(outputs, e, strict=True)]
                if kind == "finite":
                    name = f"_c{len(checks)}"
                    lines.append(f"    {name} = " + " & ".join(f"numpy.isfinite({o})" for o in outputs))
                    checks.append((label, name))
        return outputs

    # -- batched derivatives -------------------------------------------------------------

    def _columns(self, x, u, params, with_T, time_arg):
        return [line for line, _ in self._column_lines(x, u, params, with_T, time_arg)]

    def _column_lines(self, x, u, params, with_T, time_arg):
        """``(line, symbol)`` reading each argument's column or value."""
        sp = self.sp
        lines = [(f"    {s} = X[:, {i}]", s) for i, s in enumerate(x)]
        lines += [(f"    {s} = U[:, {i}]", s) for i, s in enumerate(u)]
        lines += [(f"    {s} = P[{i}]", s) for i, s in enumerate(params)]
        if with_T:
            lines.append(("    T = T_", sp.Symbol("T", real=True)))
        if time_arg:
            lines.append(("    t = t_", sp.Symbol("t", real=True)))
        return lines

    def batch_function(self, name, x, u, params, with_T, outputs, time_arg=False,
                       symmetric=False) -> str:
        """A function filling ``(B, *shape)`` arrays entry by entry (constant entries come from
        a cached template; only the columns and parameters used are read)."""
        pr = self.np_printer
        args, flat, fixed, pending, items, used = self._entries(u, with_T, time_arg, outputs,
                                                                 symmetric)
        lines = [f"def {name}({', '.join(args)}):", "    B = len(X)"]
        lines += [line for line, sym in self._column_lines(x, u, params, with_T, time_arg) if sym in used]
        lines += [f"    {sym} = {pr.doprint(value)}" for sym, value in pending]
        head = []
        for label, shape, _ in outputs:  # the arrays are named _<label>: no symbol starts with _
            layout = f"_{name}_{label}"
            head.append(f"{layout} = len(_LAYOUTS)\n_LAYOUTS.append(({shape!r}, {tuple(fixed[label])!r}))")
            lines.append(f"    _{label} = _filled(B, {layout})")
        for (label, index, _), e in zip(flat, items[0][2] if items else [], strict=True):
            at = ", ".join(str(i) for i in index)
            target = f"_{label}[:, {at}]" if index else f"_{label}[:]"
            lines.append(f"    {target} = {pr.doprint(e)}")
            if symmetric and len(index) == 3 and index[2] != index[1]:
                lines.append(f"    _{label}[:, {index[0]}, {index[2]}, {index[1]}] = _{label}[:, {at}]")
        lines.append(f"    return {', '.join('_' + label for label, _, _ in outputs)}")
        return "\n".join(head) + "\n\n\n" + "\n".join(lines)


    def _entries(self, u, with_T, time_arg, outputs, symmetric):
        """What a batched function computes: ``(args, flat, fixed, pending, items, used)``: its
        arguments, the non-constant entries ``(label, index, expr)``, the constant entries per
        output, the common subexpressions, the entries rewritten in them, the symbols read."""
        sp = self.sp
        args = (["X"] + (["U"] if u else []) + (["T_"] if with_T else [])
                + (["t_"] if time_arg else []) + ["P"])
        flat, fixed = [], {label: [] for label, _, _ in outputs}
        for label, _, entries in outputs:
            for index, e in entries.items():
                if symmetric and len(index) == 3 and index[2] < index[1]:
                    continue
                e = sp.sympify(e)
                if e.is_number:
                    if e != 0:
                        fixed[label].append((*index, float(e)))
                        if symmetric and len(index) == 3 and index[2] != index[1]:
                            fixed[label].append((index[0], index[2], index[1], float(e)))
                else:
                    flat.append((label, index, e))
        pending, items = self._stage([("output", None, [e for _, _, e in flat])], "_b")
        used = set().union(*(v.free_symbols for _, v in pending), *(e.free_symbols for _, _, e in flat))
        return args, flat, fixed, pending, items, used

    def loop_function(self, name, x, u, params, with_T, outputs, time_arg=False,
                      symmetric=False) -> str:
        """:meth:`batch_function`'s function compiled: the same entries in scalar :mod:`math`
        code, in a loop over the rows (``@njit``)."""
        pr = self.py_printer
        args, flat, fixed, pending, items, used = self._entries(u, with_T, time_arg, outputs,
                                                                 symmetric)
        lines = ["@_jit", f"def {name}({', '.join(args)}):", "    B = X.shape[0]"]
        column = {sym: line for line, sym in self._column_lines(x, u, params, with_T, time_arg)}
        for sym, line in column.items():  # the parameters once, outside the loop
            if sym in used and "P[" in line:
                lines.append(line)
        for label, shape, _ in outputs:
            lines.append(f"    _{label} = numpy.zeros((B, {', '.join(str(d) for d in shape)}))"
                         if shape else f"    _{label} = numpy.zeros(B)")
        lines.append("    for _r in range(B):")
        for sym, line in column.items():
            if sym in used and "P[" not in line:
                lines.append("    " + line.replace("[:, ", "[_r, ").replace("= T_", "= T_[_r]")
                             .replace("= t_", "= t_[_r]"))
        lines += [f"        {sym} = {pr.doprint(value)}" for sym, value in pending]
        for label, _, _ in outputs:
            for *index, value in fixed[label]:
                lines.append(f"        _{label}[{', '.join(str(i) for i in ['_r', *index])}] = {value!r}")
        for (label, index, _), e in zip(flat, items[0][2] if items else [], strict=True):
            at = ", ".join(str(i) for i in ["_r", *index])
            lines.append(f"        _{label}[{at}] = {pr.doprint(e)}")
            if symmetric and len(index) == 3 and index[2] != index[1]:
                lines.append(f"        _{label}[_r, {index[0]}, {index[2]}, {index[1]}] = _{label}[{at}]")
        if not flat and not any(fixed.values()):
            lines.append("        pass")
        lines.append(f"    return {', '.join('_' + label for label, _, _ in outputs)}")
        return "\n".join(lines)


def _dependency_order(pending):
    """``(symbol, expression)`` pairs ordered so that each follows those it uses (stable)."""
    names = {sym for sym, _ in pending}
    ordered, placed = [], set()
    rest = list(pending)
    while rest:
        keep = []
        for sym, value in rest:
            if (value.free_symbols & names) - placed - {sym}:
                keep.append((sym, value))
            else:
                ordered.append((sym, value))
                placed.add(sym)
        if len(keep) == len(rest):
            raise ValueError(f"circular definitions among {[str(s) for s, _ in keep]}")
        rest = keep
    return ordered
