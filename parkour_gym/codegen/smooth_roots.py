"""The first crossing of a guard of any smooth form along a closed-form flight, certified.

A guard that is not a polynomial in ``t`` along the flight (the linear inverted pendulum's
``x0 cosh(t/Tc) + Tc v0 sinh(t/Tc) - d``) has no coefficients for
:mod:`parkour_gym.codegen.roots`. :func:`first_crossing_smooth` finds its first crossing from
``< 0`` to ``>= 0`` in ``(0, t_max]`` by bisecting ``[0, t_max]`` into pieces, leftmost first,
until each piece is certified by an *enclosure of the guard's rate* on it, ``[r_lo, r_hi]``
(interval arithmetic on ``g'(t)``, printed from the derivation by
:mod:`parkour_gym.codegen.intervals`):

* ``r_lo >= 0``: ``g`` is nondecreasing on the piece, so it holds a crossing exactly when
  ``g(a) < 0 <= g(b)``, refined by bisection-safeguarded Newton steps to the first float where
  ``g >= 0`` (as the polynomial guards' crossing);
* ``r_hi <= 0``: ``g`` is nonincreasing, no crossing from below;
* both ends negative and the bound ``g(t) <= min(g(a) + r_hi (t - a), g(b) - r_lo (b - t)) < 0``
  (the mean value theorem), or both ends ``>= 0`` and the symmetric lower bound ``>= 0``: no
  sign change inside.

The pieces tile ``[0, t_max]`` and are taken left to right, so the first piece that holds a
crossing holds the first one: **no crossing is missed**, as with the polynomial guards' monotone
pieces, under the assumption that the guard is smooth (finite, with a finite rate) on
``[0, t_max]`` and that its crossings are not tangential to rounding (a touch of ``0`` from
below with ``g' = 0`` is bisected down to adjacent floats and kept only if a float lands on
``g >= 0``). The enclosures are exact in real arithmetic; their floating-point evaluation is
rounded to nearest, not outward, so a rise above ``0`` by less than the guard's rounding
(about 1e-16 of its terms) may be missed. The search gives up after :data:`PIECES` pieces (a
guard that is not finite, or that keeps touching 0, along the flight): NaN, the flight's
``no_impact``. A flight of 1e-9 s is found as one of 10 s: pieces are bisected down to adjacent
floats, or to ``t_max 2^-158`` (:data:`DEPTH`), where they are decided by their ends.

The functions use only floats, loops and arrays, so the same source runs as plain Python (the
numpy kernels) and compiled by numba: the generated modules copy it with the guard's three
functions as globals (:func:`parkour_gym.codegen.numpy_kernels.smooth_roots_source`); here they
are arguments, ``g_value(t, a)``, ``g_rate(t, a)`` and ``g_bounds(lo, hi, a) -> (r_lo, r_hi)``,
``a`` the flight's arguments (state, inputs, parameters) as a tuple.

>>> import math
>>> value = lambda t, a: math.cosh(t) - a[0]
>>> rate = lambda t, a: math.sinh(t)
>>> bounds = lambda lo, hi, a: (math.sinh(lo), math.sinh(hi))
>>> t = first_crossing_smooth(value, rate, bounds, (2.0,), 5.0)
>>> abs(float(t) - math.acosh(2)) < 1e-12
True
"""

import math

import numpy

#: The most pieces one search examines before it gives up (NaN).
PIECES = 20000
#: The deepest bisection: a piece ``t_max 2^-(DEPTH - 2)`` wide (1e-48 of the search) is decided
#: by its ends, as adjacent floats are (the stack of pieces holds at most ``DEPTH``).
DEPTH = 160


