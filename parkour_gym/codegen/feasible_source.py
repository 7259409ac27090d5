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
mirrored). ``GRID (G,)`` are the search's first fractions, ``PROBE (Q, m)`` the lookahead's
actions (tried in order until one flies).
"""

SOURCE = '''
def _feasible_rows(x, base, nxt, look, F, LIN, LO, HI, MIRROR, MSIDE, PROBE, P):
    R, m = F.shape
    n, M = x.shape[0], base.shape[0]
    X = numpy.empty((1, n))
    U = numpy.empty((1, M))
    XP = numpy.empty((1, n))
    ok = numpy.zeros(R, dtype=numpy.bool_)
    for r in range(R):
        for i in range(n):
            X[0, i] = x[i]
        for i in range(M):
            U[0, i] = base[i]
        for j in range(m):
            a = LO[j] + F[r, j] * (HI[j] - LO[j])
            if MIRROR[j] == MIRROR[j] and not x[MSIDE[j]] > 0:
                a = MIRROR[j] - a
            U[0, LIN[j]] = a
        if step_row(X, U, P, 0, XP) != 0:
            continue
        if not look:
            ok[r] = True
            continue
        for i in range(n):
            X[0, i] = XP[0, i]
        for q in range(PROBE.shape[0]):
            for i in range(M):
                U[0, i] = nxt[i]
            for j in range(m):
                a = LO[j] + PROBE[q, j] * (HI[j] - LO[j])
                if MIRROR[j] == MIRROR[j] and not X[0, MSIDE[j]] > 0:
                    a = MIRROR[j] - a
                U[0, LIN[j]] = a
            if step_row(X, U, P, 0, XP) == 0:
                ok[r] = True
                break
    return ok


def _any_completion(x, base, nxt, look, chosen, j, t, COMPLETE, F, LIN, LO, HI, MIRROR, MSIDE,
                    PROBE, P, rows):
    m = LO.shape[0]
    K = COMPLETE.shape[0]
    C = K ** (m - 1 - j)
    for s in range(rows):
        for c in range(C):
            row = s * C + c
            rem = c
            for a in range(m - 1, -1, -1):
                if a < j:
                    F[row, a] = chosen[a]
                elif a == j:
                    F[row, a] = t[s]
                else:
                    F[row, a] = COMPLETE[rem % K]
                    rem //= K
    ok = _feasible_rows(x, base, nxt, look, F[:rows * C], LIN, LO, HI, MIRROR, MSIDE, PROBE, P)
    out = numpy.zeros(rows, dtype=numpy.bool_)
    for s in range(rows):
        for c in range(C):
            if ok[s * C + c]:
                out[s] = True
                break
    return out


def feasible_map(X, BASE, NEXT, LOOK, A, LIN, LO, HI, MIRROR, MSIDE, GRID, COMPLETE, PROBE,
                 SECTIONS, ROUNDS, MARGIN, P, CHOSEN, BOX):
    B, m = X.shape[0], LO.shape[0]
    G = GRID.shape[0]
    C = COMPLETE.shape[0] ** (m - 1)
    cell = 1.0 / (G - 1)
    F = numpy.empty((max(G, SECTIONS) * C, m))
    t = numpy.empty(max(G, SECTIONS))
    for b in range(B):
        empty = False
        for j in range(m):
            if empty:
                BOX[b, j, 0] = numpy.nan
                BOX[b, j, 1] = numpy.nan
                CHOSEN[b, j] = 0.5 * (min(max(A[b, j], -1.0), 1.0) + 1.0)
                continue
            for g in range(G):
                t[g] = GRID[g]
            ok = _any_completion(X[b], BASE[b], NEXT[b], LOOK[b], CHOSEN[b], j, t, COMPLETE, F,
                                 LIN, LO, HI, MIRROR, MSIDE, PROBE, P, G)
            best, best_start, start = 0, -1, 0
            for g in range(G):
                if not ok[g]:
                    start = g + 1
                elif g - start + 1 > best:
                    best, best_start = g - start + 1, start
            if best == 0:
                empty = True
                BOX[b, j, 0] = numpy.nan
                BOX[b, j, 1] = numpy.nan
                CHOSEN[b, j] = 0.5 * (min(max(A[b, j], -1.0), 1.0) + 1.0)
                continue
            ends = numpy.empty(2)
            ends[0] = GRID[best_start]
            ends[1] = GRID[best_start + best - 1]
            for side in range(2):
                if (side == 0 and best_start == 0) or (side == 1 and best_start + best == G):
                    continue
                good = ends[side]
                bad = good - cell if side == 0 else good + cell
                for _round in range(ROUNDS):
                    step = (bad - good) / (SECTIONS + 1)
                    for s in range(SECTIONS):
                        t[s] = good + step * (s + 1)
                    okf = _any_completion(X[b], BASE[b], NEXT[b], LOOK[b], CHOSEN[b], j, t,
                                          COMPLETE, F, LIN, LO, HI, MIRROR, MSIDE, PROBE, P,
                                          SECTIONS)
                    run = 0
                    for s in range(SECTIONS):
                        if not okf[s]:
                            break
                        run += 1
                    new_bad = bad if run == SECTIONS else good + step * (run + 1)
                    good = good + step * run
                    bad = new_bad
                ends[side] = good + MARGIN if side == 0 else good - MARGIN
            if ends[0] > ends[1]:
                middle = 0.5 * (ends[0] + ends[1])
                ends[0] = middle
                ends[1] = middle
            BOX[b, j, 0] = ends[0]
            BOX[b, j, 1] = ends[1]
            CHOSEN[b, j] = ends[0] + 0.5 * (min(max(A[b, j], -1.0), 1.0) + 1.0) * (ends[1] - ends[0])
'''


def compiled_source() -> str:
    """:data:`SOURCE` for a numba kernel module (its ``_jit`` and ``step_row``)."""
    return SOURCE + """
_feasible_rows = _jit(_feasible_rows)
_any_completion = _jit(_any_completion)
feasible_map = _jit(feasible_map)
"""
