"""Gymnasium rendering conventions: render modes, ``render_fps``, ``"human"`` only with a display."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from graspenvs.gym_env import RENDER_MODES, check_render_mode, display_available


def test_human_mode_without_a_display_says_what_to_do(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="no display.*rgb_array.*--video"):
        gym.make("graspenvs/ClutterPick-v0", render_mode="human")  # refused before any scene is built


def test_human_mode_is_accepted_where_a_display_exists(monkeypatch):
    monkeypatch.setenv("DISPLAY", ":0")
    check_render_mode("human")  # no error; the viewer itself is SAPIEN's


def test_unknown_render_mode_is_refused():
    with pytest.raises(ValueError, match="render_mode must be one of"):
        gym.make("graspenvs/ClutterPick-v0", render_mode="sensors")


def test_available_render_modes_follow_the_display(monkeypatch):
    from graspenvs.gym_env import available_render_modes

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert available_render_modes() == ["rgb_array"]
    monkeypatch.setenv("DISPLAY", ":0")
    assert available_render_modes() == ["rgb_array", "human"]


def test_render_metadata_and_modes(small_env):
    env = small_env  # made without render_mode
    # the modes this machine can serve: "human" only with a display (check_env re-makes each mode)
    expected = list(RENDER_MODES) if display_available() else ["rgb_array"]
    assert env.metadata["render_modes"] == expected and env.metadata["render_fps"] == 1
    assert env.render_mode is None
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None


def test_rgb_array_frames_follow_the_scene():
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=3, camera_width=32, camera_height=32,
                   render_mode="rgb_array")
    try:
        assert env.render_mode == "rgb_array"
        env.reset(seed=0)
        a = env.render()
        env.reset(seed=1)  # another pile
        b = env.render()
        assert a.shape == b.shape == (512, 512, 3) and a.dtype == np.uint8
        changed = np.abs(a.astype(int) - b.astype(int)).sum(axis=-1) > 40
        assert changed.sum() > 500  # the objects moved: pixels of the pile changed
    finally:
        env.close()
