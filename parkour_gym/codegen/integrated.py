"""The kernels of an integrated flight (``Equations.flow``): the vector field, its Jacobian for
the variational equation, the guard and its gradient for the event and the implicit function
theorem, the take-off, landing and impact checks, and the impact map's derivatives.

The flight itself is integrated at run time (:class:`parkour_gym.symbolic.SymbolicSystem`).
"""

from __future__ import annotations

from parkour_gym.codegen.derivation import dedup, equations_of
from parkour_gym.codegen.numpy_kernels import PREAMBLE
from parkour_gym.codegen.printers import Writer


def integrated_source(spec, controls: tuple[str, ...]) -> str:
    """The kernels of a flight given by its vector field ``f(x)`` (integrated at run time).

    Scalar kernels on Python floats: ``takeoff`` (the flight conditions, in the take-off
    state and the inputs), ``landing`` (the landing conditions, in the pre-impact state, the
    inputs and ``T``), ``impact``, the flow ``f`` and its Jacobian for the integrator and its
    variational equation, the guard and its gradient for the event and the implicit function
    theorem; batched ``impact_jacobian`` and ``impact_hessian``.
    """
    import sympy as sp

    from parkour_gym.definition import Symbols

    symbols = Symbols(spec)
    eqs = equations_of(spec, symbols)
    x, u = list(symbols.state), list(symbols.inputs)
    xi = [u[spec.input_names.index(c)] for c in controls]
    n, m = len(x), len(xi)
    params = list(symbols.params)
    flow = sp.Matrix(eqs.flow)
    guard = sp.sympify(eqs.guard)
    delta = sp.Matrix(eqs.impact_map)
    miss = eqs.no_impact_reason
    reasons = dedup(["non_finite_input", *(c[0] for c in eqs.flight_conditions), miss,
                      *(c[0] for c in eqs.landing_conditions), *(c[0] for c in eqs.impact_conditions)])
    code_of = {r: i + 1 for i, r in enumerate(reasons)}
    nf = code_of["non_finite_input"]
    flight_messages = (*((r, msg) for r, _, msg in eqs.flight_conditions),
                       (miss, "the guard is not crossed within max_flight_time"),
                       *((r, msg) for r, _, msg in eqs.landing_conditions))
    gen = Writer(sp, list(eqs.constants.items()))
    out = [PREAMBLE, f"FAILURE_REASONS = {tuple(reasons)!r}\n",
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
    out.append(gen.start_state(eqs, x, params, code_of))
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
