"""JAX environments of every registered id, printed from the systems' definitions (``jax`` extra).

``env, params = parkour_gym.jax.make("ParkourBot-Climb-v2")`` gives the functional twin of
``gym.make("ParkourBot-Climb-v2")`` (:class:`~parkour_gym.jax.env.ImpactFuncEnv`): Gymnasium's
functional API and gymnax's ``reset``/``step``, for ``jax.jit``, ``jax.vmap`` and ``lax.scan``.
:func:`vector_env` wraps it as a Gymnasium vector environment. Float64 when
``jax_enable_x64`` is on (then equal to the Gymnasium env to rounding), float32 otherwise.
``docs/jax.md`` is the manual.
"""

from __future__ import annotations

from typing import Any

from parkour_gym.jax.env import EnvParams, EnvState, ImpactFuncEnv, make_func_env

__all__ = ["EnvParams", "EnvState", "ImpactFuncEnv", "make", "vector_env"]


def make(env_id: str, **kwargs: Any) -> tuple[ImpactFuncEnv, EnvParams]:
    """``(env, params)`` of a registered id; ``kwargs`` are ``gym.make``'s (``energy_noise``,
    ``start_noise``, ``penalty``, ``world``, ``parameter_noise``, ...), the default params.

    The default params pass :meth:`~parkour_gym.jax.env.ImpactFuncEnv.check_params`, which
    ``reset`` and ``step`` run on any params given outside ``jax.jit`` (under ``jit``, call it
    before: traced params cannot raise).

    Raises:
        ValueError: one line, for an id that is no parkour-gym
            :class:`~parkour_gym.envs.impact.ImpactEnv` (``"CartPole-v1"``) or whose system has
            no kernels printed from its definition (not a
            :class:`~parkour_gym.symbolic.SymbolicSystem`, or a subclass that flies its own
            way), and for a keyword ``gym.make`` refuses.
    """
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
