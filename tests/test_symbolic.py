"""The ParkourBot as a definition (parkour_gym.systems.parkourbot, generated kernels) against the
hand-written closed form it replaced (tests/handwritten_parkourbot.py).

Two independent implementations of Section VI: the generated one derives its flight, impact map
and every first and second slot derivative from the equations by sympy; the hand-written one
types them out. They must agree to rounding (1e-12, relative to each quantity's scale) at random
feasible points, for both control sets (``theta``; ``theta`` and ``E``), and give the same
failure code on fuzzed inputs. The generated scalar ``step`` and batched ``step_batch`` must agree
bit for bit. Last, the kernels are cached: generated once, imported after, readable.
"""

from __future__ import annotations

import ast
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from handwritten_parkourbot import (
    ParkourBot,
    ParkourBotParams,
    fly,
    fly_and_rebound_batch,
    rebound,
)
from hypothesis import assume, given
from hypothesis import strategies as st

from parkour_gym import codegen, errors
from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.system import FlightDerivatives
from parkour_gym.systems.parkourbot import SPEC, parkourbot

RTOL = 1e-12
NAN, INF = float("nan"), float("inf")


def assert_matches(actual, expected, what=""):
    """Equal to rounding: ``|a - e| <= 1e-12 (|e| + max(1, max |e|))`` entrywise."""
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, (what, actual.shape, expected.shape)
    scale = max(1.0, float(np.abs(expected).max(initial=0.0)))
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=RTOL * scale, err_msg=what)


# -- random feasible points ---------------------------------------------------------------------

moving_right = st.tuples(
    st.floats(-1.2, 0.3), st.floats(-2.0, 2.0), st.floats(0.4, 3.0), st.floats(-2.0, 3.0)
)


@st.composite
def feasible_points(draw, energy_as_control: bool):
    """Parameters and 1..6 impacts ``k = 1..B``, each feasible in the hand-written model.

    Returns ``(params dict, energies (B,), x_prev (B, 4), tau_prev (B,), xi (B, m))``; with the
    energy scheduled, ``energies`` is the per-impact schedule.
    """
    params = dict(m=draw(st.floats(0.5, 2.0)), g=draw(st.floats(0.2, 2.0)),
                  l=draw(st.floats(0.1, 0.5)))
    if draw(st.booleans()):
        params["d"] = draw(st.floats(0.9, 1.6))
    p = ParkourBotParams(**params)
    rows = []
    for _ in range(draw(st.integers(1, 6))):
        q1, q2, v1, v2 = draw(moving_right)
        theta = draw(st.floats(0.15, 1.35))
        if draw(st.booleans()):  # mirror: moving left, the leg at the left wall
            q1, v1, theta = -q1, -v1, math.pi - theta
        energy = draw(st.floats(-0.2, 0.5))
        tau_prev = draw(st.floats(-3.0, 3.0))
        try:
            _, *x_minus = fly(q1, q2, v1, v2, theta, p)
            rebound(*x_minus, theta, energy, p)
        except errors.ImpactError:
            continue
        rows.append(((q1, q2, v1, v2), tau_prev, theta, energy))
    assume(rows)
    x_prev = np.array([r[0] for r in rows])
    tau_prev = np.array([r[1] for r in rows])
    theta = np.array([r[2] for r in rows])
    energies = np.array([r[3] for r in rows])
    xi = np.column_stack([theta, energies]) if energy_as_control else theta[:, None]
    return params, energies, x_prev, tau_prev, xi


def both_systems(params, energies, energy_as_control):
    """The hand-written and the generated ParkourBot with the same parameters and energies."""
    energy = 0.0 if energy_as_control else tuple(energies.tolist())
    hand = ParkourBot(ParkourBotParams(**params), energy, energy_as_control)
    generated = parkourbot(energy=energy, energy_as_control=energy_as_control, **params)
    return hand, generated


def hand_flights(hand, x_prev, tau_prev, xi):
    """``(tau (B,), x_minus (B, 4))`` of the hand-written flights."""
    out = [hand.flight(k + 1, x_prev[k], tau_prev[k], xi[k]) for k in range(len(xi))]
    return np.array([t for t, _ in out]), np.array([x for _, x in out])


