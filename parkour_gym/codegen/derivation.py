"""The derivation: from a definition's equations to every expression a kernel prints (sympy).

:func:`derive` checks the definition (one line naming the field and the fix for what is
missing or names an unknown symbol), then derives, for the chosen controls:

* the pre-impact state ``x^-(x, T) = flight(x, T)`` and the flight's rates at both ends;
* the impact time ``T(w)`` of ``w = (x, xi)``: the closed-form duration, or, given only the guard
  ``G(w, T) = guard(flight(x, T), u) = 0``, its derivatives by the implicit function theorem,
  ``dT/dw = -(dG/dw) / (dG/dT)``, and second derivatives by the total derivative along ``T(w)``;
* for a guard-only flight, the guard along the flight ``g(t)`` and, where it is a polynomial in
  ``t`` (every ballistic flight with a polynomial guard), its coefficients, so that the impact
  time is found exactly (:mod:`parkour_gym.codegen.roots`); any other smooth ``g(t)`` is found
  by the certified search of :mod:`parkour_gym.codegen.smooth_roots` on ``g`` and an interval
  enclosure of ``g'``;
* the impact map's Jacobians and Hessians, and the failure reasons with their codes.

Nothing here prints code: :mod:`~parkour_gym.codegen.numpy_kernels`,
:mod:`~parkour_gym.codegen.numba_kernels` and :mod:`~parkour_gym.codegen.autograd` print what
this returns.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any


@dataclass
class Derivation:
    """Every expression of a closed-form or guard-only system's kernels (sympy objects).

    Attributes:
        spec, controls: the definition and the chosen controls.
        eqs: the :class:`~parkour_gym.definition.Equations` (landing conditions folded into the
            flight conditions).
        x, u, xi, params: the state, input, control and parameter symbols.
        t, T: the time since take-off and the flight's duration.
        flight, x_minus, flow_start, flow_end, delta: ``x(t)``, ``x(T)``, ``x'(0)``, ``x'(T)``
            and the impact map, as sympy matrices.
        duration: the closed-form ``T(x, u)``, or ``None`` for a guard-only flight.
        guard_t: the guard along the flight, ``g(t)`` (guard-only), else ``None``.
        guard_coefficients: ``g``'s coefficients in ``t``, highest power first, where ``g`` is a
            polynomial in ``t``; else ``None`` (the certified search on ``g`` itself).
        d_T, d2_T: ``dT/dw`` and ``d2T/dw2`` over ``w = (x, xi)``.
        d_xm, d2_xm: the same of ``x^-``, ``[out][w]`` and ``[out][w][w]``.
        reasons, code_of: the failure reasons in code order and ``reason -> code``.
        constants: ``[(symbol, expression)]`` evaluated, not differentiated.
    """

    spec: Any
    controls: tuple[str, ...]
    eqs: Any
    x: list
    u: list
    xi: list
    params: list
    t: Any
    T: Any
    flight: Any
    x_minus: Any
    flow_start: Any
    flow_end: Any
    delta: Any
    duration: Any
    guard_t: Any
    guard_coefficients: list | None
    d_T: list
    d2_T: list
    d_xm: list
    d2_xm: list
    reasons: list
    code_of: dict
    constants: list

    @property
    def guard_only(self) -> bool:
        return self.duration is None

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def m(self) -> int:
        return len(self.xi)

    def flight_items(self) -> list:
        """The flight's stage (:class:`~parkour_gym.codegen.printers.Writer`): ``T`` (the closed
        form, or the guard's first crossing), the flight conditions in order, the finite
        pre-impact state."""
        nf = self.code_of["non_finite_input"]
        if self.guard_only and self.guard_coefficients is None:
            # a guard of any smooth form: the certified search on the flight's arguments
            # (parkour_gym.codegen.smooth_roots)
            items = [("bracket", self.code_of[self.eqs.no_impact_reason],
                      [self.max_flight_time, *self.x, *self.u, *self.params])]
        elif self.guard_only:
            items = [("root", self.code_of[self.eqs.no_impact_reason],
                      [*self.guard_coefficients, self.max_flight_time])]
        else:
            items = [("define", self.T, self.duration)]
        items += [("check", self.code_of[r], c) for r, c, _ in self.eqs.flight_conditions]
        return items + [("finite", nf, list(self.x_minus))]

    def impact_items(self) -> list:
        """The impact's stage: the impact conditions in order, the finite post-impact state."""
        items = [("check", self.code_of[r], c) for r, c, _ in self.eqs.impact_conditions]
        return items + [("finite", self.code_of["non_finite_input"], list(self.delta))]

    def derivative_functions(self) -> list[tuple[str, tuple, dict]]:
        """The batched derivative kernels, ``(name, (x, u, params), keywords)`` of
        :meth:`~parkour_gym.codegen.printers.Writer.batch_function` (numpy) and
        :meth:`~parkour_gym.codegen.printers.Writer.loop_function` (numba); signatures in
        :mod:`parkour_gym.codegen`."""
        import sympy as sp

        x, u, params, xi, n, m = self.x, self.u, self.params, self.xi, self.n, self.m
        d_T, flight, delta = self.d_T, self.flight, self.delta
        phi = flight.jacobian(x).subs(self.t, self.T)
        out = [("flight_jacobian", (x, u, params), dict(with_T=True, outputs=[
            ("d_tau_d_state", (n,), {(i,): d_T[i] for i in range(n)}),
            ("d_tau_d_control", (m,), {(j,): d_T[n + j] for j in range(m)}),
            ("phi", (n, n), {(i, j): phi[i, j] for i in range(n) for j in range(n)}),
            ("f_start", (n,), {(i,): self.flow_start[i] for i in range(n)}),
            ("f_end", (n,), {(i,): self.flow_end[i] for i in range(n)})]))]
        d_delta_x, d_delta_c = delta.jacobian(x), delta.jacobian(xi)
        out.append(("impact_jacobian", (x, u, params), dict(with_T=False, outputs=[
            ("d_state", (n, n), {(i, j): d_delta_x[i, j] for i in range(n) for j in range(n)}),
            ("d_control", (n, m), {(i, j): d_delta_c[i, j] for i in range(n) for j in range(m)})])))
        # The flight's Hessian over (x, tau, xi): tau enters linearly, its rows and columns are 0.
        P = n + 1 + m
        pos = list(range(n)) + list(range(n + 1, P))  # the index of w_a among (x, tau, xi)
        entries = {(i, pos[a], pos[b]): self.d2_xm[i][a][b]
                   for i in range(n) for a in range(n + m) for b in range(n + m)}
        entries.update({(n, pos[a], pos[b]): self.d2_T[a][b]
                        for a in range(n + m) for b in range(n + m)})
        out.append(("flight_hessian", (x, u, params),
                    dict(with_T=True, outputs=[("H", (n + 1, P, P), entries)], symmetric=True)))
        v = x + xi
        entries = {(i, a, b): sp.diff(delta[i], v[a], v[b])
                   for i in range(n) for a in range(n + m) for b in range(n + m)}
        out.append(("impact_hessian", (x, u, params),
                    dict(with_T=False, outputs=[("H", (n, n + m, n + m), entries)], symmetric=True)))
        d_tau_p, d_x_plus_p = self.parameter_derivatives()
        n_params = len(params)
        out.append(("parameter_jacobian", (x, u, params), dict(with_T=True, outputs=[
            ("d_tau_d_params", (n_params,), {(j,): d_tau_p[j] for j in range(n_params)}),
            ("d_x_plus_d_params", (n, n_params),
             {(i, j): d_x_plus_p[i][j] for i in range(n) for j in range(n_params)})])))
        out.append(("flight_at", (x, [], params), dict(with_T=False, time_arg=True, outputs=[
            ("X", (n,), {(i,): flight[i] for i in range(n)})])))
        if self.guard_only:
            out.append(("guard", (x, u, params), dict(with_T=False, time_arg=True, outputs=[
                ("g", (), {(): self.guard_t})])))
            out.append(("guard_rate", (x, u, params), dict(with_T=False, time_arg=True, outputs=[
                ("g", (), {(): sp.diff(self.guard_t, self.t)})])))
        return out

    def parameter_derivatives(self) -> tuple[list, list]:
        """``(dT/dp, dx^+/dp)`` of one flight and impact over every symbolic parameter ``p``
        (the others held fixed), as expressions of the take-off state ``x``, the inputs ``u``,
        the parameters and the duration ``T``: ``P`` and ``n`` rows of ``P``.

        ``dT/dp`` is the closed form's partial derivative, or for a guard-only flight the
        implicit function theorem on ``G(x, u, p, T) = guard(flight(x, T), u) = 0``, ``dT/dp =
        -(dG/dp) / (dG/dT)``, as for the controls; ``dx^-/dp = D_p flight(x, T) + f(x^-) dT/dp``
        and ``dx^+/dp = D_p Delta(x^-, u) + D_x Delta(x^-, u) dx^-/dp``, with ``Delta``'s
        partial derivatives evaluated at ``x^- = flight(x, T)``. Constants (``Equations.
        constants``) are held fixed, as in every slot derivative."""
        import sympy as sp

        x, p, t, T, n = self.x, self.params, self.t, self.T, self.n
        if self.guard_only:
            G = self.guard_t.subs(t, T)
            G_T = sp.diff(G, T)
            d_T = [-sp.diff(G, q) / G_T for q in p]
        else:
            d_T = [sp.diff(self.duration, q) for q in p]
        d_xm = [[sp.diff(self.flight[i], q).subs(t, T) + self.flow_end[i] * d_T[j]
                 for j, q in enumerate(p)] for i in range(n)]
        at_minus = dict(zip(x, self.x_minus, strict=True))
        D_x = self.delta.jacobian(x).subs(at_minus, simultaneous=True)
        D_p = self.delta.jacobian(p).subs(at_minus, simultaneous=True) if p else None
        d_xp = [[D_p[i, j] + sum(D_x[i, k] * d_xm[k][j] for k in range(n))
                 for j in range(len(p))] for i in range(n)]
        return d_T, d_xp

    @property
    def max_flight_time(self):
        """The ``max_flight_time`` parameter's symbol (guard-only and integrated flights)."""
        return next(p for p in self.params if p.name == "max_flight_time")


