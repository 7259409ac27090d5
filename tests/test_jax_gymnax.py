"""``parkour_gym.jax.make`` is a gymnax env (gymnax 1.0.1's API, docs/jax.md): a PureJaxRL-style
loop written as for a gymnax env runs on it in float32 and in float64 (``jax_enable_x64``) with
the carries' dtypes unchanged; its step is the functional twin's; its spaces sample within their
bounds; the time limit truncates; ``api="gymnax-0.0"`` gives the five values of before 1.0."""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

import parkour_gym.jax as pj  # noqa: E402

ID = "ParkourBot-Climb-v1"
N_ENVS, N_STEPS = 16, 12


def purejaxrl_loop(env, params):
    """A PureJaxRL-style rollout as gymnax code writes it: ``jit(vmap)`` reset, then a
    ``lax.scan`` of ``vmap(step)`` with actions sampled from ``action_space(params)``; the
    carries ``(obs, state, key)``, the scan's outputs the six values."""
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    sample = jax.vmap(env.action_space(params).sample)

    def run(key):
        k_reset, key = jax.random.split(key)
        obs, state = reset(jax.random.split(k_reset, N_ENVS), params)

        def body(carry, _):
            obs, state, key = carry
            key, k_act, k_step = jax.random.split(key, 3)
            action = sample(jax.random.split(k_act, N_ENVS))
            keys = jax.random.split(k_step, N_ENVS)
            obs2, state2, reward, terminated, truncated, info = step(keys, state, action, params)
            return (obs2, state2, key), (obs, state, action, keys, obs2, state2, reward,
                                         terminated, truncated, info)

        first = (obs, state)
        _, trace = jax.lax.scan(body, (obs, state, key), None, N_STEPS)
        return first, trace

    return jax.jit(run)


@pytest.fixture(scope="module", params=[False, True], ids=["float32", "float64"])
def world(request):
    """``(x64, env, params, first, trace)``: the loop's run, everything traced and run under
    ``jax.enable_x64(x64)``."""
    x64 = request.param
    with jax.enable_x64(x64):
        env, params = pj.make(ID)
        first, trace = purejaxrl_loop(env, params)(jax.random.PRNGKey(0))
    return x64, env, params, first, trace


def _dtypes(tree):
    return [leaf.dtype for leaf in jax.tree.leaves(tree)]


def test_the_loop_runs_and_keeps_every_carry_dtype(world):
    x64, env, params, (obs0, state0), trace = world
    obs, state, _, _, obs2, state2, reward, terminated, truncated, info = trace
    floats = jnp.float64 if x64 else jnp.float32
    assert state0.x.dtype == floats and state2.x.dtype == floats
    assert _dtypes(state0) == _dtypes(state2)  # the scan also refuses a change
    space = env.observation_space(params)
    assert obs0.dtype == obs2.dtype == space.dtype == jnp.float32
    assert obs2.shape == (N_STEPS, N_ENVS, *space.shape)
    assert reward.dtype == jnp.float32 and terminated.dtype == truncated.dtype == jnp.bool_
    assert info["final_observation"].dtype == jnp.float32
    assert np.isfinite(np.asarray(reward)).all()
    # episodes end (random actions crash or finish the climb) and are reset inside step
    assert np.asarray(terminated).any() and not np.asarray(truncated).any()
    k = np.asarray(state2.k)
    assert (k[np.asarray(terminated)] == 0).all()
    assert (k[~np.asarray(terminated)] > 0).all()


def test_the_step_is_the_functional_twins(world):
    """The same key, state and action: the functional twin's five values (its ``done`` is
    ``terminated``), the reward in float32; ``final_observation`` the finished impact's."""
    x64, env, params, _, trace = world
    obs, state, action, keys, obs2, state2, reward, terminated, _, info = trace
    with jax.enable_x64(x64):
        fstep = jax.jit(jax.vmap(jax.vmap(env.func_env.step, in_axes=(0, 0, 0, None)),
                                 in_axes=(0, 0, 0, None)))
        fobs, fstate, freward, fdone, finfo = fstep(keys, state, action, params)
    np.testing.assert_array_equal(np.asarray(obs2), np.asarray(fobs))
    for a, b in zip(jax.tree.leaves(state2), jax.tree.leaves(fstate), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(reward), np.asarray(freward).astype(np.float32))
    np.testing.assert_array_equal(np.asarray(terminated), np.asarray(fdone))
    np.testing.assert_array_equal(np.asarray(info["failure"]), np.asarray(finfo["failure"]))
    ended = np.asarray(terminated)
    final = np.asarray(info["final_observation"])
    np.testing.assert_array_equal(final[~ended], np.asarray(obs2)[~ended])
    # a finished episode's last observation shows the finished state, not the new episode's
    np.testing.assert_array_equal(final[ended][:, :env.n],
                                  np.asarray(info["state"])[ended].astype(np.float32))
    assert not np.array_equal(final[ended], np.asarray(obs2)[ended])


