"""The ParkourBot model of Section VI: physics, failure modes, the batched twin, parameters.

The system under test is the product's, the definition :mod:`parkour_gym.systems.parkourbot`
served by its generated kernels (:func:`parkour_gym.systems.parkourbot.parkourbot`). Reference
values are derived here from the paper's equations, not taken from the code (the hand-written
closed form is cross-checked in ``test_symbolic.py``).
"""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from parkour_gym import errors
from parkour_gym.rollout import rollout
from parkour_gym.systems.parkourbot import PAPER_X0, parkourbot

BOT = parkourbot()
P = BOT.params
X0 = np.array([-1.0, -0.5, 1.0, 1.0])
RIGHT, LEFT = math.pi / 4, 3 * math.pi / 4


def mech_energy(x, m=1.0, g=1.0):
    """``m (|qdot|^2 / 2 + g q2)``, written from the paper's model (q2ddot = -g)."""
    return m * (0.5 * (x[2] ** 2 + x[3] ** 2) + g * x[1])


def step(x, theta, energy, system=BOT, impact=1):
    """One flight and impact on Python floats: ``(duration, x_minus, x_plus)``."""
    duration, x_minus, x_plus = system.step(impact, [float(v) for v in x],
                                            [float(theta), float(energy)])
    return duration, np.array(x_minus), np.array(x_plus)


def step_batch(x, theta, energy, system=BOT):
    """:meth:`step_batch` with the inputs ``[theta, E]`` of each row."""
    return system.step_batch(np.asarray(x, dtype=float),
                             np.column_stack([np.asarray(theta, float), np.asarray(energy, float)]))


def perturbed_path(n, data, spread):
    """Angles near the period-1 orbit ``pi/4, 3pi/4, ...``."""
    offsets = data.draw(st.lists(st.floats(-spread, spread), min_size=n, max_size=n))
    return np.array([(RIGHT if k % 2 == 0 else LEFT) + u for k, u in enumerate(offsets)])


# -- physics ------------------------------------------------------------------------------


def test_paper_start_bounces_in_place_period_one():
    n = 8
    angles = [RIGHT if k % 2 == 0 else LEFT for k in range(n)]
    traj = rollout(parkourbot(), X0, angles)
    mirrored = np.array([1.0, -0.5, -1.0, 1.0])
    for k in range(1, n + 1):
        expected = mirrored if k % 2 == 1 else X0
        np.testing.assert_allclose(traj.x_plus[k - 1], expected, atol=1e-12)
    # d = 1 + l cos(pi/4): the body reaches q1 = +-1 after a flight of 2 time units each.
    np.testing.assert_allclose(traj.taus, 2.0 * np.arange(1, n + 1), atol=1e-12)
    # Pre-impact: same height, vertical velocity reversed.
    np.testing.assert_allclose(traj.x_minus[0], [1.0, -0.5, 1.0, -1.0], atol=1e-12)


def test_paper_constants():
    assert PAPER_X0 == (-1.0, -0.5, 1.0, 1.0)
    assert P.m == 1.0 and P.g == 1.0 and P.l == 0.3
    assert P.d == pytest.approx(1 + 0.3 * math.cos(math.pi / 4), abs=1e-15)
    assert P.floor == -10.0 and P.max_flight_time == 20.0 and P.energy_bounds == (-0.5, 0.5)
    assert parkourbot(l=0.5).params.d == pytest.approx(1 + 0.5 * math.cos(math.pi / 4))
    assert parkourbot(l=0.5, d=2.0).params.d == 2.0
    assert BOT.input_names == ("theta", "E") and BOT.controls == ("theta",)
    assert BOT.state_dim == 4 and BOT.control_dim == 1


def test_foot_touches_the_wall_at_impact():
    for theta, x in ((0.6, X0), (2.5, np.array([1.0, -0.5, -1.2, 0.8]))):
        _, x_minus, _ = step(x, theta, 0.0)
        wall = P.d if x[2] > 0 else -P.d
        assert x_minus[0] + P.l * math.cos(theta) == pytest.approx(wall, abs=1e-12)


