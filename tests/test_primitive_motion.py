"""The grasp primitive's joint-space playback: same drive targets as ManiSkill's controller, the planned
path followed, a blocked approach aborted, a lifted object held."""

from __future__ import annotations

import numpy as np
import torch
from conftest import single_object_scene, top_down_action

from graspenvs.grasp_primitive import PREGRASP_OFFSET, execute_grasp, parse_grasp_action, plan_grasp
from graspenvs.motion import gripper_action

# Stated tolerances of the playback (measured on a single block: ≤ 3 mm off the lines, the PD arm
# ≤ 0.065 rad behind a moving waypoint, 0.001 rad after a segment's end).
PATH_TOLERANCE = 0.005            # m, TCP distance from the straight approach and lift lines
JOINT_LAG_TOLERANCE = 0.1         # rad, arm joints behind the planned waypoint after its control step
SEGMENT_END_TOLERANCE = 0.005     # rad, arm joints off the approach's last waypoint when it closes


def _drive_targets(base) -> np.ndarray:
    return np.array([float(np.asarray(j._objs[0].drive_target).reshape(-1)[0]) for j in base.agent.robot.active_joints])


def test_joint_drives_set_exactly_what_the_maniskill_controller_sets(small_env):
    small_env.reset(seed=0)
    base = small_env.unwrapped
    q = base.ready_qpos[0, :7] + torch.linspace(-0.2, 0.2, 7)
    for g in (-1.0, -0.37, 0.0, 0.61, 1.0, 1.7, gripper_action(0.05)):
        action = torch.cat([q.float(), torch.tensor([g], dtype=torch.float32)])[None]
        base.agent.set_action(action)  # ManiSkill's pd_joint_pos path
        expected = _drive_targets(base)
        base._drives.set_targets(q + 1.0, 0.0)  # something else in between
        base._drives.set_targets(q, g)
        np.testing.assert_array_equal(_drive_targets(base), expected)


def test_primitive_follows_the_planned_joint_path(small_env):
    small_env.reset(seed=0, options={"scene": single_object_scene("block_blue", xy=(0.0, 0.05))})
    base = small_env.unwrapped
    z0 = base.objects[0].pose.p[0, 2].item()
    grasp = parse_grasp_action(top_down_action(0.0, 0.05, z0))
    _pre_q, approach, lift = plan_grasp(base.planner, grasp, base.ready_qpos)
    waypoints = {tuple(q.float().tolist()) for q in approach + lift}
    # The arm's log: (target, joints after the control step, TCP after it).
    log: list[tuple[tuple, np.ndarray, np.ndarray]] = []
    inner = base.control_step

    def logged(q, g):
        inner(q, g)
        log.append((tuple(torch.as_tensor(q).float().tolist()), base.agent.robot.get_qpos()[0, :7].numpy().copy(),
                    base.tcp_position()))

    base.control_step = logged
    try:
        out = execute_grasp(base, grasp)
    finally:
        del base.control_step
    assert out.lifted == 0
    planned = [(t, q, p) for t, q, p in log if t in waypoints]
    assert len(planned) >= len(approach) + len(lift) - 2  # repeated targets (converge / close) fold
    lag = max(float(np.max(np.abs(np.array(t) - q))) for t, q, _ in planned)
    assert lag < JOINT_LAG_TOLERANCE, f"arm {lag:.3f} rad behind the plan"
    last = tuple(approach[-1].float().tolist())
    at_grasp = [q for t, q, _ in log if t == last]
    assert float(np.max(np.abs(np.array(last) - at_grasp[-1]))) < SEGMENT_END_TOLERANCE
    pre = grasp.position - PREGRASP_OFFSET * grasp.rotation[:, 2]
    lines = {"approach": (approach, pre, grasp.position), "lift": (lift, grasp.position, grasp.position + [0, 0, 0.1])}
    for name, (segment, a, b) in lines.items():
        u = (b - a) / np.linalg.norm(b - a)
        targets = {tuple(q.float().tolist()) for q in segment}
        for t, _q, p in log:
            if t in targets:
                d = p - a
                off = float(np.linalg.norm(d - np.dot(d, u) * u))
                assert off < PATH_TOLERANCE, f"TCP {off * 1000:.1f} mm off the {name} line"

def test_blocked_approach_aborts_as_collision_and_lifts_nothing(small_env):
    # Fingers opened to 2 cm over a 4.5 cm block, aimed at its bottom: they land on its top face.
    small_env.reset(seed=0, options={"scene": single_object_scene("block_blue", xy=(0.0, 0.0))})
    base = small_env.unwrapped
    before = base.objects[0].pose.p[0].numpy().copy()
    out = execute_grasp(base, parse_grasp_action(top_down_action(0.0, 0.0, 0.004, width=0.001)))
    assert out.failure_reason == "collision" and out.lifted == -1
    assert base.objects[0].pose.p[0, 2].item() < before[2] + 0.01  # not lifted


