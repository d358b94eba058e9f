"""The sensor cameras' robot culling (graspenvs.sensor_visuals): its geometry, the same valid points as
with the whole robot rendered (arm parked, and reaching over the pile), visibility restored after each
capture, and the "full" switch."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from graspenvs.gym_env import current_observation
from graspenvs.sensor_visuals import frustum_planes, sight_planes


def _inside(planes: np.ndarray, x) -> bool:
    return bool(np.all(planes[:, :3] @ np.asarray(x, float) + planes[:, 3] <= 0))


def test_frustum_and_sight_hull_geometry():
    # camera at (1, 0, 0) looking along world −x (OpenGL: −z forward), 90° field of view, near 0.1, far 5
    model = np.eye(4)
    model[:3, :3] = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]   # columns: x right → +y, y up → +z, z back → +x
    model[:3, 3] = [1, 0, 0]
    planes = frustum_planes(model, np.array([[50.0, 0, 50], [0, 50.0, 50], [0, 0, 1]]), 100, 100, 0.1, 5.0)
    assert _inside(planes, [0, 0, 0]) and _inside(planes, [0, 0.9, 0])      # ahead, within ±45°
    assert not _inside(planes, [0, 1.2, 0])                                 # beside the image edge
    assert not _inside(planes, [2, 0, 0]) and not _inside(planes, [0.95, 0, 0])  # behind, nearer than near
    assert not _inside(planes, [-5, 0, 0])                                  # beyond far
    hull = sight_planes(np.array([1.0, 0, 0]), np.array([-0.1, -0.1, -0.1]), np.array([0.1, 0.1, 0.1]))
    assert _inside(hull, [0, 0, 0]) and _inside(hull, [0.5, 0.0, 0.0])     # the box and the way to it
    assert not _inside(hull, [0.5, 0.3, 0.0]) and not _inside(hull, [-0.3, 0, 0])  # beside it, behind the box


def _same_valid_points(a: dict, b: dict) -> bool:
    va, vb = a["valid"] > 0, b["valid"] > 0
    return bool(np.array_equal(va, vb) and all(np.array_equal(a[k][va], b[k][va])
                                               for k in ("points", "rgb", "segmentation")))


def test_culled_sensors_see_the_same_valid_points_parked_and_over_the_pile():
    kw = {"num_objects": 3, "camera_width": 48, "camera_height": 48}
    envs = {m: gym.make("graspenvs/ClutterPick-v0", sensor_robot=m, **kw) for m in ("full", "culled")}
    try:
        obs = {m: e.reset(seed=3)[0] for m, e in envs.items()}
        assert _same_valid_points(obs["full"], obs["culled"])
        culling = envs["culled"].unwrapped._sensor_culling
        parked = dict(zip(culling.names, culling.in_sight()))
        assert not parked["panda_link0"] and parked["panda_hand"]  # the base is culled; the parked hand shows
        assert all(b.visibility == 1.0 for b in culling.bodies)     # everything shown again after the capture
        # the arm reaching down over the pile (TCP ≈ 0.2 m above the table): more of it in sight
        for e in envs.values():
            e.unwrapped.agent.robot.set_qpos(np.array([0, 0.4, 0, -1.8, 0, 2.2, 0.785, 0.04, 0.04], np.float32))
        reaching = {m: current_observation(e) for m, e in envs.items()}
        assert culling.in_sight().sum() > sum(parked.values())
        assert _same_valid_points(reaching["full"], reaching["culled"])
    finally:
        for e in envs.values():
            e.close()


def test_full_switch_and_bad_value():
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=2, camera_width=32, camera_height=32, sensor_robot="full")
    try:
        env.reset(seed=0)
        assert env.unwrapped._sensor_culling is None
    finally:
        env.close()
    with pytest.raises(ValueError, match="sensor_robot must be one of"):
        gym.make("graspenvs/ClutterPick-v0", sensor_robot="none")
