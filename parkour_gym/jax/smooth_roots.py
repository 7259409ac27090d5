"""The certified first crossing of a smooth guard in JAX:
:func:`parkour_gym.codegen.smooth_roots.first_crossing_smooth` without Python branches on values.

The same pieces in the same order (bisection of ``[0, t_max]``, leftmost first, each piece
certified by the enclosure of the guard's rate), the stack of pieces a fixed-size array, the
loops ``lax.while_loop``, each branch computed and one selected with ``jnp.where``; so it traces
under ``jit`` and ``vmap``. ``g_value(t)``, ``g_rate(t)`` and ``g_bounds(lo, hi) -> (r_lo,
r_hi)`` close over the flight's arguments. Scalars in, a scalar out; NaN where the guard is not
crossed in ``(0, t_max]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from parkour_gym.codegen.smooth_roots import DEPTH, PIECES
from parkour_gym.jax.roots import refine as refine_root

#: What a piece decided: go on, a bracket to refine, a crossing at the bracket's end, none.
_GO, _BRACKET, _END, _NONE = 0, 1, 2, 3


def _no_sign_change(f_lo, f_hi, r_lo, r_hi, width):
    below = (f_lo < 0.0) & (f_hi < 0.0)
    above = (f_lo >= 0.0) & (f_hi >= 0.0)
    s_below = (f_hi - f_lo - r_lo * width) / (r_hi - r_lo)
    s_above = (f_hi - f_lo - r_hi * width) / (r_lo - r_hi)
    return (below & (f_lo + r_hi * s_below < 0.0)) | (above & (f_lo + r_lo * s_above >= 0.0))


def first_crossing_smooth(g_value, g_rate, g_bounds, t_max):
    """The first ``t`` in ``(0, t_max]`` where ``g_value`` goes from ``< 0`` to ``>= 0``, NaN
    where there is none (or the search gave up after ``PIECES`` pieces)."""
    t_max = jnp.asarray(t_max) + 0.0
    zero = 0.0 * t_max
    empty = jnp.zeros(DEPTH, t_max.dtype)
    stack = (empty.at[0].set(zero), empty.at[0].set(t_max), empty.at[0].set(g_value(zero)),
             empty.at[0].set(g_value(t_max)))
    decided = jnp.where(t_max > 0.0, _GO, _NONE).astype(jnp.int32)

    def cond(k):
        return (k[0] < PIECES) & (k[2] == _GO)

    def body(k):
        i, count, _, stack, _ = k
        empty_stack = count == 0
        top = jnp.maximum(count - 1, 0)
        lo, hi, f_lo, f_hi = (s[top] for s in stack)
        r_lo, r_hi = g_bounds(lo, hi)
        rising = (f_lo < 0.0) & (0.0 <= f_hi)
        monotone = r_lo >= 0.0
        skip = ~monotone & ((r_hi <= 0.0) | _no_sign_change(f_lo, f_hi, r_lo, r_hi, hi - lo))
        mid = 0.5 * (lo + hi)
        tiny = ~((lo < mid) & (mid < hi)) | (count + 1 > DEPTH)
        split = ~monotone & ~skip & ~tiny
        mode = jnp.where(monotone & rising, _BRACKET,
                         jnp.where(~monotone & ~skip & tiny & rising, _END, _GO))
        mode = jnp.where(empty_stack, _NONE, mode).astype(jnp.int32)
        f_mid = g_value(mid)
        go = split & ~empty_stack
        pushed = tuple(s.at[top].set(jnp.where(go, a, s[top])).at[top + 1].set(
            jnp.where(go, b, s[jnp.minimum(top + 1, DEPTH - 1)]))
            for s, a, b in zip(stack, (mid, hi, f_mid, f_hi), (lo, mid, f_lo, f_mid), strict=True))
        count = jnp.where(empty_stack | (mode != _GO), count,
                          jnp.where(go, count + 1, count - 1))
        bracket = (lo, hi, f_lo, f_hi)
        return i + 1, count, mode, pushed, bracket

    start = (jnp.int32(0), jnp.int32(1), decided, stack, (zero, t_max, zero, zero))
    _, _, mode, _, (lo, hi, f_lo, f_hi) = jax.lax.while_loop(cond, body, start)
    refine = mode == _BRACKET
    r = refine_root(lambda t: (g_value(t), g_rate(t)), g_value, jnp.where(refine, lo, 0.0),
                    jnp.where(refine, hi, 1.0), jnp.where(refine, f_lo, -1.0),
                    jnp.where(refine, f_hi, 1.0), refine)
    return jnp.where(refine, r, jnp.where(mode == _END, hi, jnp.nan))
