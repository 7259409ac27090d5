"""Guards of any smooth form (docs/systems.md, Impact detection): the certified search of
:mod:`parkour_gym.codegen.smooth_roots` against functions of known crossings, and the linear
inverted pendulum walker of ``tests/outside_lipm.py``, whose guard ``x cosh(t/Tc) + Tc v
sinh(t/Tc) - d`` is not a polynomial in ``t``: its impacts against the closed form, every
backend against the numpy kernels, its derivatives against finite differences and its
closed-form twin, the capture-point step of the textbook, and ``parkour-plan --import``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from parkour_gym.codegen import intervals
from parkour_gym.codegen.smooth_roots import first_crossing_smooth

HERE = Path(__file__).resolve().parent
OUTSIDE = HERE / "outside_lipm.py"


@pytest.fixture(scope="module")
def lipm():
    """The walker's module, imported once (its task registered for this process)."""
    sys.path.insert(0, str(HERE))
    try:
        import outside_lipm
    finally:
        sys.path.remove(str(HERE))
    return outside_lipm


@pytest.fixture(scope="module")
def task(lipm):
    from parkour_gym.tasks import make_task

    return make_task(lipm.TASK)


# -- the search -------------------------------------------------------------------------------


def _search(expr, t, *a):
    """The search of the guard ``expr`` in ``t`` and the symbols ``a`` (sympy), as the kernels
    print it: ``search(a values, t_max)`` and the printed guard ``value(t, a values)``."""
    import sympy as sp

    from parkour_gym.codegen.printers import Writer

    namespace = {"math": math, "numpy": np, "_NAN": math.nan,
                 **{h.__name__: h for h in intervals.HELPERS}}
    exec(Writer(sp, []).smooth_guard_functions(expr, t, list(a)), namespace)  # noqa: S102
    value = namespace["_guard_value"]
    return (lambda values, t_max: first_crossing_smooth(
        value, namespace["_guard_rate"], namespace["_guard_rate_bounds"], values, t_max)), value


@settings(max_examples=200, deadline=None)
@given(w=st.floats(0.5, 20.0), phase=st.floats(-3.0, 3.0), level=st.floats(-0.99, 0.99),
       t_max=st.floats(0.1, 5.0))
def test_the_search_finds_the_first_rising_crossing_of_a_sine(w, phase, level, t_max):
    import sympy as sp

    t, a, b, c = sp.symbols("t a b c", real=True)
    search, value = _search(sp.sin(a * t + b) - c, t, a, b, c)
    # sin(w t + phase) = level rising where w t + phase = asin(level) + 2 pi k
    first = math.asin(level) - phase
    first += 2 * math.pi * math.ceil(-first / (2 * math.pi))
    crossings = [(first + 2 * math.pi * k) / w for k in range(200)]
    expected = next((c for c in crossings if 0 < c <= t_max), math.nan)
    if abs(math.sin(phase) - level) < 1e-9 or abs(expected - t_max) < 1e-9 or \
            abs(first) < 1e-9:
        return  # a crossing at an end, decided by rounding
    got = search((w, phase, level), t_max)
    if math.isnan(expected):
        assert math.isnan(got)
    else:
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-14)
        # where the guard is >= 0, and < 0 just before (to its rounding)
        assert value(got, (w, phase, level)) >= 0 > value(got - 1e-11, (w, phase, level))


def test_the_search_misses_no_narrow_bump_and_finds_nanosecond_flights():
    import sympy as sp

    t, a = sp.symbols("t a", real=True)
    # a bump 2e-4 s wide at t = 1.3 s that a 256-sample grid of [0, 3] steps over
    bump = _search(2 * sp.exp(-((t - 1.3) / a) ** 2) - 1, t, a)[0]
    assert bump((1e-4,), 3.0) == pytest.approx(1.3 - 1e-4 * math.sqrt(math.log(2)), rel=1e-12)
    assert math.isnan(bump((1e-4,), 1.29))
    # a cosh guard crossed after 1e-9 s, and one never crossed (falls back below)
    rising = _search(sp.cosh(t) - 1 + a * sp.sinh(t) - 1e-9 * a, t, a)[0]
    assert rising((1.0,), 10.0) == pytest.approx(1e-9, rel=1e-6)
    never = _search(-sp.cosh(t) + a * sp.sinh(t), t, a)[0]
    assert math.isnan(never((0.5,), 10.0))


# -- the walker ---------------------------------------------------------------------------------


