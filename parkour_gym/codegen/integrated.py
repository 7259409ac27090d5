"""The kernels of an integrated flight (``Equations.flow``): the vector field, its Jacobian for
the variational equation, the guard and its gradient for the event and the implicit function
theorem, the take-off, landing and impact checks, and the impact map's derivatives.

Two modules come from one derivation. The numpy module holds the scalar pieces; the flight is
integrated at run time by scipy's ``solve_ivp`` (:class:`parkour_gym.symbolic.SymbolicSystem`,
the fallback). The compiled module (numba) also integrates: it holds the fixed-structure
integrator of :mod:`parkour_gym.codegen.integrator` (DOP853 with event location) over the
generated flow, and with it the closed-form compiled module's kernels under the same
signatures (:mod:`parkour_gym.codegen`): ``flight``, ``impact``, ``start_state``,
``step_batch``, ``flight_jacobian`` (``Phi`` from the variational equation, the impact time's
derivatives by the implicit function theorem), ``impact_jacobian``, ``impact_hessian``, the
planner's ``linearize`` and ``gradient`` and the vector environment's ``vector_step`` (the
templates of :mod:`~parkour_gym.codegen.numba_kernels`, unchanged). The flight's second
derivatives are not here: they are a module of their own, made when a second-order method first
asks (:mod:`~parkour_gym.codegen.flow_hessian`).
"""

from __future__ import annotations

from parkour_gym.codegen import feasible_source, numba_kernels
from parkour_gym.codegen.derivation import built_equations, dedup
from parkour_gym.codegen.integrator import integrator_source
from parkour_gym.codegen.jax_kernels import integrated_jax_source
from parkour_gym.codegen.numpy_kernels import PREAMBLE
from parkour_gym.codegen.printers import Writer


