"""The agents' Gymnasium wrappers: :class:`AgentActions` (the agents' action mode, rescaled to
``[-1, 1]``), :class:`ActionModeWrapper` (acting in another action mode of the env's system) and
:class:`ScaleReward` (the training-only reward multiplier).

Their real home is here; the RL Baselines3 Zoo files name them by the stable path
``agents.runs.AgentActions`` and ``agents.runs.ScaleReward`` (:mod:`agents.runs`).
Importing this module needs Gymnasium and NumPy only.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from parkour_gym.actions import ActionLayout


class ScaleReward(gym.RewardWrapper):
    """Multiply every reward by ``scale`` (training only; the evaluation reports the true J).

    Args:
        env: the env (in :func:`make_env`'s chain, outside the ``Monitor``, so that the monitor
            logs the true returns).
        scale: the factor, a finite number > 0.
    """

    def __init__(self, env: gym.Env, scale: float):
        super().__init__(env)
        scale = float(scale)
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"ScaleReward: scale must be a finite number > 0, got {scale}")
        self.scale = scale

    def reward(self, reward):
        return self.scale * reward


class ActionModeWrapper(gym.ActionWrapper):
    """Act in another action mode of the env's system than the one the env was made with.

    An action of mode ``action_mode`` (e.g. the ParkourBot's ``"toward_wall"``) is turned into
    the input values it sets at the current state (its :class:`~parkour_gym.actions.ActionLayout`,
    clipped to its range), then into the env's own action for those values (the env's layout),
    so ``gym.make("ParkourBot-Climb-v0")`` (the paper's mode) behaves as if made with
    ``action_mode="toward_wall"``. The state comes from ``info["state"]`` of the last ``reset``
    or ``step`` (the mirrored modes read their side from it).

    Args:
        env: an :class:`~parkour_gym.envs.impact.ImpactEnv` (possibly wrapped, e.g. monitored).
        action_mode: a mode of the env's system convention.

    Raises:
        ValueError: for a mode the system does not have.
    """

    def __init__(self, env: gym.Env, action_mode: str):
        super().__init__(env)
        base = env.unwrapped
        self.action_mode = action_mode
        self.layout = ActionLayout(base.convention, base.task.system, action_mode,
                                   base.optional_actions)
        self.action_space = gym.spaces.Box(np.array(self.layout.low, np.float32),
                                           np.array(self.layout.high, np.float32), dtype=np.float32)
        self._state = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._state = [float(v) for v in info["state"]]
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self._state = [float(v) for v in info["state"]]
        return obs, reward, terminated, truncated, info

    def action(self, action):
        if self._state is None:
            raise RuntimeError("step() called before reset(); call reset()")
        values = self.layout.to_inputs([float(a) for a in np.ravel(action)], self._state)
        # float64, not the env's float32: a float32 angle may round past the range's end
        return np.asarray(self.env.unwrapped.layout.from_inputs(values, self._state), dtype=float)


class AgentActions(gym.wrappers.RescaleAction):
    """The agents' action convention on a made env: the action mode ``action_mode``, rescaled to
    ``[-1, 1]`` component by component (:func:`make_env`'s step 3).

    Where the env was made in that mode (as :func:`make_env` makes it) this is exactly
    ``RescaleAction(env, float32(-1), float32(1))``; otherwise :class:`ActionModeWrapper`
    converts first (what an RL Zoo run on an id whose default mode differs gets).

    Args:
        env: an :class:`~parkour_gym.envs.impact.ImpactEnv`, possibly wrapped.
        action_mode: the agents' mode (default: the system convention's ``agents_mode``, the
            ParkourBot's ``"toward_wall"``).
    """

    def __init__(self, env: gym.Env, action_mode: str | None = None):
        base = env.unwrapped
        mode = base.convention.agents_mode if action_mode is None else action_mode
        self.action_mode = mode
        inner = env if mode == base.action_mode else ActionModeWrapper(env, mode)
        super().__init__(inner, np.float32(-1.0), np.float32(1.0))