def _closed_form_time(x, v, Tc, d):
    """The first ``t`` with ``x cosh(t/Tc) + Tc v sinh(t/Tc) = d``: ``A y^2 - d y + B = 0`` in
    ``y = exp(t/Tc)``, ``A = (x + Tc v)/2``, ``B = (x - Tc v)/2``, the root above 1."""
    A, B = (x + Tc * v) / 2, (x - Tc * v) / 2
    disc = d * d - 4 * A * B
    with np.errstate(invalid="ignore", divide="ignore"):
        y = (d + np.sqrt(np.maximum(disc, 0))) / (2 * A)
        return np.where((A > 0) & (disc >= 0), Tc * np.log(y), np.nan)


def _rows(count, seed=0):
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-0.3, 0.15, count), rng.uniform(-0.2, 1.2, count)])
    return X, rng.uniform(0.0, 0.6, (count, 1))


def test_its_impacts_are_the_closed_forms_on_every_backend(task):
    system = task.system
    X, U = _rows(400)
    T, X_minus, X_plus, code = system.step_batch(X, U)
    Tc, d, t_max = system.params.Tc, system.params.d, system.params.max_flight_time
    exact = _closed_form_time(X[:, 0], X[:, 1], Tc, d)
    reaches = exact <= t_max
    assert np.array_equal(code == 0, reaches) and 50 < reaches.sum() < 390
    np.testing.assert_allclose(T[reaches], exact[reaches], rtol=1e-12)
    np.testing.assert_allclose(X_minus[reaches, 0], d, rtol=0, atol=1e-13)
    assert set(code[~reaches]) == {system.failure_reasons.index("no_impact") + 1}
    numpy_kernels = system._kernels
    Tn, _, Xpn, cn = numpy_kernels.step_batch(X, U, system._P)
    assert np.array_equal(cn, code) and np.array_equal(Tn[reaches], T[reaches])
    # (the state at T: numpy's cosh against libm's, equal to a rounding)
    np.testing.assert_allclose(Xpn[reaches], X_plus[reaches], rtol=1e-14, atol=1e-15)
    for i in np.flatnonzero(reaches)[:8]:  # the single step is the batch's row
        assert system.step(1, X[i].tolist(), U[i].tolist())[0] == T[i]


def test_its_jax_twin_gives_the_same_impacts(task):
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    system = task.system
    X, U = _rows(128, seed=1)
    T, _, X_plus, code = system._kernels.step_batch(X, U, system._P)
    step = jax.jit(jax.vmap(lambda x, v, s: system._kernels.step_checked_jax(x, v, s, *system._P)))
    cj, Tj, _, xpj = (np.asarray(a) for a in step(X[:, 0], X[:, 1], U[:, 0]))
    ok = code == 0
    assert np.array_equal(cj, code) and ok.sum() > 20
    np.testing.assert_allclose(Tj[ok], T[ok], rtol=1e-13)
    np.testing.assert_allclose(xpj[ok], X_plus[ok], rtol=1e-12, atol=1e-14)


def test_its_functional_jax_env_steps_as_its_gymnasium_env(lipm):
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    import gymnasium as gym

    import parkour_gym.jax as pj

    env, params = pj.make(lipm.ENV_ID)
    key = jax.random.PRNGKey(0)
    state = env.initial(key, params)
    single = gym.make(lipm.ENV_ID)
    single.reset(seed=0)
    for step in ([0.35], [0.3]):
        state = env.transition(state, jax.numpy.array(step), key, params)
        np.testing.assert_array_equal(np.asarray(env.observation(state, key, params)),
                                      single.step(np.array(step))[0])


def test_its_derivatives_match_finite_differences(task):
    from planners import checks

    rng = np.random.default_rng(2)
    for _ in range(3):
        z = np.clip(task.initial_guess + rng.normal(scale=0.03, size=task.initial_guess.shape),
                    0.25, 0.4)
        assert checks.check_gradient(task, z) < 1e-7
        assert checks.check_hessian(task, z) < 1e-5
        assert checks.check_parameter_jacobian(task, z) < 1e-7


