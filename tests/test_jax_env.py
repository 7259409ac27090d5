"""The JAX kernels and functional environments (parkour_gym.jax) against the numba/numpy step
and the Gymnasium environments, in float64."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

jax = pytest.importorskip("jax")
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
from jax_episodes import compare_episodes  # noqa: E402
from shipped import ENV_IDS, TASK_IDS  # noqa: E402

import parkour_gym.jax as pj  # noqa: E402
from parkour_gym.codegen.roots import first_crossing, first_crossing_quadratic  # noqa: E402
from parkour_gym.definition import Equations, ImpactInput, Parameter, SystemSpec  # noqa: E402
from parkour_gym.jax.roots import first_crossing as jax_first_crossing  # noqa: E402
from parkour_gym.jax.roots import first_crossing_quadratic as jax_crossing  # noqa: E402
from parkour_gym.plugins import import_system  # noqa: E402
from parkour_gym.symbolic import SymbolicSystem  # noqa: E402
from parkour_gym.systems import twins  # noqa: E402,F401  (registers the guard-only twins)
from parkour_gym.tasks import make_task  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _own_system_task():
    """The README's own system (``docs/examples/own_system.py``), imported as ``--import`` does."""
    import_system(str(ROOT / "docs" / "examples" / "own_system.py"))
    return "ball-apex"


KERNEL_TASKS = (*TASK_IDS, *twins.TWINS)


