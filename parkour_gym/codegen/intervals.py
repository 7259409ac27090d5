"""Interval enclosures of a guard's rate along a flight, for :mod:`~parkour_gym.codegen.smooth_roots`.

:func:`interval_lines` prints a sympy expression of the flight time ``t`` as code computing an
enclosure ``[lo, hi]`` of its values for ``t`` in ``[t_lo, t_hi]`` (the other symbols are
numbers): natural interval arithmetic, node by node, so the enclosure holds the true range (in
real arithmetic; rounded to nearest) and shrinks to it as the interval does. Subexpressions free
of ``t`` are printed as plain numbers. Supported in ``t``: sums, products, integer powers,
powers of a nonnegative base, ``exp``, ``log``, ``sqrt``, ``sinh``, ``cosh``, ``tanh``,
``asinh``, ``atan``, ``sin``, ``cos``, ``Abs``; anything else is a one-line ``ValueError``
(:func:`unsupported`) at generation.

The helpers below (``_i*``) take and return floats, NaN-propagating (a NaN bound makes the
piece uncertified, never certified wrongly), with the same source as plain Python and as numba
(copied into the generated modules); :mod:`parkour_gym.jax.intervals` is their JAX twin.
"""

import math

_NAN = math.nan


def _iscale(c, a0, a1):
    """``c [a0, a1]``."""
    if c != c or a0 != a0 or a1 != a1:
        return _NAN, _NAN
    if c >= 0.0:
        return c * a0, c * a1
    return c * a1, c * a0


def _imul(a0, a1, b0, b1):
    """``[a0, a1] [b0, b1]``."""
    p, q, r, s = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    if p != p or q != q or r != r or s != s:
        return _NAN, _NAN
    return min(min(p, q), min(r, s)), max(max(p, q), max(r, s))


def _ipow(a0, a1, n):
    """``[a0, a1] ** n``, ``n`` a nonzero integer (as a float)."""
    if a0 != a0 or a1 != a1:
        return _NAN, _NAN
    if n < 0.0:
        if a0 <= 0.0 <= a1:
            return _NAN, _NAN
        a0, a1 = 1.0 / a1, 1.0 / a0
        n = -n
    p, q = a0**n, a1**n
    if n % 2.0 == 1.0 or a0 >= 0.0:
        return p, q
    if a1 <= 0.0:
        return q, p
    return 0.0, max(p, q)


def _ipowr(a0, a1, e):
    """``[a0, a1] ** e`` for a real exponent ``e`` and a nonnegative base (NaN otherwise)."""
    if a0 != a0 or a1 != a1 or e != e or not (a0 > 0.0 or (a0 == 0.0 and e > 0.0)):
        return _NAN, _NAN
    if e >= 0.0:
        return a0**e, a1**e
    return a1**e, a0**e


def _icosh(a0, a1):
    """``cosh [a0, a1]``: the smallest at 0."""
    if a0 != a0 or a1 != a1:
        return _NAN, _NAN
    if a0 >= 0.0:
        return math.cosh(a0), math.cosh(a1)
    if a1 <= 0.0:
        return math.cosh(a1), math.cosh(a0)
    return 1.0, max(math.cosh(a0), math.cosh(a1))


def _iabs(a0, a1):
    """``|[a0, a1]|``."""
    if a0 != a0 or a1 != a1:
        return _NAN, _NAN
    if a0 >= 0.0:
        return a0, a1
    if a1 <= 0.0:
        return -a1, -a0
    return 0.0, max(-a0, a1)


def _isin(a0, a1):
    """``sin [a0, a1]``: the ends, and 1 or -1 where a peak lies inside."""
    if a0 != a0 or a1 != a1:
        return _NAN, _NAN
    if a1 - a0 >= 2.0 * math.pi:
        return -1.0, 1.0
    s0, s1 = math.sin(a0), math.sin(a1)
    lo, hi = min(s0, s1), max(s0, s1)
    if 0.5 * math.pi + 2.0 * math.pi * math.ceil((a0 - 0.5 * math.pi) / (2.0 * math.pi)) <= a1:
        hi = 1.0
    if -0.5 * math.pi + 2.0 * math.pi * math.ceil((a0 + 0.5 * math.pi) / (2.0 * math.pi)) <= a1:
        lo = -1.0
    return lo, hi


def _icos(a0, a1):
    """``cos [a0, a1]``: the ends, and 1 or -1 where a peak lies inside."""
    if a0 != a0 or a1 != a1:
        return _NAN, _NAN
    if a1 - a0 >= 2.0 * math.pi:
        return -1.0, 1.0
    c0, c1 = math.cos(a0), math.cos(a1)
    lo, hi = min(c0, c1), max(c0, c1)
    if 2.0 * math.pi * math.ceil(a0 / (2.0 * math.pi)) <= a1:
        hi = 1.0
    if math.pi + 2.0 * math.pi * math.ceil((a0 - math.pi) / (2.0 * math.pi)) <= a1:
        lo = -1.0
    return lo, hi