def dedup(names) -> list:
    """``names`` without repeats, first occurrences kept in order."""
    out = []
    for name in names:
        if name not in out:
            out.append(name)
    return out


def equations_of(spec, symbols):
    """``spec.equations(symbols)``, checked: one ``ValueError`` line naming what is wrong."""
    import sympy as sp

    eqs = spec.equations(symbols)
    name = spec.name
    where = f"system {name!r}:"
    if eqs.flight is None and eqs.flow is None:
        raise ValueError(f"{where} Equations needs flight=[x(t)...] (closed form) or flow=[f(x)...] "
                         "(integrated)")
    if eqs.flow is None and eqs.duration is None and eqs.guard is None:
        raise ValueError(f"{where} Equations needs duration=T(x, u) or guard=phi(x, u) "
                         "(negative in flight, 0 at the impact)")
    if eqs.flow is not None and eqs.guard is None:
        raise ValueError(f"{where} an integrated flight (Equations.flow) needs guard=phi(x, u), "
                         "negative in flight and 0 at the impact")
    n = len(spec.state)
    for label, value in (("flight", eqs.flight), ("flow", eqs.flow), ("impact_map", eqs.impact_map)):
        if value is not None and len(value) != n:
            raise ValueError(f"{where} Equations.{label} has {len(value)} expressions; the state "
                             f"{spec.state} has {n}")
    searched = eqs.duration is None
    if searched and not any(p.name == "max_flight_time" and p.symbolic for p in spec.parameters):
        kind = "an integrated flight (Equations.flow)" if eqs.flow is not None else \
            "a guard-only flight (Equations.guard without duration)"
        raise ValueError(f"{where} {kind} needs Parameter('max_flight_time', <seconds>, ...): "
                         "the longest flight searched for the impact")
    state = set(symbols.state)
    inputs = set(symbols.inputs)
    params = set(symbols.params)
    constants = set(eqs.constants)
    known = state | inputs | params | constants

    def check(label, expr, allowed):
        expr = sp.sympify(expr)
        # a division by zero, 0/0 or an infinity: no kernel computes it (sympy cannot print zoo)
        condition = label.endswith("]") and "conditions" in label
        for value, what in ((sp.zoo, "complex infinity (zoo: a division by zero?)"),
                            (sp.nan, "not a number (nan: 0/0 or oo - oo?)"),
                            *(() if condition else ((sp.oo, "infinity (oo)"), (-sp.oo, "infinity (-oo)")))):
            if expr == value or expr.has(value):
                raise ValueError(f"{where} Equations.{label} {'is' if expr == value else 'holds'} {what}: "
                                 f"{_shown(expr)}")
        unknown = expr.free_symbols - allowed
        if unknown:
            raise ValueError(
                f"{where} Equations.{label} uses unknown symbol(s) "
                f"{sorted(str(s) for s in unknown)}; known: the state {tuple(spec.state)}, the "
                f"inputs {spec.input_names}, the parameters "
                f"{tuple(str(p) for p in symbols.params)}"
                + (", t (flight only), T (conditions)" if allowed else ""))

    for c, value in eqs.constants.items():
        check(f"constants[{c}]", value, state | inputs | params)
    for i, e in enumerate(eqs.flight or ()):
        check(f"flight[{i}]", e, state | params | constants | {symbols.t})
    for i, e in enumerate(eqs.flow or ()):
        check(f"flow[{i}]", e, state | params | constants)
    for i, e in enumerate(eqs.impact_map):
        check(f"impact_map[{i}]", e, known)
    if eqs.duration is not None:
        check("duration", eqs.duration, known)
    if eqs.guard is not None:
        check("guard", eqs.guard, known)
    for label, conditions in (("flight_conditions", eqs.flight_conditions),
                              ("landing_conditions", eqs.landing_conditions),
                              ("impact_conditions", eqs.impact_conditions)):
        for reason, condition, _ in conditions:
            check(f"{label}[{reason!r}]", condition, known | {symbols.T})
    if eqs.flow is None and eqs.duration is None:
        _check_searchable(where, eqs, symbols)
    return eqs