@given(n=st.integers(1, 12), data=st.data(), m=st.floats(0.5, 3.0), g=st.floats(0.5, 2.0))
def test_zero_energy_conserves_mechanical_energy(n, data, m, g):
    angles = perturbed_path(n, data, 0.15)
    try:
        traj = rollout(parkourbot(m=m, g=g), X0, angles)
    except errors.ImpactError:
        assume(False)
    e0 = mech_energy(X0, m, g)
    for k in range(n):
        assert mech_energy(traj.x_minus[k], m, g) == pytest.approx(e0, rel=1e-12, abs=1e-12)
        assert mech_energy(traj.x_plus[k], m, g) == pytest.approx(e0, rel=1e-12, abs=1e-12)
    assert traj.x_plus[:, 1] == pytest.approx(traj.x_minus[:, 1])  # positions unchanged


@given(
    energy=st.floats(-0.9, 3.0),
    theta=st.floats(RIGHT - 0.2, RIGHT + 0.2),
    m=st.floats(0.3, 4.0),
    g=st.floats(0.3, 2.0),
)
def test_energy_input_adds_exactly_E(energy, theta, m, g):
    bot = parkourbot(energy=energy, m=m, g=g)
    # Pre-impact state with radial speed sqrt(2) at pi/4 (the paper's orbit), m-independent.
    x_minus = (1.0, -0.5, 1.0, -1.0)
    s, c = math.sin(theta), math.cos(theta)
    radial = -c * 1.0 + s * -1.0
    assume(radial * radial + 2 * energy / m > 0.01)
    try:
        x_plus = bot.impact_map(1, np.array(x_minus), np.array([theta]))
    except errors.ReboundIntoWall:
        assume(False)
    gained = mech_energy(x_plus, m, g) - mech_energy(x_minus, m, g)
    assert gained == pytest.approx(energy, abs=1e-12)
    # The normal velocity is kept and the radial one reverses (eq. of Section VI).
    assert s * x_plus[2] + c * x_plus[3] == pytest.approx(s * 1.0 + c * -1.0, abs=1e-12)
    assert -c * x_plus[2] + s * x_plus[3] == pytest.approx(
        math.sqrt(radial**2 + 2 * energy / m), abs=1e-12
    )


def test_energy_schedule_indexed_by_impact():
    bot = parkourbot(energy=(0.1, 0.2, 0.3))
    assert [bot.impact_inputs(k, [0.75]) for k in (1, 2, 3)] == [[0.75, 0.1], [0.75, 0.2],
                                                                  [0.75, 0.3]]
    np.testing.assert_array_equal(bot.impact_inputs_batch(np.array([3, 1]), np.array([[0.5], [0.6]])),
                                  [[0.5, 0.3], [0.6, 0.1]])
    with pytest.raises(ValueError, match="impact 4"):
        bot.impact_inputs(4, [0.75])
    with pytest.raises(ValueError, match="impact 4"):
        bot.impact_inputs_batch(np.array([1, 4]), np.array([[0.75], [0.75]]))
    traj = rollout(bot, X0, [0.75, 2.4, 0.75])
    e = [mech_energy(X0)] + [mech_energy(x) for x in traj.x_plus]
    np.testing.assert_allclose(np.diff(e), [0.1, 0.2, 0.3], atol=1e-12)
    # A slice keeps the schedule of its impacts (the receding-horizon planner's tail).
    tail = bot.sliced(1, 3)
    assert [tail.impact_inputs(k, [0.75])[1] for k in (1, 2)] == [0.2, 0.3]
    with pytest.raises(ValueError, match="impact 2"):
        parkourbot(energy=(0.1, float("nan")))
    with pytest.raises(ValueError, match="impact 1"):
        parkourbot(energy=float("inf"))


