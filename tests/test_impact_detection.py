"""Exact impact detection of guard-only flights, and definition errors at definition time.

* :func:`parkour_gym.codegen.roots.first_crossing` against polynomials built from known simple
  roots (the crossing from below is the first root in ``(0, t_max]`` where ``p' > 0``), with
  roots from 1e-9 to the search's end;
* every shipped system written the other way (:mod:`parkour_gym.systems.twins`): the guard-only
  juggler and ParkourBot against their closed forms, the closed-form hopper against its guard,
  on the same rows: the same feasibility, impact times and states, for flights from 1e-6 s to
  ``max_flight_time``; the issue's rising ball (a 10.2 ms flight with ``max_flight_time = 3``,
  which the old 256-sample grid reported as ``no_impact``);
* a definition missing ``max_flight_time`` or naming unknown symbols fails at once, in one line.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import parkour_gym  # noqa: F401
from parkour_gym.codegen.roots import first_crossing
from parkour_gym.definition import Equations, ImpactInput, Parameter, SystemSpec
from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.systems import twins
from parkour_gym.tasks import make_task

# -- the root finder ------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(roots=st.lists(st.floats(-3.0, 6.0), min_size=1, max_size=5),
       tiny=st.sampled_from([None, 1e-9, 1e-6, 1e-3]), sign=st.sampled_from([-1.0, 1.0]),
       scale=st.floats(1e-3, 1e3), t_max=st.floats(0.5, 5.0))
def test_first_crossing_is_the_first_rising_root(roots, tiny, sign, scale, t_max):
    roots = sorted({round(r, 2) for r in roots} | ({tiny} if tiny else set()))
    if (any(b - a < 1e-3 for a, b in zip(roots, roots[1:], strict=False) if a != tiny)
            or any(abs(r - t_max) < 1e-6 for r in roots)):
        return  # clustered roots, or a root at the search's end (decided by rounding)
    c = sign * scale * np.poly(roots)
    rate = np.polyder(c)
    rising = [r for r in roots if 0 < r <= t_max and np.polyval(rate, r) > 0]
    got = first_crossing(c, t_max)
    if not rising:
        assert math.isnan(got)
    else:
        assert got == pytest.approx(rising[0], rel=1e-9, abs=1e-15)
        assert np.polyval(c, got) >= -1e-12 * scale


def test_first_crossing_edge_cases():
    assert math.isnan(first_crossing(np.array([0.0, 0.0, 1.0]), 1.0))  # constant
    assert math.isnan(first_crossing(np.array([1.0, -1.0]), 0.5))  # root past t_max
    assert first_crossing(np.array([1.0, -0.5]), 0.5) == 0.5  # root at t_max
    assert first_crossing(np.array([0.0, 2.0, -1e-9]), 1.0) == pytest.approx(5e-10, rel=1e-15)
    # a guard that dips below and returns between two samples of a grid is crossed twice
    c = np.poly([1.0, 1.0 + 1e-7]) * -1.0  # negative outside [1, 1 + 1e-7]
    # (two roots 1e-7 apart: the coefficients' rounding moves them by ~1e-16 / 1e-7)
    assert first_crossing(c, 3.0) == pytest.approx(1.0, rel=1e-8)


# -- the twins ------------------------------------------------------------------------------


def _rows(task, rng, count):
    """Take-off states around the task's start and controls around its guess, spread wide."""
    n, m = task.system.state_dim, task.system.control_dim
    x = task.x0 + rng.normal(size=(count, n)) * rng.choice([0.01, 0.3, 1.0], size=(count, 1))
    xi = task.initial_guess[0] + rng.normal(size=(count, m)) * rng.choice([0.01, 0.3],
                                                                           size=(count, 1))
    return x, xi