def _check_searchable(where: str, eqs, symbols) -> None:
    """A guard along a closed-form flight is one the certified search can bound
    (:func:`parkour_gym.codegen.intervals.unsupported` of its rate), else one ``ValueError``
    line naming what it cannot bound."""
    import sympy as sp

    from parkour_gym.codegen.intervals import unsupported

    t = symbols.t
    along = sp.sympify(eqs.guard).subs(dict(zip(symbols.state, eqs.flight, strict=True)),
                                       simultaneous=True)
    bad = unsupported(sp.diff(along, t), t)
    if bad:
        raise ValueError(
            f"{where} the guard along the flight uses {', '.join(bad)} of t, which the certified "
            "root search cannot bound (it bounds sums, products, powers, exp, log, sqrt, sinh, "
            "cosh, tanh, asinh, atan, sin, cos, Abs); write the guard with those, give the "
            "duration in closed form, or the flight as flow=[f(x)...]")


def guard_at(spec, x, u, params) -> float | None:
    """The guard ``phi(x, u)`` of ``spec`` at the state ``x`` and inputs ``u`` with the
    parameter values ``params`` (the equations' numeric parameters, in order), from the
    equations alone (no kernel is generated); ``None`` for a flight with a closed-form duration.
    """
    import sympy as sp

    symbols, eqs = built_equations(spec)
    if eqs.duration is not None or eqs.guard is None:
        return None
    guard = sp.sympify(eqs.guard)
    for _ in range(len(eqs.constants) + 1):  # constants may name constants
        guard = guard.subs(eqs.constants)
    values = dict(zip(symbols.state, x, strict=True)) | dict(zip(symbols.inputs, u, strict=True))
    values |= dict(zip(symbols.params, params, strict=True))
    try:
        return float(guard.subs(values))
    except (TypeError, ValueError):  # not a real number there
        return math.nan


