"""JAX environments of every registered id, printed from the systems' definitions (``jax`` extra).

``env, params = parkour_gym.jax.make("ParkourBot-Climb-v2")`` gives the JAX twin of
``gym.make("ParkourBot-Climb-v2")`` as a gymnax environment
(:class:`~parkour_gym.jax.gymnax_env.GymnaxEnv`: gymnax 1.0.1's ``reset``/``step``,
``action_space(params)``, ``default_params``), for rejax, PureJaxRL and gymnax code, ``jax.jit``,
``jax.vmap`` and ``lax.scan``. :func:`func_env` gives the same twin as Gymnasium's functional
env (:class:`~parkour_gym.jax.env.ImpactFuncEnv`), :func:`vector_env` as a Gymnasium vector
environment. Float64 when ``jax_enable_x64`` is on (then equal to the Gymnasium env to
rounding), float32 otherwise. ``docs/jax.md`` is the manual.
"""

from __future__ import annotations

from typing import Any

from parkour_gym.jax.env import EnvParams, EnvState, ImpactFuncEnv, make_func_env
from parkour_gym.jax.gymnax_env import APIS, Box, GymnaxEnv, GymnaxLegacyEnv, check_api, gymnax_env

__all__ = ["APIS", "Box", "EnvParams", "EnvState", "GymnaxEnv", "GymnaxLegacyEnv",
           "ImpactFuncEnv", "func_env", "make", "vector_env"]


def make(env_id: str, *, api: str = "gymnax-1.0", **kwargs: Any) -> tuple[GymnaxEnv, EnvParams]:
    """``(env, params)`` of a registered id, as ``gymnax.make`` returns them: the gymnax env
    (``api="gymnax-1.0"``: gymnax 1.0.1's six-value ``step``; ``"gymnax-0.0"``: the five of
    gymnax before 1.0, which rejax 0.1.3 and PureJaxRL call) and its default params;
    ``kwargs`` are ``gym.make``'s (``energy_noise``, ``start_noise``, ``penalty``, ``world``,
    ``parameter_noise``, ...).

    The default params pass :meth:`~parkour_gym.jax.env.ImpactFuncEnv.check_params`, which
    ``reset`` and ``step`` run on any params given outside ``jax.jit`` (under ``jit``, call it
    before: traced params cannot raise).

    Raises:
        ValueError: one line, for an ``api`` not in :data:`APIS`, an id that is no parkour-gym
            :class:`~parkour_gym.envs.impact.ImpactEnv` (``"CartPole-v1"``) or whose system has
            no kernels printed from its definition (not a
            :class:`~parkour_gym.symbolic.SymbolicSystem`, or a subclass that flies its own
            way), and for a keyword ``gym.make`` refuses.
    """
    check_api(api)  # before anything is built
    env, params = make_func_env(env_id, **kwargs)
    return gymnax_env(env, api), params


def func_env(env_id: str, **kwargs: Any) -> tuple[ImpactFuncEnv, EnvParams]:
    """``(env, params)``: the twin of ``env_id`` as Gymnasium's functional env
    (:class:`~parkour_gym.jax.env.ImpactFuncEnv`: ``initial``, ``transition``, ... and a
    five-value ``step``), with :func:`make`'s keywords and checks."""
    return make_func_env(env_id, **kwargs)


def vector_env(env_id: str, num_envs: int, **kwargs: Any):
    """A :class:`gymnasium.envs.functional_jax_env.FunctionalJaxVectorEnv` of ``num_envs``
    copies of the functional twin of ``env_id`` (JAX arrays in and out; next-step autoreset,
    Gymnasium's default). For clients that need a Gymnasium vector env. ``num_envs`` is
    checked as every vector env's is (:func:`parkour_gym.envs.impact.check_num_envs`: a
    positive integer under the cap) before anything is built."""
    from gymnasium.envs.functional_jax_env import FunctionalJaxVectorEnv

    from parkour_gym.envs.impact import check_num_envs

    num_envs = check_num_envs(num_envs)
    env, _ = make_func_env(env_id, **kwargs)
    return FunctionalJaxVectorEnv(env, num_envs)