def integrated_sources(spec, controls: tuple[str, ...], built=None) -> tuple[str, str]:
    """The numpy and the compiled (numba) kernel modules of a flight given by its vector field.

    Both hold the scalar kernels: ``takeoff`` (the flight conditions, in the take-off state and
    the inputs), ``landing`` (the landing conditions, in the pre-impact state, the inputs and
    ``T``), ``impact``, the flow ``f`` and its Jacobian (row-major ``n * n``) for the integrator
    and its variational equation, the guard and its gradient (in the state and the controls)
    for the event and the implicit function theorem; the parameter sensitivities' pieces
    (``flow_parameter_jacobian``, ``guard_parameter_gradient`` and the batched
    ``impact_parameter_jacobian``, for :meth:`~parkour_gym.symbolic.SymbolicSystem.
    parameter_jacobian`); and the batched ``impact_jacobian`` and ``impact_hessian``. The
    compiled module adds the integrator and the whole flight (:func:`compiled_flight`).
    ``built``: :func:`~parkour_gym.codegen.derivation.built_equations`' pair (evaluated here if
    None).
    """
    import sympy as sp

    symbols, eqs = built or built_equations(spec)
    x, u = list(symbols.state), list(symbols.inputs)
    xi = [u[spec.input_names.index(c)] for c in controls]
    n, m, M = len(x), len(xi), len(u)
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
    numpy_out = [PREAMBLE, f"FAILURE_REASONS = {tuple(reasons)!r}\n",
                 f"FLIGHT_MESSAGES = {flight_messages!r}\n",
                 f"IMPACT_MESSAGES = {tuple((r, msg) for r, _, msg in eqs.impact_conditions)!r}\n",
                 f"CONTROLS = {tuple(controls)!r}\nHAS_DURATION = False\nINTEGRATED = True\n"
                 f"NO_IMPACT = {code_of[miss]}\n",
                 integrated_jax_source(gen, eqs, x, u, params, code_of)]
    numba_out = [numba_kernels.PREAMBLE + f"\nN_STATE, N_INPUT, N_PARAM = {n}, {M}, {len(params)}\n"
                 f"NO_IMPACT = {code_of[miss]}\n"]
    xs, us, ps = ([str(v) for v in group] for group in (x, u, params))

    def scalar(name, args, items, tail, finite_inputs=(), fail="0.0"):
        """The scalar kernel ``name`` in both modules: ``(code, 0.0, None)`` on a failed check in
        the numpy one, ``(code, <fail>)`` in the compiled one (numba's tuples unify)."""
        for compiled, out in ((False, numpy_out), (True, numba_out)):
            result = fail if compiled else "0.0, None"
            if finite_inputs:
                lines = gen.flight_head(name, args, finite_inputs, nf, result, compiled=compiled)
            else:
                lines = ([f"@_scalar({len(args)})"] if compiled else []) + [
                    f"def {name}({', '.join(args)}):"]
            gen.scalar_stage(items, "_s", lines, result, as_float=compiled)
            lines.append(f"    {tail(compiled)}")
            out.append("\n".join(lines))

    checks = [("check", code_of[r], c) for r, c, _ in eqs.flight_conditions]
    scalar("takeoff", xs + us + ps, checks,
           lambda compiled: "return 0, 0.0" if compiled else "return 0, 0.0, None", xs + us)
    numpy_out.append(gen.start_state(eqs, x, params, code_of))
    numba_out.append(gen.start_state(eqs, x, params, code_of, compiled=True))
    checks = [("check", code_of[r], c) for r, c, _ in eqs.landing_conditions]
    scalar("landing", xs + us + ps + ["T"], checks + [("finite", nf, list(x))],
           lambda compiled: "return 0, 0.0" if compiled else "return 0, 0.0, None")
    checks = [("check", code_of[r], c) for r, c, _ in eqs.impact_conditions]
    scalar("impact", xs + us + ps, checks + [("finite", nf, list(delta))],
           lambda compiled: "return 0, 0.0, _out", fail="0.0, (" + "0.0, " * n + ")")
    scalar("flow", xs + ps, [("output", None, list(flow))], lambda compiled: "return _out")
    jacobian = flow.jacobian(x)
    scalar("flow_jacobian", xs + ps, [("output", None, list(jacobian))],
           lambda compiled: "return _out")
    scalar("guard", xs + us + ps, [("output", None, [guard])], lambda compiled: "return _out[0]")
    gradient = [sp.diff(guard, v) for v in x + xi]
    scalar("guard_gradient", xs + us + ps, [("output", None, gradient)],
           lambda compiled: f"return _out[:{n}], _out[{n}:]")
    # The parameter sensitivities (the variational equation S' = Df S + Df/Dp, S(0) = 0, and
    # the implicit function theorem on the guard; SymbolicSystem.parameter_jacobian). An
    # integrated flight has at least one parameter, max_flight_time.
    P = len(params)
    scalar("flow_parameter_jacobian", xs + ps, [("output", None, list(flow.jacobian(params)))],
           lambda compiled: "return _out")
    scalar("guard_parameter_gradient", xs + us + ps,
           [("output", None, [sp.diff(guard, q) for q in params])],
           lambda compiled: "return _out")
    d_p = delta.jacobian(params)
    parameter_outputs = [("d_params", (n, P), {(i, j): d_p[i, j]
                                               for i in range(n) for j in range(P)})]
    numpy_out.append(gen.batch_function("impact_parameter_jacobian", x, u, params, with_T=False,
                                        outputs=parameter_outputs))
    numba_out.append(gen.loop_function("impact_parameter_jacobian", x, u, params, with_T=False,
                                       outputs=parameter_outputs))
    d_x, d_c = delta.jacobian(x), delta.jacobian(xi)
    jacobian_outputs = [
        ("d_state", (n, n), {(i, j): d_x[i, j] for i in range(n) for j in range(n)}),
        ("d_control", (n, m), {(i, j): d_c[i, j] for i in range(n) for j in range(m)})]
    v = x + xi
    hessian_outputs = [("H", (n, n + m, n + m), {
        (i, a, b): sp.diff(delta[i], v[a], v[b])
        for i in range(n) for a in range(n + m) for b in range(n + m)})]
    for name, outputs, symmetric in (("impact_jacobian", jacobian_outputs, False),
                                     ("impact_hessian", hessian_outputs, True)):
        numpy_out.append(gen.batch_function(name, x, u, params, with_T=False, outputs=outputs,
                                            symmetric=symmetric))
        numba_out.append(gen.loop_function(name, x, u, params, with_T=False, outputs=outputs,
                                           symmetric=symmetric))
    sparsity = [[not jacobian[i, k].is_zero for k in range(n)] for i in range(n)]
    numba_out.append(compiled_flight(xs, us, ps, m, sparsity))
    numba_out.append(numba_kernels.compiled_step_batch(x, u, params))
    numba_out.append(numba_kernels.compiled_planner(n, m, M, len(params)))
    numba_out.append(numba_kernels.compiled_vector_step(n, M, len(params)))
    numba_out.append(numba_kernels.compiled_step_row(x, u, params))
    numba_out.append(feasible_source.compiled_source())
    return "\n\n".join(numpy_out) + "\n", "\n\n\n".join(numba_out) + "\n"


