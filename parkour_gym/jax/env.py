"""The functional JAX twin of an :class:`~parkour_gym.envs.impact.ImpactEnv`.

:class:`ImpactFuncEnv` follows Gymnasium's functional API
(:class:`gymnasium.experimental.functional.FuncEnv`: ``initial``, ``transition``,
``observation``, ``reward``, ``terminal``) and gymnax's (``reset(key, params) -> (obs, state)``,
``step(key, state, action, params) -> (obs, state, reward, done, info)``, resetting a finished
episode inside ``step`` as gymnax does). Everything it computes comes from the Gymnasium
environment it is built from: the task's start, targets and weights, the action layout (its
float32 bounds, the mirrored angle), the impact inputs before the action, the noise input, the
penalty and reward scale, the ``-v2`` feasible map (:mod:`parkour_gym.jax.feasible`) and the
system's checked step printed for JAX from its definition
(:mod:`parkour_gym.codegen.jax_kernels`). So one episode with the same actions and the same
noise draws has the Gymnasium env's rewards (``-reward_scale L_k``, the penalty
``-reward_scale * penalty * (N - k)`` at a failure) and observations.

Noise: ``initial`` draws ``start_noise * normal(key, (n,))`` and ``transition`` one
``impact_noise * normal(key)`` per impact on the system's noise input (the Gymnasium env's
``standard_normal`` calls, in the same order, from JAX keys instead of its ``np_random``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.experimental.functional import FuncEnv

from parkour_gym.jax.feasible import FeasibleMap


class EnvState(NamedTuple):
    """One episode's state: the post-impact state ``x`` (n,), the impact time ``tau``, the
    impacts flown ``k``, whether the episode is over, the last impact's failure code (0: none)
    and stage cost ``L_k`` (0 at the start and at a failure), and the observation's history
    ``(history, n + a)``: row ``i - 1`` the pair ``(x_{k-i}^+, a_{k-i+1})`` of the ``i``-th
    latest impact flown (its start state and the action given, clipped to the action box),
    zeros where ``k < i`` (the Gymnasium env's ``history`` keyword; ``(0, n + a)`` without)."""

    x: jax.Array
    tau: jax.Array
    k: jax.Array
    done: jax.Array
    failure: jax.Array
    stage_cost: jax.Array
    history: jax.Array


class EnvParams(NamedTuple):
    """What an episode may vary (``params._replace(...)``): the start state ``x0`` (n,) and
    time ``tau0``, the start noise std, the impact noise std (the Gymnasium env's
    ``energy_noise`` on the ParkourBot), the failure penalty per impact not flown and the reward
    scale (the Gymnasium env's ``reset`` options and keywords); and the system's parameters
    ``system`` in its specification's order (the kernel reads them traced)."""

    x0: jax.Array
    tau0: jax.Array
    start_noise: jax.Array
    impact_noise: jax.Array
    penalty: jax.Array
    reward_scale: jax.Array
    system: jax.Array


class ImpactFuncEnv(FuncEnv):
    """The functional twin of the Gymnasium environment ``env`` (an unwrapped
    :class:`~parkour_gym.envs.impact.ImpactEnv`); see the module. ``default_params`` are the
    env's keywords."""

    def __init__(self, env):
        from parkour_gym.envs.impact import ImpactEnv

        if not isinstance(env, ImpactEnv):
            name = env.spec.id if env.spec is not None else type(env).__name__
            raise ValueError(f"{name}: {type(env).__name__} is not a parkour-gym ImpactEnv, so "
                             "it has no JAX twin")
        task, layout = env.task, env.layout
        system = task.system
        if not hasattr(system, "checked_jax_step"):
            raise ValueError(f"task {task.name!r}: {type(system).__name__} is not a "
                             "SymbolicSystem, so no JAX kernel is printed for it")
        self.system_step, system_params = system.checked_jax_step()
        #: The Gymnasium env, whose checks :meth:`check_params` runs.
        self.gym_env = env
        self._system_parameters = tuple(p for p in system.spec.parameters if p.symbolic)
        self.env_id = env.spec.id if env.spec is not None else None
        self.observation_space = env.observation_space
        self.action_space = env.action_space
        self.history = env.history
        self.failure_reasons = env.failure_reasons
        self.n, self.N = system.state_dim, task.n_impacts
        self.inputs = tuple(layout.inputs)
        self.low, self.high = np.array(layout.low), np.array(layout.high)
        self.mirrored = tuple(layout._mirrored)
        self.base = jnp.asarray(env._base_inputs)
        self.noise_index = env._noise_index
        self.context = jnp.asarray(env._context)
        self.weights, self.targets = jnp.asarray(task.weights), jnp.asarray(task.targets)
        self.time_weights = jnp.asarray(task.time_weights)
        self.time_targets = jnp.asarray(task.time_targets)
        self.feasible = (FeasibleMap(env.feasible, self.system_step)
                         if env.feasible_actions else None)
        self._params = EnvParams(
            x0=jnp.asarray(env._x0), tau0=jnp.asarray(float(task.tau0)),
            start_noise=jnp.asarray(env.start_noise), impact_noise=jnp.asarray(env.impact_noise),
            penalty=jnp.asarray(env.penalty), reward_scale=jnp.asarray(env.reward_scale),
            system=jnp.asarray(system_params))
        super().__init__()

    def get_default_params(self, **kwargs) -> EnvParams:
        return self._params

    def check_params(self, params: EnvParams) -> None:
        """Check ``params`` as the Gymnasium env checks its keywords and reset options (its own
        checks: :meth:`~parkour_gym.envs.impact.ImpactEnv.check_start` for ``x0`` with the
        start noise, :func:`~parkour_gym.arguments.check_std` for the noise stds,
        :func:`~parkour_gym.arguments.check_non_negative` for the penalty,
        :func:`~parkour_gym.arguments.check_reward_scale`; ``tau0`` finite; each entry of
        ``system`` as the system's specification checks that parameter). ``x0``'s flight
        conditions are the env's system parameters', not ``params.system``'s.

        Outside ``jax.jit`` (concrete params) :meth:`initial` and :meth:`transition`, so
        :meth:`reset` and :meth:`step`, run this on every params they are given; under ``jit``
        the params are traced and cannot be checked: call this on them before.

        Raises:
            ValueError: one line naming the field (``params.penalty``, ...) and its value.
        """
        from parkour_gym.actions import real_array
        from parkour_gym.arguments import check_non_negative, check_reward_scale, check_std
        from parkour_gym.definition import _checked

        if not isinstance(params, EnvParams):
            raise ValueError(f"params must be an EnvParams (the second value of "
                             f"parkour_gym.jax.make), got {type(params).__name__}")

        def number(name):
            return float(real_array(np.asarray(getattr(params, name)), (), f"params.{name}"))

        start_noise, impact_noise = number("start_noise"), number("impact_noise")
        check_std("params.start_noise", start_noise)
        check_std("params.impact_noise", impact_noise)
        check_non_negative("params.penalty", number("penalty"))
        check_reward_scale("params.reward_scale", number("reward_scale"))
        number("tau0")
        self.gym_env.check_start(np.asarray(params.x0), start_noise, "params.x0")
        values = real_array(np.asarray(params.system), (len(self._system_parameters),),
                            "params.system")
        for parameter, value in zip(self._system_parameters, values.tolist(), strict=True):
            _checked(f"params.system: {self.gym_env.task.system.spec.name}", parameter, value)

    def _checked_params(self, params: EnvParams | None) -> EnvParams:
        """``params`` (``None``: the defaults), checked by :meth:`check_params` where concrete."""
        if params is None:
            return self.default_params
        if not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(params)):
            self.check_params(params)
        return params

    # -- FuncEnv --------------------------------------------------------------------------

    def initial(self, rng, params: EnvParams | None = None) -> EnvState:
        p = self._checked_params(params)
        x = p.x0 + p.start_noise * jax.random.normal(rng, (self.n,), dtype=p.x0.dtype)
        zero = jnp.zeros((), p.x0.dtype)
        history = jnp.zeros((self.history, self.n + len(self.inputs)), p.x0.dtype)
        return EnvState(x=x, tau=p.tau0 + zero, k=jnp.zeros((), jnp.int32),
                        done=jnp.zeros((), bool), failure=jnp.zeros((), jnp.int32),
                        stage_cost=zero, history=history)

    def _coming(self, k):
        """The coming impact's full inputs before the action, the next one's, and whether a
        next impact follows (the feasible map's lookahead)."""
        i = jnp.minimum(k, self.N - 1)
        look = k + 1 < self.N
        return self.base[i], self.base[jnp.minimum(k + 1, self.N - 1)], look

    def _layout_action(self, state: EnvState, action, p: EnvParams):
        """The action in the layout's coordinates (``-v2``: through the feasible map). A
        non-finite action (NaN or infinite) is NaN in every entry, so the kernel fails the impact
        with ``non_finite_input`` whatever the clipping and the feasible map would make of it."""
        a = jnp.asarray(action, dtype=state.x.dtype).reshape(len(self.inputs))
        a = jnp.where(jnp.isfinite(a).all(), a, jnp.nan)
        if self.feasible is None:
            return a
        base, nxt, look = self._coming(state.k)
        chosen, _ = self.feasible(state.x, base, jnp.where(look, nxt, base), look, a, p.system)
        return jnp.asarray(self.low) + chosen * (jnp.asarray(self.high) - jnp.asarray(self.low))

    def impact_inputs(self, state: EnvState, action, rng, params: EnvParams | None = None):
        """The coming impact's full inputs ``(M,)``: the action's (clipped to the float32
        bounds, mirrored by the side), the schedule's, and the noise."""
        p = self.default_params if params is None else params
        a = jnp.clip(self._layout_action(state, action, p), self.low, self.high)
        u = self.base[jnp.minimum(state.k, self.N - 1)]
        for j, i in enumerate(self.inputs):
            value = a[j]
            for jj, mirror, side in self.mirrored:
                if jj == j:
                    value = jnp.where(state.x[side] > 0, value, mirror - value)
            u = u.at[i].set(value)
        if self.noise_index is not None:
            u = u.at[self.noise_index].add(p.impact_noise * jax.random.normal(rng, dtype=u.dtype))
        return u

    def stage_cost(self, k, x, tau):
        """``L_k(x, tau)`` (:meth:`parkour_gym.tasks.Task.stage_cost`), ``k`` 1-based."""
        i = k - 1
        e = x - self.targets[i]
        dt = tau - self.time_targets[i]
        return 0.5 * (e @ self.weights[i] @ e) + 0.5 * self.time_weights[i] * dt * dt

    def transition(self, state: EnvState, action, rng, params: EnvParams | None = None) -> EnvState:
        p = self._checked_params(params)
        u = self.impact_inputs(state, action, rng, p)
        code, T, _, x_plus = self.system_step(state.x, u, p.system)
        failed = code != 0
        k = state.k + 1
        tau = state.tau + T
        stage = self.stage_cost(jnp.minimum(k, self.N), x_plus, tau)
        given = jnp.clip(jnp.asarray(action, state.x.dtype).reshape(len(self.inputs)),
                         self.action_space.low, self.action_space.high)
        pair = jnp.concatenate([state.x, given])[None]
        flown = EnvState(x=x_plus, tau=tau, k=k, done=k == self.N,
                         failure=jnp.zeros((), jnp.int32), stage_cost=stage,
                         history=jnp.concatenate([pair, state.history])[:self.history])
        crashed = state._replace(done=jnp.ones((), bool), failure=code.astype(jnp.int32),
                                 stage_cost=jnp.zeros_like(state.stage_cost))
        out = jax.tree.map(lambda a, b: jnp.where(failed, a, b), crashed, flown)
        return jax.tree.map(lambda a, b: jnp.where(state.done, a, b), state, out)

    def observation(self, state: EnvState, rng=None, params: EnvParams | None = None):
        p = self.default_params if params is None else params
        ctx = self.context[jnp.minimum(state.k, self.N)]
        parts = [state.x, ctx]
        if self.feasible is not None:
            base, nxt, look = self._coming(state.k)
            _, box = self.feasible(state.x, base, jnp.where(look, nxt, base), look,
                                   jnp.zeros(len(self.inputs), state.x.dtype), p.system)
            whole = jnp.tile(jnp.asarray([0.0, 1.0]), (len(self.inputs), 1))
            shown = jnp.where(jnp.isnan(box) | state.done, whole, box)
            width = jnp.asarray(self.high) - jnp.asarray(self.low)
            ends = jnp.asarray(self.low)[:, None] + shown * width[:, None]
            parts += [ends[:, 0], ends[:, 1]]
        parts.append(state.history.reshape(-1))
        return jnp.concatenate(parts).astype(jnp.float32)

    def reward(self, state: EnvState, action, next_state: EnvState, rng=None,
               params: EnvParams | None = None):
        p = self.default_params if params is None else params
        failed = next_state.failure != 0
        cost = jnp.where(failed, p.penalty * (self.N - state.k), next_state.stage_cost)
        return jnp.where(state.done, 0.0, -p.reward_scale * cost)

    def terminal(self, state: EnvState, rng=None, params: EnvParams | None = None):
        return state.done

    def state_info(self, state: EnvState, params: EnvParams | None = None) -> dict:
        return {"state": state.x, "impact": state.k, "impact_time": state.tau,
                "stage_cost": state.stage_cost, "failure": state.failure}

    def transition_info(self, state, action, next_state, params=None) -> dict:
        return self.state_info(next_state, params)

    # -- gymnax-style ----------------------------------------------------------------------

    def reset(self, key, params: EnvParams | None = None):
        """``(obs, state)`` of a new episode (gymnax's ``reset``)."""
        state = self.initial(key, params)
        return self.observation(state, key, params), state

    def step(self, key, state: EnvState, action, params: EnvParams | None = None):
        """``(obs, state, reward, done, info)`` (gymnax's ``step``): one impact; a finished
        episode is reset at once (the returned ``obs`` and ``state`` are the new episode's,
        ``reward``, ``done`` and ``info`` the finished impact's)."""
        key_step, key_reset = jax.random.split(key)
        next_state = self.transition(state, action, key_step, params)
        reward = self.reward(state, action, next_state, key_step, params)
        done = self.terminal(next_state)
        info = self.transition_info(state, action, next_state, params)
        obs_next = self.observation(next_state, key_step, params)
        obs_reset, state_reset = self.reset(key_reset, params)
        state_out = jax.tree.map(lambda a, b: jnp.where(done, a, b), state_reset, next_state)
        obs = jnp.where(done, obs_reset, obs_next)
        return obs, state_out, reward, done, info

    @property
    def num_actions(self) -> int:
        return len(self.inputs)

    def __repr__(self):
        return f"ImpactFuncEnv({self.env_id!r})"


def make_func_env(env_id: str, **kwargs: Any) -> tuple[ImpactFuncEnv, EnvParams]:
    """``(env, params)``: the functional twin of ``gym.make(env_id, **kwargs)`` and its
    default parameters."""
    import gymnasium as gym

    import parkour_gym  # noqa: F401  (registers the ids)

    env = gym.make(env_id, **kwargs).unwrapped
    try:
        func = ImpactFuncEnv(env)
    except ValueError:
        env.close()
        raise
    func.check_params(func.default_params)
    return func, func.default_params
