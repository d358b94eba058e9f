"""Where the held object is: the camera estimate of its in-hand pose, and a place aimed by it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import top_down_action
from scipy.spatial.transform import Rotation

import graspenvs  # noqa: F401
from graspenvs.held_object import estimate_held_pose, privileged_held_pose, register
from graspenvs.place_primitive import yaw_quat_wxyz
from graspenvs.scene import ClutterScene

BOX_XY, REF_XY, REF_H = (-0.08, -0.15), (-0.08, 0.19), 0.035
OFFSET = 0.04  # m along the box's long side: the grasp is this far from its centre


def _box_surface(size, n: int, rng) -> np.ndarray:
    """``n`` points on the surface of a box of ``size`` (m) centred at the origin."""
    pts = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(0, 3, n)
    pts[np.arange(n), face] = np.sign(rng.uniform(-1, 1, n)) * 0.5 * np.asarray(size)[face]
    return pts


def test_registration_recovers_a_rigid_motion_from_a_partial_noisy_view():
    rng = np.random.default_rng(0)
    model = _box_surface((0.13, 0.07, 0.035), 600, rng)
    R = Rotation.from_euler("xyz", [20, -10, 35], degrees=True).as_matrix()
    t = np.array([0.03, -0.02, 0.25])
    seen = model[model[:, 0] > -0.03]  # a part of the object is hidden in the hand
    scene = seen @ R.T + t + rng.normal(0, 0.001, seen.shape)
    start = Rotation.from_euler("z", 25, degrees=True).as_matrix()  # the hand's motion: 10° off the truth
    R_est, t_est, err = register(model, scene, start @ np.eye(3), t + [0.01, 0.0, -0.01])
    angle = np.degrees(Rotation.from_matrix(R_est @ R.T).magnitude())
    assert angle < 1.0 and np.linalg.norm(t_est - t) < 0.002 and err < 0.003


def test_estimate_without_a_model_or_points_is_a_clear_error_and_falls_back_when_it_can():
    with pytest.raises(ValueError, match="not visible"):
        estimate_held_pose(np.zeros((0, 3)), None, (np.eye(3), np.zeros(3)))
    pts = np.array([[0.0, 0.0, 0.1], [0.02, 0.04, 0.16]])
    est = estimate_held_pose(pts, None, (np.eye(3), np.zeros(3)))
    assert est.source == "camera:bbox" and np.allclose(est.centre, [0.01, 0.02, 0.13]) and est.bottom > 0.09
    model = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.02, 0.01]])
    rigid = estimate_held_pose(pts[:1], model, (np.eye(3), np.array([0.0, 0.0, 0.2])))
    assert rigid.source == "camera:rigid" and rigid.bottom == pytest.approx(0.1, abs=0.01)


def offset_scene() -> ClutterScene:
    """The chocolate box alone in the grasp zone; a flat box to put it on in the place zone."""
    return ClutterScene(object_ids=["box_chocolate", "box_chocolate"],
                        poses=[[*BOX_XY, 0.0176, 1, 0, 0, 0], [*REF_XY, 0.0176, 1, 0, 0, 0]],
                        instruction="give me the chocolate box and put it on the chocolate box",
                        target_indices=[0], relation="on", reference_indices=[1],
                        meta={"grasp_zone_objects": 1, "pick_instruction": "give me the chocolate box",
                              "place_instruction": "put it on the chocolate box"})


@pytest.fixture(scope="module")
def env():
    e = gym.make("graspenvs/ClutterPickPlace-v0", num_objects=3, place_objects=2)  # 128-px cameras
    yield e
    e.close()


def test_camera_estimate_of_an_offset_grasp_matches_the_simulator_and_the_place_lands_on_the_reference(env):
    env.reset(seed=0, options={"scene": offset_scene()})
    base = env.unwrapped
    q_before = base.objects[0].pose.q[0].numpy()[[1, 2, 3, 0]]
    _, _, _, _, info = env.step(top_down_action(BOX_XY[0] + OFFSET, BOX_XY[1], 0.02, 0.078))
    assert info["phase"] == "place" and info["held_index"] == 0, info
    est = base.held_pose_estimate(0, fresh=True)
    truth = privileged_held_pose(base.object_vertices(0))
    assert est.source == "camera" and est.points > 50
    assert np.linalg.norm(est.centre - truth.centre) < 0.01, (est.centre, truth.centre)
    assert abs(est.bottom - truth.bottom) < 0.01
    turned = Rotation.from_quat(base.objects[0].pose.q[0].numpy()[[1, 2, 3, 0]]) * Rotation.from_quat(q_before).inv()
    assert np.degrees((Rotation.from_matrix(est.rotation) * turned.inv()).magnitude()) < 10.0
    # the hand holds it 4 cm off its centre: aimed by the TCP it would hang over the edge; aimed by the
    # estimate, its centre lands over the reference
    tcp_xy = base.agent.tcp.pose.p[0].numpy()[:2]
    assert np.linalg.norm(tcp_xy - truth.centre[:2]) > 0.03
    _, _, terminated, _, info = env.step(np.array([*REF_XY, REF_H, *yaw_quat_wxyz(0.0), 0.0], dtype=np.float32))
    v = base.object_vertices(0)
    landed = 0.5 * (v.min(axis=0) + v.max(axis=0))
    assert terminated and info["success"], info["verdict"]
    assert np.linalg.norm(landed[:2] - REF_XY) < 0.015



def test_the_carry_clears_a_lying_reference_beside_the_spot(env):
    """The carry ends high enough above the spot that the hand does not sweep a lying bottle (the
    reference, 11 cm from the spot) out of place: benchmark case pickplace_seen_04, its red block taken
    by a grasp tilted 27° as proposed there, then placed near the green bottle."""
    from graspenvs.cases import load_cases

    case = next(c for c in load_cases("pickplace", "seen") if c.case_id == "pickplace_seen_04")
    env.reset(seed=0, options={"scene": case})
    base = env.unwrapped
    _, _, _, _, info = env.step(np.array([0.0676, -0.1624, 0.0388, 0.0052, 0.9733, -0.2294, -0.0012, 0.0642],
                                         dtype=np.float32))
    assert info["phase"] == "place" and info["held_index"] == 8, info
    bottle = case.reference_indices[0]
    before = base.objects[bottle].pose.p[0].numpy().copy()
    _, _, terminated, _, info = env.step(np.array([-0.2995, 0.1835, 0.0, *yaw_quat_wxyz(0.0), 0.0], dtype=np.float32))
    moved = np.linalg.norm(base.objects[bottle].pose.p[0].numpy()[:2] - before[:2])
    assert moved < 0.01, f"the bottle was pushed {moved:.3f} m"
    assert terminated and info["success"], info["verdict"]


def test_a_held_object_stays_awake_until_it_is_let_go(env):
    """PhysX puts a still body to sleep within a second; asleep between still fingers, an object is
    frozen, and the next motion wakes it with its contacts reset. A held object is kept awake, and may
    sleep again once placed."""
    from graspenvs.sapien_handles import rigid_bodies

    env.reset(seed=0, options={"scene": offset_scene()})
    base = env.unwrapped
    _, _, _, _, info = env.step(top_down_action(BOX_XY[0] + OFFSET, BOX_XY[1], 0.02, 0.078))
    assert info["phase"] == "place" and info["held_index"] == 0, info
    body = rigid_bodies(base.objects[0])[0]
    for _ in range(300):  # 3 s at 100 Hz with the arm still: long enough for PhysX to put it to sleep
        base.scene.step()
    assert not body.is_sleeping and 0 in base.objects_between_fingers()
    env.step(np.array([*REF_XY, REF_H, *yaw_quat_wxyz(0.0), 0.0], dtype=np.float32))
    assert base.held is None and body.sleep_threshold > 0.0


def test_a_grasp_that_held_through_the_settle_does_not_let_go_when_the_carry_starts():
    """Fresh seen scene 1 700 044, the white mug taken by the grasp the oracle chose there: it held
    through the settle after the lift only because it had fallen asleep in the hand, and dropped at the
    place's first control step when the arm woke it (before held objects were kept awake)."""
    e = gym.make("graspenvs/ClutterPickPlace-v0", num_objects=15)
    try:
        e.reset(seed=1_700_044)
        grasp = [0.13545, -0.16954, 0.06428, 0.07826, -0.67164, 0.73518, -0.04772, 0.07910]
        _, _, _, _, info = e.step(np.array(grasp, dtype=np.float32))
        assert info["phase"] == "place" and info["held_index"] == 4, info
        _, _, terminated, _, info = e.step(np.array([-0.26669, 0.05155, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32))
        assert terminated and info["place_failure_reason"] != "dropped", info["place_failure_reason"]
    finally:
        e.close()


def test_the_hand_does_not_come_down_on_a_tall_neighbour_of_the_reference():
    """Validation case place_val_04: the object goes on a chocolate box with a 17 cm white bottle beside
    it. Lowered as held, the hand (21 cm along its closing axis) came down on the bottle, which pushed
    the arm 8 cm sideways and the object landed off the box; the place turns the hand a quarter."""
    from graspenvs.cases import load_cases

    case = next(c for c in load_cases("place", "val") if c.case_id == "place_val_04")
    e = gym.make("graspenvs/ClutterPlace-v0", split="val")
    try:
        e.reset(seed=0, options={"scene": case})
        base = e.unwrapped
        box = case.reference_indices[0]
        v = base.object_vertices(box)
        centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        _, _, terminated, _, info = e.step(np.array([*centre[:2], v[:, 2].max(), *yaw_quat_wxyz(0.0), 0.0],
                                                    dtype=np.float32))
        assert terminated and info["success"], info["verdict"]
    finally:
        e.close()


def test_a_long_held_object_meeting_the_bowl_rim_slows_down_and_lands_on_the_bowl():
    """Fresh seen scene 1 700 094, the marker taken by the grasp the oracle chose there, set on the orange
    bowl: held at an angle, it reaches past the fingers and meets the rim 8 cm above where the descent
    expected contact. At full descent speed it struck the rim at 13 N and the release flung the bowl
    70 cm; the descent now slows before the first contact the held object's points predict."""
    e = gym.make("graspenvs/ClutterPickPlace-v0", num_objects=15)
    try:
        e.reset(seed=1_700_094)
        base = e.unwrapped
        grasp = [-0.16432, -0.16101, 0.09839, 0.10811, -0.96592, -0.23337, -0.02902, 0.07081]
        _, _, _, _, info = e.step(np.array(grasp, dtype=np.float32))
        assert info["phase"] == "place" and info["held_index"] == 11, info
        bowl = base.reference_indices[0]
        before = base.objects[bowl].pose.p[0].numpy().copy()
        _, _, terminated, _, info = e.step(np.array([-0.15869, 0.2744, 0.00701, 1.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32))
        moved = np.linalg.norm(base.objects[bowl].pose.p[0].numpy()[:2] - before[:2])
        assert moved < 0.03, f"the bowl was pushed {moved:.3f} m"
        assert terminated and info["success"], info["verdict"]
    finally:
        e.close()


def test_a_place_the_ik_cannot_reach_from_the_tilted_lift_pose_is_reached_from_the_ready_pose():
    """Fresh seen scene 1 700 078, the blue ball taken by the oracle's fourth grasp there (tilted 27°),
    set near the yellow cup: IK started from the lift pose finds no joint solution above the spot for
    any of the four yaws, although one exists; started from the ready pose it does."""
    e = gym.make("graspenvs/ClutterPickPlace-v0", num_objects=15)
    try:
        e.reset(seed=1_700_078)
        for grasp in ([-0.1991948, -0.1963353, 0.0565429, 0.2058986, -0.7809768, -0.5618812, -0.1788033, 0.0612850],
                      [-0.2347280, -0.1430676, 0.0551843, 0.2857915, 0.9448017, -0.1592534, -0.0176424, 0.0785135],
                      [-0.1887262, -0.2239501, 0.0608831, 0.0473644, 0.8893781, 0.4540687, 0.0241817, 0.0721162],
                      [-0.1763452, -0.2108367, 0.0452375, 0.1312167, 0.9529393, 0.1961566, 0.1902933, 0.0727132]):
            _, _, _, _, info = e.step(np.array(grasp, dtype=np.float32))
        assert info["phase"] == "place" and info["held_index"] == 12, info
        _, _, terminated, _, info = e.step(np.array([0.1105591, 0.1695663, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32))
        assert terminated and info["place_failure_reason"] != "unreachable"
        assert info["success"], info["verdict"]
    finally:
        e.close()


def test_a_bowl_held_by_its_rim_stays_where_it_is_let_go():
    """Fresh seen scene 1 700 014, the orange bowl taken by its rim with the oracle's grasp there, set near
    the chocolate box: squeezed into the pads, the bowl was kicked out of the opening hand (in the oracle's
    rollout at 1.6 m/s, 36 cm; replayed here without the cap, 6.8 cm). With the depenetration capped during
    the release it stays within 2 cm of where it was let go, and the place holds."""
    from graspenvs.place_primitive import RELEASE_DEPENETRATION
    from graspenvs.sapien_handles import rigid_bodies

    e = gym.make("graspenvs/ClutterPickPlace-v0", num_objects=15)
    try:
        e.reset(seed=1_700_014)
        base = e.unwrapped
        grasp = [-0.1595201, -0.1447318, 0.0874675, 0.0328686, -0.8948517, 0.4384733, -0.0768191, 0.0491176]
        _, _, _, _, info = e.step(np.array(grasp, dtype=np.float32))
        assert info["phase"] == "place" and info["held_index"] == 4, info
        bowl = base.objects[4]
        default = rigid_bodies(bowl)[0].max_depenetration_velocity
        assert default > 1e3 * RELEASE_DEPENETRATION  # PhysX's default: unbounded
        landed = []
        step = base.control_step

        def watch(q, gripper):  # the bowl's position when the hand starts to open
            if gripper > 0 and not landed:
                landed.append(bowl.pose.p[0].numpy().copy())
            step(q, gripper)

        base.control_step = watch
        _, _, terminated, _, info = e.step(np.array([0.0923811, 0.3219341, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32))
        slid = np.linalg.norm(bowl.pose.p[0].numpy()[:2] - landed[0][:2])
        assert slid < 0.02, f"the bowl slid {slid:.3f} m after the release"
        assert terminated and info["success"], info["verdict"]
        assert rigid_bodies(bowl)[0].max_depenetration_velocity == default  # restored after the release
    finally:
        e.close()
