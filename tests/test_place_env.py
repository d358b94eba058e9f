"""ClutterPlace-v0: a physical place judged on the settled scene, its relations, bad input, determinism."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import assert_info_layout

import graspenvs  # noqa: F401
from graspenvs.objects import load_catalogue
from graspenvs.place_primitive import parse_place_action, yaw_quat_wxyz
from graspenvs.relations import RELATIONS, judge_relation
from graspenvs.scene import ClutterScene
from graspenvs.task_info import PlaceInfo
from graspenvs.tasks.placing import can_hold

BOX = ("box_biscuit", 0.12, 0.06, 0.07)  # id, size x, y, z (m)
BOX_XY = (-0.08, 0.0)


def box_scene(relation: str = "on", held: str = "block_red") -> ClutterScene:
    """A biscuit box standing at BOX_XY and the robot holding ``held``."""
    return ClutterScene(object_ids=[BOX[0], held],
                        poses=[[*BOX_XY, BOX[3] / 2, 1, 0, 0, 0], [-0.3, 0.0, 0.3, 1, 0, 0, 0]],
                        instruction=f"put it {relation} the biscuit box", target_indices=[1], held_index=1,
                        relation=relation, reference_indices=[0])


def place_action(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    return np.array([x, y, z, *yaw_quat_wxyz(yaw), 0.0], dtype=np.float32)


@pytest.fixture(scope="module")
def place_env():
    env = gym.make("graspenvs/ClutterPlace-v0", num_objects=1, camera_width=32, camera_height=32)
    yield env
    env.close()


def test_place_on_a_box_really_ends_on_the_box(place_env):
    _obs, info = place_env.reset(seed=0, options={"scene": box_scene("on")})
    assert info["phase"] == "place" and info["held_index"] == 1 and info["attempts"] == 0
    assert_info_layout(place_env, info, PlaceInfo)  # no grasp keys: a place episode lifts nothing
    base = place_env.unwrapped
    assert 1 in base.objects_between_fingers()  # the scripted grasp holds it
    _, reward, terminated, _, info = place_env.step(place_action(*BOX_XY, BOX[3]))
    assert terminated and info["success"] and reward == 1.0, info
    v = info["verdict"]
    assert v["touches_reference"] and not v["touches_table"] and v["footprint_distance"] < 0
    block_bottom = base.object_vertices(1)[:, 2].min()
    assert abs(block_bottom - BOX[3]) < 0.005  # resting on the box top, after settling
    assert info["attempts"] == 1 and info["phase"] == "done" and info["termination"] == "success"
    assert_info_layout(place_env, info, PlaceInfo)
    with pytest.raises(RuntimeError, match="episode is over"):
        place_env.step(place_action(*BOX_XY, BOX[3]))


def test_place_30cm_away_fails_on_and_is_not_near(place_env):
    place_env.reset(seed=0, options={"scene": box_scene("on")})
    _, reward, _, _, info = place_env.step(place_action(BOX_XY[0], BOX_XY[1] + 0.30, 0.0))
    assert not info["success"] and reward == 0.0
    base = place_env.unwrapped
    assert info["verdict"]["footprint_distance"] > 0.25 and info["verdict"]["touches_table"]
    refs = {0: base.object_vertices(0)}
    for rel in ("near", "next to", "around", "beside", "close to"):
        assert not judge_relation(rel, base.object_vertices(1), base.contacts_of(1), refs).holds


def test_place_next_to_the_box_is_near_and_not_on(place_env):
    place_env.reset(seed=0, options={"scene": box_scene("next to")})
    _, _, _, _, info = place_env.step(place_action(BOX_XY[0], BOX_XY[1] + 0.03 + 0.07, 0.0))
    assert info["success"], info
    assert 0 < info["verdict"]["footprint_distance"] <= 0.15
    base = place_env.unwrapped
    assert not judge_relation("on", base.object_vertices(1), base.contacts_of(1), {0: base.object_vertices(0)}).holds


def test_same_seed_same_scene_and_same_outcome(place_env):
    def run():
        _obs, info = place_env.reset(seed=11)
        poses = np.array([o.pose.raw_pose[0].numpy() for o in place_env.unwrapped.objects])
        _, _, _, _, info2 = place_env.step(place_action(-0.05, -0.12, 0.0))
        return info["instruction"], poses, info2["verdict"]

    a, b = run(), run()
    assert a[0] == b[0] and np.array_equal(a[1], b[1]) and a[2] == b[2]


@pytest.mark.parametrize("bad, match", [
    (place_action(np.nan, 0.0, 0.0), "NaN"),
    (place_action(0.0, 0.9, 0.0), "outside the workspace"),
    (place_action(0.0, 0.0, 0.6), "outside the workspace"),
    (np.array([0, 0, 0, 0, 0, 0, 0, 0]), "quaternion has norm"),
    (np.zeros(5), "7 or 8 numbers"),
])
def test_bad_place_actions_are_clear_errors(bad, match):
    with pytest.raises(ValueError, match=match):
        parse_place_action(bad)


def test_place_yaw_is_the_twist_about_world_z():
    from scipy.spatial.transform import Rotation

    for yaw in (-2.5, -0.3, 0.0, 0.7, 3.0):
        for tilt in ((0.0, 0.0), (0.4, 0.0), (0.0, -0.6), (0.3, 0.5)):
            # a tilt S about a horizontal axis, then the yaw about world z
            R = Rotation.from_euler("z", yaw) * Rotation.from_rotvec([tilt[0], tilt[1], 0.0])
            x, y, z, w = R.as_quat()
            got = parse_place_action(np.array([0.0, 0.0, 0.05, w, x, y, z]) * [1, 1, 1, 2, 2, 2, 2]).yaw
            err = (got - yaw + np.pi) % (2 * np.pi) - np.pi
            assert abs(err) < 1e-9  # Rz(yaw)·S: twist yaw, swing S (unnormalised input)


def test_bad_place_scenes_are_clear_errors():
    with pytest.raises(ValueError, match="unknown relation"):
        box_scene("underneath")
    with pytest.raises(ValueError, match="reference indices"):
        ClutterScene(object_ids=["box_biscuit"], poses=[[0, 0, 0.035, 1, 0, 0, 0]], instruction="x",
                     target_indices=[0], relation="on", reference_indices=[3])


def test_relation_vocabulary_is_split_seen_unseen():
    seen, unseen = set(RELATIONS["seen"]), set(RELATIONS["unseen"])
    assert not seen & unseen
    assert {"on", "in", "to", "near", "around", "next to"} == seen
    assert {"upside", "on top of", "beside", "close to", "surrounding to"} == unseen
    from graspenvs.relations import relation_region

    with pytest.raises(ValueError, match="for split 'seen'"):
        relation_region("beside", "seen")
    assert relation_region("on top of", "unseen") == "in" and relation_region("near") == "out"


def test_every_holdable_object_is_held_by_the_scripted_grasp(place_env):
    """can_hold() promises that the reset's scripted grasp works: check it for every such object."""
    cat = load_catalogue()
    holdable = [s.id for split in ("seen", "unseen") for s in cat.split(split) if can_hold(s)]
    assert len(holdable) >= 10
    for obj in holdable:
        _, info = place_env.reset(seed=0, options={"scene": box_scene("on", held=obj)})
        assert info["held_index"] == 1 and 1 in place_env.unwrapped.objects_between_fingers(), obj
