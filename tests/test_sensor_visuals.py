"""The sensor cameras' robot culling (graspenvs.sensor_visuals): its geometry, the same valid points as
with the whole robot rendered (arm parked, and holding an object after a real grasp), visibility restored
after each capture, and the "full" switch."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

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


def test_culled_sensors_see_the_same_valid_points_parked_and_holding():
    from grasp_models.grasp_ops import attribute_to_objects
    from grasp_models.registry import make_place_proposer, make_proposer
    from graspenvs.proposals import propose_for_phase
    from policies import make_policy

    kw = {"num_objects": 4, "place_objects": 2, "camera_width": 64, "camera_height": 64}
    envs = {m: gym.make("graspenvs/ClutterPickPlace-v0", sensor_robot=m, **kw) for m in ("full", "culled")}
    try:
        out = {m: e.reset(seed=3) for m, e in envs.items()}
        assert _same_valid_points(out["full"][0], out["culled"][0])
        culling = envs["culled"].unwrapped._sensor_culling
        parked = dict(zip(culling.names, culling.in_sight()))
        assert not parked["panda_link0"] and parked["panda_hand"]  # the base is culled; the parked hand shows
        assert all(b.visibility == 1.0 for b in culling.bodies)     # everything shown again after the capture
        # a real grasp, the same action in both envs: the arm then holds the object above the table
        obs, info = out["full"]
        policy = make_policy("oracle")
        policy.reset(3)
        proposals = attribute_to_objects(obs, propose_for_phase(obs, info, make_proposer("antipodal"),
                                                                make_place_proposer(), np.random.default_rng(0),
                                                                envs["full"].action_space))
        action = proposals.action(policy.act(obs, proposals, info))
        steps = {m: e.step(action) for m, e in envs.items()}
        assert steps["full"][4]["phase"] == steps["culled"][4]["phase"]
        assert _same_valid_points(steps["full"][0], steps["culled"][0])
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