def test_its_derivatives_match_its_closed_form_twin(lipm, task):
    """The implicit function theorem on the guard against the closed-form duration's own
    derivatives (an independent form), slot by slot."""
    import sympy as sp

    from parkour_gym.symbolic import SymbolicSystem

    def closed_form(s):
        A, B = (s.x + s.Tc * s.v) / 2, (s.x - s.Tc * s.v) / 2
        disc = s.d**2 - 4 * A * B
        eqs = lipm.equations(s)
        return dataclasses.replace(
            eqs, guard=None, duration=s.Tc * sp.log((s.d + sp.sqrt(disc)) / (2 * A)),
            flight_conditions=[("no_impact", (A > 0) & (disc >= 0), "never reaches d")])

    twin = SymbolicSystem(dataclasses.replace(lipm.SPEC, name="lipm-closed", equations=closed_form))
    system = task.system
    X, U = _rows(64, seed=3)
    T, _, _, code = system.step_batch(X, U)
    ok = code == 0
    X, U, T = np.ascontiguousarray(X[ok]), np.ascontiguousarray(U[ok]), T[ok]
    assert np.allclose(twin.step_batch(X, U)[0], T, rtol=1e-12)
    for name in ("flight_jacobian", "flight_hessian"):
        ours = system._fast.__dict__[name](X, U, T, system._P)
        theirs = twin._fast.__dict__[name](X, U, T, twin._P)
        for a, b in zip(ours if isinstance(ours, tuple) else (ours,),
                        theirs if isinstance(theirs, tuple) else (theirs,), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())


def test_a_step_onto_the_capture_point_brings_it_to_rest_over_the_foot(task):
    """The textbook's instantaneous capture point ``x + Tc v``: stepping there leaves the
    orbital energy ``v^2 - x^2 / Tc^2`` at 0, and the walker comes to rest over the new foot
    (``x, v -> 0``), so it never takes another step."""
    from parkour_gym.errors import ImpactError

    system = task.system
    Tc, d = system.params.Tc, system.params.d
    for x0 in ([-0.1, 0.5], [-0.2, 0.9], [0.0, 0.8]):
        T, x_minus, _ = system.step(1, x0, [0.3])
        capture = x_minus[0] + Tc * x_minus[1]
        x_plus = np.asarray(system.step(1, x0, [capture])[2])
        assert x_minus[0] == pytest.approx(d, rel=1e-14)
        assert x_plus[1] ** 2 - x_plus[0] ** 2 / Tc**2 == pytest.approx(0.0, abs=1e-14)
        # x(t) = x+ exp(-t / Tc): after 10 Tc, 4.5e-5 of it (rounding's share of the unstable
        # mode, 1e-16 exp(t / Tc), is still below 1e-11)
        rest = system.sample_flight(x_plus, 0.0, 10 * Tc, num=3)
        assert np.all(np.diff(np.abs(rest), axis=0) < 0)  # x and v shrink toward the foot
        np.testing.assert_allclose(rest[-1], x_plus * math.exp(-10), rtol=1e-6)
        with pytest.raises(ImpactError, match="not crossed within max_flight_time"):
            system.step(2, list(x_plus), [0.3])


def test_the_planner_stops_it_on_the_capture_point(task):
    import planners

    result = planners.plan(task)
    assert result.success and result.cost < 1e-10
    trajectory = task.rollout(result.x)
    Tc = task.system.params.Tc
    last_minus = trajectory.x_minus[-1]
    assert result.x[-1, 0] == pytest.approx(last_minus[0] + Tc * last_minus[1], abs=1e-6)
    x, v = trajectory.x_plus[-1]
    assert abs(v**2 - x**2 / Tc**2) < 1e-5


def test_parkour_plan_with_import_plans_it(tmp_path):
    proc = subprocess.run([sys.executable, "-c", "from planners.cli import main; main()",
                           "--import", str(OUTSIDE), "--task", "lipm-stop", "--json"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["task"] == "lipm-stop" and out["success"] and out["cost"] < 1e-10
    assert len(out["steps"]) == 3


def test_its_vector_env_equals_its_single_envs(lipm):
    """The fused compiled vector step (the search inside the compiled ``flight``) against
    single environments, bit for bit."""
    import gymnasium as gym

    actions = np.array([[[0.2], [0.35], [0.42]], [[0.3], [0.4], [0.1]], [[0.36], [0.3], [0.3]]])
    venv = gym.make_vec(lipm.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    singles = [gym.make(lipm.ENV_ID) for _ in range(3)]
    obs, _ = venv.reset(seed=0)
    assert np.array_equal(obs, [env.reset(seed=i)[0] for i, env in enumerate(singles)])
    flown = 0
    for step in actions:
        obs, reward, terminated, _, info = venv.step(step)
        flown += int(np.sum(info["failure"] == 0))
        for i, env in enumerate(singles):
            o, r, te, _, inf = env.step(step[i])
            assert np.array_equal(obs[i], o) and reward[i] == r and terminated[i] == te
            assert np.array_equal(info["failure"][i], inf["failure"])
        if terminated.any():
            break
    assert flown >= 3
