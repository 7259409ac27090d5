"""What the JAX ``-v2`` map costs on this machine (docs/jax.md, Speed): XLA's elementwise
``sin`` and ``cos`` against a product, a square root and a division (ns per element, JAX's
default dtype), and the ``ParkourBot-Climb-v2`` twin's feasible map alone, ``jit(vmap)`` over
1024 states (ms per call, best of 7), at the states 3 random steps from the resets.

    python docs/examples/jax_map_cost.py

Runs on any parkour-gym that has ``parkour_gym.jax`` (the map is called as
``env.feasible(x, base, next_base, look, action, model)``), so the same script times an older
commit's package put first on ``PYTHONPATH``.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp

import parkour_gym.jax as pj


def best_seconds(f, *args, repeats: int = 7) -> float:
    """The best of ``repeats`` timed calls of the jitted ``f`` (compiled before)."""
    jax.block_until_ready(f(*args))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - start)
    return best


def main(n_envs: int = 1024) -> None:
    x = jax.random.uniform(jax.random.PRNGKey(0), (n_envs, 198))
    for name, op in (("multiply", lambda v: 2 * v), ("sqrt", jnp.sqrt), ("divide", lambda v: 1 / v),
                     ("sin", jnp.sin), ("cos", jnp.cos)):
        print(f"{name:>8}: {best_seconds(jax.jit(op), x) / x.size * 1e9:5.2f} ns per element")
    env, params = pj.func_env("ParkourBot-Climb-v2")
    keys = jax.random.split(jax.random.PRNGKey(0), n_envs)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    for i in range(3):
        action = jax.random.uniform(jax.random.PRNGKey(i), (n_envs, 1), minval=-1, maxval=1)
        _, state, *_ = step(keys, state, action, params)

    def feasible(x, k):
        base, nxt, look = env._coming(k)
        return env.feasible(x, base, jnp.where(look, nxt, base), look, jnp.zeros(1, x.dtype),
                            params.model)[1]

    seconds = best_seconds(jax.jit(jax.vmap(feasible)), state.x, state.k)
    print(f"the map alone: {seconds * 1e3:.2f} ms per {n_envs} states ({jax.devices()[0].platform}, "
          f"{state.x.dtype})")


if __name__ == "__main__":
    main()
