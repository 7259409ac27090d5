"""The JAX twin as a gymnax environment (what ``parkour_gym.jax.make`` returns).

:class:`GymnaxEnv` has gymnax's ``Environment`` interface as of gymnax 1.0.1 (the latest
release; ``gymnax/environments/environment.py`` there), so rejax, PureJaxRL-style loops and
gymnax-based code use it as they use a gymnax env, with nothing in between:

* ``default_params``; ``action_space(params)`` and ``observation_space(params)`` are
  :class:`Box` es with gymnax's ``spaces.Box`` attributes (``low``, ``high``, ``shape``,
  ``dtype``, ``sample(key)``, ``contains(x)``);
* ``reset(key, params) -> (obs, state)``;
* ``step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)``
  (gymnax 1.x's six values): ``terminated`` the natural end (the task's ``N`` impacts flown or
  an impact failed), ``truncated`` the time limit ``params.max_steps_in_episode`` (impacts)
  reached first; an episode that is either is reset inside ``step`` (the returned ``obs`` and
  ``state`` are the new episode's), and ``info`` adds gymnax 1.x's ``terminated``,
  ``truncated`` and ``final_observation`` (the finished episode's last observation) to the
  twin's keys.

``api="gymnax-0.0"`` (:class:`GymnaxLegacyEnv`) gives the five values of gymnax before 1.0,
``(obs, state, reward, done, info)`` with ``done = terminated | truncated``: what rejax 0.1.3
(its ``PPO`` unpacks five, on gymnax 1.0.1's own envs too) and PureJaxRL's loops call.

Every other attribute (``with_world``, ``check_params``, ``world_names``, ``initial``,
``transition``, ...) is the Gymnasium functional twin's (:class:`~parkour_gym.jax.env.
ImpactFuncEnv`, :attr:`GymnaxEnv.func_env`), whose ``step`` keeps its five values.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from parkour_gym.jax.env import EnvParams, EnvState, ImpactFuncEnv

#: The step APIs :func:`parkour_gym.jax.make` offers: gymnax 1.0.1's six values, and the five of
#: gymnax before 1.0.
APIS = ("gymnax-1.0", "gymnax-0.0")


class Box:
    """gymnax's ``spaces.Box`` (1.0.1) over a Gymnasium ``Box``'s bounds: ``low`` and ``high``
    (numpy arrays of ``shape``, in ``dtype``), ``shape``, ``dtype``; jittable ``sample`` and
    ``contains``. Where gymnax's ``sample`` draws a uniform between the bounds (infinite for
    most of an observation), this one draws as Gymnasium's ``Box.sample`` does: uniform where
    both bounds are finite, ``low`` plus a standard exponential where only ``low`` is, ``high``
    minus one where only ``high`` is, a standard normal where neither is; always within the
    bounds."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.shape = tuple(shape)
        self.dtype = dtype
        self.low = np.broadcast_to(np.asarray(low, dtype), self.shape)
        self.high = np.broadcast_to(np.asarray(high, dtype), self.shape)

    @classmethod
    def of(cls, space) -> Box:
        """The :class:`Box` of a Gymnasium ``Box`` (its bounds, shape and dtype)."""
        return cls(space.low, space.high, space.shape, space.dtype)

    def __repr__(self):
        return f"Box(shape={self.shape}, dtype={np.dtype(self.dtype).name})"

    def sample(self, key: jax.Array) -> jax.Array:
        """One point of the box ``shape`` in ``dtype`` (see the class)."""
        k_uniform, k_exp, k_normal = jax.random.split(key, 3)
        low, high = jnp.asarray(self.low), jnp.asarray(self.high)
        bounded_low, bounded_high = np.isfinite(self.low), np.isfinite(self.high)
        width = jnp.where(bounded_low & bounded_high, high - low, 0)
        uniform = low + width * jax.random.uniform(k_uniform, self.shape, self.dtype)
        exp = jax.random.exponential(k_exp, self.shape, self.dtype)
        normal = jax.random.normal(k_normal, self.shape, self.dtype)
        value = jnp.where(bounded_low, jnp.where(bounded_high, uniform, low + exp),
                          jnp.where(bounded_high, high - exp, normal))
        return jnp.clip(value, low, high).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        """Whether every entry of ``x`` lies within the bounds (gymnax's test)."""
        x = jnp.asarray(x)
        return jnp.logical_and(jnp.all(x >= self.low), jnp.all(x <= self.high))