def _random_rows(task, rng, B):
    """States and inputs about the task's own: its start and the post-impact states of its
    guess, perturbed, and inputs about its guess; some rows fail (every code is exercised)."""
    system = task.system
    traj_x = [np.asarray(task.x0, float)]
    x = list(task.x0)
    for k in range(1, task.n_impacts + 1):
        try:
            _, _, x = system.step(k, x, system.impact_inputs(k, task.initial_guess[k - 1]))
        except Exception:
            break
        traj_x.append(np.asarray(x))
    X = np.array([traj_x[i] for i in rng.integers(0, len(traj_x), B)])
    X = X * (1 + 0.2 * rng.standard_normal(X.shape)) + 0.05 * rng.standard_normal(X.shape)
    U = np.array([system.impact_inputs(k, task.initial_guess[k - 1])
                  for k in rng.integers(1, task.n_impacts + 1, B)], dtype=float)
    U = U * (1 + 0.3 * rng.standard_normal(U.shape)) + 0.1 * rng.standard_normal(U.shape)
    wide = slice(3, B // 4)  # far from the guess: the conditions fail
    U[wide] = 3 * U[wide] + 3 * rng.standard_normal(U[wide].shape)
    X[:3, 0] = [np.nan, np.inf, -np.inf]  # non-finite inputs
    return X, U


def _bowl_equations(s):
    """A ball in a circular bowl of radius ``R``: the guard ``|q|^2 - R^2`` is of degree 4 in
    ``t`` along the flight; the impact reflects the velocity off the wall, kicked inward by ``u``."""
    t = s.t
    normal = (s.q1 / s.R, s.q2 / s.R)
    outward = s.v1 * normal[0] + s.v2 * normal[1]
    return Equations(flight=[s.q1 + s.v1 * t, s.q2 + s.v2 * t - s.g * t**2 / 2, s.v1, s.v2 - s.g * t],
                     guard=s.q1**2 + s.q2**2 - s.R**2,
                     impact_map=[s.q1, s.q2, *(v - ((1 + s.e) * outward + s.u) * n
                                               for v, n in zip((s.v1, s.v2), normal, strict=True))],
                     impact_conditions=[("not_outward", outward > 0, "the ball does not move into the wall")])


BOWL = SystemSpec(name="bowl-jax", state=("q1", "q2", "v1", "v2"),
                  inputs=(ImpactInput("u", "inward kick, m/s"), ImpactInput("e", "restitution", default=0.8)),
                  parameters=(Parameter("g", 9.81, "m/s^2", "positive"), Parameter("R", 1.0, "m", "positive"),
                              Parameter("max_flight_time", 1.0, "s", "positive")),
                  equations=_bowl_equations, controls=("u",), noise_input="e")


def _bowl_rows(rng, B):
    """Take-offs inside the bowl, some thrown up too hard to reach the wall within 1 s."""
    radius = np.sqrt(rng.uniform(0, 1, B))
    angle = rng.uniform(0, 2 * np.pi, B)
    X = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), *rng.normal(0, 2, (2, B))])
    X[: B // 4, 3] = np.abs(X[: B // 4, 3]) + 6.0
    U = np.column_stack([rng.normal(0, 1, B), rng.uniform(0.5, 1.0, B)])
    X[:3, 0] = [np.nan, np.inf, -np.inf]
    return X, U


#: The kernel cases beyond the tasks: an integrated flight (drag) and a guard of degree 4.
OTHER_KERNELS = ("climb-drag", "bowl", "own-system")


@pytest.mark.parametrize("name", [*KERNEL_TASKS, *OTHER_KERNELS])
def test_the_jax_step_equals_the_compiled_step_with_its_failure_codes(name):
    rng = np.random.default_rng(7)
    if name == "bowl":
        system = SymbolicSystem(BOWL)
        X, U = _bowl_rows(rng, 400)
    else:
        task = (make_task(_own_system_task()) if name == "own-system" else
                make_task("climb", drag=0.1) if name == "climb-drag" else make_task(name))
        system = task.system
        X, U = _random_rows(task, rng, 400)
    T, X_minus, X_plus, code = system.step_batch(X, U)
    kernel, P = system.checked_jax_step()
    step = jax.jit(jax.vmap(kernel, in_axes=(0, 0, None)))
    jcode, jT, jXm, jXp = (np.asarray(v) for v in step(jnp.asarray(X), jnp.asarray(U), P))
    np.testing.assert_array_equal(jcode, code)
    ok = code == 0
    assert ok.sum() > 20 and (~ok).sum() > 3, (name, np.unique(code, return_counts=True))
    assert len(np.unique(code)) >= 2
    np.testing.assert_allclose(jT[ok], T[ok], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jXm[ok], X_minus[ok], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jXp[ok], X_plus[ok], rtol=1e-12, atol=1e-12)


def test_the_quadratic_crossing_equals_the_numba_functions():
    rng = np.random.default_rng(3)
    rows = rng.standard_normal((3000, 4))
    rows[:, 2] = -np.abs(rows[:, 2])         # below at take-off
    rows[:, 3] = 2 * np.abs(rows[:, 3])
    rows[:500, 0] = 0.0                      # lines
    rows[500:700, 2] = -1e-12                # just below
    rows[700:800, 3] = -1.0                  # t_max <= 0
    rows[800:900, 2] = np.abs(rows[800:900, 2])  # above at take-off
    want = np.array([first_crossing_quadratic(*r) for r in rows])
    got = np.asarray(jax.jit(jax.vmap(jax_crossing))(*(jnp.asarray(rows[:, i]) for i in range(4))))
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[~np.isnan(want)], want[~np.isnan(want)], rtol=1e-15, atol=0)
    assert (~np.isnan(want)).sum() > 500


@pytest.mark.parametrize("degree", [3, 4, 6])
def test_the_polynomial_crossing_equals_the_numba_function(degree):
    """Polynomials from known real roots (some with a leading 0 at run time, some constant),
    against :func:`parkour_gym.codegen.roots.first_crossing`. Roots closer than 0.05 are left
    out: there ``p`` is flat to rounding about the crossing (``p' ~ 1e-5``), and XLA's fused
    arithmetic, evaluated without ``jit`` the same float as the Python function, may stop a
    few hundred floats away, ``p`` evaluating to 0 at both."""
    rng = np.random.default_rng(degree)
    rows = []
    while len(rows) < 1000:
        roots = np.sort(rng.uniform(-1, 4, degree))
        if np.diff(roots).min() > 0.05:
            rows.append(np.poly(roots) * rng.choice([-1, 1]) * 10 ** rng.uniform(-3, 3))
    C = np.array(rows)
    C[::10, 0] = 0.0
    C[5::37, :-1] = 0.0
    t_max = rng.uniform(0.1, 5, len(C))
    t_max[:20] = -1.0
    want = np.array([first_crossing(c, t) for c, t in zip(C, t_max, strict=True)])
    crossing = jax.jit(jax.vmap(lambda c, t: jax_first_crossing([c[i] for i in range(degree + 1)], t)))
    got = np.asarray(crossing(jnp.asarray(C), jnp.asarray(t_max)))
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    found = ~np.isnan(want)
    assert found.sum() > 400
    np.testing.assert_allclose(got[found], want[found], rtol=1e-12, atol=0)


