"""One episode loop of a Gymnasium env and its JAX twin on the same actions and noise draws,
shared by tests/test_jax_env.py and tests/test_jax_world.py (float64: they enable x64)."""

from __future__ import annotations

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import parkour_gym.jax as pj


class _Draws:
    """A stand-in for the Gymnasium env's ``np_random`` that returns given normal draws."""

    def __init__(self, draws):
        self.draws = list(draws)

    def standard_normal(self, size=None):
        value = self.draws.pop(0)
        return np.asarray(value) if size is not None else float(value)


def compare_episodes(env_id, episodes=4, seed=0, **kwargs):
    """Run the Gymnasium env and the JAX twin on the same actions and noise draws (``kwargs``:
    both ``make``'s keywords; a ``parameter_noise`` would draw differently, so none); the
    number of steps compared."""
    genv = gym.make(env_id, **kwargs).unwrapped
    fenv, params = pj.func_env(env_id, **kwargs)
    transition = jax.jit(fenv.transition)
    reward = jax.jit(fenv.reward)
    observe = jax.jit(fenv.observation)
    initial = jax.jit(fenv.initial)
    rng = np.random.default_rng(seed)
    genv.action_space.seed(seed)  # the same actions on every run
    key = jax.random.PRNGKey(seed)
    n = genv.task.system.state_dim
    steps = 0
    for _ in range(episodes):
        key, k0 = jax.random.split(key)
        state = initial(k0, params)
        start_draw = np.asarray(jax.random.normal(k0, (n,), dtype=jnp.float64))
        genv.reset(seed=int(rng.integers(1 << 30)))
        genv.np_random = _Draws([start_draw])
        obs, _ = genv.reset()
        np.testing.assert_allclose(np.asarray(state.x), genv._state, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(observe(state)), obs)
        done = False
        while not done:
            a = genv.action_space.sample() if rng.random() < 0.7 else np.zeros(genv.action_space.shape,
                                                                                  np.float32)
            key, kt = jax.random.split(key)
            genv.np_random = _Draws([float(jax.random.normal(kt, dtype=jnp.float64))])
            obs, r, done, _, info = genv.step(a)
            nxt = transition(state, jnp.asarray(a), kt, params)
            jr = float(reward(state, jnp.asarray(a), nxt, kt, params))
            assert jr == pytest.approx(r, rel=1e-12, abs=1e-12), (env_id, steps)
            assert bool(nxt.done) == done and int(nxt.failure) == info["failure"]
            np.testing.assert_allclose(np.asarray(nxt.x), info["state"], rtol=1e-12, atol=1e-12)
            assert float(nxt.stage_cost) == pytest.approx(info["stage_cost"], rel=1e-12, abs=1e-14)
            if "world" in info:  # made with world= or parameter_noise=: the same world flown
                flown = dict(zip(fenv.world_names, np.asarray(nxt.world).tolist(), strict=True))
                assert flown == {name: info["world"][name] for name in fenv.world_names}
            jobs = np.asarray(observe(nxt))
            np.testing.assert_allclose(jobs, obs, rtol=2e-7, atol=1e-12)
            state = nxt
            steps += 1
    return steps
