"""The hostile review of cfe2ad4 (issue 34), the JAX API and memory cases: the JAX twin checks its
inputs where the Gymnasium env does (X2, X4, X5), and SB3 training estimates its memory before
it allocates (M1, M2)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

import parkour_gym  # noqa: E402,F401  (registers the ids)
import parkour_gym.jax as pj  # noqa: E402


def _one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert text and "\n" not in text, text
    return text


# -- X2: an id that is no parkour-gym env ------------------------------------------------------


def test_x2_a_foreign_id_is_refused_with_the_documented_one_line_value_error():
    with pytest.raises(ValueError) as info:
        pj.make("CartPole-v1")
    assert _one_line(info) == ("CartPole-v1: CartPoleEnv is not a parkour-gym ImpactEnv, so it "
                               "has no JAX twin")


# -- X4: an infinite action is a failure in jit, as NaN is --------------------------------------


@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v1", "ParkourBot-Climb-v2"])
def test_x4_an_infinite_action_fails_the_impact_as_nan_does(env_id):
    env, params = pj.make(env_id)
    key = jax.random.PRNGKey(0)
    _, state = env.reset(key, params)
    step = jax.jit(env.step)
    code = env.failure_reasons.index("non_finite_input") + 1
    penalty = -float(params.reward_scale) * float(params.penalty) * env.N
    for value in (np.nan, np.inf, -np.inf):
        _, _, reward, done, info = step(key, state, jnp.array([value]), params)
        assert (int(info["failure"]), bool(done)) == (code, True), value
        assert float(reward) == pytest.approx(penalty, rel=1e-6), value
    # the Gymnasium twin refuses the same action before flying
    gym_env = gym.make(env_id).unwrapped
    gym_env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        gym_env.step(np.array([np.inf], np.float32))


# -- X5: the params are checked where they are concrete ---------------------------------------


def test_x5_bad_params_are_refused_by_reset_step_and_check_params():
    env, params = pj.make("ParkourBot-Climb-v1")
    key = jax.random.PRNGKey(0)
    _, state = env.reset(key, params)
    action = jnp.zeros(1)
    cases = {
        "params.penalty must be a finite number >= 0, got -5.0": params._replace(penalty=-5.0),
        "params.x0 must be finite, got [nan, 0.0, 1.0, 1.0]: entry [0] is nan":
            params._replace(x0=jnp.array([np.nan, 0.0, 1.0, 1.0])),
        "params.reward_scale must be > 0, got 0.0": params._replace(reward_scale=jnp.asarray(0.0)),
        "params.impact_noise must be a finite number >= 0, got -0.5":
            params._replace(impact_noise=jnp.asarray(-0.5)),
        "params.system: parkourbot parameter 'm' must be > 0, got -1.0":
            params._replace(system=params.system.at[0].set(-1.0)),
    }
    for message, bad in cases.items():
        for call in (lambda p: env.check_params(p), lambda p: env.reset(key, p),
                     lambda p: env.step(key, state, action, p)):
            with pytest.raises(ValueError) as info:
                call(bad)
            assert _one_line(info) == message
    # the defaults, and params varied within range, pass
    env.check_params(params._replace(impact_noise=jnp.asarray(0.02), penalty=jnp.asarray(0.0)))
    obs, _ = env.reset(key, params._replace(x0=jnp.array([-1.0, -0.5, 1.0, 1.5])))
    assert np.isfinite(np.asarray(obs)).all()
