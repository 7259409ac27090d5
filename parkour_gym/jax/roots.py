"""The first crossing of a polynomial guard in JAX: :func:`parkour_gym.codegen.roots.first_crossing`
and :func:`~parkour_gym.codegen.roots.first_crossing_quadratic` without Python branches on values.

The same operations in the same order as the numpy and numba functions (a quadratic's monotone
pieces split at the vertex, the stable quadratic formula, then the first float with ``p >= 0``,
by stepping up float by float and bisecting where that takes long; a higher degree's pieces
from the roots of each derivative in turn, each root by safeguarded Newton), each branch
computed and one selected with ``jnp.where``, and the loops as ``lax.while_loop``, so it traces under ``jit``
and ``vmap``. Scalars in, a scalar out; NaN where the guard is not crossed in ``(0, t_max]``.
"""

from __future__ import annotations

import functools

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


def _horner(c, t):
    """``p(t)`` and ``p'(t)`` of the coefficients ``c`` (a sequence, highest power first)."""
    value, rate = c[0] + 0.0 * t, 0.0 * t
    for cj in c[1:]:
        rate = rate * t + value
        value = value * t + cj
    return value, rate


#: The modes of :func:`_refine`'s iteration: iterating, converged to rounding, ended at ``hi``.
_RUN, _POLISH, _HI = 0, 1, 2


def _refine(c, lo, hi, f_lo, f_hi, enabled):
    """:func:`parkour_gym.codegen.roots._refine`: :func:`refine` of the polynomial ``p``
    (coefficients ``c``, highest first)."""
    return refine(lambda t: _horner(c, t), lambda t: _horner(c, t)[0], lo, hi, f_lo, f_hi, enabled)


def refine(value_rate, value_at, lo, hi, f_lo, f_hi, enabled):
    """The root of ``g`` on ``[lo, hi]`` with ``f_lo < 0 <= f_hi``, ``g`` monotone there, by
    bisection safeguarding Newton's steps, then up to 16 floats upward to the first with
    ``g >= 0``; the bracket's upper end otherwise. ``value_rate(t) -> (g(t), g'(t))`` and
    ``value_at(t) -> g(t)`` take and give arrays of the rows' shape (a polynomial's,
    :func:`_refine`; a smooth guard's, :mod:`parkour_gym.jax.smooth_roots`). Rows where
    ``enabled`` is false return ``hi`` at once."""

    def iterating(k):
        return (k[0] < 200) & (k[5] == _RUN)

    def newton(k):
        i, lo, hi, t, _, _ = k
        outside = ~((lo < t) & (t < hi))
        t = jnp.where(outside, 0.5 * (lo + hi), t)
        give_up = outside & ~((lo < t) & (t < hi))
        value, rate = value_rate(t)
        up = value >= 0.0
        step = jnp.where(rate != 0.0, value / jnp.where(rate != 0.0, rate, 1.0), jnp.inf)
        converged = jnp.abs(step) <= 4.0e-16 * jnp.abs(t)
        mode = jnp.where(give_up, _HI, jnp.where(converged, _POLISH, _RUN)).astype(jnp.int32)
        lo = jnp.where(give_up | up, lo, t)
        hi = jnp.where(~give_up & up, t, hi)
        return i + 1, lo, hi, jnp.where(give_up | converged, t, t - step), value, mode

    t0 = hi - f_hi * (hi - lo) / (f_hi - f_lo)
    start = (jnp.int32(0), lo, hi, t0, f_hi, jnp.where(enabled, _RUN, _HI).astype(jnp.int32))
    _, lo, hi, t, value, mode = jax.lax.while_loop(iterating, newton, start)

    def polishing(k):
        return (k[0] < 16) & ~k[4]

    def upward(k):
        j, t, value, out, _ = k
        hit = value >= 0.0
        t_up = jnp.nextafter(t, jnp.inf)
        over = ~hit & (t_up >= hi)
        done = hit | over
        out = jnp.where(hit, t, jnp.where(over, hi, out))
        value = jnp.where(done, value, value_at(t_up))
        return j + 1, jnp.where(done, t, t_up), value, out, done

    _, _, _, out, _ = jax.lax.while_loop(polishing, upward,
                                         (jnp.int32(0), t, value, hi, mode != _POLISH))
    return out


def first_crossing(c, t_max):
    """:func:`parkour_gym.codegen.roots.first_crossing` of the coefficients ``c`` (a sequence of
    ``d + 1`` scalars, highest power first, ``d >= 1`` fixed when traced): the first ``t`` in
    ``(0, t_max]`` where the polynomial goes from ``< 0`` to ``>= 0``, NaN where there is none.

    The same monotone pieces (the roots of each derivative in turn, from the linear one up),
    each piece's root by the same safeguarded Newton iteration; the breakpoints are a fixed
    number of slots, those not found at ``t_max``. A leading coefficient that is 0 at run time
    keeps the degree (the same polynomial: its pieces are still monotone, and the crossing is
    the same float to rounding); degrees up to 2 are :func:`first_crossing_quadratic`."""
    d = len(c) - 1
    if d <= 2:
        padded = [0.0] * (2 - d) + list(c)
        return first_crossing_quadratic(*padded, t_max)
    c = [jnp.asarray(v) + 0.0 * t_max for v in c]
    D = [c]
    for k in range(1, d):
        D.append([D[k - 1][j] * (d - k + 1 - j) for j in range(d - k + 1)])
    zero = 0.0 * t_max
    points = [zero, t_max]
    for k in range(d - 1, 0, -1):
        found, last = [zero], zero
        for a, b in zip(points[:-1], points[1:], strict=True):
            fa, fb = _horner(D[k], a)[0], _horner(D[k], b)[0]
            change = ~((fa == 0.0) | (fb == 0.0) | ((fa < 0.0) == (fb < 0.0)))
            sign = jnp.where(fa < 0.0, 1.0, -1.0)  # oriented so that p rises on the piece
            r = _refine([sign * v for v in D[k]], a, b, sign * fa, sign * fb, change)
            ok = change & (last < r) & (r < t_max)
            found.append(jnp.where(ok, r, t_max))
            last = jnp.where(ok, r, last)
        points = list(jnp.sort(jnp.stack([*found, t_max])))
    f = [_horner(D[0], p)[0] for p in points]
    lo, hi, f_lo, f_hi, rising = zero, t_max, zero, zero, jnp.zeros(t_max.shape, bool)
    for i in reversed(range(len(points) - 1)):  # the first rising piece is selected last
        here = (f[i] < 0.0) & (0.0 <= f[i + 1])
        lo, hi = jnp.where(here, points[i], lo), jnp.where(here, points[i + 1], hi)
        f_lo, f_hi = jnp.where(here, f[i], f_lo), jnp.where(here, f[i + 1], f_hi)
        rising = rising | here
    constant = functools.reduce(jnp.logical_and, [v == 0.0 for v in c[:-1]])
    ok = rising & (t_max > 0.0) & ~constant
    r = _refine(D[0], jnp.where(ok, lo, 0.0), jnp.where(ok, hi, 1.0), jnp.where(ok, f_lo, -1.0),
                jnp.where(ok, f_hi, 1.0), ok)
    return jnp.where(ok, r, jnp.nan)
