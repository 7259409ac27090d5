"""Gymnasium environments of the ParkourBot (registered by ``import parkour_gym``)."""

from parkour_gym.envs.parkour import ACTION_MODES, ParkourBotEnv, ParkourBotVectorEnv

__all__ = ["ACTION_MODES", "ParkourBotEnv", "ParkourBotVectorEnv"]
