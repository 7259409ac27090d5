"""The exact impact time of a guard that is a polynomial in the flight time.

A guard-only flight (``Equations.guard`` without a duration) reaches its impact at the first
``t`` in ``(0, t_max]`` where the guard along the flight, ``g(t)``, crosses from negative to
``>= 0`` (negative in flight, 0 at the impact; a flight may start on the surface, as a hop starts
on its stone). For every ballistic flight with a polynomial guard ``g`` is a polynomial in ``t``,
and :func:`first_crossing` finds that crossing without sampling: the real roots of ``g'``, found
the same way from ``g''`` and so on down to a linear polynomial, split ``[0, t_max]`` into pieces
on which ``g`` is monotone, so each piece holds at most one crossing and no sign change can hide
between two evaluations; the crossing is then refined by a safeguarded Newton iteration to the
nearest floating-point numbers.

The functions use only floats, loops and one array, so the same source runs as plain Python (the
numpy kernels) and compiled by numba (the generated modules copy it; see
:func:`parkour_gym.codegen.numba_kernels.numba_source`).

>>> round(float(first_crossing(numpy.array([4.905, -0.05, -1e-12]), 3.0)), 9)  # rising at 0.05 m/s
0.01019368
>>> math.isnan(first_crossing(numpy.array([1.0, 0.0, 1.0]), 3.0))  # never negative
True
"""

import math

import numpy


def _horner(c, s, deg, t):
    """``p(t)`` and ``p'(t)`` of the polynomial ``c[s:s + deg + 1]`` (highest power first)."""
    value = c[s]
    rate = 0.0
    for j in range(s + 1, s + deg + 1):
        rate = rate * t + value
        value = value * t + c[j]
    return value, rate


def _refine(c, s, deg, lo, hi, f_lo, f_hi):
    """The root of ``p`` on ``[lo, hi]``, where ``p`` is monotone with ``f_lo < 0 <= f_hi`` after
    the sign is taken so (the caller passes ``c`` already oriented): bisection safeguarding
    Newton's steps, until the bracket is two adjacent floats or a step is below rounding.
    Returns the bracket's upper end (``p >= 0`` there)."""
    t = hi - f_hi * (hi - lo) / (f_hi - f_lo)
    for _ in range(200):
        if not lo < t < hi:
            t = 0.5 * (lo + hi)
            if not lo < t < hi:
                return hi
        value, rate = _horner(c, s, deg, t)
        if value >= 0.0:
            hi = t
        else:
            lo = t
        step = value / rate if rate != 0.0 else math.inf
        if abs(step) <= 4.0e-16 * abs(t):
            # Newton has converged to rounding: the root is t or a few floats above it.
            for _ in range(16):
                if value >= 0.0:
                    return t
                t = numpy.nextafter(t, math.inf)
                if t >= hi:
                    return hi
                value = _horner(c, s, deg, t)[0]
            return hi
        t = t - step
    return hi


def _quadratic(a, b, c, t):
    return (a * t + b) * t + c


def _polish(a, b, c, t, lo, hi):
    """The crossing of ``a t^2 + b t + c`` on ``[lo, hi]`` (``p(lo) < 0 <= p(hi)``) from its
    estimate ``t`` (the quadratic formula's, correct to a few floats): ``t`` if ``p(t) >= 0``,
    else moved up float by float to the first with ``p >= 0``; bisected if that takes long."""
    t = min(max(t, lo), hi)
    for _ in range(16):
        if _quadratic(a, b, c, t) >= 0.0:
            return t
        t = numpy.nextafter(t, math.inf)
        if t >= hi:
            return hi
    for _ in range(1100):  # the estimate was off (rounding near a double root): bisect
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            return hi
        if _quadratic(a, b, c, mid) >= 0.0:
            hi = mid
        else:
            lo = mid
    return hi


