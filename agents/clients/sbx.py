"""SBX (stable-baselines3 in JAX)'s PPO with its defaults: ``sbx.PPO("MlpPolicy", gym.make(env_id),
seed=seed)``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agents.clients import not_installed

NAME = "sbx"


def missing() -> str | None:
    return not_installed("sbx", "flax", "tensorflow_probability", install="pip install sbx-rl")


def run(env_id: str, steps: int, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """SBX's PPO trained ``steps`` steps on ``gym.make(env_id)``; its deterministic ``predict``."""
    import gymnasium as gym
    from sbx import PPO

    import parkour_gym  # noqa: F401  (registers the ids)

    model = PPO("MlpPolicy", gym.make(env_id), seed=seed)
    model.learn(total_timesteps=steps)
    return lambda obs: np.asarray(model.predict(obs, deterministic=True)[0])
