"""The feasible-action map of :mod:`parkour_gym.feasible` in JAX, for the ``-v2`` environments.

The same search (:mod:`parkour_gym.codegen.feasible_source`, documented in
:mod:`parkour_gym.feasible`) with the same constants and the same arithmetic, written for
``jit`` and ``vmap``: every grid point, completion and lookahead probe is flown at once
(``vmap`` over the system's checked JAX step) where the numba loop stops at the first that
flies, and the longest feasible run is selected with ``jnp.where``. A flight whose action is
the same in every row (a grid point of the first component, a probe) has the kernel's work on
the action alone (the angle's sine) evaluated once while tracing, not once per row
(:meth:`FeasibleMap._fly_rows`): the same operations on the same floats. Each sectioning
round finds its first point that does not fly (of ``SECTIONS``, in the bracket) by bisection
over their indices (flights and verdicts in turns, :meth:`FeasibleMap._interval`),
``ceil(log2(SECTIONS + 1))`` calls (4) where the numba loop tries them in order (up to 15): the
same point, so the same floats, wherever the conditions cross once within the bracket
(one grid cell, 1/32 of the range, in the first round, 16 times less in each next); where they
cross several times there the two may stop at different crossings, both inside it. So the
intervals and the mapped actions are the numba kernel's, to the step's rounding
(``tests/test_jax_env.py``).
"""

from __future__ import annotations

import functools
import itertools
import operator

import jax
import jax.extend
import jax.numpy as jnp
import numpy as np


class _Sides:
    """One value per combination of the mirrored components' sides, each concrete
    (:meth:`FeasibleMap._flown_sides`)."""

    def __init__(self, values):
        self.values = values