def test_energy_as_control_uses_the_second_component():
    bot = parkourbot(energy=5.0, energy_as_control=True)
    assert bot.control_dim == 2 and bot.controls == ("theta", "E")
    traj = rollout(bot, X0, [[0.8, 0.25], [2.3, -0.1]])
    e = [mech_energy(X0)] + [mech_energy(x) for x in traj.x_plus]
    np.testing.assert_allclose(np.diff(e), [0.25, -0.1], atol=1e-12)
    lo, hi = bot.control_bounds
    assert lo[1] == P.energy_bounds[0] and hi[1] == P.energy_bounds[1]
    assert parkourbot(energy_bounds=(-0.2, 0.3)).input_bounds("E") == (-0.2, 0.3)
    assert parkourbot().control_dim == 1


def test_impact_control_bounds_point_the_leg_at_each_wall_ahead():
    lo, hi = parkourbot(energy_as_control=True).impact_control_bounds(X0, 3)
    np.testing.assert_array_equal(lo, [[0.0, -0.5], [math.pi / 2, -0.5], [0.0, -0.5]])
    np.testing.assert_array_equal(hi, [[math.pi / 2, 0.5], [math.pi, 0.5], [math.pi / 2, 0.5]])
    lo, hi = parkourbot().impact_control_bounds(np.array([1.0, 0.0, -1.0, 0.0]), 2)
    np.testing.assert_array_equal(lo[:, 0], [math.pi / 2, 0.0])
    np.testing.assert_array_equal(hi[:, 0], [math.pi, math.pi / 2])


def test_sample_flight_is_the_ballistic_arc():
    bot = parkourbot(g=2.0)
    pts = bot.sample_flight(np.array([0.0, 1.0, 0.5, 2.0]), 3.0, 4.0, num=5)
    t = np.linspace(0, 1, 5)
    np.testing.assert_allclose(pts[:, 1], 1.0 + 2.0 * t - t * t)
    np.testing.assert_allclose(pts[:, 0], 0.5 * t)
    np.testing.assert_allclose(pts[:, 3], 2.0 - 2.0 * t)


# -- failure modes ------------------------------------------------------------------------

NAN = float("nan")

#: For each failure class: (pre-flight state, angle, energy, system) that triggers it.
FAILURE_CASES = {
    errors.NonFiniteInput: [
        ((NAN, -0.5, 1.0, 1.0), RIGHT, 0.0, BOT),
        ((-1.0, -0.5, float("inf"), 1.0), RIGHT, 0.0, BOT),
        ((-1.0, -0.5, 1.0, 1.0), NAN, 0.0, BOT),
        ((-1.0, -0.5, 1.0, 1.0), RIGHT, float("-inf"), BOT),
        ((-1.0, -0.5, 1.0, 1.0), RIGHT, 1e308, BOT),  # the post-impact speed overflows
        ((-1.0, 0.0, 1.0, 1e308), RIGHT, 0.0, BOT),  # the pre-impact height overflows
    ],
    errors.NoHorizontalVelocity: [((0.0, 0.0, 0.0, 1.0), RIGHT, 0.0, BOT)],
    errors.LegPointsAway: [
        ((-1.0, -0.5, 1.0, 1.0), LEFT, 0.0, BOT),
        ((1.0, -0.5, -1.0, 1.0), RIGHT, 0.0, BOT),
    ],
    errors.FootCannotReach: [
        ((1.1, -0.5, 1.0, 1.0), RIGHT, 0.0, BOT),  # foot at 1.31 > d = 1.21
        ((-1.1, -0.5, -1.0, 1.0), LEFT, 0.0, BOT),  # foot at -1.31 < -d
    ],
    errors.FlightTooLong: [((-1.0, -0.5, 0.05, 1.0), RIGHT, 0.0, BOT)],  # 40 > 20
    errors.BelowFloor: [((-1.0, -0.5, 1.0, -10.0), RIGHT, 0.0, BOT)],  # q2 = -22.5 < -10
    errors.LegNotCompressed: [((-1.0, -0.5, 1.0, 3.5), RIGHT, 0.0, BOT)],  # rdot = (1.5 - 1) / sqrt 2 > 0
    errors.InsufficientEnergy: [((-1.0, -0.5, 1.0, 1.0), RIGHT, -1.5, BOT)],  # 2 - 3 < 0
    errors.ReboundIntoWall: [((-1.0, -0.5, 1.0, 1.0), 1.4, 0.0, BOT)],  # steep leg: keeps going
}


