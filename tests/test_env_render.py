"""Rendering of the ParkourBot environment: rgb_array frames and a headless-safe human mode."""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import parkour_gym  # noqa: F401  (registers the environments)

pytest.importorskip("matplotlib")

RIGHT, LEFT = math.pi / 4, 3 * math.pi / 4


def test_rgb_array_frames_show_the_episode_and_change_every_step():
    env = gym.make("ParkourBot-Climb-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frames = [env.render()]
    for angle in (0.7, 2.5, 0.6):
        env.step(np.array([angle]))
        frames.append(env.render())
    for frame in frames:
        assert frame.dtype == np.uint8 and frame.shape == (480, 480, 3)
        assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10  # not blank
    for before, after in zip(frames, frames[1:], strict=False):
        assert (before != after).any(axis=2).sum() > 100
    env.close()
    env.close()  # safe twice


def test_render_imports_matplotlib_only_on_first_render():
    code = (
        "import sys, gymnasium as gym, numpy as np, parkour_gym\n"
        "env = gym.make('ParkourBot-Bounce-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0); env.step(np.array([0.78]))\n"
        "assert 'matplotlib' not in sys.modules\n"
        "frame = env.render()\n"
        "assert 'matplotlib' in sys.modules and 'matplotlib.pyplot' not in sys.modules\n"
        "print(frame.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(480, 480, 3)"


def test_human_mode_is_headless_safe():
    env_vars = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    code = (
        "import gymnasium as gym, numpy as np, parkour_gym\n"
        "import matplotlib.pyplot as plt\n"
        "env = gym.make('ParkourBot-Bounce-v0', render_mode='human')\n"
        "env.reset(seed=0)\n"
        "for a in (0.78, 2.36): env.step(np.array([a]))\n"
        "assert env.render() is None and plt.get_fignums() == []\n"
        "env.close(); env.close()\n"
        "print(plt.get_backend().lower())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=env_vars)
    assert out.stdout.strip() == "agg"


def test_render_without_a_mode_warns_and_returns_none():
    env = gym.make("ParkourBot-Bounce-v0").unwrapped
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_an_env_that_rendered_still_pickles():
    env = gym.make("ParkourBot-Bounce-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([RIGHT]))
    first = env.render()
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.render(), first)
    clone.step(np.array([LEFT]))
    assert not np.array_equal(clone.render(), first)


def test_record_video_writes_an_mp4_of_a_v2_episode(tmp_path):
    """gymnasium's RecordVideo with the ``plot`` extra (moviepy): one mp4 per episode, as long
    as the episode's frames at the env's ``render_fps``."""
    pytest.importorskip("moviepy", reason="moviepy is not installed: pip install 'parkour-gym[plot]'")
    from gymnasium.wrappers import RecordVideo
    from moviepy import VideoFileClip

    env = RecordVideo(gym.make("ParkourBot-Climb-v2", render_mode="rgb_array"), str(tmp_path / "videos"),
                      episode_trigger=lambda episode: True, disable_logger=True)
    env.reset(seed=0)
    env.action_space.seed(0)
    frames, done = 1, False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        frames, done = frames + 1, terminated or truncated
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    assert video.read_bytes()[4:8] == b"ftyp"  # an ISO media file
    with VideoFileClip(str(video)) as clip:
        fps = env.unwrapped.metadata["render_fps"]
        assert clip.duration == pytest.approx(frames / fps, abs=1 / fps)
        assert clip.size == [480, 480]
