"""The feasible-action search as kernel source: one text, compiled into every system's numba
module (calling that module's ``step_row``, one impact of one row) and run as Python over any
system's ``step_batch`` otherwise (:mod:`parkour_gym.feasible`, which documents the search).

``feasible_map(X, BASE, NEXT, LOOK, A, LIN, LO, HI, MIRROR, MSIDE, GRID, COMPLETE, PROBE,
SECTIONS, ROUNDS, MARGIN, P, CHOSEN, BOX)``: for each state ``X[b]`` (``(B, n)``) with the
impact's inputs before the action ``BASE[b]`` (``(B, M)``), and the next impact's ``NEXT[b]``
when ``LOOK[b]``, maps the action ``A[b]`` (``(B, m)``, in ``[-1, 1]``, clipped) component by
component: component ``j``'s feasible interval ``BOX[b, j]`` (fractions of the range; NaN when
none) is found with the components before it at their chosen values ``CHOSEN[b, :j]`` and some
completion of those after it on the grid of fractions ``COMPLETE (K,)`` per axis, and
``CHOSEN[b, j]`` is ``A[b, j]`` mapped affinely onto it. The action's component ``j`` sets
input ``LIN[j]`` to ``LO[j] + f (HI[j] - LO[j])`` for the fraction ``f`` (mirrored about
``MIRROR[j]`` when state component ``MSIDE[j]`` is not positive; ``MIRROR[j]`` NaN: not
mirrored). ``GRID (G,)`` are the search's first fractions (evenly spaced from 0 to 1),
``PROBE (Q, m)`` the lookahead's actions (tried until one flies), ``SECTIONS`` and ``ROUNDS``
the sectioning that moves an end from its grid point to the boundary, ``MARGIN`` the fraction
it is then drawn inward.

Its closures (inlined by numba, so that the arrays they use are not passed and
reference-counted at every action tried, which cost several times the impact itself): ``flies``
whether the fractions ``F (m,)`` fly the impact and leave the next one flyable, ``completes``
whether the value ``t`` of component ``j`` has a feasible completion (stopping at the first that
flies), ``boundary`` the sectioning from a feasible ``good`` toward an infeasible ``bad``
(returning the last feasible point; each round's first point that does not fly found by
bisection over the round's points). They work in rows allocated once per call and filled once
per state: ``XS`` the state and ``US`` the impact's inputs (the action's entries set per action;
``flip[j]``: component ``j`` mirrored at this state), ``XN`` the post-impact state, ``UN`` the
next impact's inputs, ``XP`` the probe's post-impact state (each ``(1, n)`` or ``(1, M)``).
The probes are tried from the last one that flew (``last``), the others after it in turn:
neighbouring actions tend to be saved by the same probe, and whether one flies does not depend
on the order.
"""

SOURCE = '''
def feasible_map(X, BASE, NEXT, LOOK, A, LIN, LO, HI, MIRROR, MSIDE, GRID, COMPLETE, PROBE,
                 SECTIONS, ROUNDS, MARGIN, P, CHOSEN, BOX):
    B, n, m = X.shape[0], X.shape[1], LO.shape[0]
    M, G, K = BASE.shape[1], GRID.shape[0], COMPLETE.shape[0]
    cell = 1.0 / (G - 1)
    ok = numpy.empty(G, dtype=numpy.bool_)
    F = numpy.empty(m)
    flip = numpy.empty(m, dtype=numpy.bool_)
    last = numpy.zeros(1, dtype=numpy.int64)
    XS, XN, XP = numpy.empty((1, n)), numpy.empty((1, n)), numpy.empty((1, n))
    US, UN = numpy.empty((1, M)), numpy.empty((1, M))

    def flies(look):
        for j in range(m):
            a = LO[j] + F[j] * (HI[j] - LO[j])
            US[0, LIN[j]] = MIRROR[j] - a if flip[j] else a
        if step_row(XS, US, P, 0, XN) != 0:
            return False
        if not look:
            return True
        Q = PROBE.shape[0]
        for i in range(Q):
            q = (last[0] + i) % Q
            for j in range(m):
                a = LO[j] + PROBE[q, j] * (HI[j] - LO[j])
                if MIRROR[j] == MIRROR[j] and not XN[0, MSIDE[j]] > 0:
                    a = MIRROR[j] - a
                UN[0, LIN[j]] = a
            if step_row(XN, UN, P, 0, XP) == 0:
                last[0] = q
                return True
        return False

    def completes(look, b, j, t):
        for a in range(j):
            F[a] = CHOSEN[b, a]
        F[j] = t
        C = 1  # K ** (m - 1 - j) completions, in integers (numba's ** is a float pow)
        for _ in range(m - 1 - j):
            C *= K
        for c in range(C):
            rem = c
            for a in range(m - 1, j, -1):
                F[a] = COMPLETE[rem % K]
                rem //= K
            if flies(look):
                return True
        return False

    def boundary(look, b, j, good, bad):
        for _ in range(ROUNDS):
            step = (bad - good) / (SECTIONS + 1)
            flown, first = -1, SECTIONS  # point s at good + step (s + 1): flown flies, first not
            while first - flown > 1:
                s = (flown + first) // 2
                if completes(look, b, j, good + step * (s + 1)):
                    flown = s
                else:
                    first = s
            if first < SECTIONS:
                bad = good + step * (first + 1)
            good = good + step * first
        return good

    for b in range(B):
        look = LOOK[b]
        for i in range(n):
            XS[0, i] = X[b, i]
        for i in range(M):
            US[0, i] = BASE[b, i]
            UN[0, i] = NEXT[b, i]
        for j in range(m):
            flip[j] = MIRROR[j] == MIRROR[j] and not X[b, MSIDE[j]] > 0
        empty = False
        for j in range(m):
            unit = 0.5 * (min(max(A[b, j], -1.0), 1.0) + 1.0)
            best, best_start = 0, -1
            if not empty:
                for g in range(G):
                    ok[g] = completes(look, b, j, GRID[g])
                start = 0
                for g in range(G):
                    if not ok[g]:
                        start = g + 1
                    elif g - start + 1 > best:
                        best, best_start = g - start + 1, start
            if best == 0:
                empty = True
                BOX[b, j, 0] = numpy.nan
                BOX[b, j, 1] = numpy.nan
                CHOSEN[b, j] = unit
                continue
            lower, upper = GRID[best_start], GRID[best_start + best - 1]
            if best_start > 0:
                lower = boundary(look, b, j, lower, lower - cell) + MARGIN
            if best_start + best < G:
                upper = boundary(look, b, j, upper, upper + cell) - MARGIN
            if lower > upper:
                lower = upper = 0.5 * (lower + upper)
            BOX[b, j, 0] = lower
            BOX[b, j, 1] = upper
            CHOSEN[b, j] = lower + unit * (upper - lower)
'''


def compiled_source() -> str:
    """:data:`SOURCE` for a numba kernel module (its ``_jit`` and ``step_row``)."""
    return SOURCE + """
feasible_map = _jit(feasible_map)
"""