@pytest.mark.parametrize("energy_as_control", [False, True])
@given(data=st.data())
def test_flight_and_impact_map_match_the_closed_form(energy_as_control, data):
    params, energies, x_prev, tau_prev, xi = data.draw(feasible_points(energy_as_control))
    hand, generated = both_systems(params, energies, energy_as_control)
    assert generated.control_dim == hand.control_dim == xi.shape[1]
    for k in range(1, len(xi) + 1):
        b = k - 1
        tau_h, xm_h = hand.flight(k, x_prev[b], tau_prev[b], xi[b])
        tau_g, xm_g = generated.flight(k, x_prev[b], tau_prev[b], xi[b])
        assert_matches(tau_g - tau_prev[b], tau_h - tau_prev[b], "duration")
        assert_matches(xm_g, xm_h, "x_minus")
        assert_matches(generated.impact_map(k, xm_h, xi[b]), hand.impact_map(k, xm_h, xi[b]),
                       "x_plus")
        # The environment's path: one step on Python floats with the full inputs [theta, E].
        u = generated.impact_inputs(k, xi[b])
        assert u == [float(xi[b, 0]), float(energies[b])]
        duration, xm_s, xp_s = generated.step(k, x_prev[b].tolist(), u)
        assert_matches(duration, tau_h - tau_prev[b], "step duration")
        assert_matches(xp_s, hand.impact_map(k, xm_h, xi[b]), "step x_plus")
        assert_matches(generated.sample_flight(x_prev[b], tau_prev[b], tau_h, 7),
                       hand.sample_flight(x_prev[b], tau_prev[b], tau_h, 7), "sample_flight")


@pytest.mark.parametrize("energy_as_control", [False, True])
@given(data=st.data())
def test_first_slot_derivatives_match_the_closed_form(energy_as_control, data):
    params, energies, x_prev, tau_prev, xi = data.draw(feasible_points(energy_as_control))
    hand, generated = both_systems(params, energies, energy_as_control)
    k = np.arange(1, len(xi) + 1)
    tau, x_minus = hand_flights(hand, x_prev, tau_prev, xi)
    expected = hand.flight_derivatives_batch(k, x_prev, tau_prev, xi, tau, x_minus)
    actual = generated.flight_derivatives_batch(k, x_prev, tau_prev, xi, tau, x_minus)
    for name in FlightDerivatives.__dataclass_fields__:
        assert_matches(getattr(actual, name), getattr(expected, name), name)
    # The single-impact form is the batch's row.
    one = generated.flight_derivatives(1, x_prev[0], tau_prev[0], xi[0], tau[0], x_minus[0])
    for name in FlightDerivatives.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(one, name), getattr(actual, name)[0])
    expected = hand.impact_map_derivatives_batch(k, x_minus, xi)
    actual = generated.impact_map_derivatives_batch(k, x_minus, xi)
    assert_matches(actual.d_state, expected.d_state, "D1 Delta")
    assert_matches(actual.d_control, expected.d_control, "D2 Delta")


@pytest.mark.parametrize("energy_as_control", [False, True])
@given(data=st.data())
def test_second_slot_derivatives_match_the_closed_form(energy_as_control, data):
    params, energies, x_prev, tau_prev, xi = data.draw(feasible_points(energy_as_control))
    hand, generated = both_systems(params, energies, energy_as_control)
    k = np.arange(1, len(xi) + 1)
    tau, x_minus = hand_flights(hand, x_prev, tau_prev, xi)
    m = xi.shape[1]
    expected = hand.flight_second_derivatives(k, x_prev, tau_prev, xi, tau, x_minus)
    actual = generated.flight_second_derivatives(k, x_prev, tau_prev, xi, tau, x_minus)
    assert actual.shape == (len(k), 5, 5 + m, 5 + m)
    assert_matches(actual, expected, "flight Hessian")
    np.testing.assert_array_equal(actual, np.swapaxes(actual, 2, 3))
    expected = hand.impact_map_second_derivatives(k, x_minus, xi)
    actual = generated.impact_map_second_derivatives(k, x_minus, xi)
    assert actual.shape == (len(k), 4, 4 + m, 4 + m)
    assert_matches(actual, expected, "impact Hessian")
    np.testing.assert_array_equal(actual, np.swapaxes(actual, 2, 3))


