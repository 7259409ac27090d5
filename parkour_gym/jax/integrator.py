"""An integrated flight in JAX: :func:`parkour_gym.codegen.integrator.integrate` (DOP853 with
event location) without Python branches on values.

The same tableau, step-size control, first step and Illinois location on the 7th-order dense
output as the compiled integrator, each decision computed and one outcome selected with
``jnp.where``, the step loop and the location loop as ``lax.while_loop``, so the flight traces
under ``jit``, ``vmap`` and ``lax.scan`` (under ``vmap`` a batch runs until its longest flight
ends). The same accepted steps, so a flight ends within rounding of the compiled one's. The
tolerances are the compiled integrator's (``rtol 1e-11``, ``atol 1e-12``) in float64; in float32
(``jax_enable_x64`` off) they are raised to 64 rounding errors of the dtype, which float32 can
resolve. Only the state is integrated (no variational equation: the JAX environments need the
step, not its derivatives).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from parkour_gym.codegen import integrator as _ref

_N = _ref._RK_N_STAGES  # 12 stages; stage 12 is the next step's first (FSAL)
_EXTENDED = _ref._RK_N_STAGES_EXTENDED  # 16 with the dense output's three
_POWER = _ref._RK_INTERPOLATOR_POWER

#: The running status of the step loop (the finished ones are the compiled integrator's).
_RUNNING = 2


def _combination(row, K, count):
    """``sum_j row[j] K[j]`` over the nonzero ``row[:count]``, in the compiled step's order."""
    total = None
    for j in range(count):
        c = float(row[j])
        if c != 0.0:
            term = c * K[j]
            total = term if total is None else total + term
    return total


#: The stages' rows, ``(16, 16)``: stage ``s`` is flown from ``y + h sum_j ROWS[s, j] K[j]``;
#: the tableau's rows, but row 12 (the FSAL stage, the field at the step's end) is ``B``'s.
_ROWS = np.array(_ref._RK_A, dtype=float)
_ROWS[_N] = 0.0
_ROWS[_N, :_N] = _ref._RK_B


def _stages(f, y, h, K, first, last):
    """``K (16, n)`` with the stages ``first..last - 1`` of the step ``h`` from ``y`` set, in a
    ``lax.fori_loop`` (the field ``f`` traced once): each stage's combination sums the nonzero
    terms of its row in the compiled step's order (:func:`_combination`; a zero term is left
    out, not added), so the same floats."""
    rows = jnp.asarray(_ROWS, dtype=y.dtype)

    def stage(s, K):
        total = jnp.zeros_like(y)
        for j in range(last - 1):
            c = rows[s, j]
            total = jnp.where(c != 0.0, total + c * K[j], total)
        return K.at[s].set(f(y + h * total))

    return jax.lax.fori_loop(first, last, stage, K)


def _tolerances(dtype):
    eps = float(jnp.finfo(dtype).eps)
    return max(_ref._RTOL, 64.0 * eps), max(_ref._ATOL, 64.0 * eps), eps


def _initial_step(f, y, f0, t_end, rtol, atol):
    """:func:`parkour_gym.codegen.integrator._initial_step` (Hairer's estimate for order 7)."""
    size = y.shape[0]
    scale = atol + jnp.abs(y) * rtol
    d0 = jnp.sqrt(jnp.sum((y / scale) ** 2) / size)
    d1 = jnp.sqrt(jnp.sum((f0 / scale) ** 2) / size)
    h0 = jnp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / d1)
    h0 = jnp.minimum(h0, t_end)
    f1 = f(y + h0 * f0)
    d2 = jnp.sqrt(jnp.sum(((f1 - f0) / scale) ** 2) / size) / h0
    h1 = jnp.where((d1 <= 1e-15) & (d2 <= 1e-15), jnp.maximum(1e-6, h0 * 1e-3),
                   (0.01 / jnp.maximum(d1, d2)) ** (1.0 / 8.0))
    return jnp.where(t_end == 0.0, 0.0, jnp.minimum(jnp.minimum(100.0 * h0, h1), t_end))


def _error_norm(K, h, y, y_new, rtol, atol):
    """The step's scaled error (accepted below 1), as the compiled ``_error_norm``."""
    scale = atol + jnp.maximum(jnp.abs(y), jnp.abs(y_new)) * rtol
    e5 = _combination(_ref._RK_E5, K, _N + 1) / scale
    e3 = _combination(_ref._RK_E3, K, _N + 1) / scale
    err5, err3 = jnp.sum(e5 * e5), jnp.sum(e3 * e3)
    zero = (err5 == 0.0) & (err3 == 0.0)
    norm = jnp.abs(h) * err5 / jnp.sqrt(jnp.where(zero, 1.0, (err5 + 0.01 * err3) * y.shape[0]))
    return jnp.where(zero, 0.0, norm)


def _interpolate(F, y, x):
    """The dense output at the step fraction ``x`` (``F`` the 7 coefficient rows)."""
    value = jnp.zeros_like(y)
    for r in range(_POWER - 1, -1, -1):
        value = value + F[r]
        value = value * (x if (_POWER - 1 - r) % 2 == 0 else 1.0 - x)
    return y + value