def first_crossing_quadratic(a, b, c, t_max):
    """:func:`first_crossing` of ``a t^2 + b t + c`` (``a`` may be 0) on scalars, no array: the
    monotone pieces split at the vertex, the root of the rising piece from the stable quadratic
    formula, moved to the first float with ``p >= 0`` (every ballistic flight's guard of degree
    1 in the state is such a quadratic)."""
    if not t_max > 0.0:
        return math.nan
    if a == 0.0:
        if not (b > 0.0 and c < 0.0):
            return math.nan  # constant or falling, or not below at take-off
        r = -c / b
        return _polish(a, b, c, r, 0.0, t_max) if r <= t_max else math.nan
    vertex = -b / (2.0 * a)
    lo, f_lo = 0.0, c
    for piece in range(2):
        hi = vertex if piece == 0 and 0.0 < vertex < t_max else t_max
        f_hi = _quadratic(a, b, c, hi)
        if f_lo < 0.0 <= f_hi:
            disc = b * b - 4.0 * a * c
            r = 0.5 * (lo + hi)
            if disc >= 0.0:
                q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
                r1, r2 = q / a, (c / q if q != 0.0 else q / a)
                r = r1 if lo <= r1 <= hi else r2
            return _polish(a, b, c, r, lo, hi)
        if hi == t_max:
            break
        lo, f_lo = hi, f_hi
    return math.nan


def first_crossing(c, t_max):
    """The first ``t`` in ``(0, t_max]`` where ``p(t) = sum_j c[j] t^(d - j)`` goes from ``< 0`` to
    ``>= 0``; NaN when there is none.

    Args:
        c: the coefficients, highest power first (``numpy.polyval``'s order), a float64 array
            of length ``d + 1``; leading zeros are dropped.
        t_max: the end of the search, > 0.

    Returns:
        The crossing to floating-point precision (``p >= 0`` there, ``p < 0`` just before).
    """
    d = len(c) - 1
    s = 0
    while s < d and c[s] == 0.0:
        s += 1
    d -= s
    if d == 0 or not t_max > 0.0:
        return math.nan
    if d <= 2:
        return first_crossing_quadratic(c[s] if d == 2 else 0.0, c[s + d - 1], c[s + d], t_max)
    # D[k]: the k-th derivative's coefficients, highest first, in D[k, 0 : d - k + 1].
    D = numpy.zeros((d, d + 1))
    for j in range(d + 1):
        D[0, j] = c[s + j]
    for k in range(1, d):
        for j in range(d - k + 1):
            D[k, j] = D[k - 1, j] * (d - k + 1 - j)
    # Breakpoints on [0, t_max] between which D[k] is monotone: start from the linear D[d - 1]
    # (monotone everywhere) and add the roots of each derivative in turn.
    points = numpy.empty(d + 1)
    points[0], points[1] = 0.0, t_max
    count = 2
    found = numpy.empty(d + 1)
    for k in range(d - 1, 0, -1):
        deg = d - k
        found[0] = 0.0
        new = 1
        for i in range(count - 1):
            a, b = points[i], points[i + 1]
            fa = _horner(D[k], 0, deg, a)[0]
            fb = _horner(D[k], 0, deg, b)[0]
            if fa == 0.0 or fb == 0.0 or (fa < 0.0) == (fb < 0.0):
                continue  # no interior sign change (an end root is a breakpoint already)
            if fa < 0.0:
                r = _refine(D[k], 0, deg, a, b, fa, fb)
            else:
                neg = -D[k]
                r = _refine(neg, 0, deg, a, b, -fa, -fb)
            if found[new - 1] < r < t_max:
                found[new] = r
                new += 1
        found[new] = t_max
        count = new + 1
        for i in range(count):
            points[i] = found[i]
    # The first piece on which p rises from < 0 to >= 0.
    f_a = _horner(D[0], 0, d, points[0])[0]
    for i in range(count - 1):
        b = points[i + 1]
        f_b = _horner(D[0], 0, d, b)[0]
        if f_a < 0.0 <= f_b:
            return _refine(D[0], 0, d, points[i], b, f_a, f_b)
        f_a = f_b
    return math.nan