def test_failure_cases_cover_every_failure_type():
    assert set(FAILURE_CASES) == set(errors.FAILURE_TYPES)
    assert errors.FAILURE_REASONS == tuple(t.reason for t in errors.FAILURE_TYPES)
    assert len(set(errors.FAILURE_REASONS)) == len(errors.FAILURE_REASONS)
    # The system's failure codes index its reasons, in the order they are checked.
    assert BOT.failure_reasons == errors.FAILURE_REASONS
    assert parkourbot(energy_as_control=True).failure_reasons == errors.FAILURE_REASONS


CASES = [(cls, *case) for cls, cases in FAILURE_CASES.items() for case in cases]


@pytest.mark.parametrize("impact", [1, 4])
@pytest.mark.parametrize(("cls", "x", "theta", "energy", "system"), CASES)
def test_each_failure_raises_its_error(cls, x, theta, energy, system, impact):
    with pytest.raises(errors.ImpactError) as info:
        step(x, theta, energy, system, impact)
    err = info.value
    assert type(err) is cls
    assert isinstance(err, ValueError)
    assert err.impact == impact
    assert err.reason == cls.reason
    assert str(err).startswith(f"impact {impact}: {cls.reason}: ")
    clone = pickle.loads(pickle.dumps(err))
    assert type(clone) is cls and str(clone) == str(err) and clone.impact == impact


@pytest.mark.parametrize(("cls", "x", "theta", "energy", "system"), CASES)
def test_batch_failure_code_matches_scalar(cls, x, theta, energy, system):
    duration, x_minus, x_plus, code = step_batch(np.array([x, X0]), [theta, RIGHT], [energy, 0.0],
                                                 system)
    assert code[0] == 1 + system.failure_reasons.index(cls.reason)
    assert code[1] == 0
    assert np.isfinite(x_minus).all() and np.isfinite(x_plus).all() and np.isfinite(duration).all()
    assert duration[0] == 0.0 and (x_plus[0] == x_minus[0]).all()
    np.testing.assert_allclose(x_plus[1], [1.0, -0.5, -1.0, 1.0], atol=1e-12)


def test_finite_values_whose_sum_overflows_are_not_a_non_finite_failure():
    # Every entry is finite; only their sum overflows. Scalar and batch agree on the outcome.
    x, u = [-1.0, 1.5e308, 1.0, 1.0], [RIGHT, 5e307]
    duration, x_minus, x_plus = BOT.step(1, x, u)
    assert duration == pytest.approx(2.0) and x_minus[1] == 1.5e308 and x_plus[2] < 0
    assert BOT.step_batch(np.array([x]), np.array([u]))[3].tolist() == [0]
    # A pre-impact state of finite entries summing past the largest float: the leg is not
    # compressed (the body still rises fast), not a non-finite state.
    x, u = [-1.0, 8e307, 1.0, 4e307], [RIGHT, 0.0]
    with pytest.raises(errors.LegNotCompressed):
        BOT.step(1, x, u)
    assert BOT.step_batch(np.array([x]), np.array([u]))[3].tolist() == [
        1 + errors.FAILURE_REASONS.index("leg_not_compressed")]


