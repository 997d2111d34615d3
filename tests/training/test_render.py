"""render_mode="rgb_array": frames of the vehicle that gymnasium's RecordVideo writes to a video."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from training.render import View, render_frame
from training.tasks import QuadEnv


def level(position) -> np.ndarray:
    state = np.zeros(13)
    state[:3], state[6] = position, 1.0
    return state


def test_a_frame_is_an_rgb_image_that_moves_with_the_vehicle_and_its_attitude():
    target = np.array([0.0, 0.0, -1.0])
    here = render_frame(level([0.0, 0.0, -1.0]), target, 0.17)
    assert here.shape == (240, 480, 3) and here.dtype == np.uint8
    north = render_frame(level([0.5, 0.0, -1.0]), target, 0.17)
    assert not np.array_equal(here, north)
    rolled = level([0.0, 0.0, -1.0])
    rolled[6:10] = [np.cos(0.3), np.sin(0.3), 0.0, 0.0]              # 34° of roll: the side view changes
    side = render_frame(rolled, target, 0.17)
    assert not np.array_equal(here[:, 240:], side[:, 240:])
    red = np.all(here == (200, 30, 30), axis=-1)                      # the front arm, in both views
    assert red[:, :240].any() and red[:, 240:].any()


def test_a_vehicle_outside_the_view_is_not_drawn_and_nothing_breaks():
    far = render_frame(level([40.0, 0.0, -1.0]), np.zeros(3), 0.17, view=View(64, 1.0))
    assert far.shape == (64, 128, 3) and not np.all(far == (200, 30, 30), axis=-1).any()
    with pytest.raises(ValueError, match="View"):
        View(8, 1.0)


def test_record_video_writes_an_episode(tmp_path):
    env = gym.wrappers.RecordVideo(QuadEnv("position", render_mode="rgb_array", episode_steps=40),
                                   str(tmp_path), episode_trigger=lambda episode: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(4, np.float32))
        done = terminated or truncated
    env.close()
    (video,) = tmp_path.glob("*.mp4")
    assert video.stat().st_size > 1000
    assert env.unwrapped.metadata["render_fps"] == 50


def test_without_a_render_mode_nothing_is_drawn_and_an_unknown_mode_is_refused():
    assert QuadEnv("hover").render() is None
    with pytest.raises(ValueError, match="render_mode 'human'"):
        QuadEnv("hover", render_mode="human")