def compiled_flight(xs: list[str], us: list[str], ps: list[str], m: int, sparsity) -> str:
    """The compiled flight over the generated scalar kernels: the integrator's right-hand side
    ``_rhs`` (the flow, and ``Df Phi`` with only the Jacobian's nonzero entries ``sparsity[i][k]``)
    and event ``_event`` (the guard), the integrator, the scalar ``flight`` and the batched
    ``flight_jacobian``, for the state, input and parameter names ``xs``, ``us``, ``ps`` and
    ``m`` controls."""
    n, M, p = len(xs), len(us), len(ps)
    ys = ", ".join(f"y[{i}]" for i in range(n))
    Us = ", ".join(f"U[{i}]" for i in range(M))
    Ps = ", ".join(f"P[{i}]" for i in range(p))
    products = []
    for i in range(n):
        terms = [f"_J[{n * i + k}] * y[{n + n * k} + j]" for k in range(n) if sparsity[i][k]]
        products.append(f"            out[{n + n * i} + j] = {' + '.join(terms) or '0.0'}")
    rhs = f'''@_jit
def _rhs(y, P, out):
    """The flow ``f(x)`` at ``x = y[:{n}]`` into ``out[:{n}]``; with the variational equation
    (``len(y) == {n + n * n}``, ``Phi = y[{n}:]`` row-major) also ``Df(x) Phi`` into ``out[{n}:]``."""
    _f = flow({ys}, {Ps})
    for i in range({n}):
        out[i] = _f[i]
    if y.shape[0] > {n}:
        _J = flow_jacobian({ys}, {Ps})
        for j in range({n}):
{chr(10).join(products)}


@_jit
def _event(y, U, P):
    """The guard at the state ``y[:{n}]`` and the inputs ``U`` (negative in flight, 0 at the impact)."""
    return guard({ys}, {Us}, {Ps})'''
    args = xs + us + ps
    zeros = "(" + "0.0, " * n + ")"
    ys_minus = ", ".join(f"_y[{i}]" for i in range(n))
    flight = f'''@_scalar({n + M + p})
def flight({", ".join(args)}):
    """``(code, T, x_minus)`` from the take-off state, the inputs and the parameters (in the
    specification's order): the take-off conditions, the integration to the guard's first
    crossing within ``max_flight_time`` (else, or where the integration fails, ``NO_IMPACT``),
    the landing conditions; a failure returns ``(code, 0.0, zeros)``."""
    _c = takeoff({", ".join(args)})[0]
    if _c != 0:
        return _c, 0.0, {zeros}
    _status, T, _y = integrate(numpy.array(({", ".join(xs)},)), max_flight_time, {n},
                               numpy.array(({", ".join(us)},)), ({", ".join(ps)},), True)
    if _status != 1:
        return NO_IMPACT, 0.0, {zeros}
    _c = landing({ys_minus}, {", ".join(us + ps)}, T)[0]
    if _c != 0:
        return _c, 0.0, {zeros}
    return 0, T, ({ys_minus},)'''
    Xs = ", ".join(f"X[_r, {i}]" for i in range(n))
    Ur = ", ".join(f"U[_r, {i}]" for i in range(M))
    ends = ", ".join(f"y[{i}]" for i in range(n))
    jacobian = f'''@_jit
def flight_jacobian(X, U, T_, P):
    """The flight's slot derivatives of each row: ``(d tau / d x (B, {n}), d tau / d xi (B, {m}),
    Phi (B, {n}, {n}), f(x) (B, {n}), f(x(T)) (B, {n}))`` for take-off states ``X`` (B, {n}), inputs
    ``U`` (B, {M}) and durations ``T_`` (B,): ``Phi = d x(T) / d x`` from the variational equation
    integrated to ``T``, and by the implicit function theorem on the guard ``D tau = -(D_x phi
    Phi, D_xi phi) / (D_x phi f(x(T)))``. A row whose integration fails holds NaN."""
    B = X.shape[0]
    d_tau_d_state = numpy.zeros((B, {n}))
    d_tau_d_control = numpy.zeros((B, {m}))
    phi = numpy.zeros((B, {n}, {n}))
    f_start = numpy.zeros((B, {n}))
    f_end = numpy.zeros((B, {n}))
    y0 = numpy.empty({n + n * n})
    for _r in range(B):
        for i in range({n}):
            y0[i] = X[_r, i]
            for j in range({n}):
                y0[{n} + {n} * i + j] = 1.0 if i == j else 0.0
        _status, _t, y = integrate(y0, T_[_r], {n}, U[_r], P, False)
        if _status != 0:
            d_tau_d_state[_r] = numpy.nan
            d_tau_d_control[_r] = numpy.nan
            phi[_r] = numpy.nan
            f_start[_r] = numpy.nan
            f_end[_r] = numpy.nan
            continue
        _fs = flow({Xs}, {Ps})
        _fe = flow({ends}, {Ps})
        _gx, _gxi = guard_gradient({ends}, {Ur}, {Ps})
        rate = 0.0
        for i in range({n}):
            f_start[_r, i] = _fs[i]
            f_end[_r, i] = _fe[i]
            rate += _gx[i] * _fe[i]
            for j in range({n}):
                phi[_r, i, j] = y[{n} + {n} * i + j]
        for j in range({n}):
            s = 0.0
            for i in range({n}):
                s += _gx[i] * phi[_r, i, j]
            d_tau_d_state[_r, j] = -s / rate
        for j in range({m}):
            d_tau_d_control[_r, j] = -_gxi[j] / rate
    return d_tau_d_state, d_tau_d_control, phi, f_start, f_end'''
    return "\n\n\n".join([rhs, integrator_source("@_jit"), flight, jacobian])
