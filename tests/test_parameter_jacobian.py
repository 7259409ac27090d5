"""Exact parameter derivatives of one impact (``system.parameter_jacobian``, issue 35).

Every shipped system (the ParkourBot's climb system, its drag variant, the juggler, its
guard-only twin, the hopper) against central finite differences of ``system.step`` with one
parameter moved, at random feasible points; and against an independent form: JAX's forward-mode
derivative of the generated ``step_checked_jax`` with respect to its parameter arguments (the
closed-form systems: the same step, differentiated by JAX, not by sympy), the closed-form twin of
each guard-only system (the implicit function theorem against the closed form's direct
derivative), and the closed-form ParkourBot as the drag system's zero-drag limit (the
variational equation against the closed form).

The finite differences. ``step`` is smooth in the parameters where the impact is feasible, so a
central difference with one Richardson step, ``(4 D(h/2) - D(h)) / 3``, has truncation error
``O(h^4)`` (``~ h^4 |d^5 step / dp^5| / 480``) and rounding error ``~ 1e-16 |step| / h``. At
``h = 1e-3`` times the parameter's size (at least 1e-3) the truncation is ~1e-12 and the
rounding ~1e-13 relative for the closed-form and guard-only flights. An integrated flight's
``step`` is smooth only to the integrator's tolerance (rtol 1e-11: its step sequence changes
with the parameters), whose noise the difference divides by ``h``: ~1e-8 at ``h = 1e-3``. The
tests assert the issue's 1e-7 relative (the largest error over the whole Jacobian divided by
its largest entry) and, so that a steep point's truncation cannot hide a wrong derivative, the
error must also be within ``2 x`` the truncation estimate ``4/3 |D_R(h) - D_R(h/2)|`` where that
is larger (as ``tests/test_drag.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from parkour_gym.errors import ImpactError
from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.systems import hopper, juggler, twins
from parkour_gym.systems.parkourbot import DRAG_SPEC, parkourbot
from parkour_gym.tasks import make_task

#: The relative agreement with the finite differences (the issue's aim) and with an
#: independent closed form.
FD_RTOL, EXACT_RTOL = 1e-7, 1e-10

#: The finite-difference step, relative to the parameter's size.
H = 1e-3


def with_parameter(system: SymbolicSystem, name: str, value: float) -> SymbolicSystem:
    """``system`` with parameter ``name`` set to ``value``, every other one as it was (a derived
    default, the ParkourBot's ``d``, stays at its value)."""
    params = {**system.params.to_dict(), name: value}
    params = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
    return SymbolicSystem(system.spec, controls=system.controls, schedule=system.schedule,
                          **params)


def impact_outputs(system, x, u) -> np.ndarray:
    """``(duration, x_plus...)`` of :meth:`step`, shape ``(1 + n,)``."""
    T, _, x_plus = system.step(1, list(x), list(u))
    return np.array([T, *x_plus])


def finite_difference(system, x, u, names, h=H) -> np.ndarray:
    """``d (duration, x_plus) / d p`` by Richardson-extrapolated central differences, shape
    ``(1 + n, p)``; raises ImpactError where a neighbour is infeasible."""
    columns = []
    for name in names:
        p0 = float(getattr(system.params, name))
        step = h * max(1.0, abs(p0))

        def central(s, name=name, p0=p0):
            plus = impact_outputs(with_parameter(system, name, p0 + s), x, u)
            minus = impact_outputs(with_parameter(system, name, p0 - s), x, u)
            return (plus - minus) / (2 * s)

        columns.append((4 * central(step / 2) - central(step)) / 3)
    return np.array(columns).T


def analytic(system, x, u, names) -> np.ndarray:
    d_T, d_x = system.parameter_jacobian(x, u, names)
    assert d_T.shape == (len(names),) and d_x.shape == (system.state_dim, len(names))
    return np.vstack([d_T[None], d_x])


def relative_error(actual, expected) -> float:
    """The largest entry's error over the largest entry of ``expected``."""
    return float(np.abs(actual - expected).max() / np.abs(expected).max())


def feasible(fun, *args):
    try:
        return fun(*args)
    except ImpactError:
        assume(False)


# -- the systems and their random feasible points ----------------------------------------------
#
# A point is drawn with ``uniform(low, high)`` and ``coin()``: hypothesis' draws in the property
# tests, a seeded generator's in the printed figures.

def bot_point(uniform, coin):
    """A ParkourBot take-off moving at either wall with the leg pointing at it (tests/
    test_gradient.py's flight_case) and an energy input."""
    q1, q2, v1, v2 = uniform(-1.2, 0.3), uniform(-2.0, 2.0), uniform(0.4, 3.0), uniform(-2.0, 3.0)
    theta = uniform(0.15, 1.35)
    if coin():
        q1, v1, theta = -q1, -v1, math.pi - theta
    return [q1, q2, v1, v2], [theta, uniform(-0.1, 0.4)]


def drag_point(uniform, coin):
    """A drag ParkourBot take-off (tests/test_drag.py's flight cases), mirrored or not."""
    q1, q2, v1, v2 = uniform(-0.8, 0.5), uniform(-1.0, 1.0), uniform(0.5, 1.5), uniform(-1.0, 1.5)
    theta = uniform(0.4, 1.2)
    if coin():
        q1, v1, theta = -q1, -v1, math.pi - theta
    return [q1, q2, v1, v2], [theta, uniform(-0.1, 0.3)]


def juggler_point(uniform, coin):
    """A ball above the paddle; the tilt, the paddle's speed, the restitution and height."""
    x = [uniform(-0.3, 0.3), uniform(0.3, 2.0), uniform(-0.5, 0.5), uniform(-1.0, 2.0)]
    return x, [uniform(-0.3, 0.3), uniform(-1.0, 1.0), uniform(0.5, 0.95), uniform(-0.2, 0.2)]


def hopper_point(uniform, coin):
    """A hip moving forward above the stone, the leg swung forward, an energy input."""
    x = [uniform(-0.5, 0.5), uniform(0.7, 1.3), uniform(0.5, 2.0), uniform(-1.0, 1.5)]
    return x, [uniform(0.05, 0.6), uniform(-0.2, 0.5), uniform(0.0, 0.15)]


def _juggler_guard():
    return SymbolicSystem(twins.TWINS["juggle-guard"][0], controls=("phi", "u"))


def _hopper_closed():
    return SymbolicSystem(twins.TWINS["hop-closed"][0])


#: label -> (the system, a point strategy's body, parameter draws ``(name, low, high)``).
SYSTEMS = {
    "climb": (lambda: make_task("climb").system, bot_point,
              (("m", 0.5, 2.0), ("g", 0.5, 2.0), ("l", 0.1, 0.5))),
    "drag": (lambda: parkourbot(drag=0.1), drag_point,
             (("drag", 0.01, 0.3), ("g", 0.5, 1.5))),
    "juggler": (juggler.juggler, juggler_point, (("g", 5.0, 12.0),)),
    "juggler-guard": (_juggler_guard, juggler_point, (("g", 5.0, 12.0),)),
    "hopper": (lambda: SymbolicSystem(hopper.SPEC), hopper_point,
               (("m", 0.5, 2.0), ("g", 5.0, 12.0), ("l", 0.3, 0.6))),
}

_BUILT: dict = {}


def system_of(label: str) -> SymbolicSystem:
    if label not in _BUILT:
        _BUILT[label] = SYSTEMS[label][0]()
    return _BUILT[label]


def random_case(label, uniform, coin):
    """``(system with random parameters, x, u)`` of ``label`` (feasible or not)."""
    system = system_of(label)
    for name, low, high in SYSTEMS[label][2]:
        system = with_parameter(system, name, uniform(low, high))
    x, u = SYSTEMS[label][1](uniform, coin)
    return system, x, u


@st.composite
def case(draw, label):
    """A feasible :func:`random_case`."""
    system, x, u = random_case(label, lambda low, high: draw(st.floats(low, high)),
                               lambda: draw(st.booleans()))
    feasible(system.step, 1, x, u)
    return system, x, u


def seeded_cases(label, count, seed=35):
    """``count`` feasible :func:`random_case` from a seeded generator (every finite-difference
    neighbour feasible too)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        system, x, u = random_case(label, rng.uniform, lambda: rng.random() < 0.5)
        try:
            system.step(1, x, u)
            finite_difference(system, x, u, system.parameter_names)
        except ImpactError:
            continue
        out.append((system, x, u))
    return out


def check_against_finite_differences(system, x, u) -> float:
    names = system.parameter_names
    exact = analytic(system, x, u, names)
    fd = feasible(finite_difference, system, x, u, names)
    error = relative_error(exact, fd)
    if error >= FD_RTOL:
        truncation = 4.0 / 3.0 * np.abs(
            fd - feasible(finite_difference, system, x, u, names, H / 2)).max()
        assert np.abs(exact - fd).max() < 2.0 * truncation, (error, truncation)
    return error


@pytest.mark.parametrize("label", [label for label in SYSTEMS if label != "drag"])
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=st.data())
def test_parameter_jacobian_against_finite_differences(label, data):
    system, x, u = data.draw(case(label))
    check_against_finite_differences(system, x, u)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=st.data())
def test_integrated_parameter_jacobian_against_finite_differences(data):
    system, x, u = data.draw(case("drag"))
    check_against_finite_differences(system, x, u)


# -- independent forms ------------------------------------------------------------------------

#: The closed-form systems whose JAX step JAX differentiates (the hopper's closed-form twin
#: stands for the hopper).
CLOSED_FORM = ("climb", "juggler", "hopper-closed")


def jax_parameter_jacobian(system, x, u) -> np.ndarray:
    """``d (duration, x_plus) / d P`` by ``jax.jacfwd`` of the generated ``step_checked_jax``
    with respect to its parameter arguments, in float64: shape ``(1 + n, p)``."""
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    step, P = system.checked_jax_step()
    x, u = jnp.asarray(x, dtype=jnp.float64), jnp.asarray(u, dtype=jnp.float64)

    def outputs(P):
        code, T, _, x_plus = step(x, u, P)
        return jnp.concatenate([T[None], x_plus]), code

    jacobian, code = jax.jacfwd(outputs, has_aux=True)(jnp.asarray(P, dtype=jnp.float64))
    assert int(code) == 0
    return np.asarray(jacobian)


def _closed_form_system(label):
    return _hopper_closed() if label == "hopper-closed" else system_of(label)


def _closed_form_cases(label, count):
    if label != "hopper-closed":
        return seeded_cases(label, count)
    # the hopper's points, flown by its closed-form twin
    return [(twins.twin_system(twins.TWINS["hop-closed"][0], system), x, u)
            for system, x, u in seeded_cases("hopper", count)]


@pytest.mark.parametrize("label", CLOSED_FORM)
def test_closed_form_parameter_jacobian_equals_jax_forward_mode(label):
    pytest.importorskip("jax")
    for system, x, u in _closed_form_cases(label, 10):
        exact = analytic(system, x, u, system.parameter_names)
        assert relative_error(exact, jax_parameter_jacobian(system, x, u)) < EXACT_RTOL


#: Each guard-only system and its closed-form twin (the same physics and parameters).
GUARD_TWINS = {"juggler-guard": lambda s: twins.twin_system(juggler.SPEC, s),
               "hopper": lambda s: twins.twin_system(twins.TWINS["hop-closed"][0], s)}


@pytest.mark.parametrize("label", GUARD_TWINS)
def test_guard_only_parameter_jacobian_equals_the_closed_form_twin(label):
    # The implicit function theorem on the guard against the closed form's direct derivative.
    for system, x, u in seeded_cases(label, 10):
        twin = GUARD_TWINS[label](system)
        assert twin.parameter_names == system.parameter_names
        assert relative_error(analytic(system, x, u, system.parameter_names),
                              analytic(twin, x, u, system.parameter_names)) < EXACT_RTOL


def test_zero_drag_variational_equation_equals_the_closed_form():
    # The integrated flight's variational equation at drag 0 against the closed form's
    # derivatives, for every parameter the two share; d/d drag only against differences.
    closed = parkourbot()
    integrated = SymbolicSystem(DRAG_SPEC, drag=0.0)
    names = closed.parameter_names
    for _, x, u in seeded_cases("climb", 5):
        error = relative_error(analytic(integrated, x, u, names), analytic(closed, x, u, names))
        assert error < 1e-8


# -- the interface ----------------------------------------------------------------------------

def test_named_columns_follow_the_names_order():
    system, x, u = seeded_cases("climb", 1)[0]
    d_T, d_x = system.parameter_jacobian(x, u, system.parameter_names)
    d_T2, d_x2 = system.parameter_jacobian(x, u, ["l", "g"])
    index = [system.parameter_names.index(n) for n in ("l", "g")]
    np.testing.assert_array_equal(d_T2, d_T[index])
    np.testing.assert_array_equal(d_x2, d_x[:, index])
    d_T1, d_x1 = system.parameter_jacobian(x, u, "g")
    assert d_T1.shape == (1,) and d_x1.shape == (4, 1)
    empty = system.parameter_jacobian(x, u, [])
    assert empty[0].shape == (0,) and empty[1].shape == (4, 0)


@pytest.mark.parametrize("name", ["energy_bounds", "gravity", "E", "q1"])
def test_unknown_or_pair_parameter_is_one_line(name):
    system, x, u = seeded_cases("climb", 1)[0]
    with pytest.raises(ValueError) as info:
        system.parameter_jacobian(x, u, ["g", name])
    message = str(info.value)
    assert "\n" not in message and repr(name) in message
    assert "known: m, g, l, d, floor, max_flight_time" in message


def test_infeasible_impact_raises_as_step():
    system = system_of("climb")
    with pytest.raises(ImpactError, match="impact 1"):
        system.parameter_jacobian([-1.0, -0.5, 1.0, 1.0], [3 * math.pi / 4, 0.0], ["g"])


def test_compiled_and_numpy_kernels_agree():
    for label in ("climb", "juggler-guard"):
        system, x, u = seeded_cases(label, 1)[0]
        if system._fast is system._kernels:
            pytest.skip("no numba")
        T = system.step(1, x, u)[0]
        args = (np.array([x]), np.array([u]), np.array([T]), system._P)
        for a, b in zip(system._fast.parameter_jacobian(*args),
                        system._kernels.parameter_jacobian(*args), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)


def independent_error(label, system, x, u) -> tuple[str, float]:
    """The independent form of ``label``'s derivatives at a point and the relative error."""
    names = system.parameter_names
    exact = analytic(system, x, u, names)
    if label in GUARD_TWINS:
        return "closed-form twin", relative_error(exact, analytic(GUARD_TWINS[label](system), x,
                                                                  u, names))
    if label == "drag":
        closed = parkourbot(**{k: v for k, v in system.params.to_dict().items() if k != "drag"})
        at_zero = with_parameter(system, "drag", 0.0)
        names = closed.parameter_names
        return "closed form at drag 0", relative_error(analytic(at_zero, x, u, names),
                                                       analytic(closed, x, u, names))
    return "jax.jacfwd", relative_error(exact, jax_parameter_jacobian(system, x, u))


def test_agreement_figures():
    """The figures of issue 35, printed (``pytest -s``): per system, the largest relative error
    over seeded feasible points against the finite differences and the independent form."""
    pytest.importorskip("jax")
    print("\nparameter_jacobian: largest relative error (max |error| / max |entry|)")
    for label in SYSTEMS:
        cases = seeded_cases(label, 4 if label == "drag" else 12)
        fd = max(check_against_finite_differences(*c) for c in cases)
        form = None
        other = 0.0
        for c in cases:
            try:
                form, error = independent_error(label, *c)
            except ImpactError:  # the drag's point infeasible without drag
                continue
            other = max(other, error)
        print(f"  {label:14s} finite differences {fd:.1e}   {form} {other:.1e}")
        assert fd < FD_RTOL
        assert other < (1e-8 if label == "drag" else EXACT_RTOL)
