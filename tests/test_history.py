"""``history=k``: the observation stacks the last ``k`` impacts' (start state, action) pairs.

Checked on the single env, the vector env (its compiled and numpy paths) and the JAX twin:
``history=0`` is the observation without history, bit for bit; the pairs are the right states
and clipped actions, newest first, zeros before the episode's first impacts, and start again at
every reset and autoreset; the three give the same observations; bad values are one-line errors.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from shipped import ENV_IDS

from parkour_gym.arguments import MAX_HISTORY

K = 3

#: One id of each system and version: the ParkourBot's paper (-v0), toward-wall (-v1) and
#: feasible (-v2) actions, the juggler's two and the hopper's two action components.
IDS = ("ParkourBot-Climb-v0", "ParkourBot-Bounce-v1", "ParkourBot-Climb-v2", "Juggler-Walk-v1",
       "Juggler-Walk-v2", "Hopper-Stones-v2")


def make(env_id, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the note on a -v0/-v1 id
        return gym.make(env_id, **kwargs)


def make_vec(env_id, num_envs, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            **kwargs)


def actions_for(space, rng, steps, spread=1.0):
    """``steps`` float32 actions of ``space``, uniform about its middle over ``1.6 spread``
    times its width: beyond its bounds (clipped) at the largest spread."""
    middle, width = (space.low + space.high) / 2, 0.8 * spread * (space.high - space.low)
    return rng.uniform(middle - width, middle + width, (steps, *space.shape)).astype(np.float32)


def base_size(env):
    """The observation's length without history: state, ``k / N``, target, -v2's intervals."""
    n, a = env.task.system.state_dim, env.action_space.shape[0]
    return 2 * n + 1 + (2 * a if env.feasible_actions else 0)


def expected_history(pairs, k, width):
    """The history entries after ``pairs`` (oldest first, one per impact flown), ``k`` of them
    shown, newest first, zeros after: float32 ``(k * width,)``."""
    out = np.zeros((k, width), np.float32)
    for i, pair in enumerate(reversed(pairs[-k:] if k else [])):
        out[i] = pair
    return out.ravel()


def episode(env, actions, seed):
    """Observations and infos of the single env reset with ``seed`` over ``actions``
    (stopping at the episode's end)."""
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        obs, _, terminated, _, info = env.step(a)
        out.append((obs, info))
        if terminated:
            break
    return out


# -- the single env ------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_history_zero_is_the_observation_without_history_bit_for_bit(env_id):
    plain, zero, stacked = make(env_id).unwrapped, make(env_id, history=0).unwrapped, \
        make(env_id, history=K).unwrapped
    assert plain.history == zero.history == 0
    assert zero.observation_space == plain.observation_space
    assert zero.observation_space.shape == (base_size(zero),)
    size = base_size(zero)
    assert stacked.observation_space.shape[0] > size
    assert stacked.observation_space.low[:size].tolist() == zero.observation_space.low.tolist()
    assert stacked.observation_space.high[:size].tolist() == zero.observation_space.high.tolist()
    actions = actions_for(plain.action_space, np.random.default_rng(1), 8)
    for seed in (0, 1):
        runs = [episode(env, actions, seed) for env in (plain, zero, stacked)]
        assert len({len(run) for run in runs}) == 1
        for (o_plain, i_plain), (o_zero, _), (o_stacked, _) in zip(*runs, strict=True):
            assert o_zero.dtype == o_plain.dtype == np.float32
            assert o_zero.tobytes() == o_plain.tobytes()
            assert o_stacked[:size].tobytes() == o_plain.tobytes()
            n = len(i_plain["state"])
            assert o_plain[:n].tolist() == i_plain["state"].astype(np.float32).tolist()


@pytest.mark.parametrize("env_id", IDS[1:])  # -v0's middle angle is a vertical leg
def test_history_stacks_the_impacts_flown_and_starts_again_at_reset(env_id):
    env = make(env_id, history=K, start_noise=0.01).unwrapped
    space, box = env.observation_space, env.action_space
    n, a = env.task.system.state_dim, box.shape[0]
    size = base_size(env)
    assert space.shape == (size + K * (n + a),) and space.dtype == np.float32
    pair_low, pair_high = space.low[size:].reshape(K, n + a), space.high[size:].reshape(K, n + a)
    assert np.isneginf(pair_low[:, :n]).all() and np.isposinf(pair_high[:, :n]).all()
    assert (pair_low[:, n:] == box.low).all() and (pair_high[:, n:] == box.high).all()
    rng = np.random.default_rng(2)
    flown = 0
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        assert obs in space and not obs[size:].any()  # zeros before the first impact
        pairs = []
        spread = 1.0 if env.feasible_actions else 0.15  # -v1: about the middle, which flies
        for a_k in actions_for(box, rng, 12, spread):
            x = info["state"]
            obs, _, terminated, _, info = env.step(a_k)
            assert obs in space
            if info["failure"] == 0:  # a failed impact is not stacked: it was not flown
                pairs.append(np.concatenate([x, np.clip(a_k, box.low, box.high)]))
                flown += 1
            assert obs[size:].tobytes() == expected_history(pairs, K, n + a).tobytes()
            if terminated:
                break
    assert flown >= 2 * K


def test_a_failure_keeps_the_history_of_the_impacts_flown():
    env = make("ParkourBot-Bounce-v1", history=2).unwrapped
    obs, _ = env.reset(seed=0)
    first, _, _, _, _ = env.step([0.7])
    obs, _, terminated, _, info = env.step([1.55])  # a leg nearly vertical: rebound_into_wall
    assert terminated and info["failure"] != 0
    assert obs[9:].tobytes() == first[9:].tobytes() and first[9:13].tolist() == [-1, -0.5, 1, 1]


@pytest.mark.parametrize("value", [-1, 1.5, 3.0, True, "3", None, MAX_HISTORY + 1])
def test_bad_history_values_are_one_line_errors_naming_history(value):
    makers = [lambda: make("ParkourBot-Climb-v2", history=value),
              lambda: make_vec("Juggler-Walk-v1", 2, history=value)]
    for maker in makers:
        with pytest.raises(ValueError, match="^history must be an integer in") as err:
            maker()
        assert "\n" not in str(err.value)
    assert make("ParkourBot-Climb-v1", history=MAX_HISTORY).unwrapped.history == MAX_HISTORY
    assert make("ParkourBot-Climb-v1", history=np.int64(2)).unwrapped.history == 2


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_every_id_takes_history_through_make_and_make_vec(env_id):
    env = make(env_id, history=K)
    obs, _ = env.reset(seed=0)
    for a in actions_for(env.action_space, np.random.default_rng(3), 4):
        assert obs in env.observation_space
        obs, _, terminated, _, _ = env.step(a)
        if terminated:
            obs, _ = env.reset()
    venv = make_vec(env_id, 4, history=K)
    assert venv.single_observation_space == env.observation_space
    obs, _ = venv.reset(seed=0)
    for a in actions_for(venv.action_space, np.random.default_rng(4), 8):
        assert obs in venv.observation_space
        obs = venv.step(a)[0]
    assert obs in venv.observation_space and obs[:, base_size(env.unwrapped):].any()


@pytest.mark.parametrize("env_id", ["ParkourBot-Climb-v0", "Juggler-Walk-v1", "Hopper-Stones-v2"])
def test_gymnasium_check_env_passes_with_history(env_id):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the explained warnings: tests/test_env.py
        check_env(make(env_id, history=K).unwrapped)


def test_sb3_ppo_learns_a_few_steps_with_history():
    from stable_baselines3 import PPO

    env = make("ParkourBot-Climb-v2", history=K)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    assert model.observation_space == env.observation_space
    assert model.predict(env.reset(seed=0)[0], deterministic=True)[0] in env.action_space


# -- the vector env: each sub-environment is the single env ----------------------------------


@pytest.mark.parametrize(("env_id", "fused"), [("ParkourBot-Bounce-v1", True),
                                               ("ParkourBot-Bounce-v1", False),
                                               ("Juggler-Walk-v2", True),
                                               ("Hopper-Stones-v2", True)],
                         ids=["parkour-compiled", "parkour-numpy", "juggler-v2", "hopper-v2"])
def test_the_vector_env_equals_the_single_envs(env_id, fused):
    kwargs = {"history": K, "start_noise": 0.01}
    B, steps, seed = 4, 20, 5
    venv = make_vec(env_id, B, **kwargs)
    if fused:
        assert venv._fused is not None  # the compiled one-pass step (numba)
    else:
        venv._fused = None
    singles = [make(env_id, **kwargs) for _ in range(B)]
    actions = actions_for(venv.action_space, np.random.default_rng(6), steps)
    obs, _ = venv.reset(seed=seed)
    expected = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    assert np.array_equal(obs, np.array(expected))
    done, ended, stacked = np.zeros(B, bool), 0, 0
    size = base_size(singles[0].unwrapped)
    for a in actions:
        obs, reward, terminated, _, _ = venv.step(a)
        for i, env in enumerate(singles):
            if done[i]:
                o, r, t = env.reset()[0], 0.0, False
            else:
                o, r, t = env.step(a[i])[:3]
            assert obs[i].tobytes() == o.tobytes(), (i, obs[i], o)
            assert reward[i] == r and terminated[i] == t
        assert obs in venv.observation_space
        ended += int(terminated.sum())
        stacked = max(stacked, int((obs[:, size:] != 0).any(axis=1).sum()))
        done = terminated
    assert ended >= 2 and stacked >= 2  # autoresets happened, histories were stacked


# -- the JAX twin ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def twin():
    """``(env_id, func env, params, jitted step, jitted reset)`` of ``Juggler-Walk-v2``,
    history ``K`` (two action components, the -v2 intervals before the history)."""
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    import parkour_gym.jax as pj

    env_id = "Juggler-Walk-v2"
    fenv, params = pj.func_env(env_id, history=K)
    return env_id, fenv, params, jax.jit(fenv.step), jax.jit(fenv.reset)


def test_the_jax_twin_equals_the_gymnasium_env_and_resets_its_history(twin):
    import jax

    env_id, fenv, params, step, reset = twin
    genv = make(env_id, history=K).unwrapped
    assert fenv.observation_space == genv.observation_space
    n, a = genv.task.system.state_dim, genv.action_space.shape[0]
    obs, state = reset(jax.random.PRNGKey(0), params)
    assert state.history.shape == (K, n + a) and not np.asarray(state.history).any()
    g_obs, _ = genv.reset(seed=0)
    assert np.asarray(obs).tobytes() == g_obs.tobytes()
    size, ends = base_size(genv), 0
    for i, action in enumerate(actions_for(genv.action_space, np.random.default_rng(7), 16)):
        obs, state, reward, done, _ = step(jax.random.PRNGKey(i), state, action, params)
        g_obs, g_reward, g_done, _, _ = genv.step(action)
        assert bool(done) == g_done and float(reward) == pytest.approx(g_reward, rel=1e-12, abs=1e-12)
        if g_done:  # the twin has reset at once (gymnax): a fresh history
            assert not np.asarray(state.history).any() and not np.asarray(obs)[size:].any()
            g_obs, _ = genv.reset()
            ends += 1
        np.testing.assert_allclose(np.asarray(obs), g_obs, rtol=2e-7, atol=1e-12)
        assert np.asarray(obs) in genv.observation_space
    assert ends >= 1 and np.asarray(state.history).any()


def test_the_jax_twin_with_history_zero_has_an_empty_history():
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    import parkour_gym.jax as pj

    fenv, params = pj.func_env("ParkourBot-Bounce-v1")
    obs, state = fenv.reset(jax.random.PRNGKey(0), params)
    assert state.history.shape == (0, 5) and obs.shape == fenv.observation_space.shape == (9,)
    obs, state, *_ = fenv.step(jax.random.PRNGKey(1), state, np.array([0.7]), params)
    assert state.history.shape == (0, 5) and obs.shape == (9,)
    with pytest.raises(ValueError, match="^history must be"):
        pj.make("ParkourBot-Bounce-v1", history=-2)