def integrate(f, g, y0, t_end):
    """``y' = f(y)`` from ``y0`` at ``t = 0`` to the guard ``g``'s first crossing from ``< 0`` to
    ``>= 0`` within ``t_end``.

    Args:
        f: the vector field, ``(n,) -> (n,)``.
        g: the guard, ``(n,) -> ()`` (negative in flight, 0 at the impact).
        y0: the take-off state, ``(n,)``.
        t_end: the longest flight (time; 0, or NaN, ends at once with status 0).

    Returns:
        ``(status, t, y)`` as the compiled integrator's: 1, the crossing at ``t`` with ``y`` the
        state there on the dense output; 0, ``t_end`` reached without one; -1, the step size
        fell below the rounding of ``t``.
    """
    rtol, atol, eps = _tolerances(y0.dtype)
    f0 = f(y0)
    h_abs = _initial_step(f, y0, f0, t_end, rtol, atol)
    zero = jnp.zeros_like(t_end)
    K_empty = jnp.zeros((_EXTENDED, *y0.shape), y0.dtype)
    g0 = g(y0)
    start = (zero, y0, f0, h_abs, jnp.zeros((), bool), g0,
             jnp.where(zero < t_end, _RUNNING, 0).astype(jnp.int32), K_empty, y0, zero, g0)

    def running(c):
        return c[6] == _RUNNING

    def step(c):
        t, y, fy, h_abs, rejected, g_old, _, _, _, _, _ = c
        t_fixed = jax.lax.stop_gradient(t)
        min_step = 10.0 * (jnp.nextafter(t_fixed, jnp.inf) - t_fixed)
        h_abs = jnp.where(~rejected & ~(h_abs >= min_step), min_step, h_abs)
        fail = ~(h_abs >= min_step)
        t_new = jnp.minimum(t + h_abs, t_end)
        h = t_new - t
        K = _stages(f, y, h, jnp.zeros((_EXTENDED, *y.shape), y.dtype).at[0].set(fy), 1, _N + 1)
        y_new = y + h * _combination(_ref._RK_B, K, _N)
        error = _error_norm(K, h, y, y_new, rtol, atol)
        accept = error < 1.0
        grow = error ** _ref._ERROR_EXPONENT
        factor = jnp.where(error == 0.0, _ref._MAX_FACTOR,
                           jnp.minimum(_ref._MAX_FACTOR, _ref._SAFETY * grow))
        factor = jnp.where(rejected, jnp.minimum(1.0, factor), factor)
        shrink = _ref._SAFETY * grow
        factor = jnp.where(accept, factor, jnp.where(shrink > _ref._MIN_FACTOR, shrink,
                                                     _ref._MIN_FACTOR))
        g_new = g(y_new)
        crossed = ~fail & accept & (g_old < 0.0) & (0.0 <= g_new)
        advance = ~fail & accept & ~crossed
        status = jnp.where(fail, -1, jnp.where(crossed, 1, jnp.where(
            advance & ~(t_new < t_end), 0, _RUNNING))).astype(jnp.int32)
        keep = ~advance
        return (jnp.where(keep, t, t_new), jnp.where(keep, y, y_new),
                jnp.where(keep, fy, K[_N]), h * factor, ~accept, jnp.where(keep, g_old, g_new),
                status, K, y_new, h, g_new)

    t, y, _, _, _, g_old, status, K, y_new, h, g_new = jax.lax.while_loop(running, step, start)

    # The crossing on the crossing step's dense output (three more stages).
    K = _stages(f, y, h, K, _N + 1, _EXTENDED)
    dy = y_new - y
    F = [dy, h * K[0] - dy, 2.0 * dy - h * (K[_N] + K[0])]
    F += [h * _combination(_ref._RK_D[r], K, _EXTENDED) for r in range(_POWER - 3)]
    safe_h = jnp.where(status == 1, h, 1.0)

    def unsettled(c):
        i, lo, hi, _, _, _, done = c
        return (i < 200) & ~done

    def locate(c):
        i, lo, hi, f_lo, f_hi, side, _ = c
        narrow = hi - lo <= 4.0 * eps * jnp.abs(hi)
        tt = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        outside = ~((lo < tt) & (tt < hi))
        tt = jnp.where(outside, 0.5 * (lo + hi), tt)
        stop = narrow | (outside & ~((lo < tt) & (tt < hi)))
        value = g(_interpolate(F, y, (tt - t) / safe_h))
        up = value >= 0.0
        f_lo_up = jnp.where(side == 1, 0.5 * f_lo, f_lo)  # Illinois: halve the end kept twice
        f_hi_down = jnp.where(side == -1, 0.5 * f_hi, f_hi)
        new = (jnp.where(up, lo, tt), jnp.where(up, tt, hi), jnp.where(up, f_lo_up, value),
               jnp.where(up, value, f_hi_down), jnp.where(up, 1, -1).astype(jnp.int32))
        old = (lo, hi, f_lo, f_hi, side)
        lo, hi, f_lo, f_hi, side = (jnp.where(stop, o, v) for o, v in zip(old, new, strict=True))
        return i + 1, lo, hi, f_lo, f_hi, side, stop | (up & (value == 0.0))

    _, _, hi, _, _, _, _ = jax.lax.while_loop(
        unsettled, locate, (jnp.int32(0), t, t + h, g_old, g_new, jnp.int32(0), status != 1))
    at = _interpolate(F, y, (hi - t) / safe_h)
    return status, jnp.where(status == 1, hi, t), jnp.where(status == 1, at, y)
