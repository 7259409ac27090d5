"""Actions that keep the coming impact feasible, from a system's own conditions.

A system's named conditions (its ``flight_conditions``, ``impact_conditions`` and landing
conditions, compiled into its failure codes) are inequalities in the impact's inputs. For one
state they cut the action range of an :class:`~parkour_gym.actions.ActionLayout` into feasible
and infeasible parts. :class:`FeasibleActions` maps an action ``a`` in ``[-1, 1]^m`` onto the
feasible part, for any system of the class (closed-form, guard-only or integrated flight alike),
by a bracketing search on the compiled conditions, component by component:

* component ``j``'s **feasible interval** is the set of its values for which the impact flies
  with the components before it at the values already chosen and *some* values of those after
  it (on a grid of :data:`COMPLETION` fractions per axis): a grid of :data:`GRID` points over
  the range marks the feasible values, the longest feasible run is kept (the first of equal
  ones), and each of its ends not on the range's edge is moved to the conditions' boundary by a
  sectioning search in the bracket of one grid cell (its feasible end and infeasible
  neighbour): :data:`ROUNDS` rounds, each cutting the bracket into ``SECTIONS + 1`` equal parts
  and keeping the part before its first point that does not fly, that point found by bisection
  over the :data:`SECTIONS` points (4 flights of the 15, not up to 15; the same point wherever
  the conditions cross once in the bracket): the boundary to ``range / (GRID - 1) / (SECTIONS +
  1)**ROUNDS``, 8e-6 of the range; then each end is drawn inward by the safety margin
  :data:`MARGIN` (a fraction of the range);
* ``a_j`` is mapped affinely onto that interval (``-1`` its lower end, ``+1`` its upper end).

For one action component (the ParkourBot's angle) the interval is the exact feasible interval
of the conditions, less the margin. For several (the juggler's tilt and speed, the hopper's
angle and energy) the map is triangular: the first component ranges over every value some
feasible impact has, the second over the values feasible with the first one chosen, and so on,
so the map reaches the whole feasible set (a box inside it would not: the juggler's is a cross).

"Feasible" means that the impact flies (no failure code) and, when a next impact follows
(``look``), that the post-impact state can fly it with at least one of a few probe actions
(:data:`LOOKAHEAD`): a juggled ball must come down inside the workspace, a ParkourBot must reach
the other wall above the floor. Intervals are in the layout's action coordinates (the
ParkourBot's ``toward_wall`` angle), so a mirrored input stays mirrored. Where no value of a
component flies, its interval is ``NaN`` and it and the later components are mapped across
their whole range (the impact then fails, as it must).

The search is one kernel source (:mod:`parkour_gym.codegen.feasible_source`), compiled into
each system's numba module over its scalar flight and impact; without numba (or for a
hand-written system) the same source runs as Python over the system's ``step_batch``.
"""

from __future__ import annotations

import itertools

import numpy as np

from parkour_gym.codegen import feasible_source

#: Grid points of the first pass over each component's range.
GRID = 33
#: Fractions of the range at which each later component is tried when asking whether an earlier
#: component's value has a feasible completion.
COMPLETION = np.linspace(0.0, 1.0, 9)
#: Points per round of the search that moves an end of an interval to the conditions' boundary.
SECTIONS = 15
#: Rounds of that search: the bracket shrinks 16-fold per round.
ROUNDS = 3
#: The safety margin: each moved end is drawn inward by this fraction of the action range.
MARGIN = 1e-3
#: Fractions of the action range whose actions probe the next impact, per axis (tried until
#: one flies, from the last one that flew; the order does not change the result).
LOOKAHEAD = (0.5, 0.25, 0.75, 0.05, 0.95)

#: The attribute of a system that holds its searches (:func:`controls_intervals`), made with its
#: parameter values: a system with other values (``with_params``) must not inherit it.
SEARCH_CACHE = "_feasible_actions"