#: The ids whose -v2 feasible map takes the longest to compile (m = 2, or a twin of a fast one).
SLOW_IDS = {"Hopper-Stones-v2", "Juggler-v2", "Juggler-Height-v2", "ParkourBot-BounceTerminal-v2"}


@pytest.mark.parametrize("env_id", [pytest.param(e, marks=pytest.mark.slow) if e in SLOW_IDS else e
                                    for e in sorted(ENV_IDS)])
def test_the_jax_env_equals_the_gymnasium_env(env_id):
    assert compare_episodes(env_id, episodes=3) >= 3


def test_the_jax_env_equals_the_gymnasium_env_under_noise():
    noise = {"start_noise": 0.01, "energy_noise": 0.02}
    assert compare_episodes("ParkourBot-Climb-v2", episodes=3, seed=1, **noise) >= 10
    assert compare_episodes("ParkourBot-Bounce-v1", episodes=3, seed=2, **noise) >= 3


def test_jit_vmap_over_4096_envs_and_scan_over_an_episode():
    env, params = pj.func_env("ParkourBot-Climb-v1")
    B = 4096
    keys = jax.random.split(jax.random.PRNGKey(0), B)
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    assert obs.shape == (B, *env.observation_space.shape) and obs.dtype == jnp.float32
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (B, 1), minval=0.3, maxval=1.2)
    obs2, state2, reward, done, info = step(keys, state, actions, params)
    assert reward.shape == (B,) and done.dtype == jnp.bool_ and np.isfinite(np.asarray(reward)).all()

    # One episode in lax.scan with the planner's controls: the return is -J.
    from planners import plan

    task = make_task("climb")
    result = plan(task, method="gauss-newton")
    genv = gym.make("ParkourBot-Climb-v1").unwrapped
    genv.reset(seed=0)
    acts = []
    for xi in result.x:
        acts.append(genv.action_from_inputs(xi, genv._state))
        genv.step(acts[-1])

    def body(carry, a):
        s, key = carry
        key, k = jax.random.split(key)
        nxt = env.transition(s, a, k, params)
        return (nxt, key), env.reward(s, a, nxt, k, params)

    s0 = env.initial(jax.random.PRNGKey(0), params)
    _, rewards = jax.jit(lambda s: jax.lax.scan(body, (s, jax.random.PRNGKey(2)),
                                                jnp.asarray(np.array(acts))))(s0)
    assert -float(rewards.sum()) == pytest.approx(result.cost, rel=1e-9)


def test_the_gymnasium_vector_wrapper_steps():
    venv = pj.vector_env("ParkourBot-Bounce-v1", 8)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (8, *venv.single_observation_space.shape)
    obs, reward, terminated, truncated, info = venv.step(jnp.zeros((8, 1)))
    assert reward.shape == (8,) and np.isfinite(np.asarray(reward)).all()


@pytest.mark.parametrize("env_id", ["ParkourBot-Bounce-v1",
                                    pytest.param("ParkourBot-Climb-v2", marks=pytest.mark.slow)])
def test_the_jax_env_with_an_integrated_flight_equals_the_gymnasium_env(env_id):
    """With air drag every flight is integrated (DOP853 to the guard's event) in both."""
    assert compare_episodes(env_id, episodes=2, seed=3, drag=0.05, energy_noise=0.02) >= 3
