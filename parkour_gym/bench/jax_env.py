"""``parkour-bench-env --jax``: the JAX twins (:mod:`parkour_gym.jax`) in a PureJaxRL-style loop
beside gymnax's ``Pendulum-v1``, and the seconds each twin takes to compile, with the aims.

Measured in one process, on JAX's default device and dtype (float32 unless
``jax_enable_x64`` is on):

* env-steps per second of one jitted function per env: ``n_envs`` environments reset by
  ``jax.vmap(env.reset)``, then ``lax.scan`` over ``n_steps`` of ``jax.vmap(env.step)`` with
  actions drawn uniformly in the action box each step, every finished episode reset inside
  ``step`` (gymnax's autoreset, which both have), the rewards summed so nothing is left out;
  the twin and the peer take turns, best of ``repeats`` calls each, compiled before;
* compile seconds per twin: ``jax.jit(jax.vmap(env.reset))`` and ``jax.jit(jax.vmap(env.step))``
  at ``n_envs`` traced, lowered and compiled (``.lower(...).compile()``), one twin at a time,
  the Gymnasium env's ``gym.make`` excluded.

gymnax is optional (not in an extra: it pins ``gymnasium < 1.4``): ``pip install flax seaborn
&& pip install --no-deps gymnax`` installs what its ``Pendulum-v1`` needs without downgrading
Gymnasium (docs/jax.md, Speed). Without it the peer column says ``gymnax not installed``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

#: The twin whose speed has an aim, and its peer (gymnax's id).
SPEED_ID = "ParkourBot-Climb-v2"
PEER_ID = "Pendulum-v1"
#: The aims (issue 36): the twin's steps/s at least this times the peer's; every twin compiled
#: within this many seconds.
SPEED_AIM = 0.2
COMPILE_AIM_S = 60.0
#: Twins beyond the registered ids: the integrated (drag) flights, ``(id, keywords)``.
INTEGRATED_TWINS = (("ParkourBot-Climb-v2", {"drag": 0.05}), ("ParkourBot-Bounce-v1", {"drag": 0.05}))
GYMNAX_INSTALL = "pip install flax seaborn && pip install --no-deps gymnax"


def scan_loop(env, params, n_envs: int, n_steps: int, space):
    """The jitted loop ``key -> sum of rewards`` of ``n_envs`` copies of the gymnax-style
    ``env`` (``reset(key, params)``, ``step(key, state, action, params)``) over ``n_steps``
    steps, actions uniform in the box ``space`` (its ``low``, ``high``, ``shape``: a Gymnasium
    or gymnax ``Box``)."""
    import jax
    import jax.numpy as jnp

    low, high = (jnp.broadcast_to(jnp.asarray(v, jnp.float32), space.shape)
                 for v in (space.low, space.high))

    def run(key):
        k_reset, k_loop = jax.random.split(key)
        _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, n_envs), params)

        def body(carry, _):
            key, state = carry
            key, k_action, k_step = jax.random.split(key, 3)
            action = jax.random.uniform(k_action, (n_envs, *low.shape), minval=low, maxval=high)
            out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, n_envs),
                                                              state, action, params)
            return (key, out[1]), out[2].sum()  # (obs, state, reward, ...) in both APIs

        _, rewards = jax.lax.scan(body, (k_loop, state), None, n_steps)
        return rewards.sum()

    return jax.jit(run)


def gymnax_peer():
    """``(env, params)`` of gymnax's :data:`PEER_ID`, or ``None`` without gymnax."""
    try:
        import gymnax
    except ImportError:
        return None
    return gymnax.make(PEER_ID)


