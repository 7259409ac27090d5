"""stable-baselines3's PPO with SB3's defaults: ``PPO("MlpPolicy", gym.make(env_id), seed=seed)``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agents.clients import not_installed

NAME = "sb3"


def missing() -> str | None:
    return not_installed("stable_baselines3", "torch", install="pip install -e '.[agents]'")


def run(env_id: str, steps: int, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """SB3's PPO trained ``steps`` steps on ``gym.make(env_id)``; its deterministic ``predict``."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    import parkour_gym  # noqa: F401  (registers the ids)

    model = PPO("MlpPolicy", gym.make(env_id), seed=seed, device="cpu")
    model.learn(total_timesteps=steps)
    return lambda obs: model.predict(obs, deterministic=True)[0]