def test_the_time_limit_truncates_and_resets():
    env, params = pj.make(ID)
    assert params.max_steps_in_episode.dtype == jnp.int32
    assert int(params.max_steps_in_episode) == env.N  # the default never cuts an episode
    short = params._replace(max_steps_in_episode=jnp.asarray(2, jnp.int32))
    env.check_params(short)
    step = jax.jit(env.step)
    obs, state = env.reset(jax.random.PRNGKey(0), short)
    action = jnp.array([0.7], jnp.float32)
    obs, state, _, terminated, truncated, _ = step(jax.random.PRNGKey(1), state, action, short)
    assert not terminated and not truncated and int(state.k) == 1
    before = state
    obs, state, _, terminated, truncated, info = step(jax.random.PRNGKey(2), state, action, short)
    assert not terminated and truncated and int(state.k) == 0  # cut and reset
    assert bool(info["truncated"]) and not bool(info["terminated"])
    flown = env.func_env.transition(before, action, jax.random.split(jax.random.PRNGKey(2))[0],
                                    short)
    np.testing.assert_array_equal(np.asarray(info["final_observation"]),
                                  np.asarray(env.func_env.observation(flown)))
    # the legacy five values: done = terminated | truncated, with the same keys
    legacy, _ = pj.make(ID, api="gymnax-0.0")
    out = jax.jit(legacy.step)(jax.random.PRNGKey(2), before, action, short)
    assert len(out) == 5 and bool(out[3])
    np.testing.assert_array_equal(np.asarray(out[0]), np.asarray(obs))


@pytest.mark.parametrize("value", [0, 2.5, -1])
def test_a_time_limit_that_is_no_whole_number_of_impacts_is_refused(value):
    env, params = pj.make(ID)
    with pytest.raises(ValueError) as info:
        env.step(jax.random.PRNGKey(0), env.reset(jax.random.PRNGKey(0))[1], jnp.zeros(1),
                 params._replace(max_steps_in_episode=value))
    assert str(info.value) == ("params.max_steps_in_episode must be a whole number >= 1 "
                               f"(impacts), got {float(value)}")


def test_an_unknown_api_is_one_line_before_any_work():
    with pytest.raises(ValueError) as info:
        pj.make("no-such-id", api="gymnax-2")
    assert str(info.value) == ("api must be one of 'gymnax-1.0', 'gymnax-0.0' (gymnax 1.0.1's "
                               "six-value step, or the five of gymnax before 1.0), got 'gymnax-2'")


@pytest.mark.parametrize("x64", [False, True], ids=["float32", "float64"])
def test_the_spaces_are_the_gymnasium_envs_and_sample_within_their_bounds(x64):
    with jax.enable_x64(x64):
        env, params = pj.make(ID)
        for space, gym_space in ((env.action_space(params), env.func_env.action_space),
                                 (env.observation_space(params), env.func_env.observation_space)):
            assert space.shape == gym_space.shape and space.dtype == gym_space.dtype
            np.testing.assert_array_equal(space.low, gym_space.low)
            np.testing.assert_array_equal(space.high, gym_space.high)
            draws = jax.jit(jax.vmap(space.sample))(jax.random.split(jax.random.PRNGKey(3), 2000))
            d = np.asarray(draws)
            assert d.dtype == np.float32 and d.shape == (2000, *space.shape)
            assert np.isfinite(d).all() and (d >= space.low).all() and (d <= space.high).all()
            assert all(bool(space.contains(row)) for row in d[:20])
            assert all(row in gym_space for row in d[:20])
            bounded = np.isfinite(space.low) & np.isfinite(space.high)
            width = (space.high - space.low)[bounded]
            # a uniform over the box: within 1% of each end
            assert (d.min(axis=0)[bounded] - space.low[bounded] < 0.01 * width).all()
            assert (space.high[bounded] - d.max(axis=0)[bounded] < 0.01 * width).all()
            assert (d[:, ~bounded].std(axis=0) > 0.5).all()  # unbounded: spread, not constant
            assert not bool(space.contains(np.where(bounded, space.high + 1, space.low)))


def test_the_func_env_stays_and_the_rest_is_forwarded():
    env, params = pj.make(ID)
    fenv, fparams = pj.func_env(ID)
    assert isinstance(env.func_env, pj.ImpactFuncEnv) and isinstance(fenv, pj.ImpactFuncEnv)
    assert env.world_names == fenv.world_names and env.name == ID and env.num_actions == 1
    heavy = env.with_world(params, world={"m": 1.3})
    assert float(heavy.world[env.world_names.index("m")]) == pytest.approx(1.3, rel=1e-6)
    assert len(fenv.step(jax.random.PRNGKey(0), fenv.reset(jax.random.PRNGKey(0))[1],
                         jnp.zeros(1), fparams)) == 5