def steps_per_second(n_envs: int, n_steps: int, repeats: int) -> tuple[float, float | None]:
    """Env-steps per second ``(twin of SPEED_ID, gymnax PEER_ID or None)`` of
    :func:`scan_loop`, the two taking turns, best of ``repeats`` each."""
    import jax

    import parkour_gym.jax as pj

    env, params = pj.func_env(SPEED_ID)
    loops = [scan_loop(env, params, n_envs, n_steps, env.action_space)]
    peer = gymnax_peer()
    if peer is not None:
        penv, pparams = peer
        loops.append(scan_loop(penv, pparams, n_envs, n_steps, penv.action_space(pparams)))
    key = jax.random.PRNGKey(0)
    for loop in loops:  # compiled before timing
        loop(key).block_until_ready()
    best = [math.inf] * len(loops)
    for r in range(repeats):
        for i, loop in enumerate(loops):
            start = time.perf_counter()
            loop(jax.random.PRNGKey(r + 1)).block_until_ready()
            best[i] = min(best[i], time.perf_counter() - start)
    rates = [n_envs * n_steps / t for t in best]
    return rates[0], (rates[1] if peer is not None else None)


def compile_seconds(env_id: str, kwargs: dict, n_envs: int) -> float:
    """Seconds to trace, lower and compile ``jit(vmap(reset))`` and ``jit(vmap(step))`` of the
    twin of ``env_id`` (made with ``kwargs``) at ``n_envs``, ``gym.make`` excluded."""
    import jax
    import jax.numpy as jnp

    import parkour_gym.jax as pj
    from parkour_gym.tasks import older_versions_quiet

    with older_versions_quiet():
        env, params = pj.func_env(env_id, **kwargs)
    keys = jax.random.split(jax.random.PRNGKey(0), n_envs)
    start = time.perf_counter()
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    reset.lower(keys, params).compile()
    # the state's shapes, not a reset run: its run would be timed too (the -v2 map's constants,
    # evaluated while the step is traced, wait for the device)
    _, state = jax.eval_shape(reset, keys, params)
    actions = jnp.zeros((n_envs, *env.action_space.shape), jnp.float32)
    jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None))).lower(keys, state, actions,
                                                                 params).compile()
    return time.perf_counter() - start


def twin_ids() -> list[tuple[str, dict]]:
    """Every shipped twin: each id registered by ``parkour_gym`` and its systems' twins
    (:mod:`parkour_gym.systems.twins`), then :data:`INTEGRATED_TWINS`."""
    import parkour_gym.systems.twins  # noqa: F401  (registers the twins' ids)
    from parkour_gym.tasks import env_ids

    return [(env_id, {}) for env_id in sorted(env_ids())] + list(INTEGRATED_TWINS)


def label(env_id: str, kwargs: dict) -> str:
    return env_id + "".join(f" {k}={v}" for k, v in kwargs.items())


def print_jax(n_envs: int, n_steps: int, repeats: int, ids: Sequence[str] | None) -> None:
    """Print both tables with their aims (``ids``: compile only these, default every twin)."""
    import jax

    from parkour_gym.bench import verdict

    print(f"JAX {jax.__version__} on {jax.devices()[0].platform}, "
          f"{'float64' if jax.config.jax_enable_x64 else 'float32'}")
    print(f"PureJaxRL-style loop: jit(scan of vmap(step)), {n_envs} envs x {n_steps} steps, "
          f"autoreset, best of {repeats}")
    ours, peer = steps_per_second(n_envs, n_steps, repeats)
    if peer is None:
        print(f"  {SPEED_ID:<22} {ours:>10.3g} steps/s   gymnax {PEER_ID}: gymnax not installed "
              f"({GYMNAX_INSTALL})")
    else:
        ratio = ours / peer
        print(f"  {SPEED_ID:<22} {ours:>10.3g} steps/s   gymnax {PEER_ID} {peer:>10.3g} steps/s  "
              f"{ratio:.3f}x (aim >= {SPEED_AIM:g}: {verdict(ratio >= SPEED_AIM)})")
    twins = twin_ids() if not ids else [(env_id, {}) for env_id in ids]
    print(f"\ncompile seconds per twin: jit(vmap(reset)) + jit(vmap(step)) at {n_envs} envs, "
          "one at a time")
    worst = 0.0
    for env_id, kwargs in twins:
        seconds = compile_seconds(env_id, kwargs, n_envs)
        worst = max(worst, seconds)
        print(f"  {label(env_id, kwargs):<42} {seconds:7.1f} s", flush=True)
    print(f"  slowest {worst:.1f} s (aim <= {COMPILE_AIM_S:g} s each: "
          f"{verdict(worst <= COMPILE_AIM_S)})")