def test_lifted_object_is_detected_between_the_fingers(small_env):
    small_env.reset(seed=0, options={"scene": single_object_scene("can_red", xy=(0.0, 0.0))})
    base = small_env.unwrapped
    z0 = base.objects[0].pose.p[0, 2].item()
    out = execute_grasp(base, parse_grasp_action(top_down_action(0.0, 0.0, z0 + 0.03)))
    assert out.lifted == 0 and out.failure_reason == ""
    assert base.objects_between_fingers() == [0]
    assert base.objects[0].pose.p[0, 2].item() > z0 + 0.06


def test_min_jerk_path_ends_still_and_keeps_the_peak_speed():
    import torch

    from graspenvs.motion import min_jerk_path

    q0, q1 = torch.zeros(7), torch.tensor([0.0, 1.2, 0.0, -0.6, 0.0, 0.3, 0.0])
    path = min_jerk_path(q0, q1, peak_speed=1.0, dt=0.05)
    steps = torch.stack([q0, *path])
    speed = (steps[1:] - steps[:-1]).abs().max(dim=1).values / 0.05
    assert torch.allclose(path[-1], q1) and len(path) in (45, 46)  # ceil(1.875 * 1.2 / 0.05), float32 rounding
    assert speed.max() <= 1.0 + 1e-6 and speed[0] < 0.05 and speed[-1] < 0.05  # starts and stops gently
    assert torch.all(steps[1:, 1] >= steps[:-1, 1])  # no overshoot: every joint moves one way
    assert len(min_jerk_path(q0, q0 + 1e-4, peak_speed=1.0, dt=0.05, min_steps=10)) == 10


def test_ik_solutions_are_brought_inside_the_joint_limits_or_refused(small_env):
    from graspenvs.motion import within_limits

    limits = torch.tensor([[-2.9, 2.9], [-1.8, 1.8]])
    turned = within_limits(torch.tensor([-3.6, 0.5]), limits)  # -3.6 rad + 2π = 2.68 rad: the same pose
    assert turned is not None and torch.allclose(turned, torch.tensor([2.0 * np.pi - 3.6, 0.5]))
    assert within_limits(torch.tensor([0.0, 2.5]), limits) is None  # 2.5 − 2π is past the low limit too
    small_env.reset(seed=0)
    base = small_env.unwrapped
    planner, lim = base.planner, base.planner.limits
    tcp = base.agent.tcp.pose
    p = tcp.p[0].numpy().astype(np.float64)
    from scipy.spatial.transform import Rotation
    R = Rotation.from_quat(tcp.q[0].numpy()[[1, 2, 3, 0]]).as_matrix()
    q_now = base.agent.robot.get_qpos().clone()
    # turning the parked hand about world z drives the wrist joint far: at 195° and 210° pinocchio's
    # solution puts it past +2.90 rad (3.18, 2.96), where no full turn brings it inside
    for yaw in np.radians([0, 90, 180, 195, 210, 270]):
        q = planner.ik(p, Rotation.from_euler("z", yaw).as_matrix() @ R, q_now)
        assert q is None or bool(torch.all((q >= lim[:, 0]) & (q <= lim[:, 1]))), (yaw, q)


def test_the_carry_keeps_the_hand_from_dipping_between_its_ends(small_env):
    from graspenvs.motion import min_jerk_path
    from graspenvs.place_primitive import CARRY_MAX_DIP, CARRY_PEAK_SPEED, carry_path

    # a pick-n-place carry's two ends (a lift pose and an "above" pose whose IK turned the wrist by
    # ~3 rad): the plain joint-space move swings the hand ~10 cm below both ends
    q0 = np.array([0.449, 0.4389, -0.3941, -2.0203, -0.4403, 2.4012, 2.0986, 0.0073, 0.0073])
    above = torch.tensor([-0.4565, 0.9694, 0.9779, -1.5602, -0.3883, 2.2489, -0.993])
    small_env.reset(seed=0)
    base = small_env.unwrapped
    base._set_robot(q0)
    q_full = base.agent.robot.get_qpos().clone()

    def heights(path):
        return np.array([pose.p[2] for pose in base.planner.tcp_poses([q_full[0, :7], *path], q_full)])

    np.testing.assert_allclose(heights([])[0], base.tcp_position()[2], atol=1e-4)  # FK = the simulator's TCP
    plain = heights(min_jerk_path(q_full[0, :7], above, CARRY_PEAK_SPEED, 1.0 / base.control_freq))
    assert min(plain[0], plain[-1]) - plain.min() > 0.05
    path = carry_path(base, above)
    z = heights(path)
    assert torch.allclose(path[-1], above) and min(z[0], z[-1]) - z.min() <= CARRY_MAX_DIP
    steps = torch.stack([q_full[0, :7], *path])
    assert (steps[1:] - steps[:-1]).abs().max() * base.control_freq <= CARRY_PEAK_SPEED + 1e-5  # still gentle
