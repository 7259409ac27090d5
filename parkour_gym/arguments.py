"""The one-line checks of the numbers an environment takes: its keywords (penalty, noise stds,
reward scale, history), its reset options, a world's parameter noise and the JAX twin's ``params``.

Each raises a ``ValueError`` of one line naming the argument, before any work; the Gymnasium
envs (:mod:`parkour_gym.envs.impact`), the worlds (:mod:`parkour_gym.world`) and the JAX twin
(:mod:`parkour_gym.jax.env`) share them, so the same value is refused with the same words.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

from parkour_gym.actions import FLOAT32_MAX

#: Start and impact noise stds are refused if this many stds leave float32's range.
NOISE_SIGMAS = 40


def check_non_negative(name: str, value) -> None:
    """A one-line ``ValueError`` naming ``name`` unless ``value`` is a finite number >= 0 (the
    penalty and the noise stds of the env's keywords, its reset options and the JAX twin's
    params)."""
    if isinstance(value, bool) or not (isinstance(value, Real) and math.isfinite(value)
                                       and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def check_reward_scale(name: str, value) -> None:
    """A one-line ``ValueError`` naming ``name`` unless ``value`` is a finite number > 0."""
    check_non_negative(name, value)
    if not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def check_std(name: str, value) -> None:
    """A one-line ``ValueError`` naming ``name`` unless ``value`` is a noise std an episode can
    draw with: a finite number >= 0 whose :data:`NOISE_SIGMAS` stds stay within float32's range
    (the reset options, the JAX twin's params)."""
    check_non_negative(name, value)
    if value > FLOAT32_MAX / NOISE_SIGMAS:
        raise ValueError(f"{name} = {value!r} is too large: {NOISE_SIGMAS} "
                         f"stds must stay within float32's range ({FLOAT32_MAX:.4g})")


#: The most (post-impact state, action) pairs an observation may stack (``history``): a few
#: episodes' worth of impacts, and at most ``MAX_HISTORY * (n + a)`` extra float32 entries.
MAX_HISTORY = 256


def check_history(name: str, value) -> int:
    """``value`` as an int in ``[0, MAX_HISTORY]`` (the envs' ``history`` keyword: the impacts
    the observation stacks), else a one-line ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, Integral) or not 0 <= value <= MAX_HISTORY:
        raise ValueError(f"{name} must be an integer in [0, {MAX_HISTORY}] (the impacts the "
                         f"observation stacks), got {value!r}")
    return int(value)