def test_failures_later_in_a_rollout_name_their_impact():
    good = [RIGHT, LEFT, RIGHT, LEFT, RIGHT]
    # Leg at impact 3 pointing at the wall behind.
    with pytest.raises(errors.LegPointsAway, match=r"^impact 3: leg_points_away") as info:
        rollout(parkourbot(), X0, good[:2] + [LEFT] + good[3:])
    assert info.value.impact == 3
    # Too much energy removed at impact 4.
    with pytest.raises(errors.InsufficientEnergy) as info:
        rollout(parkourbot(energy=(0, 0, 0, -1.5, 0)), X0, good)
    assert info.value.impact == 4 and "impact 4" in str(info.value)
    # A steep leg at impact 5 keeps the body moving into the right wall.
    with pytest.raises(errors.ReboundIntoWall) as info:
        rollout(parkourbot(), X0, good[:4] + [1.4])
    assert info.value.impact == 5
    # A long horizon falls below the floor when the chute has a high floor (impact 2 on).
    with pytest.raises(errors.BelowFloor) as info:
        rollout(parkourbot(floor=-0.6), X0, [0.6, 2.2, 0.6])
    assert info.value.impact == 2
    # Energy removed at impact 2 slows the body: the third flight (6.3) is too long.
    with pytest.raises(errors.FlightTooLong) as info:
        rollout(parkourbot(energy=(0.0, -0.9, 0.0), max_flight_time=2.5), X0, [RIGHT, LEFT, RIGHT])
    assert info.value.impact == 3 and "impact 3" in str(info.value)


def test_impact_map_rejects_non_finite_angle_and_state():
    bot = parkourbot()
    with pytest.raises(errors.NonFiniteInput, match="impact 2"):
        bot.impact_map(2, np.array([1.0, -0.5, 1.0, -1.0]), np.array([NAN]))
    with pytest.raises(errors.NonFiniteInput, match="impact 3"):
        bot.impact_map(3, np.array([1.0, NAN, 1.0, -1.0]), np.array([RIGHT]))
    with pytest.raises(errors.NonFiniteInput, match="impact 1"):
        parkourbot(energy_as_control=True).impact_map(
            1, np.array([1.0, -0.5, 1.0, -1.0]), np.array([RIGHT, float("inf")]))


def test_system_pickles_and_steps_identically():
    bot = parkourbot(energy=(0.1, -0.05, 0.2), m=1.5, l=0.35)
    clone = pickle.loads(pickle.dumps(bot))
    assert clone.params == bot.params and clone.schedule == bot.schedule
    angles = [0.75, 2.4, 0.8]
    a, b = rollout(bot, X0, angles), rollout(clone, X0, angles)
    assert (a.x_plus == b.x_plus).all() and (a.taus == b.taus).all()


# -- no NaN leaves the model ----------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False)
moderate = st.floats(-5.0, 5.0)
state_value = st.one_of(finite, moderate)


@given(
    x=st.tuples(state_value, state_value, state_value, state_value),
    theta=st.one_of(finite, st.floats(-7.0, 7.0)),
    energy=st.one_of(finite, st.floats(-2.0, 2.0)),
)
def test_fuzz_model_is_finite_or_raises(x, theta, energy):
    bot = parkourbot(energy=energy)
    try:
        tau, x_minus = bot.flight(1, np.array(x), 0.0, np.array([theta]))
        x_plus = bot.impact_map(1, x_minus, np.array([theta]))
    except errors.ImpactError as err:
        assert err.impact == 1 and err.reason in errors.FAILURE_REASONS
        return
    assert math.isfinite(tau) and tau > 0
    assert np.isfinite(x_minus).all() and np.isfinite(x_plus).all()


special = st.sampled_from([0.0, NAN, float("inf"), -float("inf"), 1e308, -1e308, 5e-324])
batch_value = st.one_of(moderate, moderate, special, finite)
row = st.tuples(
    st.tuples(batch_value, batch_value, batch_value, batch_value),
    st.one_of(st.floats(-4.0, 4.0), special, st.sampled_from([RIGHT, LEFT, math.pi / 2])),
    st.one_of(st.floats(-2.0, 2.0), special),
)


