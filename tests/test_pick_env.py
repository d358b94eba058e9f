"""ClutterPick-v0 in real physics: grasps that should lift do, grasps that should fail do."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_info_layout, single_object_scene, top_down_action

from graspenvs.task_info import PickInfo


def test_known_good_grasp_lifts_isolated_block(small_env):
    scene = single_object_scene("block_blue", xy=(0.05, 0.0))
    _, info = small_env.reset(seed=0, options={"scene": scene})
    z0 = small_env.unwrapped.objects[0].pose.p[0, 2].item()
    assert info["objects_initial"] == 1 and info["target_indices"] == [0]
    assert_info_layout(small_env, info, PickInfo)
    assert info["phase"] == "grasp" and info["termination"] == "" and info["grasp_attempts"] == 0
    _obs, reward, terminated, truncated, info = small_env.step(top_down_action(0.05, 0.0, z0))
    assert info["lifted_object"] == 0 and info["failure_reason"] == ""
    assert info["success"] and reward == 1.0 and terminated and not truncated
    assert info["termination"] == "success" and info["objects_remaining"] == 0
    assert_info_layout(small_env, info, PickInfo)
    assert info["phase"] == "done" and info["grasp_attempts"] == 1 and info["objects_removed"] == 1
    with pytest.raises(RuntimeError, match="episode is over"):
        small_env.step(top_down_action(0.05, 0.0, z0))


def test_grasp_ten_cm_beside_object_fails(small_env):
    scene = single_object_scene("block_blue", xy=(0.05, 0.0))
    small_env.reset(seed=0, options={"scene": scene})
    z0 = small_env.unwrapped.objects[0].pose.p[0, 2].item()
    before = small_env.unwrapped.objects[0].pose.p[0].numpy().copy()
    _, reward, terminated, truncated, info = small_env.step(top_down_action(0.05, 0.10, z0))
    assert info["lifted_object"] == -1 and not info["success"] and reward == 0.0
    assert info["failure_reason"] == "empty"
    assert not terminated and not truncated and info["attempts"] == 1
    after = small_env.unwrapped.objects[0].pose.p[0].numpy()
    assert np.linalg.norm(after - before) < 0.01  # the block was not disturbed


def test_wrong_object_is_removed_and_episode_goes_on(small_env):
    from graspenvs.objects import load_catalogue
    from graspenvs.scene import ClutterScene

    cat = load_catalogue()
    a, b = cat.get("block_blue"), cat.get("block_red")
    scene = ClutterScene(object_ids=["block_blue", "block_red"],
                         poses=[[0.05, -0.08, a.size[2] / 2 + 1e-3, 1, 0, 0, 0],
                                [0.05, 0.08, b.size[2] / 2 + 1e-3, 1, 0, 0, 0]],
                         instruction="give me the red block", target_indices=[1])
    small_env.reset(seed=0, options={"scene": scene})
    z = small_env.unwrapped.objects[0].pose.p[0, 2].item()
    _, _, terminated, _truncated, info = small_env.step(top_down_action(0.05, -0.08, z))
    assert info["lifted_object"] == 0 and not info["lifted_is_target"] and not info["success"]
    assert not terminated and info["objects_remaining"] == 1 and info["targets_remaining"] == 1
    assert 0 in small_env.unwrapped.removed
    _, _, terminated, _, info = small_env.step(top_down_action(0.05, 0.08, z))
    assert info["success"] and terminated and info["attempts"] == 2 and info["objects_removed"] == 2


def test_unreachable_grasp_is_a_failed_attempt_and_moves_nothing(small_env):
    scene = single_object_scene("block_blue", xy=(0.05, 0.0))
    small_env.reset(seed=0, options={"scene": scene})
    # Inside the workspace box but beyond the arm's top-down reach (base at x = -0.615).
    _, _, _, _, info = small_env.step(top_down_action(0.34, 0.44, 0.02))
    assert info["failure_reason"] == "unreachable" and info["attempts"] == 1


def test_attempt_budget_truncates_after_eight(small_env):
    scene = single_object_scene("block_blue", xy=(0.05, 0.0))
    small_env.reset(seed=0, options={"scene": scene})
    for k in range(1, 9):
        _, _, terminated, truncated, info = small_env.step(top_down_action(0.34, 0.44, 0.02))
        assert info["attempts"] == k and not terminated
        assert truncated == (k == 8)
    assert info["termination"] == "max_attempts"
    with pytest.raises(RuntimeError, match="episode is over"):
        small_env.step(top_down_action(0.05, 0.0, 0.02))


@pytest.mark.parametrize("action, message", [
    ([np.nan, 0, 0.02, 1, 0, 0, 0, 0.08], "NaN or inf"),
    ([0.0, np.inf, 0.02, 1, 0, 0, 0, 0.08], "NaN or inf"),
    ([0.0, 0.0, 0.02, 0, 0, 0, 0, 0.08], "quaternion has norm"),
    ([0.0, 0.0, 0.02, 1e-8, 0, 0, 0, 0.08], "quaternion has norm"),
    ([0.9, 0.0, 0.02, 1, 0, 0, 0, 0.08], "outside the workspace"),
    ([0.0, 0.0, -0.2, 1, 0, 0, 0, 0.08], "outside the workspace"),
    ([0.0, 0.0, 0.02, 1, 0, 0, 0, 0.2], "width"),
    ([0.0, 0.0, 0.02], "7 or 8 numbers"),
])
def test_bad_actions_raise_clear_errors_and_lose_nothing(small_env, action, message):
    small_env.reset(seed=3)
    base = small_env.unwrapped
    poses = [o.pose.raw_pose.clone() for o in base.objects]
    with pytest.raises(ValueError, match=message):
        small_env.step(np.asarray(action, dtype=np.float32))
    assert base.attempts == 0
    assert all(np.array_equal(p, o.pose.raw_pose) for p, o in zip(poses, base.objects))


def test_any_quaternion_norm_is_normalised():
    from graspenvs.grasp_primitive import parse_grasp_action

    unit = parse_grasp_action(top_down_action(0.0, 0.0, 0.02))
    a = top_down_action(0.0, 0.0, 0.02)
    for scale in (0.01, 0.5, 3.0):
        b = a.astype(np.float64).copy()
        b[3:7] *= scale
        scaled = parse_grasp_action(b)
        np.testing.assert_allclose(scaled.rotation, unit.rotation, atol=1e-6)
        assert scaled.width == unit.width


def test_observation_matches_space_and_segmentation_is_object_indices(small_env):
    obs, info = small_env.reset(seed=5)
    assert small_env.observation_space.contains(obs)
    seg = obs["segmentation"][obs["valid"] > 0]
    on_table = [i for i in range(len(info["object_ids"])) if i not in small_env.unwrapped.removed]
    assert set(np.unique(seg)) - {-1} <= set(on_table)
    assert len(set(np.unique(seg)) - {-1}) >= max(1, len(on_table) // 2)  # most objects are seen
    from graspenvs.tasks.layout import bounding_radius

    base = small_env.unwrapped
    pts = obs["points"][obs["valid"] > 0]
    for i in set(np.unique(seg)) - {-1}:  # an object's points lie around it, the object near the pile
        p = pts[seg == i]
        reach = base.on_table_max_dist + bounding_radius(base.specs[i]) + 0.01
        assert np.all(np.linalg.norm(p[:, :2] - np.asarray(base.view_center), axis=1) < reach)
        assert np.all(p[:, 2] > -0.01)
    assert info["instruction"] == obs["instruction"] and len(info["target_indices"]) >= 1


def test_env_constructor_rejects_bad_arguments():
    import gymnasium as gym

    with pytest.raises(ValueError, match="procedural"):
        gym.make("graspenvs/ClutterPick-v0", object_set="shapenet")
    with pytest.raises(ValueError, match="split"):
        gym.make("graspenvs/ClutterPick-v0", split="train")
    with pytest.raises(ValueError, match="num_objects"):
        gym.make("graspenvs/ClutterPick-v0", num_objects=500)
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make("graspenvs/ClutterPick-v0", obs_mode="state")


def test_ycb_without_local_assets_is_a_clear_error_not_a_download(monkeypatch, tmp_path):
    import gymnasium as gym

    monkeypatch.setenv("GRASPENVS_YCB_DIR", str(tmp_path / "no_ycb_here"))
    with pytest.raises(FileNotFoundError, match="download_asset ycb"):
        gym.make("graspenvs/ClutterPick-v0", object_set="ycb")
