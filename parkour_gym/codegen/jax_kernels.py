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

Closed-form flights and guard-only flights whose guard along the flight is a polynomial of
degree at most 2 in ``t`` (every ballistic flight with a guard of degree 1 in the state: the
shipped twins, the hopper) have the kernel; the module's ``JAX_STEP`` says whether it does.
Higher degrees and integrated flights (``Equations.flow``) do not yet: their root search and
integrator are loops with data-dependent trip counts, not printed for JAX.
"""

from __future__ import annotations


def jax_supported(d) -> bool:
    """Whether the :class:`~parkour_gym.codegen.derivation.Derivation` ``d`` has the kernel."""
    return not d.guard_only or (d.guard_coefficients is not None and len(d.guard_coefficients) <= 3)


def jax_source(d, gen) -> str:
    """``JAX_STEP`` and, where :func:`jax_supported`, ``step_checked_jax`` of ``d`` (``gen`` its
    :class:`~parkour_gym.codegen.printers.Writer`)."""
    if not jax_supported(d):
        return ("JAX_STEP = False\nJAX_UNSUPPORTED = 'its guard along the flight is a polynomial "
                "of degree above 2 in t'\n")
    x, u, params, n = d.x, d.u, d.params, d.n
    nf = d.code_of["non_finite_input"]
    args = [str(v) for v in x + u + params]
    lines = [f"def step_checked_jax({', '.join(args)}):", "    import jax.numpy", ""]
    if d.guard_only:
        lines.append("    from parkour_gym.jax.roots import first_crossing_quadratic as "
                     "_first_crossing_quadratic")
    lines.append(f"    _zero = jax.numpy.zeros_like({args[0]})")
    finite = " & ".join(f"jax.numpy.isfinite({v})" for v in x + u)
    lines.append(f"    _in = {finite}")
    checks = [(nf, "_in")]
    xm = gen.batch_stage(d.flight_items(), "_f", lines, checks, backend="jax")
    lines += [f"    _m{i} = {e}" for i, e in enumerate(xm)]
    lines += [f"    {v} = _m{i}" for i, v in enumerate(x)]
    xp = gen.batch_stage(d.impact_items(), "_i", lines, checks, backend="jax")
    lines += [f"    _p{i} = {e}" for i, e in enumerate(xp)]
    lines.append("    code = jax.numpy.zeros((), dtype=jax.numpy.int32)")
    for c, name in reversed(checks):  # the first failed condition's code is set last
        lines.append(f"    code = jax.numpy.where({name}, code, {c})")
    lines.append("    return (code, T + _zero, jax.numpy.stack((" + ", ".join(
        f"_m{i}" for i in range(n)) + ",)), jax.numpy.stack((" + ", ".join(
        f"_p{i}" for i in range(n)) + ",)))")
    if any("functools." in line for line in lines):  # sympy prints Max and Min as reduce
        lines.insert(1, "    import functools")
    return "JAX_STEP = True\n\n\n" + "\n".join(lines) + "\n"