def near_orbit_row():
    return st.tuples(
        st.tuples(st.floats(-1.2, -0.8), st.floats(-1, 1), st.floats(0.5, 1.5), st.floats(-1, 2)),
        st.floats(0.3, 1.3),
        st.floats(-1.0, 1.0),
    )


@given(rows=st.lists(st.one_of(row, near_orbit_row()), min_size=1, max_size=12),
       m=st.floats(0.5, 2.0), g=st.floats(0.0, 2.0))
def test_batch_equals_scalar_exactly(rows, m, g):
    bot = parkourbot(m=m, g=g)
    x = np.array([r[0] for r in rows], dtype=float)
    theta = np.array([r[1] for r in rows], dtype=float)
    energy = np.array([r[2] for r in rows], dtype=float)
    duration, x_minus, x_plus, code = step_batch(x, theta, energy, bot)
    assert duration.shape == (len(rows),) and x_minus.shape == x_plus.shape == (len(rows), 4)
    assert np.isfinite(duration).all() and np.isfinite(x_minus).all() and np.isfinite(x_plus).all()
    for i in range(len(rows)):
        try:
            d_i, xm_i, xp_i = step(x[i], theta[i], energy[i], bot)
        except errors.ImpactError as err:
            assert code[i] == 1 + bot.failure_reasons.index(err.reason), (rows[i], err)
            continue
        assert code[i] == 0, rows[i]
        assert duration[i] == d_i
        assert (x_minus[i] == xm_i).all() and (x_plus[i] == xp_i).all()


@given(n=st.integers(1, 10), data=st.data())
def test_batch_steps_reproduce_a_rollout(n, data):
    angles = perturbed_path(n, data, 0.2)
    bot = parkourbot(energy=0.05)
    try:
        traj = rollout(bot, X0, angles)
    except errors.ImpactError:
        assume(False)
    x = X0[None].copy()
    for k in range(n):
        _, x_minus, x, code = step_batch(x, angles[k : k + 1], [0.05], bot)
        assert code[0] == 0
        assert (x_minus[0] == traj.x_minus[k]).all() and (x[0] == traj.x_plus[k]).all()


# -- parameters ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(m=0.0), "m"),
        (dict(m=-1.0), "m"),
        (dict(m=NAN), "m"),
        (dict(g=-0.1), "g"),
        (dict(g=float("inf")), "g"),
        (dict(l=0.0), "l"),
        (dict(l="long"), "l"),
        (dict(m=True), "m"),
        (dict(d=-1.0), "d"),
        (dict(d=NAN), "d"),
        (dict(floor=NAN), "floor"),
        (dict(max_flight_time=0.0), "max_flight_time"),
        (dict(max_flight_time=float("inf")), "max_flight_time"),
        (dict(energy_bounds=(1.0, -1.0)), "energy_bounds"),
        (dict(energy_bounds=(0.0, NAN)), "energy_bounds"),
        (dict(energy_bounds=(0.0, 1.0, 2.0)), "energy_bounds"),
        (dict(energy_bounds=0.5), "energy_bounds"),
        (dict(mass=1.0), "mass"),
    ],
)
def test_parameter_validation_names_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=f"'{name}'"):
        parkourbot(**kwargs)


def test_params_round_trip_through_dict():
    p = parkourbot(m=2.0, l=0.4, energy_bounds=(-1, 1)).params
    assert parkourbot(**p.to_dict()).params == p
    assert p.energy_bounds == (-1.0, 1.0)
    assert p.to_dict()["energy_bounds"] == [-1.0, 1.0]  # JSON: a list
    assert json.loads(json.dumps(p.to_dict())) == p.to_dict()
    with pytest.raises(AttributeError, match="read-only"):
        p.m = 3.0