def test_the_paper_orbit_matches_along_a_whole_trajectory():
    for energy_as_control in (False, True):
        hand = ParkourBot(ParkourBotParams(), 0.15, energy_as_control)
        generated = parkourbot(energy=0.15, energy_as_control=energy_as_control)
        xi = np.array([[0.7, 0.15], [2.5, 0.15], [0.8, 0.15], [2.3, 0.15]])[:, :generated.control_dim]
        x, tau = np.array([-1.0, -0.5, 1.0, 1.0]), 0.0
        for k in range(1, 5):
            tau_h, xm_h = hand.flight(k, x, tau, xi[k - 1])
            tau_g, xm_g = generated.flight(k, x, tau, xi[k - 1])
            assert_matches(tau_g, tau_h)
            assert_matches(xm_g, xm_h)
            x_h = hand.impact_map(k, xm_h, xi[k - 1])
            assert_matches(generated.impact_map(k, xm_g, xi[k - 1]), x_h)
            x, tau = x_h, tau_h


# -- failure codes on fuzzed inputs -------------------------------------------------------------

#: Values that exercise every branch: zeros (q1dot = 0), the smallest subnormal (a flight that
#: never ends), NaN and infinities.
SPECIALS = (0.0, NAN, INF, -INF, 5e-324, -5e-324)


def fuzzed_rows(rng, n, magnitude=1e6):
    """``(x (n, 4), theta (n,), E (n,))``: mostly near the walls and the orbit, with specials and
    values of every order of magnitude up to ``magnitude`` mixed in."""
    x = rng.normal(size=(n, 4)) * [1.0, 1.0, 1.5, 1.5]
    theta = rng.uniform(-0.5, 3.7, n)
    energy = rng.normal(size=n) * 0.4
    for a, p in ((x, 0.05), (theta, 0.03), (energy, 0.03)):
        mask = rng.random(a.shape) < p
        a[mask] = rng.choice(SPECIALS, mask.sum())
        big = rng.random(a.shape) < p
        a[big] = (rng.choice([-1.0, 1.0], big.sum())
                  * 10.0 ** rng.uniform(0.0, math.log10(magnitude), big.sum()))
    x[rng.random(n) < 0.02, 2] = 0.0  # q1dot = 0 with a finite rest
    theta[rng.random(n) < 0.02] = math.pi / 2  # the leg straight down: points at no wall
    return x, theta, energy


def on_a_boundary(x, theta, energy, p, eps=1e-9):
    """Rows that reach a condition whose quantity is within rounding (``eps`` relative) of its
    threshold.

    The two implementations round differently (the duration is ``(wall d - q1 - l cos theta) /
    q1dot`` by hand and ``-(l cos theta - d wall + q1) / q1dot`` generated), so there the
    condition may go either way. The other conditions compare inputs exactly.
    """
    with np.errstate(all="ignore"):
        q1, q2, v1, v2 = x.T
        s, c = np.sin(theta), np.cos(theta)
        gap = np.copysign(p.d, v1) - q1 - p.l * c  # from the foot to the wall ahead
        T = gap / v1
        q2m = q2 + v2 * T - 0.5 * p.g * T * T
        v2m = v2 - p.g * T
        normal, radial = s * v1 + c * v2m, -c * v1 + s * v2m
        radial_sq = radial * radial + 2.0 * energy / p.m
        radial_plus = np.sqrt(np.abs(radial_sq))
        v1p = s * normal - c * radial_plus
        flies = (np.isfinite(x).all(axis=1) & np.isfinite(theta) & np.isfinite(energy)
                 & (v1 * c > 0))
        near = flies & ((np.abs(gap) <= eps * (p.d + np.abs(q1) + p.l))
                        | (np.abs(T - p.max_flight_time) <= eps * p.max_flight_time))
        lands = flies & (T > 0) & (T <= p.max_flight_time)
        near |= lands & (np.abs(q2m - p.floor)
                         <= eps * (np.abs(q2) + np.abs(v2 * T) + p.g * T * T + 1.0))
        hits = lands & (q2m >= p.floor) & np.isfinite(q2m + v2m)
        near |= hits & ((np.abs(radial) <= eps * (np.abs(v1) + np.abs(v2m)))
                        | (np.abs(radial_sq) <= eps * (radial * radial + 2.0 * np.abs(energy) / p.m))
                        | (np.abs(v1p) <= eps * (np.abs(normal) + radial_plus)))
    return near


