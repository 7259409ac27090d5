"""rejax's PPO with its defaults on the JAX twin as ``parkour_gym.jax.make`` gives it: no glue.

``rejax.PPO.create(env=env, env_params=params, total_timesteps=steps)`` with
``env, params = parkour_gym.jax.make(env_id, api="gymnax-0.0")``, trained by
``jax.jit(algo.train)``. The ``api`` is rejax's: rejax 0.1.3 (the latest release) unpacks the
five values of gymnax's step before 1.0, on gymnax 1.0.1's own envs too (docs/jax.md). Install
(rejax needs gymnax, which pins ``gymnasium < 1.4``, so without its dependencies)::

    pip install --no-deps rejax==0.1.3 gymnax==1.0.1 distrax chex flax toolz msgpack \
        tensorflow-probability dm-tree seaborn pandas

Not set: none of rejax's hyperparameters (``num_envs`` 64, ``num_steps`` 64, 8 epochs of 16
minibatches, its MLPs), only its evaluation, once at the end (``eval_freq``) and not at the
start. Works in float32 and with ``jax_enable_x64`` on (the twin's reward and observation are
float32 in both).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable

import numpy as np

NAME = "rejax_ppo"

#: What ``import rejax`` needs: rejax, gymnax, and what they import.
MODULES = ("rejax", "gymnax", "distrax", "chex", "flax", "tensorflow_probability", "tree",
           "seaborn")
INSTALL = ("pip install --no-deps rejax==0.1.3 gymnax==1.0.1 distrax chex flax toolz msgpack "
           "tensorflow-probability dm-tree seaborn pandas")


def _tensorflow_probability_tables() -> None:
    """tensorflow-probability 0.25 (the latest, which distrax and so rejax import) registers a
    type in ``jax.interpreters.xla.pytype_aval_mappings``, which jax 0.8 and later no longer
    have (the table lives on as ``jax.core.pytype_aval_mappings``, which it registers in as
    well): without the alias ``import rejax`` fails there with an ``AttributeError``. Set only
    where missing; the env needs nothing of the kind."""
    import jax
    import jax.interpreters.xla as xla

    if not hasattr(xla, "pytype_aval_mappings"):
        xla.pytype_aval_mappings = jax.core.pytype_aval_mappings


def missing() -> str | None:
    """Why rejax's PPO cannot run here (one line with the install command), or ``None``."""
    for module in MODULES:
        if importlib.util.find_spec(module) is None:
            needs = "" if module == "rejax" else " (rejax needs it)"
            return f"{module} is not installed{needs}: {INSTALL}"
    try:
        _tensorflow_probability_tables()
        import rejax  # noqa: F401
    except Exception as exc:  # an incompatible release of a dependency
        first = str(exc).splitlines()[0] if str(exc) else ""
        return f"import rejax fails: {type(exc).__name__}: {first}"
    return None


def run(env_id: str, steps: int, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """rejax's PPO trained about ``steps`` impacts (rounded up to whole iterations of
    ``num_envs x num_steps``) on the twin of ``env_id``, seeded with ``seed``; its
    deterministic policy: the Gaussian's mean for one observation (float32,
    ``gym.make(env_id).observation_space``), clipped to the action box (float32).

    Raises:
        ValueError: one line, for ``steps`` not a whole number >= 1 or ``seed`` not a whole
            number, and where :func:`missing` says why rejax cannot run.
    """
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise ValueError(f"steps must be a whole number >= 1, got {steps!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ValueError(f"seed must be a whole number, got {seed!r}")
    reason = missing()
    if reason is not None:
        raise ValueError(reason)
    import jax
    import jax.numpy as jnp
    from rejax import PPO

    import parkour_gym.jax as pj

    env, params = pj.make(env_id, api="gymnax-0.0")
    algo = PPO.create(env=env, env_params=params, total_timesteps=int(steps),
                      eval_freq=int(steps), skip_initial_evaluation=True)
    ts, _ = jax.jit(algo.train)(jax.random.PRNGKey(int(seed)))
    space = env.action_space(params)

    @jax.jit
    def mean(obs):
        return algo.actor.apply(ts.actor_ts.params, obs[None],
                                method=lambda actor, o: actor._action_dist(o).mean())[0]

    def policy(obs: np.ndarray) -> np.ndarray:
        action = np.asarray(mean(jnp.asarray(obs, jnp.float32)), np.float32)
        return np.clip(action, space.low, space.high)

    return policy