class FeasibleMap:
    """``map(x (n,), base (M,), nxt (M,), look (), a (m,), P) -> (chosen (m,), box (m, 2))``, the
    fractions of the range the unit action ``a`` maps to and each component's feasible
    interval (NaN: none), of one state (``P`` the system's parameters); built from a
    :class:`parkour_gym.feasible.FeasibleActions` (its constants) and the system's checked JAX
    step."""

    def __init__(self, feasible, step):
        (lin, low, high, mirror, side, grid, complete, probe, sections, rounds,
         margin) = feasible._constants
        self.m = len(low)
        self.lin = tuple(int(i) for i in lin)
        self.low, self.high = jnp.asarray(low), jnp.asarray(high)
        self.mirror = tuple(None if np.isnan(v) else float(v) for v in mirror)
        self.side = tuple(int(s) for s in side)
        self.grid = np.asarray(grid)
        self.complete = np.asarray(complete)
        self.probe = np.asarray(probe)
        self.sections, self.rounds, self.margin = int(sections), int(rounds), float(margin)
        self.step = step
        #: Bisection steps that find the first of ``sections`` points that does not fly.
        self._halvings = int(np.ceil(np.log2(self.sections + 1)))

    def _inputs(self, x, base, F):
        """The full inputs of the fractions ``F (m,)`` at ``x`` (mirrored where the mode is)."""
        u = base
        for j in range(self.m):
            a = self.low[j] + F[j] * (self.high[j] - self.low[j])
            if self.mirror[j] is not None:
                a = jnp.where(x[self.side[j]] > 0, a, self.mirror[j] - a)
            u = u.at[self.lin[j]].set(a)
        return u

    def _fly_rows(self, x, base, F, P):
        """``(code (R,), T (R,), x_minus (R, n), x_plus (R, n))``: the impacts at ``x`` of the
        fractions ``F (R, m)`` that are the same in every row of a ``vmap`` (the grid's, the
        probes'; concrete, called under :func:`jax.ensure_compile_time_eval`), so that the
        kernel's work on the action alone (the angle's cosine and sine) is done once, while
        tracing, instead of once per row (XLA would otherwise fuse the constants' sines into
        every row's arithmetic, where a call of the sine keeps it from being vectorized): the
        action's entries are passed as values of their own beside ``base``'s (a stacked input
        row would be traced with ``base``), for each combination of the mirrored components'
        sides, and :meth:`_flown_sides` selects each value of the action alone by the side of
        ``x`` where it meets the state. The same operations on the same floats as the kernel
        at :meth:`_inputs`'."""
        flipped = [j for j in range(self.m) if self.mirror[j] is not None]
        k = len(flipped)
        sides = np.array(list(itertools.product((False, True), repeat=k)),
                         dtype=bool).reshape(2 ** k, k)  # a row per combination of sides
        actions = []
        for j in range(self.m):
            a = self.low[j] + F[:, j] * (self.high[j] - self.low[j])
            if j in flipped:
                flip = jnp.asarray(sides[:, flipped.index(j)])[None, :]
                actions.append(jnp.where(flip, self.mirror[j] - a[:, None], a[:, None]))
            else:
                actions.append(jnp.broadcast_to(a[:, None], (len(a), 2 ** k)))
        A = jnp.stack(actions, -1)  # (R, 2^k, m): each row's action for each combination of sides
        if not k:
            return jax.vmap(lambda a: self._flown(x, base, a[0], P))(A)
        unflipped = jnp.stack([x[self.side[j]] > 0 for j in flipped])
        here = [jnp.all(unflipped != side) for side in sides]  # x's combination of sides
        return jax.vmap(lambda a: self._flown_sides(x, base, a, P, here))(A)

    def _flown(self, x, base, a, P):
        """The kernel at ``x`` with the action ``a (m,)`` set into ``base``'s inputs as values of
        their own (not a stacked row)."""
        u = [base[i] for i in range(len(base))]
        for j in range(self.m):
            u[self.lin[j]] = a[j]
        return self.step(x, u, P)

    def _flown_sides(self, x, base, A, P, here):
        """:meth:`_flown` of the action ``A[c] (m,)`` of the combination of sides ``c`` where
        ``here[c]`` (one is): the kernel's operations on the actions alone (concrete) evaluated
        for each combination, each value then selected by ``here`` where it meets the state's
        or the parameters', so the rest is computed once. The same operations on the same
        floats as :meth:`_flown` of the selected action."""
        closed = jax.make_jaxpr(lambda x, a, base, P: self._flown(x, base, a, P))(
            *(jax.ShapeDtypeStruct(jnp.shape(v), jnp.result_type(v)) for v in (x, A[0], base, P)))
        V = len(here)
        env = {}

        def read(v):
            return v.val if isinstance(v, jax.extend.core.Literal) else env[v]

        def plain(value):
            if not isinstance(value, _Sides):
                return value
            out = value.values[0]
            for c in range(1, V):
                out = jnp.where(here[c], value.values[c], out)
            return out

        for var, value in zip(closed.jaxpr.constvars, closed.consts, strict=True):
            env[var] = value
        for var, value in zip(closed.jaxpr.invars, (x, _Sides([A[c] for c in range(V)]), base, P),
                              strict=True):
            env[var] = value
        for eqn in closed.jaxpr.eqns:
            ins = [read(v) for v in eqn.invars]
            params = eqn.primitive.get_bind_params(eqn.params)  # as jax.core.eval_jaxpr binds
            sided = [isinstance(i, _Sides) for i in ins]
            if any(sided) and all(s or isinstance(v, jax.extend.core.Literal)
                                  for s, v in zip(sided, eqn.invars, strict=True)):
                each = [eqn.primitive.bind(*(i.values[c] if s else i
                                                       for i, s in zip(ins, sided, strict=True)),
                                           **params) for c in range(V)]
                outs = ([_Sides(list(o)) for o in zip(*each, strict=True)]
                        if eqn.primitive.multiple_results else [_Sides(each)])
            else:
                outs = eqn.primitive.bind(*map(plain, ins), **params)
                outs = outs if eqn.primitive.multiple_results else [outs]
            for var, value in zip(eqn.outvars, outs, strict=True):
                env[var] = value
        return jax.tree.unflatten(jax.tree.structure((0, 0, 0, 0)),
                                  [plain(read(v)) for v in closed.jaxpr.outvars])

    def _verdict(self, code, xp, nxt, look, P):
        """Whether an impact flown (its ``code``, its post-impact state ``xp (n,)``) flies and,
        with ``look``, leaves the next one flyable by some probe."""
        with jax.ensure_compile_time_eval():
            each = self._fly_rows(xp, nxt, jnp.asarray(self.probe, dtype=float), P)[0] == 0
        next_ok = functools.reduce(operator.or_, list(each))  # not a reduction: vectorized
        return (code == 0) & (~look | next_ok)

    def _flights(self, x, base, chosen, j, t, P):
        """``(code (S, C), x_plus (S, C, n))``: the coming impact of each value ``t[s]`` of
        component ``j`` with each of the ``C`` completions of the later components on the grid
        (the earlier ones at ``chosen``). ``chosen`` ``None`` (``j == 0``) and ``t`` concrete
        (``(S,)``): every row's fractions are the same, flown by :meth:`_fly_rows`."""
        m = self.m
        rest = list(itertools.product(self.complete, repeat=m - 1 - j)) or [()]
        C = len(rest)
        if chosen is None:
            with jax.ensure_compile_time_eval():
                t = jnp.asarray(t, dtype=float)
                tails = jnp.asarray(rest, dtype=float).reshape(C, m - 1 - j)
                F = jnp.concatenate([jnp.broadcast_to(t[:, None, None], (len(t), C, 1)),
                                     jnp.broadcast_to(tails[None], (len(t), C, m - 1 - j))], -1)
                code, _, _, xp = self._fly_rows(x, base, F.reshape(-1, m), P)
            return code.reshape(len(t), C), xp.reshape(len(t), C, -1)
        tails = jnp.asarray(rest, dtype=float).reshape(C, m - 1 - j)

        def flight(ts, tail):
            F = jnp.concatenate([chosen[:j], ts[None], tail])
            return self.step(x, self._inputs(x, base, F), P)

        code, _, _, xp = jax.vmap(lambda ts: jax.vmap(lambda tail: flight(ts, tail))(tails))(t)
        return code, xp

    def _any_flies(self, code, xp, nxt, look, P):
        """``(S,)`` of :meth:`_flights`' ``(S, C)``: whether some completion flies
        (:meth:`_verdict`)."""
        return jax.vmap(jax.vmap(lambda c, q: self._verdict(c, q, nxt, look, P)))(code, xp).any(1)

    def _interval(self, x, base, nxt, look, chosen, j, P):
        """Component ``j``'s feasible interval ``(lo, hi, none)`` (fractions of its range;
        ``none``: no value flies) with the components before it at ``chosen[:j]``: the grid's
        longest feasible run, each end not on the range's edge sectioned to the boundary and
        drawn inward by the margin."""
        G = len(self.grid)
        cell = 1.0 / (G - 1)
        S = self.sections
        grid = jnp.asarray(self.grid)
        # component 0's grid is every row's: its fractions concrete (chosen None)
        ok = self._any_flies(*self._flights(x, base, None if j == 0 else chosen, j,
                                            self.grid if j == 0 else grid, P), nxt, look, P)

        def longest(carry, g_ok):
            best, best_start, start, g = carry
            start = jnp.where(g_ok, start, g + 1)
            longer = g_ok & (g - start + 1 > best)
            return (jnp.where(longer, g - start + 1, best),
                    jnp.where(longer, start, best_start), start, g + 1), None

        (best, best_start, _, _), _ = jax.lax.scan(longest, (0, -1, 0, 0), ok)
        ends = jnp.stack([grid[jnp.maximum(best_start, 0)],
                          grid[jnp.maximum(best_start + best - 1, 0)]])
        at_edge = jnp.stack([best_start == 0, best_start + best == G])
        inward = jnp.asarray([-1.0, 1.0])  # the bad side of each end: below, above

        def section(_, bracket):
            good, bad = bracket  # (2,) each: both ends at once
            step = (bad - good) / (S + 1)

            def fly(carry):
                # the next midpoint of each end's run: lo flies (-1: good itself), hi does not
                # (S: bad); the last midpoint's verdict applied first
                lo, hi, mid, ok, _ = carry
                lo, hi = jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)
                mid = (lo + hi) // 2
                code, xp = self._flights(x, base, chosen, j, good + step * (mid + 1), P)
                # one array (the code exact as a float): XLA flies it once, not once per output
                return lo, hi, mid, ok, jnp.concatenate([code[..., None].astype(xp.dtype), xp], -1)

            def judge(carry):
                lo, hi, mid, _, flown = carry
                ok = self._any_flies(flown[..., 0], flown[..., 1:], nxt, look, P)
                return lo, hi, mid, ok, flown

            # Flights and verdicts in turns, each a branch of its own (XLA fuses each value
            # into its consumers: the flight's sines, one call per row, would keep the
            # verdict's arithmetic from being vectorized, and the verdict, taken by both ends
            # of the run, would be flown twice).
            first = jnp.full(2, -1)  # a midpoint at lo that "flew": applying it changes nothing
            C = len(self.complete) ** (self.m - 1 - j)
            start = (first, jnp.full(2, S), first, jnp.ones(2, bool),
                     jnp.zeros((2, C, 1 + len(x)), x.dtype))
            _, hi, mid, ok, _ = jax.lax.fori_loop(
                0, 2 * self._halvings, lambda i, c: jax.lax.cond(i % 2 == 0, fly, judge, c), start)
            run = jnp.where(ok, hi, mid)  # the first point that does not fly (S: bad)
            new_bad = jnp.where(run == S, bad, good + step * (run + 1))
            return good + step * run, new_bad

        good, _ = jax.lax.fori_loop(0, self.rounds, section, (ends, ends + inward * cell))
        ends = jnp.where(at_edge, ends, good - inward * self.margin)
        crossed = ends[0] > ends[1]
        middle = 0.5 * (ends[0] + ends[1])
        return (jnp.where(crossed, middle, ends[0]), jnp.where(crossed, middle, ends[1]),
                best == 0)

    def __call__(self, x, base, nxt, look, a, P, first=None):
        """``first``: component 0's interval ``(2,)`` where known (it does not depend on the
        action: the observation's), so that its search is not flown again; with one component
        the map is then affine on it."""
        chosen = jnp.zeros(self.m)
        box = jnp.full((self.m, 2), jnp.nan)
        empty = jnp.zeros((), bool)
        unit = 0.5 * (jnp.clip(a, -1.0, 1.0) + 1.0)
        for j in range(self.m):
            if j == 0 and first is not None:
                lo, hi, none = first[0], first[1], jnp.isnan(first[0])
            else:
                lo, hi, none = self._interval(x, base, nxt, look, chosen, j, P)
                none = empty | none
            box = box.at[j].set(jnp.where(none, jnp.nan, jnp.stack([lo, hi])))
            chosen = chosen.at[j].set(jnp.where(none, unit[j], lo + unit[j] * (hi - lo)))
            empty = none
        return chosen, box