#: The helpers copied into the generated modules (every one, in this order).
HELPERS = (_iscale, _imul, _ipow, _ipowr, _icosh, _iabs, _isin, _icos)

#: Increasing functions of one argument: sympy's name -> (math's, jax.numpy's).
_INCREASING = {"exp": ("exp", "exp"), "log": ("log", "log"), "sinh": ("sinh", "sinh"),
               "tanh": ("tanh", "tanh"), "asinh": ("asinh", "arcsinh"),
               "atan": ("atan", "arctan")}
#: Functions with a helper: sympy's name -> the helper's.
_HELPED = {"cosh": "_icosh", "sin": "_isin", "cos": "_icos", "Abs": "_iabs"}


def unsupported(expr, t) -> list[str]:
    """The names of the operations of ``expr`` in ``t`` that :func:`interval_lines` cannot
    bound (empty: it prints ``expr``)."""
    import sympy as sp

    bad = set()
    for node in sp.preorder_traversal(expr):
        if not node.has(t) or node.is_Symbol or isinstance(node, sp.Add | sp.Mul):
            continue
        if isinstance(node, sp.Pow):
            continue
        name = type(node).__name__
        if name not in _INCREASING and name not in _HELPED:
            bad.add(name)
    return sorted(bad)


def interval_lines(expr, t, t_lo: str, t_hi: str, printer, jax: bool = False):
    """``(lines, lo, hi)``: lines (indented four spaces) computing an enclosure ``[lo, hi]`` of
    ``expr`` over ``t`` in ``[t_lo, t_hi]`` (names of variables); ``printer`` prints the
    subexpressions free of ``t``; ``jax``: ``jax.numpy``'s functions, else :mod:`math`'s."""
    import sympy as sp

    lines: list[str] = []
    names: dict = {}
    lib = "jax.numpy" if jax else "math"

    def point(e):
        return f"({printer.doprint(e)})"

    def pair(e):
        """The names of ``e``'s enclosure, printing its lines first."""
        if e in names:
            return names[e]
        if e == t:
            return t_lo, t_hi
        if isinstance(e, sp.Pow) and e.args[1].has(t):
            return pair(sp.exp(e.args[1] * sp.log(e.args[0])))
        for a in e.args:  # the operands' lines first, then this node's names
            if a.has(t):
                pair(a)
        k = len(names)
        lo, hi = f"_l{k}", f"_h{k}"
        if isinstance(e, sp.Add):
            fixed = [a for a in e.args if not a.has(t)]
            parts = [pair(a) for a in e.args if a.has(t)]
            base = point(sp.Add(*fixed)) + " + " if fixed else ""
            lines.append(f"    {lo} = {base}" + " + ".join(p[0] for p in parts))
            lines.append(f"    {hi} = {base}" + " + ".join(p[1] for p in parts))
        elif isinstance(e, sp.Mul):
            fixed = [a for a in e.args if not a.has(t)]
            parts = [pair(a) for a in e.args if a.has(t)]
            cur = parts[0]
            for j, nxt in enumerate(parts[1:]):
                step = (f"{lo}_{j}", f"{hi}_{j}")
                lines.append(f"    {step[0]}, {step[1]} = _imul({cur[0]}, {cur[1]}, {nxt[0]}, {nxt[1]})")
                cur = step
            scale = point(sp.Mul(*fixed)) if fixed else "1.0"
            lines.append(f"    {lo}, {hi} = _iscale({scale}, {cur[0]}, {cur[1]})")
        elif isinstance(e, sp.Pow):
            base, exponent = e.args
            b = pair(base)
            helper = "_ipow" if exponent.is_integer else "_ipowr"
            power = point(exponent) if jax else f"float{point(exponent)}"
            lines.append(f"    {lo}, {hi} = {helper}({b[0]}, {b[1]}, {power})")
        else:
            name = type(e).__name__
            (a0, a1) = pair(e.args[0])
            if name in _INCREASING:
                f = f"{lib}.{_INCREASING[name][1 if jax else 0]}"
                lines.append(f"    {lo}, {hi} = {f}({a0}), {f}({a1})")
            elif name in _HELPED:
                lines.append(f"    {lo}, {hi} = {_HELPED[name]}({a0}, {a1})")
            else:  # unsupported() is checked before printing
                raise ValueError(f"no interval enclosure of {name}")
        names[e] = (lo, hi)
        return lo, hi

    lo, hi = pair(expr) if expr.has(t) else (point(expr), point(expr))
    return lines, lo, hi
