"""The JAX backend: one checked flight and impact of one row, for JAX environments.

``step_checked_jax(x_1..x_n, u_1..u_M, p_1..) -> (code, T, x_minus (n,), x_plus (n,))`` on JAX
scalars: the numpy ``step_batch``'s stages (the same derivation, the same common
subexpressions, the same order of conditions) printed with ``jax.numpy``, every quantity
computed and the first failed condition's code selected with ``jnp.where``, so the function
has no Python branch on values: ``jax.jit``, ``jax.vmap`` and ``lax.scan`` take it as it is.
``code`` is 0 or the 1-based index of the first failed condition in ``FAILURE_REASONS`` (the
numpy and numba kernels' codes); on a failed row ``T`` and the states are whatever the
arithmetic gave (NaN, inf), for the caller to mask. Float64 under ``jax_enable_x64``, else
float32 (the inputs' dtype).

Every flight has the kernel: closed-form flights; guard-only flights, the guard's first crossing
by :func:`parkour_gym.jax.roots.first_crossing` (any polynomial degree in ``t``) or, for a
guard of another smooth form, :func:`parkour_gym.jax.smooth_roots.first_crossing_smooth`; integrated
flights (``Equations.flow``), the flow and the guard printed for JAX and flown by
:func:`parkour_gym.jax.integrator.integrate` (the compiled DOP853 with event location).
"""

from __future__ import annotations


def jax_source(d, gen) -> str:
    """``step_checked_jax`` of the closed-form or guard-only
    :class:`~parkour_gym.codegen.derivation.Derivation` ``d`` (``gen`` its
    :class:`~parkour_gym.codegen.printers.Writer`)."""
    x, u, params, n = d.x, d.u, d.params, d.n
    nf = d.code_of["non_finite_input"]
    args = [str(v) for v in x + u + params]
    lines = [f"def step_checked_jax({', '.join(args)}):", "    import jax.numpy", ""]
    head = ""
    if d.guard_only and d.guard_coefficients is None:
        lines.append("    from parkour_gym.jax.smooth_roots import first_crossing_smooth as "
                     "_first_crossing_smooth")
        head = gen.smooth_guard_functions(d.guard_t, d.t, x + u + params, prefix="_jax",
                                          jax=True) + "\n\n\n"
    elif d.guard_only:
        lines.append("    from parkour_gym.jax.roots import first_crossing as _first_crossing")
    lines.append(f"    _zero = jax.numpy.zeros_like({args[0]})")
    finite = " & ".join(f"jax.numpy.isfinite({v})" for v in x + u)
    lines.append(f"    _in = {finite}")
    checks = [(nf, "_in")]
    xm = gen.batch_stage(d.flight_items(), "_f", lines, checks, backend="jax")
    lines += [f"    _m{i} = {e}" for i, e in enumerate(xm)]
    lines += [f"    {v} = _m{i}" for i, v in enumerate(x)]
    _impact_and_return(gen, d.impact_items(), lines, checks, n)
    return head + _function(lines) + "\n"


def _impact_and_return(gen, items, lines, checks, n) -> None:
    """Append the impact's stage (``items``, on the pre-impact state ``_m0..``) and the return:
    the first failed condition's code among ``checks`` (0 if none), ``T`` and the states."""
    xp = gen.batch_stage(items, "_i", lines, checks, backend="jax")
    lines += [f"    _p{i} = {e}" for i, e in enumerate(xp)]
    lines.append("    code = jax.numpy.zeros((), dtype=jax.numpy.int32)")
    for c, name in reversed(checks):  # the first failed condition's code is set last
        lines.append(f"    code = jax.numpy.where({name}, code, {c})")
    lines.append("    return (code, T + _zero, jax.numpy.stack((" + ", ".join(
        f"_m{i}" for i in range(n)) + ",)), jax.numpy.stack((" + ", ".join(
        f"_p{i}" for i in range(n)) + ",)))")


def _function(lines) -> str:
    """The printed function of ``lines`` (``def`` first), importing functools where sympy
    printed a reduce (its Max and Min)."""
    if any("functools." in line for line in lines):
        lines.insert(1, "    import functools")
    return "\n".join(lines)


def integrated_jax_source(gen, eqs, x, u, params, code_of) -> str:
    """``step_checked_jax`` of an integrated flight (``Equations.flow``) with
    the state, input and parameter symbols ``x``, ``u``, ``params`` and the failure codes
    ``code_of``, in the compiled ``step_batch``'s order: finite inputs, the take-off conditions,
    the guard crossed within ``max_flight_time`` (``eqs.no_impact_reason``), the landing
    conditions and a finite pre-impact state, the impact conditions and a finite post-impact
    state. Also ``_jax_flow(x..., p...) -> (n,)`` and ``_jax_guard(x..., u..., p...)``, the
    vector field and the guard on JAX scalars."""
    import sympy as sp

    xs, us, ps = ([str(v) for v in group] for group in (x, u, params))
    nf, n = code_of["non_finite_input"], len(x)
    pieces = []
    for name, args, exprs in (("_jax_flow", xs + ps, list(eqs.flow)),
                              ("_jax_guard", xs + us + ps, [sp.sympify(eqs.guard)])):
        lines = [f"def {name}({', '.join(args)}):", "    import jax.numpy", "",
                 f"    _zero = jax.numpy.zeros_like({args[0]})"]
        outputs = gen.batch_stage([("output", None, exprs)], "_s", lines, [], backend="jax")
        lines.append("    return " + (f"jax.numpy.stack(({', '.join(outputs)},))"
                                      if name == "_jax_flow" else outputs[0]))
        pieces.append(_function(lines))
    lines = [f"def step_checked_jax({', '.join(xs + us + ps)}):", "    import jax.numpy",
             "    from parkour_gym.jax.integrator import integrate as _integrate", "",
             f"    _zero = jax.numpy.zeros_like({xs[0]})",
             "    _in = " + " & ".join(f"jax.numpy.isfinite({v})" for v in xs + us)]
    checks = [(nf, "_in")]
    gen.batch_stage([("check", code_of[r], c) for r, c, _ in eqs.flight_conditions], "_t",
                    lines, checks, backend="jax")
    # a take-off that fails is not flown (t_end 0 ends the integration at once)
    lines += ["    _ok = " + " & ".join(name for _, name in checks),
              f"    _status, T, _y = _integrate(lambda _v: _jax_flow(*_v, {', '.join(ps)}), "
              f"lambda _v: _jax_guard(*_v, {', '.join(us + ps)}), "
              f"jax.numpy.stack(({', '.join(xs)},)) + _zero, "
              "jax.numpy.where(_ok, max_flight_time + _zero, 0.0))",
              f"    _c{len(checks)} = _status == 1"]
    checks.append((code_of[eqs.no_impact_reason], f"_c{len(checks)}"))
    lines += [f"    {v} = _y[{i}]" for i, v in enumerate(xs)]
    landing = [("check", code_of[r], c) for r, c, _ in eqs.landing_conditions]
    gen.batch_stage([*landing, ("finite", nf, list(x))], "_l", lines, checks, backend="jax")
    lines += [f"    _m{i} = {v}" for i, v in enumerate(xs)]
    impact = [("check", code_of[r], c) for r, c, _ in eqs.impact_conditions]
    _impact_and_return(gen, [*impact, ("finite", nf, list(eqs.impact_map))], lines, checks, n)
    pieces.append(_function(lines))
    return "\n\n\n".join(pieces) + "\n"
