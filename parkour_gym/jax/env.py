"""The functional JAX twin of an :class:`~parkour_gym.envs.impact.ImpactEnv`.

:class:`ImpactFuncEnv` follows Gymnasium's functional API
(:class:`gymnasium.experimental.functional.FuncEnv`: ``initial``, ``transition``,
``observation``, ``reward``, ``terminal``) and has gymnax's before 1.0 (``reset(key, params) ->
(obs, state)``, ``step(key, state, action, params) -> (obs, state, reward, done, info)``,
resetting a finished episode inside ``step`` as gymnax does); the gymnax 1.0.1 env over it,
what ``parkour_gym.jax.make`` returns, is :mod:`parkour_gym.jax.gymnax_env`. Everything it
computes comes from the Gymnasium environment it is built from: the task's start, targets and
weights, the action layout (its float32 bounds, the mirrored angle), the impact inputs before
the action, the noise input, the penalty and reward scale, the ``-v2`` feasible map
(:mod:`parkour_gym.jax.feasible`) and the system's checked step printed for JAX from its
definition (:mod:`parkour_gym.codegen.jax_kernels`). So one episode with the same actions and
the same noise draws has the Gymnasium env's rewards (``-reward_scale L_k``, the penalty
``-reward_scale * penalty * (N - k)`` at a failure) and observations.

Noise: ``initial`` draws ``start_noise * normal(key, (n,))`` and ``transition`` one
``impact_noise * normal(key)`` per impact on the system's noise input (the Gymnasium env's
``standard_normal`` calls, in the same order, from JAX keys instead of its ``np_random``).

The world (:mod:`parkour_gym.world`; ``docs/environments.md``, World and model) is part of the
params: ``params.world`` the parameter values flown, ``params.parameter_noise`` their relative
stds, drawn at every ``initial`` (:meth:`ImpactFuncEnv.draw_world`) into ``EnvState.world``,
which ``transition`` flies; the task, the reward and the ``-v2`` map keep the model's values
(``params.model``). A ``jax.vmap`` over params of different worlds is domain randomization.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.experimental.functional import FuncEnv

from parkour_gym.actions import FLOAT32_MAX
from parkour_gym.errors import ENV_FAILURE_REASON
from parkour_gym.jax.feasible import FeasibleMap
from parkour_gym.world import check_parameter_noise, check_world, domain


class EnvState(NamedTuple):
    """One episode's state: the post-impact state ``x`` (n,), the impact time ``tau``, the
    impacts flown ``k``, whether the episode is over, the last impact's failure code (0: none)
    and stage cost ``L_k`` (0 at the start and at a failure), the observation's history
    ``(history, n + a)``: row ``i - 1`` the pair ``(x_{k-i}^+, a_{k-i+1})`` of the ``i``-th
    latest impact flown (its start state and the action given, clipped to the action box),
    zeros where ``k < i`` (the Gymnasium env's ``history`` keyword; ``(0, n + a)`` without),
    the episode's world ``(w,)``: the parameter values it flies
    (:attr:`ImpactFuncEnv.world_names`), drawn at its start, and the ``-v2`` map's intervals
    of the coming impact at ``x`` ``(a, 2)`` (fractions of each action component's range, NaN
    where no value flies; :class:`~parkour_gym.jax.feasible.FeasibleMap` at the action 0, with
    the params the state was made with): what the observation shows and what a one-component
    action is mapped onto; ``(0, 2)`` without the map."""

    x: jax.Array
    tau: jax.Array
    k: jax.Array
    done: jax.Array
    failure: jax.Array
    stage_cost: jax.Array
    history: jax.Array
    world: jax.Array
    intervals: jax.Array


class EnvParams(NamedTuple):
    """What an episode may vary (``params._replace(...)``): the start state ``x0`` (n,) and
    time ``tau0``, the start noise std, the impact noise std (the Gymnasium env's
    ``energy_noise`` on the ParkourBot), the failure penalty per impact not flown and the reward
    scale (the Gymnasium env's ``reset`` options and keywords); the model's parameters ``model``
    ``(p,)`` in its specification's order (what the ``-v2`` feasible map computes with); the
    world's ``world`` ``(w,)``, the values the step flies, and ``parameter_noise`` ``(w,)``, the
    relative std of each drawn at every reset (0: none), both in the order of
    :attr:`ImpactFuncEnv.world_names` (the Gymnasium env's ``world`` and ``parameter_noise``);
    ``max_steps_in_episode`` (int32, default the task's ``N`` impacts): the time limit of the
    gymnax env (:mod:`parkour_gym.jax.gymnax_env`, where gymnax keeps it), which truncates an
    episode after that many impacts; the functional twin's own episodes end at ``N`` (in
    Gymnasium a time limit is a wrapper's). The kernels read all of them traced."""

    x0: jax.Array
    tau0: jax.Array
    start_noise: jax.Array
    impact_noise: jax.Array
    penalty: jax.Array
    reward_scale: jax.Array
    model: jax.Array
    world: jax.Array
    parameter_noise: jax.Array
    max_steps_in_episode: jax.Array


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
        #: The model's checked step (the ``-v2`` map's) and the world's (the one flown: the
        #: model's kernel, or the spec's world variant's where the env's world names one of
        #: its parameters, the drag ParkourBot's integrated flight).
        self.model_step, model_params = system.checked_jax_step()
        flown = env._world_base
        self.world_step, world_params = ((self.model_step, model_params) if flown is system
                                         else flown.checked_jax_step())
        #: The names of ``params.world``'s and ``EnvState.world``'s entries: the parameters of
        #: the flown kernel, in its definition's order.
        self.world_names: tuple[str, ...] = flown.parameter_names
        domains = [domain(system.world_parameters[name]) for name in self.world_names]
        self._world_low = np.array([low for low, _ in domains])
        self._world_strict = np.array([strict for _, strict in domains])
        #: The Gymnasium env, whose checks :meth:`check_params` runs.
        self.gym_env = env
        self._model_parameters = tuple(p for p in system.spec.parameters if p.symbolic)
        self.env_id = env.spec.id if env.spec is not None else None
        self.observation_space = env.observation_space
        self.action_space = env.action_space
        self.history = env.history
        self.failure_reasons = env.failure_reasons
        self._range_code = env._failure_codes[ENV_FAILURE_REASON]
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
        self.feasible = (FeasibleMap(env.feasible, self.model_step)
                         if env.feasible_actions else None)
        self._shown = len(self.inputs) if self.feasible is not None else 0
        self._params = EnvParams(
            x0=jnp.asarray(env._x0), tau0=jnp.asarray(float(task.tau0)),
            start_noise=jnp.asarray(env.start_noise), impact_noise=jnp.asarray(env.impact_noise),
            penalty=jnp.asarray(env.penalty), reward_scale=jnp.asarray(env.reward_scale),
            model=jnp.asarray(model_params), world=jnp.asarray(world_params),
            parameter_noise=jnp.asarray(np.array([env.parameter_noise.get(name, 0.0)
                                                  for name in self.world_names])),
            max_steps_in_episode=jnp.asarray(self.N, jnp.int32))
        super().__init__()

    def get_default_params(self, **kwargs) -> EnvParams:
        return self._params

    def with_world(self, params: EnvParams | None = None, *, world: dict | None = None,
                   parameter_noise: dict | None = None) -> EnvParams:
        """``params`` (``None``: the defaults) with the named world values set (the others
        kept, as the reset option ``world``) and, if given, ``parameter_noise`` as the relative
        stds (a parameter not named: 0), both checked by :mod:`parkour_gym.world` as
        ``gym.make`` checks them. For a batch of worlds to ``jax.vmap`` over, stack several
        (``jax.tree.map(lambda *a: jnp.stack(a), *rows)``).

        Raises:
            ValueError: one line, for a name that is no physical parameter of the model, a value
                outside its domain, a std not a finite number >= 0, or a parameter this twin's
                kernel does not fly (the world variant's ``drag`` in a twin made without it).
        """
        p = self.default_params if params is None else params
        model = self.gym_env.task.system
        named = check_world(model, world)
        noise = None if parameter_noise is None else check_parameter_noise(model, parameter_noise)
        for what, values in (("world", named), ("parameter_noise", noise or {})):
            for name in values:
                if name not in self.world_names:
                    raise ValueError(
                        f"{what} names {name!r}, which this twin of {self.env_id} does not fly "
                        f"(its kernel's parameters: {', '.join(self.world_names)}); make the twin "
                        f"with a world or parameter_noise naming it, e.g. world={{{name!r}: ...}}")
        world_row = np.array(p.world, dtype=float)
        for name, value in named.items():
            world_row[self.world_names.index(name)] = value
        p = p._replace(world=jnp.asarray(world_row, dtype=p.world.dtype))
        if noise is not None:
            stds = [noise.get(name, 0.0) for name in self.world_names]
            p = p._replace(parameter_noise=jnp.asarray(np.array(stds), dtype=p.world.dtype))
        return p

    def check_params(self, params: EnvParams) -> None:
        """Check ``params`` as the Gymnasium env checks its keywords and reset options (its own
        checks: :meth:`~parkour_gym.envs.impact.ImpactEnv.check_start` for ``x0`` with the
        start noise, :func:`~parkour_gym.arguments.check_std` for the noise stds,
        :func:`~parkour_gym.arguments.check_non_negative` for the penalty,
        :func:`~parkour_gym.arguments.check_reward_scale`; ``tau0`` finite; each entry of
        ``model`` as the system's specification checks that parameter; ``world`` and
        ``parameter_noise`` by :func:`parkour_gym.world.check_world` and
        :func:`~parkour_gym.world.check_parameter_noise`, the ``world`` and
        ``parameter_noise`` keywords' checks; ``max_steps_in_episode`` a whole number >= 1).
        ``x0``'s flight conditions are the model's.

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
        self.gym_env.check_impact_noise("params.impact_noise", impact_noise)
        check_non_negative("params.penalty", number("penalty"))
        check_reward_scale("params.reward_scale", number("reward_scale"))
        number("tau0")
        limit = number("max_steps_in_episode")
        if limit < 1 or limit != int(limit):
            raise ValueError(f"params.max_steps_in_episode must be a whole number >= 1 (impacts), "
                             f"got {limit}")
        self.gym_env.check_start(np.asarray(params.x0), start_noise, "params.x0")
        model = self.gym_env.task.system
        values = real_array(np.asarray(params.model), (len(self._model_parameters),),
                            "params.model")
        for parameter, value in zip(self._model_parameters, values.tolist(), strict=True):
            _checked(f"params.model: {model.spec.name}", parameter, value)
        w = (len(self.world_names),)
        world = real_array(np.asarray(params.world), w, "params.world").tolist()
        check_world(model, dict(zip(self.world_names, world, strict=True)), "params.world")
        noise = real_array(np.asarray(params.parameter_noise), w, "params.parameter_noise").tolist()
        check_parameter_noise(model, dict(zip(self.world_names, noise, strict=True)),
                              "params.parameter_noise")

    def _checked_params(self, params: EnvParams | None) -> EnvParams:
        """``params`` (``None``: the defaults), checked by :meth:`check_params` where concrete."""
        if params is None:
            return self.default_params
        if not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(params)):
            self.check_params(params)
        return params

    # -- FuncEnv --------------------------------------------------------------------------

    def draw_world(self, rng, world, parameter_noise):
        """One episode's world ``(w,)``: ``world * (1 + parameter_noise * z)``, ``z`` a standard
        normal truncated to the parameter's domain (:func:`parkour_gym.world.domain`: a positive
        value stays positive), by the inverse CDF (:func:`jax.random.truncated_normal`, one
        uniform per parameter, vectorized) with ``z > -1 / std`` where the domain bounds a
        positive value from below (else a plain normal); a draw that rounding puts outside the
        domain is the world's own value. The law of :func:`parkour_gym.world.draw_world`
        (redraws until in the domain; a std of 0 gives the value itself), not its stream: the
        values differ from the Gymnasium env's for the same seed. The inverse CDF's uniform
        bounds the upper tail: ``z`` below about 8 in float64, 5 in float32."""
        low = jnp.asarray(self._world_low, world.dtype)
        bounded = jnp.isfinite(low) & (world > 0) & (parameter_noise > 0)
        a = jnp.where(bounded, -1 / jnp.where(bounded, parameter_noise, 1), -jnp.inf)
        z = jax.random.truncated_normal(rng, a, jnp.inf, world.shape, dtype=world.dtype)
        values = world * (1 + parameter_noise * z)
        inside = jnp.isfinite(values) & jnp.where(self._world_strict, values > low, values >= low)
        return jnp.where(inside, values, world)

    def initial(self, rng, params: EnvParams | None = None) -> EnvState:
        p = self._checked_params(params)
        return self._with_intervals(self._start(rng, p), p)

    def _start(self, rng, p: EnvParams) -> EnvState:
        """:meth:`initial` before the intervals (NaN). A new episode's state: its world drawn
        (:meth:`draw_world`) and its start. Without
        parameter noise (every std 0) nothing is drawn for the world and the start noise comes
        from ``rng`` itself (the episodes of before the world existed, bit for bit); with it
        ``rng`` is split into the start's key and the world's. A ``lax.cond``: with params
        shared by a ``vmap`` (``in_axes=None``) a twin without noise pays nothing for the draw
        (with params batched, every row computes both)."""

        def fixed():
            return jax.random.normal(rng, (self.n,), dtype=p.x0.dtype), p.world

        def drawn():
            k_start, k_world = jax.random.split(rng)
            return (jax.random.normal(k_start, (self.n,), dtype=p.x0.dtype),
                    self.draw_world(k_world, p.world, p.parameter_noise))

        z, world = jax.lax.cond(jnp.any(p.parameter_noise > 0), drawn, fixed)
        zero = jnp.zeros((), p.x0.dtype)
        history = jnp.zeros((self.history, self.n + len(self.inputs)), p.x0.dtype)
        return EnvState(x=p.x0 + p.start_noise * z, tau=p.tau0 + zero, k=jnp.zeros((), jnp.int32),
                        done=jnp.zeros((), bool), failure=jnp.zeros((), jnp.int32),
                        stage_cost=zero, history=history, world=world,
                        intervals=jnp.full((self._shown, 2), jnp.nan, p.x0.dtype))

    def _with_intervals(self, state: EnvState, p: EnvParams) -> EnvState:
        """``state`` with its :attr:`EnvState.intervals` found (the ``-v2`` map at the action 0)."""
        if self.feasible is None:
            return state
        base, nxt, look = self._coming(state.k)
        _, box = self.feasible(state.x, base, jnp.where(look, nxt, base), look,
                               jnp.zeros(len(self.inputs), state.x.dtype), p.model)
        return state._replace(intervals=box.astype(state.x.dtype))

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
        # the first component's interval is the state's (the observation's): not searched again
        chosen, _ = self.feasible(state.x, base, jnp.where(look, nxt, base), look, a, p.model,
                                  first=state.intervals[0])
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
        return self._with_intervals(self._next(state, action, rng, p), p)

    def _next(self, state: EnvState, action, rng, p: EnvParams) -> EnvState:
        """:meth:`transition` before the intervals (the field keeps the state's)."""
        u = self.impact_inputs(state, action, rng, p)
        code, T, _, x_plus = self.world_step(state.x, u, state.world)
        # the Gymnasium env's StateOutOfRange: a flown state the float32 observation cannot hold
        far = (code == 0) & ~jnp.all(jnp.abs(x_plus) <= FLOAT32_MAX)
        code = jnp.where(far, self._range_code, code)
        failed = code != 0
        k = state.k + 1
        tau = state.tau + T
        stage = self.stage_cost(jnp.minimum(k, self.N), x_plus, tau)
        given = jnp.clip(jnp.asarray(action, state.x.dtype).reshape(len(self.inputs)),
                         self.action_space.low, self.action_space.high)
        pair = jnp.concatenate([state.x, given])[None]
        flown = state._replace(x=x_plus, tau=tau, k=k, done=k == self.N,
                               failure=jnp.zeros((), jnp.int32), stage_cost=stage,
                               history=jnp.concatenate([pair, state.history])[:self.history])
        crashed = state._replace(done=jnp.ones((), bool), failure=code.astype(jnp.int32),
                                 stage_cost=jnp.zeros_like(state.stage_cost))
        out = jax.tree.map(lambda a, b: jnp.where(failed, a, b), crashed, flown)
        return jax.tree.map(lambda a, b: jnp.where(state.done, a, b), state, out)

    def observation(self, state: EnvState, rng=None, params: EnvParams | None = None):
        """The Gymnasium env's observation (float32): ``x``, the context, for ``-v2`` the
        state's :attr:`EnvState.intervals` as action ends (the whole range where none flies or
        the episode is over), the history."""
        ctx = self.context[jnp.minimum(state.k, self.N)]
        parts = [state.x, ctx]
        if self.feasible is not None:
            box = state.intervals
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
        """The Gymnasium env's ``info`` keys, and ``world``: the episode's world ``(w,)``
        (:attr:`world_names`), always present (a fixed schema)."""
        return {"state": state.x, "impact": state.k, "impact_time": state.tau,
                "stage_cost": state.stage_cost, "failure": state.failure, "world": state.world}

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
        p = self._checked_params(params)
        key_step, key_reset = jax.random.split(key)
        next_state = self._next(state, action, key_step, p)
        reward = self.reward(state, action, next_state, key_step, p)
        done = self.terminal(next_state)
        info = self.transition_info(state, action, next_state, p)
        state_out = jax.tree.map(lambda a, b: jnp.where(done, a, b), self._start(key_reset, p),
                                 next_state)
        # The -v2 map, most of a step's work, once: on the state returned (the new episode's
        # or the next one), not on both.
        state_out = self._with_intervals(state_out, p)
        return self.observation(state_out, key_step, p), state_out, reward, done, info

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
