"""The first crossing of a quadratic guard in JAX: :func:`parkour_gym.codegen.roots.first_crossing_quadratic`
without Python branches on values.

The same operations in the same order as the numpy and numba function (the monotone pieces
split at the vertex, the stable quadratic formula, then the first float with ``p >= 0``, by
stepping up float by float and bisecting where that takes long), each branch computed and one
selected with ``jnp.where``, and the loops as ``lax.while_loop``, so it traces under ``jit``
and ``vmap``. Scalars in, a scalar out; NaN where the guard is not crossed in ``(0, t_max]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _quadratic(a, b, c, t):
    return (a * t + b) * t + c


def _polish(a, b, c, t, lo, hi):
    """:func:`parkour_gym.codegen.roots._polish`: the first float at or above ``t`` in
    ``[lo, hi]`` with ``p >= 0`` (16 float steps, then bisection)."""
    t = jnp.minimum(jnp.maximum(t, lo), hi)

    def step_cond(carry):
        i, _, done, _ = carry
        return (i < 16) & ~done

    def step_body(carry):
        i, t, done, out = carry
        hit = _quadratic(a, b, c, t) >= 0.0
        out = jnp.where(hit, t, out)
        up = jnp.nextafter(t, jnp.inf)
        over = ~hit & (up >= hi)
        out = jnp.where(over, hi, out)
        return i + 1, jnp.where(hit | over, t, up), hit | over, out

    _, _, done, out = jax.lax.while_loop(step_cond, step_body, (0, t, jnp.zeros((), bool), hi))

    def bisect_cond(carry):
        j, _, _, stop = carry
        return (j < 1100) & ~stop

    def bisect_body(carry):
        j, lo, hi, _ = carry
        mid = 0.5 * (lo + hi)
        stop = ~((lo < mid) & (mid < hi))
        up = _quadratic(a, b, c, mid) >= 0.0
        return (j + 1, jnp.where(stop | up, lo, mid), jnp.where(~stop & up, mid, hi), stop)

    _, _, hi_end, _ = jax.lax.while_loop(bisect_cond, bisect_body, (0, lo, hi, done))
    return jnp.where(done, out, hi_end)


def first_crossing_quadratic(a, b, c, t_max):
    """The first ``t`` in ``(0, t_max]`` where ``a t^2 + b t + c`` goes from ``< 0`` to ``>= 0``
    (``a`` may be 0), NaN where there is none."""
    a, b, c, t_max = jnp.broadcast_arrays(*(jnp.asarray(v) for v in (a, b, c, t_max)))
    nan = jnp.full_like(t_max, jnp.nan)
    # a == 0: a line, rising from below
    line_ok = (b > 0.0) & (c < 0.0)
    r_line = -c / b
    line_ok = line_ok & (r_line <= t_max)
    # a != 0: the piece [0, vertex or t_max], then [vertex, t_max]
    vertex = -b / (2.0 * a)
    split = (0.0 < vertex) & (vertex < t_max)
    hi0 = jnp.where(split, vertex, t_max)
    f_hi0 = _quadratic(a, b, c, hi0)
    first = (c < 0.0) & (0.0 <= f_hi0)
    f_t = _quadratic(a, b, c, t_max)
    second = ~first & split & (f_hi0 < 0.0) & (0.0 <= f_t)
    lo = jnp.where(first, 0.0, hi0)
    hi = jnp.where(first, hi0, t_max)
    disc = b * b - 4.0 * a * c
    q = -0.5 * (b + jnp.copysign(jnp.sqrt(jnp.maximum(disc, 0.0)), b))
    r1 = q / a
    r2 = jnp.where(q != 0.0, c / q, q / a)
    r_quad = jnp.where(disc >= 0.0, jnp.where((lo <= r1) & (r1 <= hi), r1, r2), 0.5 * (lo + hi))
    quad_ok = first | second
    is_line = a == 0.0
    ok = (t_max > 0.0) & jnp.where(is_line, line_ok, quad_ok)
    r = jnp.where(is_line, r_line, r_quad)
    lo = jnp.where(is_line, 0.0, lo)
    hi = jnp.where(is_line, t_max, hi)
    safe = jnp.where(ok, r, 0.0), jnp.where(ok, lo, 0.0), jnp.where(ok, hi, 1.0)
    return jnp.where(ok, _polish(a, b, c, *safe), nan)
