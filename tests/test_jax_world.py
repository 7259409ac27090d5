"""The JAX twin's world (``params.world``, ``params.parameter_noise``, ``EnvState.world``;
docs/jax.md, World): the default flies what it flew before, a world flies as the Gymnasium
env with that world, the reward stays the model's, the draw's law, ``vmap`` over worlds, and
the one-line refusals. One compiled twin of the climb serves most tests (params are traced)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

jax = pytest.importorskip("jax")
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
from jax_episodes import compare_episodes  # noqa: E402

import parkour_gym.jax as pj  # noqa: E402

ID = "ParkourBot-Climb-v1"

#: The rewards of 14 ``step`` calls (an autoreset among them) of the default twin of ``ID`` with
#: ``start_noise=0.01``, ``energy_noise=0.02`` (see the test), recorded with the twin of commit
#: 7ba0ae1, before the world existed (x64, XLA on an x86 CPU without fused multiply-adds, as
#: tests/conftest.py sets it).
BEFORE = ['-0x1.6c736d9838db3p-21', '-0x1.1f35cf40e53e2p-3', '-0x1.f09524139e763p-5',
          '-0x1.3741c016fd981p-5', '-0x1.f1a7043f127e2p-6', '-0x1.f2c90ed5b3444p-5',
          '-0x1.fc94be15187c1p-10', '-0x1.0d158a4421caep-4', '-0x1.f6ef018ae0654p-8',
          '-0x1.49ce27413a836p-6', '-0x1.3daec3e730d5dp-8', '-0x1.1036a201f965ap-4',
          '-0x1.72a68433553d4p-15', '-0x1.69a2646ae0c75p-5']
#: ``np.sum`` of the 14 post-impact states reported in ``info["state"]``, the same run.
BEFORE_STATES = '0x1.dee1dc7f0959bp+2'


@pytest.fixture(scope="module")
def twin():
    """``(env, params, reset, step, rollout)`` of ``ID``, jitted once: ``rollout(key, params)``
    runs ``ACTIONS`` through ``step`` (autoresets included) and returns the rewards ``(S,)``,
    the observations ``(S, d)`` and the first step's state."""
    env, params = pj.func_env(ID)

    def rollout(key, p):
        _, state = env.reset(key, p)

        def body(carry, a):
            s, k = carry
            k, kt = jax.random.split(k)
            obs, s, r, _, info = env.step(kt, s, a, p)
            return (s, k), (r, obs, info["world"])

        _, (rewards, obs, worlds) = jax.lax.scan(body, (state, key), ACTIONS)
        return rewards, obs, worlds

    return env, params, jax.jit(env.reset), jax.jit(env.step), jax.jit(rollout)


ACTIONS = jnp.asarray([[0.5 + 0.04 * (i % 5)] for i in range(14)])


@pytest.mark.skipif("--xla_cpu_max_isa=AVX" not in os.environ.get("XLA_FLAGS", ""),
                    reason="BEFORE was recorded without fused multiply-adds (x86, conftest.py)")
def test_the_default_world_flies_bit_for_bit_what_it_flew_before(twin):
    env, params, reset, step, _ = twin
    assert env.world_names == ("m", "g", "l", "d", "floor", "max_flight_time")
    assert np.asarray(params.world).tobytes() == np.asarray(params.model).tobytes()
    assert not np.asarray(params.parameter_noise).any()
    p = params._replace(start_noise=jnp.asarray(0.01), impact_noise=jnp.asarray(0.02))
    _, state = reset(jax.random.PRNGKey(7), p)
    key, rewards, states = jax.random.PRNGKey(8), [], []
    for a in ACTIONS:
        key, k = jax.random.split(key)
        _, state, r, _, info = step(k, state, a, p)
        rewards.append(float(r).hex())
        states.append(np.asarray(info["state"]).tolist())
    assert rewards == BEFORE
    assert float(np.sum(states)).hex() == BEFORE_STATES


def test_a_world_flies_as_the_gymnasium_env_with_that_world():
    """Observations, rewards, failures and ``info["world"]`` step for step, noise off; the
    ``-v2`` map (and the intervals observed) are the model's; the drag world flies the variant's
    integrated kernel against the drag-free model."""
    assert compare_episodes(ID, episodes=3, seed=4, world={"m": 1.3}) >= 6
    assert compare_episodes("ParkourBot-Climb-v2", episodes=2, seed=4, world={"m": 1.3}) >= 6
    assert compare_episodes("ParkourBot-Bounce-v1", episodes=2, seed=5,
                            world={"m": 0.9, "drag": 0.05}) >= 3