@pytest.mark.parametrize("twin", sorted(twins.TWINS))
@given(seed=st.integers(0, 2**31))
@settings(max_examples=25, deadline=None)
def test_twins_give_the_same_impacts(twin, seed):
    a, b = make_task(twin).system, make_task(twins.ORIGINALS[twin]).system
    x, xi = _rows(make_task(twin), np.random.default_rng(seed), 64)
    u = a.impact_inputs_batch(np.ones(len(x), dtype=int), xi)
    Ta, xma, xpa, fa = a.step_batch(x, u)
    Tb, xmb, xpb, fb = b.step_batch(x, u)
    assert np.array_equal(fa == 0, fb == 0)
    ok = fa == 0
    np.testing.assert_allclose(Ta[ok], Tb[ok], rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(xpa[ok], xpb[ok], rtol=1e-9, atol=1e-10)
    for i in np.flatnonzero(ok)[:8]:  # the scalar step is the batch's row
        T, _, x_plus = a.step(1, x[i].tolist(), u[i].tolist())
        assert T == pytest.approx(Ta[i], rel=1e-13) and np.allclose(x_plus, xpa[i], rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(log_T=st.floats(-6.0, math.log10(9.99)), v2=st.floats(-5.0, 5.0), p1=st.floats(-0.5, 0.5))
def test_guard_only_juggler_finds_every_flight_from_a_microsecond_to_the_limit(log_T, v2, p1):
    system = make_task("juggle-guard").system
    g, T = system.params.g, 10.0**log_T
    if not v2 < g * T / 2:
        v2 = g * T / 4  # then the ball is above the paddle at take-off
    p2 = -v2 * T + g * T * T / 2  # the paddle at h = 0 is reached after exactly T
    duration, x_minus = system.step(1, [p1, p2, 0.0, v2], [0.0, 0.0, 0.8, 0.0])[:2]
    assert duration == pytest.approx(T, rel=1e-9)
    assert abs(x_minus[1]) < 1e-12 * max(1.0, abs(p2))


def test_the_rising_ball_of_the_issue_is_not_a_false_no_impact():
    """A ball 1e-12 m above the paddle rising at 0.05 m/s lands after 10.2 ms; the old grid of
    256 samples up to max_flight_time = 3 s (11.7 ms apart) called it no_impact."""
    system = SymbolicSystem(twins.TWINS["juggle-guard"][0], max_flight_time=3.0)
    duration = system.step(1, [0.0, 1e-12, 0.0, 0.05], [0.0, 0.0, 0.8, 0.0])[0]
    assert duration == pytest.approx(2 * 0.05 / system.params.g, rel=1e-6)


def test_guard_only_planner_and_vector_env_are_compiled():
    task = make_task("juggle-guard")
    if task.system.compiled_kernel("flight") is None:
        pytest.skip("numba kernels disabled")
    for name in ("linearize", "gradient", "vector_step", "step_batch"):
        assert task.system.compiled_kernel(name) is not None, name


# -- definition errors ----------------------------------------------------------------------


GRAVITY = (Parameter("g", 9.81, "m/s^2", "positive"),)


def _ball(equations, parameters=GRAVITY):
    return SystemSpec(name="ball-defn", state=("z", "w"),
                      inputs=(ImpactInput("E", "energy", bounds=(-5.0, 5.0)),),
                      parameters=parameters, equations=equations, controls=("E",))


def _guarded(s):
    return Equations(flight=[s.z + s.w * s.t - s.g * s.t**2 / 2, s.w - s.g * s.t],
                     guard=-s.z, impact_map=[s.z, -s.w + s.E])


def test_a_guard_only_flight_without_max_flight_time_fails_at_definition():
    with pytest.raises(ValueError, match=r"needs Parameter\('max_flight_time'") as err:
        SymbolicSystem(_ball(_guarded))
    assert "\n" not in str(err.value)


def test_unknown_symbols_are_named():
    import sympy as sp

    def typo(s):
        return Equations(flight=[s.z + s.w * s.t, s.w], duration=s.z / sp.Symbol("speed"),
                         impact_map=[s.z, -s.w + s.E])

    with pytest.raises(ValueError, match=r"duration uses unknown symbol\(s\) \['speed'\]"):
        SymbolicSystem(_ball(typo))


def test_a_guard_with_the_sign_reversed_says_so():
    def reversed_guard(s):
        return dataclass_replace(_guarded(s), guard=s.z)

    from dataclasses import replace as dataclass_replace

    spec = _ball(reversed_guard, (Parameter("g", 9.81, "m/s^2", "positive"),
                                  Parameter("max_flight_time", 5.0, "s", "positive")))
    system = SymbolicSystem(spec)
    from parkour_gym.errors import ImpactError

    with pytest.raises(ImpactError, match="positive at take-off.*negative in flight"):
        system.step(1, [1.0, 0.0], [0.0])


def test_a_task_whose_start_has_a_positive_guard_is_refused_when_built():
    from dataclasses import replace

    from parkour_gym.tasks import build_task

    spec = _ball(lambda s: replace(_guarded(s), guard=s.z),
                 (*GRAVITY, Parameter("max_flight_time", 5.0, "s", "positive")))
    system = SymbolicSystem(spec)
    with pytest.raises(ValueError, match="task 'ball': the guard is positive at take-off") as err:
        build_task("ball", system, np.array([1.0, 0.0]), np.ones((2, 2, 2)), np.zeros((2, 2)),
                   np.zeros((2, 1)), success_threshold=1.0)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(("function", "named"), [("gamma", "gamma, polygamma"),
                                                 ("besselj", "besselj")])
def test_a_guard_the_root_search_cannot_bound_says_what_it_bounds(function, named):
    import sympy as sp

    def floor(s):  # the rate of gamma(2 - z) holds polygamma; besselj's, besselj
        value = sp.gamma(2 - s.z) if function == "gamma" else sp.besselj(0, s.z)
        return replace(_guarded(s), guard=value - 2)

    from dataclasses import replace

    spec = _ball(floor, (*GRAVITY, Parameter("max_flight_time", 5.0, "s", "positive")))
    with pytest.raises(ValueError, match=f"uses {named} of t.*cannot bound.*exp, log") as err:
        SymbolicSystem(spec)
    assert "\n" not in str(err.value)


def test_a_guard_not_polynomial_in_t_finds_the_polynomial_guards_impact():
    """``sqrt(z^2 + 1) - 2`` (not a polynomial along the flight) and ``z^2 - 3`` are the same
    surface: the certified search and the polynomial root finder give the same impacts."""
    from dataclasses import replace

    import sympy as sp

    limit = (*GRAVITY, Parameter("max_flight_time", 5.0, "s", "positive"))
    smooth = SymbolicSystem(_ball(lambda s: replace(_guarded(s), guard=sp.sqrt(s.z**2 + 1) - 2),
                                  limit))
    polynomial = SymbolicSystem(_ball(lambda s: replace(_guarded(s), guard=s.z**2 - 3), limit))
    rng = np.random.default_rng(5)
    x = np.column_stack([rng.uniform(-1.5, 1.5, 200), rng.uniform(-4.0, 6.0, 200)])
    u = np.zeros((200, 1))
    Ts, _, xps, fs = smooth.step_batch(x, u)
    Tp, _, xpp, fp = polynomial.step_batch(x, u)
    assert np.array_equal(fs, fp) and (fs == 0).all()
    np.testing.assert_allclose(Ts, Tp, rtol=1e-13)
    np.testing.assert_allclose(xps, xpp, rtol=1e-12, atol=1e-13)


# -- definition errors before generation ------------------------------------------------------


@pytest.fixture
def no_generation(monkeypatch):
    """sympy's generation of kernels fails the test if it is called."""
    from parkour_gym.codegen import sources

    def generate(*args, **kwargs):
        raise AssertionError("kernels were generated before the definition error")

    monkeypatch.setattr(sources, "generate_sources", generate)


def test_a_reversed_guard_is_said_before_any_kernel_is_generated(no_generation):
    import time
    from dataclasses import replace

    from parkour_gym.tasks import build_task

    offset = 1.0 + (time.time_ns() % 10**6) * 1e-9  # a definition no cache holds
    spec = _ball(lambda s: replace(_guarded(s), guard=s.z - offset),  # positive above z = offset
                 (*GRAVITY, Parameter("max_flight_time", 5.0, "s", "positive")))
    start = time.perf_counter()
    system = SymbolicSystem(spec)
    assert "_kernels" not in system.__dict__  # nothing generated yet
    with pytest.raises(ValueError, match="task 'ball': the guard is positive at take-off") as err:
        build_task("ball", system, np.array([2.0, 0.0]), np.ones((2, 2, 2)), np.zeros((2, 2)),
                   np.zeros((2, 1)), success_threshold=1.0)
    assert "\n" not in str(err.value) and time.perf_counter() - start < 5.0
    assert system.guard_failure([0.5, 0.0], [0.0]) is None  # below the surface: flies


def test_an_unbounded_control_of_a_feasible_actions_id_is_refused_at_definition(no_generation,
                                                                               monkeypatch):
    from parkour_gym import tasks
    from parkour_gym.envs.impact import ImpactEnv

    spec = SystemSpec(name="ball-unbounded", state=("z", "w"), inputs=(ImpactInput("E", "energy"),),
                      parameters=(*GRAVITY, Parameter("max_flight_time", 5.0, "s", "positive")),
                      equations=_guarded, controls=("E",))
    entry = dict(name="ball-unbounded", build=None, env_id="BallUnbounded-v0",
                 entry_point="parkour_gym.envs.impact:ImpactEnv", vector_entry_point=None, spec=spec)
    message = r"feasible_actions maps the action onto the feasible range.*input 'E' has \[-inf, inf\]"
    with pytest.raises(ValueError, match=rf"task 'ball-unbounded' version 2: {message}") as err:
        tasks.TaskEntry(**entry, versions={0: {}, 2: tasks.feasible_version(None, 1.0, 50.0)})
    assert "\n" not in str(err.value)
    # a -v0 id made with feasible_actions=True by hand: before make_task builds the system
    monkeypatch.setitem(tasks._REGISTRY, "ball-unbounded", tasks.TaskEntry(**entry))
    with pytest.raises(ValueError, match=f"task 'ball-unbounded': {message}"):
        ImpactEnv("ball-unbounded", feasible_actions=True)