class GymnaxEnv:
    """The gymnax environment of a functional twin ``func_env``; see the module."""

    def __init__(self, func_env: ImpactFuncEnv):
        #: The Gymnasium functional twin (``initial``, ``transition``, ... and its own
        #: five-value ``step``): what :func:`parkour_gym.jax.func_env` returns.
        self.func_env = func_env
        self._action_space = Box.of(func_env.action_space)
        self._observation_space = Box.of(func_env.observation_space)

    def __getattr__(self, name: str):
        if name == "func_env":  # not set yet (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.func_env, name)

    @property
    def default_params(self) -> EnvParams:
        """The twin's default :class:`~parkour_gym.jax.env.EnvParams` (``gym.make``'s keywords;
        ``max_steps_in_episode`` the task's ``N`` impacts)."""
        return self.func_env.default_params

    @property
    def name(self) -> str:
        """The registered id."""
        return self.func_env.env_id

    @property
    def num_actions(self) -> int:
        """The action's components."""
        return self.func_env.num_actions

    def action_space(self, params: EnvParams | None = None) -> Box:
        """The Gymnasium env's action box (float32; the same for every params)."""
        return self._action_space

    def observation_space(self, params: EnvParams | None = None) -> Box:
        """The Gymnasium env's observation box (float32; the same for every params)."""
        return self._observation_space

    def reset(self, key: jax.Array, params: EnvParams | None = None) -> tuple[jax.Array, EnvState]:
        """``(obs, state)`` of a new episode: ``obs`` float32 ``observation_space.shape``."""
        return self.func_env.reset(key, params)

    def step(self, key: jax.Array, state: EnvState, action, params: EnvParams | None = None):
        """``(obs, state, reward, terminated, truncated, info)``, gymnax 1.0.1's: one impact; see
        the module. ``obs``, ``reward`` and ``info["final_observation"]`` are float32 whether
        ``jax_enable_x64`` is on or not (the state's floats, ``info``'s ``state`` and
        ``stage_cost`` are float64 with it; the float64 reward is :attr:`func_env`'s
        ``reward``)."""
        fenv = self.func_env
        p = fenv._checked_params(params)
        key_step, key_reset = jax.random.split(key)
        flown = fenv._next(state, action, key_step, p)
        # float32 as the observation, whatever the state's floats: a float64 reward in a loop of
        # float32 networks changes the dtype of its carries (rejax's and PureJaxRL's GAE scans).
        reward = fenv.reward(state, action, flown, key_step, p).astype(jnp.float32)
        terminated = flown.done
        truncated = ~terminated & (flown.k >= p.max_steps_in_episode)
        done = terminated | truncated
        out = jax.tree.map(lambda a, b: jnp.where(done, a, b), fenv._start(key_reset, p), flown)
        # The -v2 map, most of a step's work, once: on the state returned.
        out = fenv._with_intervals(out, p)
        obs = fenv.observation(out)

        def truncating():  # a truncated episode's last observation shows its own map
            return fenv.observation(fenv._with_intervals(flown, p))

        def ending():  # a terminated episode's shows none: the whole range
            return fenv.observation(flown)

        # Under a vmap with shared params a real branch: the default limit (N) pays nothing.
        last = jax.lax.cond(jnp.any(p.max_steps_in_episode < fenv.N), truncating, ending)
        info = {**fenv.transition_info(state, action, flown, p), "terminated": terminated,
                "truncated": truncated, "final_observation": jnp.where(done, last, obs)}
        return obs, out, reward, terminated, truncated, info

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r})"


class GymnaxLegacyEnv(GymnaxEnv):
    """:class:`GymnaxEnv` with gymnax's step before 1.0 (``api="gymnax-0.0"``): five values."""

    def step(self, key: jax.Array, state: EnvState, action, params: EnvParams | None = None):
        """``(obs, state, reward, done, info)``, ``done = terminated | truncated``; ``info`` as
        :meth:`GymnaxEnv.step`'s (with ``terminated`` and ``truncated``)."""
        obs, state, reward, terminated, truncated, info = super().step(key, state, action, params)
        return obs, state, reward, terminated | truncated, info


def check_api(api: Any) -> str:
    """``api`` if it is one of :data:`APIS`.

    Raises:
        ValueError: one line, for anything else.
    """
    if not isinstance(api, str) or api not in APIS:
        raise ValueError(f"api must be one of {', '.join(map(repr, APIS))} (gymnax 1.0.1's "
                         f"six-value step, or the five of gymnax before 1.0), got {api!r}")
    return api


def gymnax_env(func_env: ImpactFuncEnv, api: str = "gymnax-1.0") -> GymnaxEnv:
    """The gymnax env of ``func_env`` with ``api``'s step (checked by :func:`check_api`)."""
    return (GymnaxEnv if check_api(api) == "gymnax-1.0" else GymnaxLegacyEnv)(func_env)