def test_the_twin_takes_the_gymnasium_envs_world_and_noise_as_its_defaults(twin):
    env, params, *_ = twin
    other, defaults = pj.func_env(ID, world={"m": 1.3}, parameter_noise={"g": 0.1})
    assert np.asarray(defaults.world).tolist() == np.asarray(
        env.with_world(params, world={"m": 1.3}).world).tolist()
    assert np.asarray(defaults.parameter_noise).tolist() == [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]
    assert np.asarray(defaults.model).tolist() == np.asarray(params.model).tolist()
    drag, dp = pj.func_env("ParkourBot-Bounce-v1", parameter_noise={"drag": 0.5})
    assert drag.world_names[-1] == "drag" and float(dp.world[-1]) == 0.0
    assert len(dp.model) == len(drag.world_names) - 1


def test_the_reward_is_the_models_task_cost_of_the_flown_states(twin):
    env, params, reset, step, _ = twin
    task = env.gym_env.task
    key = jax.random.PRNGKey(3)
    flown = {}
    for m in (1.0, 1.3):
        p = env.with_world(params, world={"m": m})
        _, state = reset(key, p)
        xs = []
        for a in ACTIONS[:task.n_impacts]:
            _, state, r, done, info = step(key, state, a, p)
            assert int(info["failure"]) == 0 and float(info["world"][0]) == m
            x, k, tau = np.asarray(info["state"]), int(info["impact"]), float(info["impact_time"])
            want = -float(p.reward_scale) * task.stage_cost(k, x.tolist(), tau)
            assert float(r) == pytest.approx(want, rel=1e-12, abs=1e-15)
            xs.append(x)
        flown[m] = np.array(xs)
    # the world changed the flight, the task did not follow it
    assert np.abs(flown[1.3] - flown[1.0]).max() > 1e-3


def _truncated_mean(std):
    """The mean of ``1 + std z`` for ``z`` a standard normal truncated to ``1 + std z > 0``."""
    a = 1 / std
    pdf = math.exp(-a * a / 2) / math.sqrt(2 * math.pi)
    cdf = 0.5 * (1 + math.erf(a / math.sqrt(2)))
    return 1 + std * pdf / cdf


def test_parameter_noise_draws_positive_seeded_worlds_of_the_truncated_law(twin):
    env, params, reset, step, _ = twin
    p = env.with_world(params, parameter_noise={"m": 0.6, "g": 0.1})
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    _, states = jax.jit(jax.vmap(reset, in_axes=(0, None)))(keys, p)
    w = np.asarray(states.world)
    nominal = np.asarray(params.world)
    assert (w[:, :2] > 0).all() and (w[:, 2:] == nominal[2:]).all()
    assert len(np.unique(w[:, 0])) == len(w) and (w[:, 0] != nominal[0]).all()
    assert (w[:, 0] < 0.4).sum() > 50  # the draw reaches deep into the tail, not a clip
    mean = _truncated_mean(0.6)  # 1.063; a clip at 0 would give 1.012
    assert abs(w[:, 0].mean() - mean) < 4 * 0.6 / math.sqrt(len(w))
    assert abs(w[:, 1].std() - 0.1) < 0.01
    # seeded: the same key the same world; the drawn world is the one flown
    _, again = reset(keys[17], p)
    assert np.asarray(again.world).tolist() == w[17].tolist()
    fixed = p._replace(world=jnp.asarray(w[17]), parameter_noise=jnp.zeros_like(p.world))
    _, s_fixed = reset(keys[17], fixed)
    _, drawn_next, *_ = step(keys[1], again, ACTIONS[0], p)
    _, fixed_next, *_ = step(keys[1], s_fixed._replace(x=again.x), ACTIONS[0], fixed)
    assert np.asarray(drawn_next.x).tolist() == np.asarray(fixed_next.x).tolist()