class FeasibleActions:
    """The feasible-action map of one system and action layout, batched over states.

    Args:
        system: the task's :class:`~parkour_gym.system.HybridImpactSystem`.
        layout: the :class:`~parkour_gym.actions.ActionLayout` whose range is searched (finite
            bounds).

    Raises:
        ValueError: the layout's range is not finite.
    """

    def __init__(self, system, layout):
        low, high = np.array(layout.low, float), np.array(layout.high, float)
        if not (np.isfinite(low).all() and np.isfinite(high).all()):
            raise ValueError(f"feasible actions need a finite action range, got low {low.tolist()}"
                             f", high {high.tolist()}")
        m = len(low)
        self.m, self.low, self.high = m, low, high
        mirror = np.full(m, np.nan)
        side = np.zeros(m, dtype=np.int64)
        for j, value, s in layout._mirrored:
            mirror[j], side[j] = value, s
        probe = LOOKAHEAD if m == 1 else LOOKAHEAD[:3]
        self._constants = (np.array(layout.inputs, dtype=np.int64), low, high, mirror, side,
                           np.linspace(0.0, 1.0, GRID), COMPLETION,
                           np.array(list(itertools.product(probe, repeat=m))), SECTIONS, ROUNDS,
                           MARGIN)
        self._kernel = system.compiled_kernel("feasible_map")
        self._params = getattr(system, "_P", ())
        if self._kernel is None:
            self._kernel = _python_kernel(system)
        self._n = system.state_dim
        self._ends = tuple(zip(low.tolist(), (high - low).tolist(), strict=True))

    def intervals(self, x, base, next_base=None, look=None) -> np.ndarray:
        """Each component's feasible interval at the action 0 (each earlier component at its
        interval's middle), as fractions of the range: ``(B, m, 2)``, ``NaN`` where no value
        flies. Arguments as :meth:`fractions`."""
        return self._run(x, base, next_base, look, None)[1]

    def one_state(self, base, next_base, look: bool) -> tuple:
        """The search's arguments for one state of an impact (:meth:`interval_of`'s ``call``),
        made once per impact: ``base`` and ``next_base`` the impact's inputs as :meth:`fractions`
        takes them (one row each), ``look`` whether a next impact follows."""
        m = self.m
        return (np.empty((1, self._n)), np.array(base, dtype=float).reshape(1, -1),
                np.array(next_base, dtype=float).reshape(1, -1), np.array([bool(look)]),
                np.zeros((1, m)), *self._constants, self._params, np.empty((1, m)),
                np.empty((1, m, 2)))

    def interval_of(self, x, call: tuple) -> list[list[float]]:
        """:meth:`intervals` of one state ``x`` (``n`` floats, a sequence or an array) at the
        impact of ``call`` (:meth:`one_state`), without the batch's conversions (the single
        env's step): its rows ``[[lo, hi], ...]`` (``m`` of them) as Python floats."""
        call[0][0] = x  # the call's own state row
        self._kernel(*call)
        return call[-1][0].tolist()

    def action_on(self, a, rows) -> list[float]:
        """One state's layout action (``m == 1``): the unit action ``a`` (one float, clipped to
        ``[-1, 1]``) mapped affinely onto its interval, ``rows`` ``[[lo, hi]]`` (a row of
        :meth:`intervals` as floats; NaN: across the whole range), in Python floats: the numbers
        of :meth:`fractions` with ``intervals`` and :meth:`to_actions`."""
        (lo, hi), = rows
        (low, width), = self._ends
        v = a[0]
        unit = 0.5 * ((-1.0 if v < -1.0 else 1.0 if v > 1.0 else v) + 1.0)  # np.clip's value
        return [low + (unit if lo != lo else lo + unit * (hi - lo)) * width]

    def shown_ends(self, rows) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """One state's intervals as the observation shows them: ``rows`` ``[[lo, hi], ...]``
        (``m`` of them, fractions, NaN: none) as ``(lower ends, upper ends)`` in the layout's
        coordinates, the whole range where NaN."""
        if self.m == 1:  # the single step's case: the loop's numbers, without the loop
            (lo, hi), = rows
            (low, width), = self._ends
            return ((low + (0.0 if lo != lo else lo) * width,),
                    (low + (1.0 if hi != hi else hi) * width,))
        lows, highs = [], []
        for (lo, hi), (low, width) in zip(rows, self._ends, strict=True):
            lows.append(low + (0.0 if lo != lo else lo) * width)
            highs.append(low + (1.0 if hi != hi else hi) * width)
        return tuple(lows), tuple(highs)

    def fractions(self, x, base, next_base=None, look=None, actions=None, intervals=None):
        """The actions ``(B, m)`` in ``[-1, 1]`` (clipped) mapped onto the feasible set, as
        fractions of the range ``(B, m)``.

        Args:
            x: states, ``(B, n)``.
            base: the coming impact's full inputs before the action sets its own, ``(B, M)``.
            next_base: the next impact's, ``(B, M)`` (with ``look``).
            look: ``(B,)`` bool: whether a next impact follows (default: none does).
            actions: ``(B, m)``; default zeros.
            intervals: :meth:`intervals` of the same states, if known: with one component
                the map is then affine on them (the same numbers as the search's), no search.
        """
        if intervals is not None and self.m == 1:
            a = np.clip(np.asarray(actions, dtype=float).reshape(-1, 1), -1.0, 1.0)
            lo, hi = intervals[:, :, 0], intervals[:, :, 1]
            mapped = lo + 0.5 * (a + 1.0) * (hi - lo)
            return np.where(np.isnan(lo), 0.5 * (a + 1.0), mapped)
        return self._run(x, base, next_base, look, actions)[0]

    def to_actions(self, fractions: np.ndarray) -> np.ndarray:
        """Fractions of the range (any shape ending in ``m``, or ``(B, m, 2)`` intervals) as
        actions in the layout's coordinates."""
        f = np.asarray(fractions, dtype=float)
        width = self.high - self.low
        if f.ndim == 3:
            return self.low[:, None] + f * width[:, None]
        return self.low + f * width

    def _run(self, x, base, next_base, look, actions):
        x = np.ascontiguousarray(x, dtype=float)
        base = np.ascontiguousarray(base, dtype=float)
        B = len(x)
        next_base = base if next_base is None else np.ascontiguousarray(next_base, dtype=float)
        look = np.zeros(B, dtype=bool) if look is None else np.ascontiguousarray(look, dtype=bool)
        actions = (np.zeros((B, self.m)) if actions is None
                   else np.ascontiguousarray(actions, dtype=float).reshape(B, self.m))
        chosen, box = np.empty((B, self.m)), np.empty((B, self.m, 2))
        self._kernel(x, base, next_base, look, actions, *self._constants, self._params, chosen, box)
        return chosen, box


