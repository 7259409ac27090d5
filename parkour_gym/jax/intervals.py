"""The interval helpers of :mod:`parkour_gym.codegen.intervals` in JAX: the same enclosures,
each branch computed and one selected with ``jnp.where`` (NaN-propagating as theirs), so the
printed enclosure of a guard's rate traces under ``jit`` and ``vmap``."""

from __future__ import annotations

import jax.numpy as jnp

_PI = jnp.pi


def _nan_if(bad, lo, hi):
    return jnp.where(bad, jnp.nan, lo), jnp.where(bad, jnp.nan, hi)


def _iscale(c, a0, a1):
    bad = jnp.isnan(c) | jnp.isnan(a0) | jnp.isnan(a1)
    return _nan_if(bad, jnp.where(c >= 0.0, c * a0, c * a1), jnp.where(c >= 0.0, c * a1, c * a0))


def _imul(a0, a1, b0, b1):
    p, q, r, s = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    return (jnp.minimum(jnp.minimum(p, q), jnp.minimum(r, s)),
            jnp.maximum(jnp.maximum(p, q), jnp.maximum(r, s)))


def _ipow(a0, a1, n):
    bad = jnp.isnan(a0) | jnp.isnan(a1)
    negative = n < 0.0
    bad = bad | (negative & (a0 <= 0.0) & (0.0 <= a1))
    safe0 = jnp.where(bad, 1.0, a0)
    safe1 = jnp.where(bad, 1.0, a1)
    a0, a1 = jnp.where(negative, 1.0 / safe1, safe0), jnp.where(negative, 1.0 / safe0, safe1)
    n = jnp.abs(n)
    p, q = a0**n, a1**n
    lo = jnp.where((n % 2.0 == 1.0) | (a0 >= 0.0), p, jnp.where(a1 <= 0.0, q, 0.0))
    hi = jnp.where((n % 2.0 == 1.0) | (a0 >= 0.0), q, jnp.where(a1 <= 0.0, p, jnp.maximum(p, q)))
    return _nan_if(bad, lo, hi)


def _ipowr(a0, a1, e):
    bad = jnp.isnan(a0) | jnp.isnan(a1) | jnp.isnan(e) | ~((a0 > 0.0) | ((a0 == 0.0) & (e > 0.0)))
    p, q = jnp.where(bad, 1.0, a0)**e, jnp.where(bad, 1.0, a1)**e
    return _nan_if(bad, jnp.where(e >= 0.0, p, q), jnp.where(e >= 0.0, q, p))


def _icosh(a0, a1):
    c0, c1 = jnp.cosh(a0), jnp.cosh(a1)
    lo = jnp.where(a0 >= 0.0, c0, jnp.where(a1 <= 0.0, c1, 1.0))
    hi = jnp.where(a0 >= 0.0, c1, jnp.where(a1 <= 0.0, c0, jnp.maximum(c0, c1)))
    return _nan_if(jnp.isnan(a0) | jnp.isnan(a1), lo, hi)


def _iabs(a0, a1):
    lo = jnp.where(a0 >= 0.0, a0, jnp.where(a1 <= 0.0, -a1, 0.0))
    hi = jnp.where(a0 >= 0.0, a1, jnp.where(a1 <= 0.0, -a0, jnp.maximum(-a0, a1)))
    return _nan_if(jnp.isnan(a0) | jnp.isnan(a1), lo, hi)


def _isin(a0, a1):
    s0, s1 = jnp.sin(a0), jnp.sin(a1)
    full = a1 - a0 >= 2.0 * _PI
    top = 0.5 * _PI + 2.0 * _PI * jnp.ceil((a0 - 0.5 * _PI) / (2.0 * _PI)) <= a1
    bottom = -0.5 * _PI + 2.0 * _PI * jnp.ceil((a0 + 0.5 * _PI) / (2.0 * _PI)) <= a1
    lo = jnp.where(full | bottom, -1.0, jnp.minimum(s0, s1))
    hi = jnp.where(full | top, 1.0, jnp.maximum(s0, s1))
    return _nan_if(jnp.isnan(a0) | jnp.isnan(a1), lo, hi)


def _icos(a0, a1):
    c0, c1 = jnp.cos(a0), jnp.cos(a1)
    full = a1 - a0 >= 2.0 * _PI
    top = 2.0 * _PI * jnp.ceil(a0 / (2.0 * _PI)) <= a1
    bottom = _PI + 2.0 * _PI * jnp.ceil((a0 - _PI) / (2.0 * _PI)) <= a1
    lo = jnp.where(full | bottom, -1.0, jnp.minimum(c0, c1))
    hi = jnp.where(full | top, 1.0, jnp.maximum(c0, c1))
    return _nan_if(jnp.isnan(a0) | jnp.isnan(a1), lo, hi)
