"""The numpy backend: scalar :mod:`math` kernels (one step) and batched numpy kernels (columns).

The scalar ``flight``, ``impact`` and ``start_state`` check the feasibility conditions in order
and compute each quantity only once the conditions before it hold; the batched ``step_batch``
and derivatives compute every row, then take the first failing condition per row. This module is
the fallback of the compiled kernels (:mod:`~parkour_gym.codegen.numba_kernels`, the same
expressions) and the home of the constants the system reads (``FAILURE_REASONS``, messages).
"""

from __future__ import annotations

import inspect

from parkour_gym.codegen import intervals, roots, smooth_roots

PREAMBLE = '''import math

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


def roots_source(decorator: str = "") -> str:
    """:mod:`parkour_gym.codegen.roots`' functions as source (``first_crossing`` named
    ``_first_crossing``, ``first_crossing_quadratic`` ``_first_crossing_quadratic``), each under
    ``decorator`` (``"@_jit"`` in the compiled module); without one (plain Python) the next
    float is :func:`math.nextafter`'s: the same number as ``numpy.nextafter``'s (numba's), with
    no ufunc call on a Python float."""
    out = []
    for function in (roots._horner, roots._refine, roots._quadratic, roots._polish,
                     roots.first_crossing_quadratic, roots.first_crossing):
        source = (inspect.getsource(function).replace("first_crossing_quadratic(",
                                                      "_first_crossing_quadratic(")
                  .replace("def first_crossing(", "def _first_crossing("))
        if not decorator:
            source = source.replace("numpy.nextafter(", "math.nextafter(")
        out.append(f"{decorator}\n{source}" if decorator else source)
    return "\n\n".join(out)


def smooth_roots_source(decorator: str = "") -> str:
    """:mod:`parkour_gym.codegen.smooth_roots`' search and :mod:`~parkour_gym.codegen.intervals`'
    helpers as source, each under ``decorator``: the search as ``_first_crossing_smooth(a,
    t_max)``, calling the module's ``_guard_value``, ``_guard_rate`` and ``_guard_rate_bounds``
    (:meth:`~parkour_gym.codegen.printers.Writer.smooth_guard_functions`) instead of taking
    them as arguments."""
    out = [f"_NAN = math.nan\nDEPTH, PIECES = {smooth_roots.DEPTH}, {smooth_roots.PIECES}"]
    functions = (*intervals.HELPERS, smooth_roots._refine_smooth, smooth_roots._no_sign_change,
                 smooth_roots.first_crossing_smooth)
    for function in functions:
        source = (inspect.getsource(function).replace("g_value, g_rate, g_bounds, a,", "a,")
                  .replace("g_value, g_rate, a,", "a,").replace("g_value(", "_guard_value(")
                  .replace("g_rate(", "_guard_rate(").replace("g_bounds(", "_guard_rate_bounds(")
                  .replace("def first_crossing_smooth(", "def _first_crossing_smooth("))
        if not decorator:
            source = source.replace("numpy.nextafter(", "math.nextafter(")
        out.append(f"{decorator}\n{source}" if decorator else source)
    return "\n\n".join(out)


def guard_search_source(d, gen, decorator: str = "") -> str:
    """What a guard-only flight's impact time needs in a module: the polynomial guard's root
    finder, or a smooth guard's certified search with its three guard functions."""
    if d.guard_coefficients is not None:
        return roots_source(decorator)
    return (smooth_roots_source(decorator) + "\n\n\n"
            + gen.smooth_guard_functions(d.guard_t, d.t, d.x + d.u + d.params,
                                         decorator=decorator))


def header(d) -> str:
    """The module's constants: failure reasons and messages, the controls, the flight's kind."""
    eqs, code_of = d.eqs, d.code_of
    lines = [f"FAILURE_REASONS = {tuple(d.reasons)!r}",
             f"FLIGHT_MESSAGES = {tuple((r, msg) for r, _, msg in eqs.flight_conditions)!r}",
             f"IMPACT_MESSAGES = {tuple((r, msg) for r, _, msg in eqs.impact_conditions)!r}",
             f"CONTROLS = {tuple(d.controls)!r}", f"HAS_DURATION = {not d.guard_only!r}",
             "INTEGRATED = False", f"NO_IMPACT = {code_of.get(eqs.no_impact_reason, 0)}"]
    if d.guard_only:
        lines.append(f"MISS_MESSAGE = ({eqs.no_impact_reason!r}, "
                     "'the guard is not crossed within max_flight_time')")
    return "\n".join(lines) + "\n"


def numpy_source(d, gen) -> str:
    """The numpy kernel module of the :class:`~parkour_gym.codegen.derivation.Derivation` ``d``
    (``gen`` its :class:`~parkour_gym.codegen.printers.Writer`)."""
    x, u, params, n = d.x, d.u, d.params, d.n
    nf = d.code_of["non_finite_input"]
    out = [PREAMBLE, header(d)]
    if d.guard_only:
        out.append(guard_search_source(d, gen))
    args = [str(v) for v in x + u + params]
    lines = gen.flight_head("flight", args, [str(v) for v in x + u], nf, "0.0, None")
    gen.scalar_stage(d.flight_items(), "_f", lines, "0.0, None")
    lines.append("    return 0, T, _out")
    out.append("\n".join(lines))
    lines = [f"def impact({', '.join(args)}):"]
    gen.scalar_stage(d.impact_items(), "_i", lines, "0.0, None")
    lines.append("    return 0, 0.0, _out")
    out.append("\n".join(lines))
    out.append(gen.start_state(d.eqs, x, params, d.code_of))

    # The batched step: the same stages on columns; the impact stage rebinds the state's names
    # to the pre-impact columns.
    lines = ["def step_batch(X, U, P):", "    B = len(X)", "    _zero = numpy.zeros(B)"]
    lines += gen._columns(x, u, params, with_T=False, time_arg=False)
    lines.append("    _in = numpy.isfinite(X).all(axis=1) & numpy.isfinite(U).all(axis=1)")
    checks = [(nf, "_in")]
    xm = gen.batch_stage(d.flight_items(), "_f", lines, checks)
    lines += [f"    _m{i} = {e}" for i, e in enumerate(xm)]
    lines += [f"    {v} = _m{i}" for i, v in enumerate(x)]
    xp = gen.batch_stage(d.impact_items(), "_i", lines, checks)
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
    for name, (xs, us, ps), kwargs in d.derivative_functions():
        out.append(gen.batch_function(name, xs, us, ps, **kwargs))
    return "\n\n".join(out) + "\n"