def test_vmap_over_worlds_gives_each_row_its_single_twin(twin):
    env, params, _, _, rollout = twin
    worlds = [{"m": 0.8, "g": 1.0}, {"m": 1.0, "g": 1.2}, {"m": 1.3, "g": 0.9}]
    rows = [env.with_world(params, world=w) for w in worlds]
    batch = jax.tree.map(lambda *a: jnp.stack(a), *rows)
    key = jax.random.PRNGKey(5)
    rewards, obs, flown = jax.jit(jax.vmap(rollout, in_axes=(None, 0)))(key, batch)
    for i, row in enumerate(rows):
        r, o, f = rollout(key, row)
        np.testing.assert_allclose(np.asarray(rewards[i]), np.asarray(r), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.asarray(obs[i]), np.asarray(o), rtol=1e-7, atol=1e-12)
        assert (np.asarray(flown[i])[:, :2] == [worlds[i]["m"], worlds[i]["g"]]).all()
    assert np.abs(np.diff(np.asarray(rewards), axis=0)).max() > 1e-4  # the worlds differ


def _one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert text and "\n" not in text, text
    return text


def test_bad_worlds_and_noise_are_one_line_errors(twin):
    env, params, _, _, _ = twin
    made = {
        "world names 'mass', which is not a physical parameter of parkourbot; known: m, g, l, d, "
        "floor, max_flight_time, drag": {"world": {"mass": 1.0}},
        "world parameter 'm' must be > 0, got -1.0": {"world": {"m": -1.0}},
        "parameter_noise['m'] must be a finite number >= 0, got -0.1": {"parameter_noise": {"m": -0.1}},
        "parameter_noise['g'] must be a finite number >= 0, got nan":
            {"parameter_noise": {"g": float("nan")}},
    }
    for message, kwargs in made.items():
        with pytest.raises(ValueError) as info:
            pj.make(ID, **kwargs)
        assert _one_line(info) == message
        with pytest.raises(ValueError) as info:  # the same check, params built from names
            env.with_world(params, **kwargs)
        assert _one_line(info) == message
    with pytest.raises(ValueError) as info:
        env.with_world(params, world={"drag": 0.1})
    assert _one_line(info).startswith("world names 'drag', which this twin of "
                                      "ParkourBot-Climb-v1 does not fly")
    key = jax.random.PRNGKey(0)
    _, state = env.reset(key, params)
    bad = {
        "params.world parameter 'm' must be > 0, got -1.0": params._replace(
            world=params.world.at[0].set(-1.0)),
        "params.parameter_noise['g'] must be a finite number >= 0, got -0.5": params._replace(
            parameter_noise=params.parameter_noise.at[1].set(-0.5)),
        "params.parameter_noise must be finite, got [inf, 0.0, 0.0, 0.0, 0.0, 0.0]: entry [0] is "
        "inf": params._replace(parameter_noise=params.parameter_noise.at[0].set(np.inf)),
    }
    for message, p in bad.items():
        for call in (env.check_params, lambda p: env.reset(key, p),
                     lambda p: env.step(key, state, ACTIONS[0], p)):
            with pytest.raises(ValueError) as info:
                call(p)
            assert _one_line(info) == message
    with pytest.raises(ValueError, match=r"^params.world must have shape \(6,\)"):
        env.check_params(params._replace(world=params.world[:5]))


def test_a_world_that_flies_past_float32_fails_as_the_gymnasium_env(twin):
    """``world={"m": 1e-300}`` (valid values) flies the climb's state to ~1e150: the impact
    fails with the Gymnasium env's ``state_out_of_range``, its reward and kept state; rows of
    other worlds in the same ``vmap`` fly on."""
    env, params, reset, step, rollout = twin
    far = env.with_world(params, world={"m": 1e-300})
    key = jax.random.PRNGKey(2)
    _, state = reset(key, far)
    _, _, r, done, info = step(key, state, ACTIONS[0], far)
    genv = env.gym_env
    genv.reset(seed=0, options={"world": {"m": 1e-300}})
    _, gym_r, _, _, gym_info = genv.step(np.asarray(ACTIONS[0], np.float32))
    assert int(info["failure"]) == gym_info["failure"] == 1 + env.failure_reasons.index(
        "state_out_of_range")
    assert bool(done) and float(r) == gym_r
    assert np.asarray(info["state"]).tolist() == np.asarray(state.x).tolist()
    batch = jax.tree.map(lambda *a: jnp.stack(a), params, far)
    rewards, obs, _ = jax.jit(jax.vmap(rollout, in_axes=(None, 0)))(key, batch)
    assert np.isfinite(np.asarray(obs)).all() and np.isfinite(np.asarray(rewards)).all()
    assert (np.asarray(rewards[1]) == float(r)).all()  # each episode fails at its first impact
    assert np.asarray(rewards[0]).max() > float(r)