def assert_same_codes_as_the_closed_form(x, theta, energy, p, generated):
    hand = fly_and_rebound_batch(x, theta, energy, p)
    out = generated.step_batch(x, np.column_stack([theta, energy]))
    code_h, code_g = hand[3], out[3]
    non_finite = 1 + generated.failure_reasons.index("non_finite_input")
    # The generated system checks every input first, the energy too; the hand-written one
    # checked the energy only at the impact, after the flight's conditions.
    late = ~np.isfinite(energy)
    assert (code_g[late] == non_finite).all()
    assert np.isin(code_h[late], [non_finite, 2, 3, 4, 5, 6]).all()
    tied = on_a_boundary(x, theta, energy, p) & ~late
    rows = np.flatnonzero((code_h != code_g) & ~late & ~tied)
    assert not rows.size, [(x[i].tolist(), theta[i], energy[i], code_h[i], code_g[i])
                           for i in rows[:5]]
    same = code_g == code_h
    ok = same & (code_g == 0)
    for a, b, what in ((out[0], hand[0], "duration"), (out[1], hand[1], "x_minus"),
                       (out[2], hand[2], "x_plus")):
        assert np.isfinite(a).all()
        assert_matches(a[ok], b[ok], what)
        np.testing.assert_array_equal(a[same & ~ok], b[same & ~ok])  # the finite placeholders
    return code_g, tied


def test_step_batch_gives_the_closed_forms_failure_codes_on_fuzzed_rows():
    rng = np.random.default_rng(20110509)
    p = ParkourBotParams()
    x, theta, energy = fuzzed_rows(rng, 40_000)
    codes, tied = assert_same_codes_as_the_closed_form(x, theta, energy, p, parkourbot())
    # The fuzz reaches success and every failure reason, and no row is left out as a tie.
    assert set(np.unique(codes)) == set(range(len(errors.FAILURE_REASONS) + 1))
    assert not tied.any()


special = st.sampled_from(SPECIALS)
moderate = st.floats(-5.0, 5.0)
value = st.one_of(moderate, moderate, moderate, special, st.floats(-1e6, 1e6))


@given(rows=st.lists(st.tuples(st.tuples(value, value, value, value),
                               st.one_of(st.floats(-4.0, 4.0), special,
                                         st.sampled_from([math.pi / 4, 3 * math.pi / 4,
                                                          math.pi / 2])),
                               st.one_of(st.floats(-2.0, 2.0), special)),
                     min_size=1, max_size=16),
       m=st.floats(0.5, 2.0), g=st.floats(0.0, 2.0), floor=st.floats(-12.0, 0.0),
       max_flight_time=st.floats(0.5, 30.0))
def test_step_batch_gives_the_closed_forms_failure_codes(rows, m, g, floor, max_flight_time):
    params = dict(m=m, g=g, floor=floor, max_flight_time=max_flight_time)
    x = np.array([r[0] for r in rows], dtype=float)
    theta = np.array([r[1] for r in rows], dtype=float)
    energy = np.array([r[2] for r in rows], dtype=float)
    assert_same_codes_as_the_closed_form(x, theta, energy, ParkourBotParams(**params),
                                         parkourbot(**params))


def test_scalar_step_and_step_batch_agree_bit_for_bit():
    rng = np.random.default_rng(7)
    x, theta, energy = fuzzed_rows(rng, 4000, magnitude=1e308)
    x[::97] = [-1.0, 8e307, 1.0, 4e307]  # finite entries whose sum overflows
    for energy_as_control in (False, True):
        system = parkourbot(energy_as_control=energy_as_control)
        u = np.column_stack([theta, energy])
        duration, x_minus, x_plus, code = system.step_batch(x, u)
        assert len(np.unique(code)) == len(system.failure_reasons) + 1
        for i in range(len(x)):
            try:
                T, xm, xp = system.step(1, x[i].tolist(), u[i].tolist())
            except errors.ImpactError as err:
                assert code[i] == 1 + system.failure_reasons.index(err.reason), i
                continue
            assert code[i] == 0, i
            assert T == duration[i] and xm == tuple(x_minus[i]) and xp == tuple(x_plus[i]), i


# -- the kernel cache ---------------------------------------------------------------------------

BUILD = ("import sys\n"
         "from parkour_gym.systems.parkourbot import parkourbot\n"
         "s = parkourbot(energy_as_control={eac})\n"
         "print(s.kernel_path)\n"
         "from parkour_gym.codegen import cache\n"
         "print(bool(cache._SOURCES))\n")


def build_in_a_fresh_process(cache: Path, energy_as_control: bool) -> tuple[str, bool]:
    env = {**os.environ, "PARKOUR_GYM_CACHE": str(cache)}
    out = subprocess.run([sys.executable, "-c", BUILD.format(eac=energy_as_control)], env=env,
                         capture_output=True, text=True, check=True).stdout.split()
    return out[0], out[1] == "True"