def _refine_smooth(g_value, g_rate, a, lo, hi, f_lo, f_hi):
    """The first float of ``[lo, hi]`` where the nondecreasing ``g`` is ``>= 0``, given ``f_lo
    < 0 <= f_hi``: bisection safeguarding Newton's steps until the bracket is two adjacent
    floats or a step is below rounding, then up float by float (as
    :func:`parkour_gym.codegen.roots._refine`)."""
    t = hi - f_hi * (hi - lo) / (f_hi - f_lo)
    for _ in range(200):
        if not lo < t < hi:
            t = 0.5 * (lo + hi)
            if not lo < t < hi:
                return hi
        value = g_value(t, a)
        if value >= 0.0:
            hi = t
        else:
            lo = t
        rate = g_rate(t, a)
        step = value / rate if rate != 0.0 else math.inf
        if abs(step) <= 4.0e-16 * abs(t):
            for _ in range(16):
                if value >= 0.0:
                    return t
                t = numpy.nextafter(t, math.inf)
                if t >= hi:
                    return hi
                value = g_value(t, a)
            return hi
        t = t - step
    return hi


def _no_sign_change(f_lo, f_hi, r_lo, r_hi, width):
    """Whether ``g`` keeps one side of 0 on a piece of ``width`` with end values ``f_lo``,
    ``f_hi`` and rate in ``[r_lo, r_hi]`` (``r_lo < 0 < r_hi``): the larger of the two
    mean-value bounds' meeting point below 0 (both ends negative), or the lower one's at or
    above 0 (both ends ``>= 0``)."""
    if f_lo < 0.0 and f_hi < 0.0:
        s = (f_hi - f_lo - r_lo * width) / (r_hi - r_lo)
        return f_lo + r_hi * s < 0.0
    if f_lo >= 0.0 and f_hi >= 0.0:
        s = (f_hi - f_lo - r_hi * width) / (r_lo - r_hi)
        return f_lo + r_lo * s >= 0.0
    return False


def first_crossing_smooth(g_value, g_rate, g_bounds, a, t_max):
    """The first ``t`` in ``(0, t_max]`` where ``g(t) = g_value(t, a)`` goes from ``< 0`` to
    ``>= 0``, NaN when there is none (or the search gave up).

    Args:
        g_value, g_rate: ``g(t)`` and ``g'(t)`` (floats) of the flight's arguments ``a``.
        g_bounds: ``(lo, hi, a) -> (r_lo, r_hi)``, an enclosure of ``g'`` on ``[lo, hi]``.
        a: the flight's arguments (a tuple of floats).
        t_max: the end of the search, > 0.

    Returns:
        The crossing to floating-point precision (``g >= 0`` there, ``g < 0`` just before).
    """
    if not t_max > 0.0:
        return math.nan
    los = numpy.empty(DEPTH)
    his = numpy.empty(DEPTH)
    f_los = numpy.empty(DEPTH)
    f_his = numpy.empty(DEPTH)
    los[0], his[0] = 0.0, t_max
    f_los[0], f_his[0] = g_value(0.0, a), g_value(t_max, a)
    count = 1
    for _ in range(PIECES):
        if count == 0:
            return math.nan
        count -= 1
        lo, hi, f_lo, f_hi = los[count], his[count], f_los[count], f_his[count]
        r_lo, r_hi = g_bounds(lo, hi, a)
        if r_lo >= 0.0:  # nondecreasing
            if f_lo < 0.0 <= f_hi:
                return _refine_smooth(g_value, g_rate, a, lo, hi, f_lo, f_hi)
            continue
        if r_hi <= 0.0 or _no_sign_change(f_lo, f_hi, r_lo, r_hi, hi - lo):
            continue  # nonincreasing, or on one side of 0 throughout
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi or count + 2 > DEPTH:  # adjacent floats: decide by the ends
            if f_lo < 0.0 <= f_hi:
                return hi
            continue
        f_mid = g_value(mid, a)
        los[count], his[count], f_los[count], f_his[count] = mid, hi, f_mid, f_hi
        los[count + 1], his[count + 1] = lo, mid
        f_los[count + 1], f_his[count + 1] = f_lo, f_mid
        count += 2
    return math.nan