def _shown(expr) -> str:
    """``str(expr)``, cut to 60 characters (a message stays one short line)."""
    text = str(expr)
    return text if len(text) <= 60 else text[:57] + "..."


#: ``id(spec) -> (spec, symbols, equations)``: :func:`built_equations` of this process (the spec
#: is kept, so its id is not reused).
_BUILT: dict[int, tuple] = {}


def built_equations(spec):
    """``(Symbols(spec), equations_of(spec, symbols))``, evaluated once a process per spec: the
    cache key (:func:`parkour_gym.codegen.cache.cache_key`) and the generation share one
    evaluation. A definition error is not kept (raised again on the next call)."""
    entry = _BUILT.get(id(spec))
    if entry is None or entry[0] is not spec:
        from parkour_gym.definition import Symbols

        symbols = Symbols(spec)
        entry = _BUILT[id(spec)] = (spec, symbols, equations_of(spec, symbols))
    return entry[1], entry[2]


def derive(spec, controls: tuple[str, ...], built=None) -> Derivation:
    """The :class:`Derivation` of a closed-form or guard-only ``spec`` with ``controls``, from
    ``built`` (:func:`built_equations`' pair; evaluated here if None)."""
    import sympy as sp

    symbols, eqs = built or built_equations(spec)
    x, u, t, T = list(symbols.state), list(symbols.inputs), symbols.t, symbols.T
    xi = [u[spec.input_names.index(c)] for c in controls]
    params = list(symbols.params)
    flight_conditions = list(eqs.flight_conditions) + [
        (r, sp.sympify(c).subs(dict(zip(x, sp.Matrix(eqs.flight).subs(t, T), strict=True)),
                               simultaneous=True), msg) for r, c, msg in eqs.landing_conditions]
    eqs = dataclasses.replace(eqs, flight_conditions=flight_conditions, landing_conditions=())

    flight = sp.Matrix(eqs.flight)
    x_minus = flight.subs(t, T)
    w = x + xi
    guard_t = coefficients = duration = None
    if eqs.duration is not None:
        duration = sp.sympify(eqs.duration)
        d_T = [sp.diff(duration, v) for v in w]
    else:
        along = dict(zip(x, flight, strict=True))
        guard_t = sp.sympify(eqs.guard).subs(along, simultaneous=True)
        G = guard_t.subs(t, T)
        G_T = sp.diff(G, T)
        d_T = [-sp.diff(G, v) / G_T for v in w]
        expanded = sp.expand(guard_t)
        if expanded.is_polynomial(t):
            coefficients = sp.Poly(expanded, t).all_coeffs()

    def total(e):
        return [sp.diff(e, v) + sp.diff(e, T) * d_T[i] for i, v in enumerate(w)]

    guard_only = duration is None
    reasons = dedup(["non_finite_input", *([eqs.no_impact_reason] if guard_only else []),
                     *(c[0] for c in eqs.flight_conditions), *(c[0] for c in eqs.impact_conditions)])
    d_xm = [total(e) for e in x_minus]
    return Derivation(
        spec=spec, controls=tuple(controls), eqs=eqs, x=x, u=u, xi=xi, params=params, t=t, T=T,
        flight=flight, x_minus=x_minus, flow_start=flight.diff(t).subs(t, 0),
        flow_end=flight.diff(t).subs(t, T), delta=sp.Matrix(eqs.impact_map), duration=duration,
        guard_t=guard_t, guard_coefficients=coefficients, d_T=d_T, d2_T=[total(d) for d in d_T],
        d_xm=d_xm, d2_xm=[[total(d) for d in row] for row in d_xm], reasons=reasons,
        code_of={r: i + 1 for i, r in enumerate(reasons)}, constants=list(eqs.constants.items()))