def test_kernels_are_generated_once_and_imported_after(tmp_path):
    path, generated = build_in_a_fresh_process(tmp_path, False)
    assert generated  # the first process derived and wrote the kernels
    assert Path(path).parent == tmp_path and Path(path).exists()
    stamp = Path(path).stat().st_mtime_ns
    again, generated = build_in_a_fresh_process(tmp_path, False)
    assert again == path and not generated  # imported from the cache, not derived again
    assert Path(path).stat().st_mtime_ns == stamp
    other, _ = build_in_a_fresh_process(tmp_path, True)
    assert other != path  # the choice of controls is part of the key
    sources = [Path(p).name for p in (path, other)]
    compiled = [name.replace(".py", "_compiled.py") for name in sources]  # numba's twins
    assert (sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".py")
            == sorted(sources + compiled))


def test_a_second_system_of_the_same_spec_shares_the_kernels():
    a = SymbolicSystem(SPEC, schedule={"E": 0.1})
    b = SymbolicSystem(SPEC, controls=("theta",), g=2.0)
    assert a.kernel_path == b.kernel_path == parkourbot().kernel_path
    assert a._kernels is b._kernels  # one module, imported once
    assert parkourbot(energy_as_control=True).kernel_path != a.kernel_path
    assert Path(a.kernel_path).parent == codegen.cache_folder()


def test_generated_source_is_readable_python_naming_the_failure_reasons():
    system = parkourbot(energy_as_control=True)
    source = Path(system.kernel_path).read_text()
    tree = ast.parse(source)
    constants = {node.targets[0].id: ast.literal_eval(node.value) for node in tree.body
                 if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)
                 and node.targets[0].id in ("FAILURE_REASONS", "CONTROLS", "HAS_DURATION")}
    assert constants == {"FAILURE_REASONS": errors.FAILURE_REASONS, "CONTROLS": ("theta", "E"),
                         "HAS_DURATION": True}
    assert system.failure_reasons == errors.FAILURE_REASONS
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert {"flight", "impact", "step_batch", "flight_jacobian", "impact_jacobian",
            "flight_hessian", "impact_hessian", "flight_at", "step_torch"} <= functions
    # Plain code: only math and numpy imported, nothing evaluated from strings, named arguments.
    imports = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import | ast.ImportFrom)
               for alias in node.names}
    assert imports <= {"math", "numpy", "torch", "jax.numpy"}
    assert not {"exec", "eval", "lambda"} & {getattr(n, "id", None) for n in ast.walk(tree)}
    flight = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "flight")
    assert [a.arg for a in flight.args.args] == ["q1", "q2", "v1", "v2", "theta", "E", "m", "g",
                                                 "l", "d", "floor", "max_flight_time"]
    # Each condition's message is there too, for the errors.
    for reason, message in (*system._kernels.FLIGHT_MESSAGES, *system._kernels.IMPACT_MESSAGES):
        assert reason in source and message in source


def test_a_change_to_a_module_the_definition_imports_regenerates_the_kernels(tmp_path):
    """The kernels are keyed by the equations as built, so a constant the definition takes from
    a helper module beside it changes the key in the next process; a changed comment does not
    (the same expressions, the same kernels)."""
    import textwrap

    helper = tmp_path / "own_restitution_helper.py"
    (tmp_path / "own_system_with_helper.py").write_text(textwrap.dedent('''
        from parkour_gym.symbolic import Equations, Parameter, SystemSpec, ImpactInput


        def equations(s):
            from own_restitution_helper import E

            t = s.t
            return Equations(flight=[s.p + s.v * t, s.v - s.g * t], duration=2 * s.v / s.g,
                             impact_map=[s.p, -E * s.v + s.u])


        SPEC = SystemSpec(name="own-helper", state=("p", "v"),
                          inputs=(ImpactInput("u", "paddle speed, m/s"),),
                          parameters=(Parameter("g", 9.81, "m/s^2", "positive"),),
                          equations=equations, controls=("u",))
    '''))
    code = ("from own_system_with_helper import SPEC\n"
            "from parkour_gym.codegen import cache\n"
            "print(cache.cache_key(SPEC, ('u',)))\n")

    def key(helper_source: str) -> str:
        helper.write_text(helper_source)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
        return subprocess.run([sys.executable, "-B", "-c", code], env=env, capture_output=True,
                              text=True, check=True).stdout.strip()

    before = key("E = 0.8\n")
    assert key("E = 0.8  # the same value\n") == before
    assert key("E = 0.7\n") != before