def _python_kernel(system):
    """The search's source run as Python, its ``step_row`` one row of ``system.step_batch``
    (no compiled kernel)."""
    def step_row(X, U, P, r, XP):
        _, _, x_plus, code = system.step_batch(X[r:r + 1], U[r:r + 1])
        if code[0] == 0:
            XP[r] = x_plus[0]
        return int(code[0])

    namespace = {"numpy": np, "step_row": step_row}
    exec(compile(feasible_source.SOURCE, feasible_source.__file__, "exec"), namespace)  # noqa: S102
    search = namespace["feasible_map"]

    def feasible_map(*args):
        with np.errstate(all="ignore"):  # the compiled kernel's IEEE semantics
            search(*args)

    return feasible_map


def controls_intervals(system, x, k: int = 1, lookahead: bool = False) -> np.ndarray:
    """:meth:`HybridImpactSystem.feasible_controls <parkour_gym.system.HybridImpactSystem.
    feasible_controls>`: each control's feasible interval at impact ``k`` from ``x``, ``(m, 2)``
    in the controls' own units (the ParkourBot's paper angle ``theta``), ``NaN`` rows where no
    value flies; searched over the range of the system's agents' action mode when that mode sets
    exactly the controls, else over :attr:`control_bounds` (which must then be finite)."""
    from parkour_gym.actions import ActionLayout, ActionMode, EnvConvention

    convention = system.convention
    names = tuple(convention.modes[convention.agents_mode]) if convention is not None else ()
    if convention is not None and names == tuple(system.controls):
        layout = ActionLayout(convention, system, convention.agents_mode, {})
    else:
        lo, hi = system.control_bounds
        direct = EnvConvention(modes={"controls": {name: ActionMode(float(a), float(b)) for name, a, b
                                                   in zip(system.controls, lo, hi, strict=True)}})
        layout = ActionLayout(direct, system, "controls", {})
    cache = system.__dict__.setdefault(SEARCH_CACHE, {})
    if layout.names not in cache:
        cache[layout.names] = FeasibleActions(system, layout)
    search = cache[layout.names]
    m = system.control_dim
    x = np.asarray(x, dtype=float).reshape(1, -1)
    base = np.array([system.impact_inputs(k, np.zeros(m))], dtype=float)
    nxt = np.array([system.impact_inputs(k + 1, np.zeros(m))], dtype=float) if lookahead else base
    box = search.to_actions(search.intervals(x, base, nxt, np.array([lookahead])))[0]
    out = np.empty((m, 2))
    for end in (0, 1):
        out[:, end] = layout.to_inputs(box[:, end].tolist(), x[0].tolist())
    out.sort(axis=1)
    out[np.isnan(box).any(axis=1)] = np.nan
    return out
