"""The explicit first derivative of Section V against central finite differences.

Every slot derivative of the ParkourBot (the product's system, generated from its definition) on
its own, then the assembled gradient (paper form, eqs. 11-12, and the adjoint form) and the full
Jacobian ``Upsilon_k^i``, at random feasible points for every ParkourBot task and N from 1 to 20.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given
from hypothesis import strategies as st
from shipped import TASK_IDS

from parkour_gym.errors import ImpactError
from parkour_gym.systems.parkourbot import SPEC, parkourbot
from parkour_gym.tasks import make_task, task_entry
from planners.derivatives import adjoint_gradient, linearize, paper_gradient, state_jacobian
from planners.objective import Objective

#: The ParkourBot's registered tasks (the paper's three cases).
PARKOURBOT_TASKS = tuple(t for t in TASK_IDS if task_entry(t).spec is SPEC)
H = 1e-5
RIGHT, LEFT = math.pi / 4, 3 * math.pi / 4


def central_difference(fun, z, h=H):
    """``d fun / d z`` by central differences with one Richardson step (error ``O(h^4)``).

    ``fun`` returns an array; the result has shape ``fun(z).shape + z.shape``.
    """
    z = np.asarray(z, dtype=float)

    def central(step):
        cols = []
        for j in range(z.size):
            e = np.zeros_like(z)
            e.flat[j] = step
            cols.append((np.asarray(fun(z + e)) - np.asarray(fun(z - e))) / (2 * step))
        return np.moveaxis(np.array(cols), 0, -1).reshape(np.shape(fun(z)) + z.shape)

    return (4 * central(h / 2) - central(h)) / 3


def assert_close(actual, expected, rtol=1e-5):
    scale = max(1.0, float(np.max(np.abs(expected))))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


def feasible(fun, *args):
    try:
        return fun(*args)
    except ImpactError:
        assume(False)


# -- slot derivatives of the model ------------------------------------------------------------

moving_right = st.tuples(
    st.floats(-1.2, 0.3), st.floats(-2.0, 2.0), st.floats(0.4, 3.0), st.floats(-2.0, 3.0)
)


@st.composite
def flight_case(draw):
    """A feasible flight: state moving at either wall, angle pointing at it, parameters."""
    q1, q2, v1, v2 = draw(moving_right)
    theta = draw(st.floats(0.15, 1.35))
    if draw(st.booleans()):  # mirror: moving left, leg at the left wall
        q1, v1, theta = -q1, -v1, math.pi - theta
    params = dict(g=draw(st.floats(0.2, 2.0)), l=draw(st.floats(0.1, 0.5)),
                  m=draw(st.floats(0.5, 2.0)))
    energy = draw(st.floats(-0.2, 0.5))
    return np.array([q1, q2, v1, v2]), draw(st.floats(-3.0, 3.0)), theta, energy, params


@given(case=flight_case(), energy_as_control=st.booleans())
def test_flight_derivatives_against_finite_differences(case, energy_as_control):
    x_prev, tau_prev, theta, energy, params = case
    bot = parkourbot(energy=0.0 if energy_as_control else energy,
                     energy_as_control=energy_as_control, **params)
    g = params["g"]
    xi = np.array([theta, energy]) if energy_as_control else np.array([theta])
    tau, x_minus = feasible(bot.flight, 1, x_prev, tau_prev, xi)
    # The perturbed flights must stay feasible too.
    feasible(lambda: central_difference(lambda z: bot.flight(1, z, tau_prev, xi)[0], x_prev))
    fd = bot.flight_derivatives(1, x_prev, tau_prev, xi, tau, x_minus)

    # D1 tau_k: with respect to the control.
    d1 = central_difference(lambda z: bot.flight(1, x_prev, tau_prev, z)[0], xi)
    assert fd.d_tau_d_control.shape == (bot.control_dim,)
    assert_close(fd.d_tau_d_control, d1)
    # D2 tau_k: with respect to the take-off state.
    d2 = central_difference(lambda z: bot.flight(1, z, tau_prev, xi)[0], x_prev)
    assert fd.d_tau_d_state.shape == (4,)
    assert_close(fd.d_tau_d_state, d2)
    # D3 tau_k: with respect to the take-off time.
    d3 = central_difference(lambda z: bot.flight(1, x_prev, z[0], xi)[0], np.array([tau_prev]))
    assert fd.d_tau_d_time == pytest.approx(float(d3[0]), rel=1e-6)

    # f: the paper's vector field [q1dot, q2dot, 0, -g] at both ends.
    def field(x):
        return np.array([x[2], x[3], 0.0, -g])

    np.testing.assert_allclose(fd.f_start, field(x_prev), atol=1e-14)
    np.testing.assert_allclose(fd.f_end, field(x_minus), atol=1e-14)
    # Phi solves dPhi/dt = A Phi, A = D1 f, Phi(tau, tau) = I (Section V).
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    assert fd.phi.shape == (4, 4)
    np.testing.assert_allclose(fd.phi, scipy.linalg.expm(A * (tau - tau_prev)), atol=1e-12)
    # The total derivative of x_k^- is alpha_k = Phi + f(x_k^-) D2 tau^T (eq. 21) ...
    dx_dstate = central_difference(lambda z: bot.flight(1, z, tau_prev, xi)[1], x_prev)
    assert_close(fd.phi + np.outer(fd.f_end, fd.d_tau_d_state), dx_dstate)
    # ... beta_k = f(x_k^-) D3 tau - Phi f(x_{k-1}^+) (eq. 21) ...
    dx_dtime = central_difference(lambda z: bot.flight(1, x_prev, z[0], xi)[1],
                                  np.array([tau_prev]))[:, 0]
    assert_close(fd.f_end * fd.d_tau_d_time - fd.phi @ fd.f_start, dx_dtime)
    # ... and the control moves x_k^- only through tau_k: f(x_k^-) D1 tau (eq. 25).
    dx_dxi = central_difference(lambda z: bot.flight(1, x_prev, tau_prev, z)[1], xi)
    assert_close(np.outer(fd.f_end, fd.d_tau_d_control), dx_dxi)


@st.composite
def impact_case(draw):
    """A feasible impact: pre-impact state, angle and energy with the rebound well defined."""
    v1 = draw(st.floats(0.3, 3.0))
    v2 = draw(st.floats(-3.0, 1.0))
    theta = draw(st.floats(0.15, 1.35))
    x_minus = np.array([draw(st.floats(0.5, 1.2)), draw(st.floats(-2.0, 2.0)), v1, v2])
    if draw(st.booleans()):
        x_minus[[0, 2]] *= -1
        theta = math.pi - theta
    m = draw(st.floats(0.5, 2.0))
    energy = draw(st.floats(-0.5, 1.0))
    s, c = math.sin(theta), math.cos(theta)
    radial = -c * x_minus[2] + s * x_minus[3]
    assume(radial < -0.05 and radial**2 + 2 * energy / m > 0.05)
    return x_minus, theta, energy, m


@given(case=impact_case(), energy_as_control=st.booleans())
def test_impact_map_derivatives_against_finite_differences(case, energy_as_control):
    x_minus, theta, energy, m = case
    bot = parkourbot(energy=0.0 if energy_as_control else energy,
                     energy_as_control=energy_as_control, m=m)
    xi = np.array([theta, energy]) if energy_as_control else np.array([theta])
    feasible(bot.impact_map, 1, x_minus, xi)
    d_state = feasible(central_difference, lambda z: bot.impact_map(1, z, xi), x_minus)
    d_control = feasible(central_difference, lambda z: bot.impact_map(1, x_minus, z), xi)
    der = bot.impact_map_derivatives(1, x_minus, xi)
    assert der.d_state.shape == (4, 4) and der.d_control.shape == (4, bot.control_dim)
    assert_close(der.d_state, d_state)
    assert_close(der.d_control, d_control)


def test_impact_map_derivatives_use_the_impact_energy_schedule():
    bot = parkourbot(energy=(0.0, 0.8))
    x_minus, xi = np.array([1.0, -0.5, 1.0, -1.0]), np.array([0.7])
    fd = central_difference(lambda z: bot.impact_map(2, z, xi), x_minus)
    assert_close(bot.impact_map_derivatives(2, x_minus, xi).d_state, fd)
    assert not np.allclose(bot.impact_map_derivatives(1, x_minus, xi).d_state, fd, atol=1e-3)


# -- the assembled gradient -------------------------------------------------------------------


@st.composite
def feasible_point(draw, energy_as_control=False, time_weight=0.0):
    """A task and a random feasible point near the period-1 orbit."""
    name = draw(st.sampled_from(PARKOURBOT_TASKS))
    n = draw(st.integers(1, 20))
    spread = 0.2 if n <= 6 else 0.06
    task = make_task(name, n_impacts=n, energy_as_control=energy_as_control,
                     time_weight=time_weight)
    offsets = draw(st.lists(st.floats(-spread, spread), min_size=n, max_size=n))
    base = task.initial_guess.copy()
    base[:, 0] = [(RIGHT if k % 2 == 0 else LEFT) + u for k, u in enumerate(offsets)]
    if energy_as_control:
        base[:, 1] = draw(st.lists(st.floats(-0.1, 0.2), min_size=n, max_size=n))
    z = base.ravel()
    # Feasible with a margin: every finite-difference neighbour too.
    for j in range(z.size):
        for sgn in (-1, 1):
            zz = z.copy()
            zz[j] += sgn * H
            feasible(task.cost, zz.reshape(base.shape))
    return task, z


def check_gradient(task, z):
    lin = linearize(task, z.reshape(task.initial_guess.shape))
    grad_paper, _ = paper_gradient(lin)
    grad_adjoint = adjoint_gradient(lin)
    def cost(w):
        return task.cost(w.reshape(task.initial_guess.shape))

    fd = central_difference(cost, z)
    assert grad_paper.shape == task.initial_guess.shape
    try:
        assert_close(grad_paper.ravel(), fd, rtol=1e-5)
    except AssertionError:
        # At steep points (gradients of 1e5 and more, near a singular impact) the difference's
        # truncation error dominates: then it must shrink as the step does (O(h^4) here).
        finer = central_difference(cost, z, h=H / 4)
        assert (np.abs(finer - grad_paper.ravel()).max()
                < np.abs(fd - grad_paper.ravel()).max() / 4)
    np.testing.assert_allclose(grad_adjoint, grad_paper, rtol=1e-9,
                               atol=1e-12 * max(1.0, np.abs(grad_paper).max()))
    return lin


@given(point=feasible_point())
def test_gradient_against_finite_differences(point):
    task, z = point
    check_gradient(task, z)


@pytest.mark.parametrize("name", PARKOURBOT_TASKS)
@pytest.mark.parametrize("n", [1, 2, 7, 20])
def test_gradient_every_task_and_horizon_at_the_initial_guess(name, n):
    task = make_task(name, n_impacts=n)
    check_gradient(task, task.initial_guess.ravel())


@given(point=feasible_point(time_weight=0.7))
def test_gradient_with_impact_time_cost(point):
    task, z = point
    lin = check_gradient(task, z)
    # D2 L_k = w_k (tau_k - tau_kd) enters C_k (the default targets are tau_kd = 2k).
    taus = lin.trajectory.taus
    np.testing.assert_allclose(lin.C[:, -1], 0.7 * (taus - 2.0 * np.arange(1, len(taus) + 1)),
                               atol=1e-12)


@given(point=feasible_point(energy_as_control=True))
def test_gradient_with_energy_as_control(point):
    task, z = point
    assert task.initial_guess.shape[1] == 2
    check_gradient(task, z)


@given(point=feasible_point())
def test_full_jacobian_against_finite_differences(point):
    task, z = point
    shape = task.initial_guess.shape
    N, m = shape
    lin = linearize(task, z.reshape(shape))
    _, jac = paper_gradient(lin)
    assert jac.shape == (N, 5, N, m)

    def states_and_times(w):
        traj = task.rollout(w.reshape(shape))
        return np.column_stack([traj.x_plus, traj.taus])

    fd = central_difference(states_and_times, z).reshape(N, 5, N, m)
    assert_close(jac, fd, rtol=1e-5)
    # eq. (11c): the k-th impact does not depend on later controls.
    for k in range(N):
        assert (jac[k, :, k + 1 :, :] == 0).all()
    np.testing.assert_allclose(state_jacobian(lin), jac.reshape(N * 5, N * m), rtol=1e-10,
                               atol=1e-12 * max(1.0, np.abs(jac).max()))


def test_full_jacobian_energy_as_control():
    task = make_task("climb", n_impacts=4, energy_as_control=True)
    z = task.initial_guess.ravel() + np.array([0.05, 0.01, -0.03, 0.02, 0.04, -0.01, 0.0, 0.03])
    shape = task.initial_guess.shape
    _, jac = paper_gradient(linearize(task, z.reshape(shape)))

    def states_and_times(w):
        traj = task.rollout(w.reshape(shape))
        return np.column_stack([traj.x_plus, traj.taus])

    fd = central_difference(states_and_times, z).reshape(4, 5, 4, 2)
    assert_close(jac, fd, rtol=1e-5)


@pytest.mark.parametrize("form", ["adjoint", "paper"])
def test_objective_gradient_and_infeasible_value(form):
    task = make_task("bounce", n_impacts=3)
    obj = Objective(task, form)
    z = task.initial_guess.ravel()
    calls = []
    fd = central_difference(lambda w: calls.append(w) or obj.value(w), z)
    assert_close(obj.gradient(z), fd, rtol=1e-5)
    assert obj.njev == 1 and obj.nfev == len(calls)
    bad = np.array([LEFT, LEFT, LEFT])  # the first leg points at the left wall
    assert obj.value(bad) == math.inf
    with pytest.raises(ImpactError, match="impact 1"):
        obj.gradient(bad)
    with pytest.raises(ValueError, match="gradient"):
        Objective(task, "numeric")
