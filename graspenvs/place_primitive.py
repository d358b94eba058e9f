"""The place primitive: carry the held object over a target, lower it until it touches, let go.

A place action is a pose **for the held object** ``[x, y, z, qw, qx, qy, qz(, ignored)]``, world
frame, metres, quaternion **wxyz**: ``(x, y)`` is where the object's centre (of its bounding box)
should come to rest, ``z`` the height of the surface it should rest on (0 = the table top), and the
quaternion a rotation about world +z (yaw) applied to the object as it is held. The hand keeps its
grasp orientation, turned by the same yaw.

Sequence (the cameras render twice: no more): IK for the whole path first (unreachable ⇒ a failed
place, nothing moves), aimed by the held object's pose in the hand (``env.held_pose_estimate``, from
the cameras by default: :mod:`graspenvs.held_object`); if needed, straight up to the carry height; a
minimum-jerk joint-space carry to ``APPROACH_HEIGHT`` above the release point (no joint faster than
``CARRY_PEAK_SPEED``; through a raised via pose where the joint move would dip the hand), then
``CARRY_HOLD_STEPS`` still, so that a swing the carry started dies down;
the held object's pose estimated again from a fresh camera capture and the descent re-aimed by it; a
straight descent, slowing to ``SLOW_SPACING`` per control step for the last ``SLOW_HEIGHT``, that
stops as soon as the held object presses on anything but the fingers (``CONTACT_FORCE``) or its
lowest point is ``RELEASE_DEPTH`` below the target surface; open; retreat straight back up. The 180°
twin yaw is tried when the requested one is out of reach, and the quarter turns when both are or the
hand or the held object would come down on an object the cameras see (:mod:`graspenvs.hand_clearance`;
the held object by the points of its pose estimate): they change the object's heading, not where it
lands. Where the held object would still meet something above the surface (a bowl's rim under a
long object, a neighbour's top), the descent slows ``SLOW_HEIGHT`` above that first contact instead.
The env then parks the arm and lets the scene settle; the relation is judged on the settled poses
(:mod:`graspenvs.relations`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from graspenvs.grasp_primitive import (
    CONVERGED,
    MAX_CONVERGE_STEPS,
    MOVE_STEPS,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    split_pose_action,
)
from graspenvs.hand_clearance import descent_hits, hand_boxes, held_contact_height
from graspenvs.held_object import HeldPose
from graspenvs.motion import gripper_action, min_jerk_path, straight_line
from graspenvs.sapien_handles import capped_depenetration

RELEASE_DEPTH = 0.01       # m: the descent aims the object's lowest point this far below the target
#                            surface, so that it ends on contact, not in the air, when the surface
#                            or the in-hand estimate is a little off
APPROACH_HEIGHT = 0.15     # m above the release point where the carry ends and the straight descent
#                            starts: the carry is a joint-space move whose hand path is not straight, and
#                            at 8 cm it could sweep a lying bottle or box beside the spot (often the
#                            reference itself) out of place before the descent
CLEARANCE_ABOVE_SURFACE = 0.01  # m: scene points this far above the target surface count as obstacles
#                                 for the hand's descent (lower ones are the surface it stops on)
CONTACT_FORCE = 1.0        # N on the held object from anything but the fingers ⇒ stop and release
DESCENT_SPACING = 0.01     # m between descent waypoints (one per 20 Hz control step: 0.2 m/s)
SLOW_HEIGHT = 0.03         # m above the expected contact where the descent slows down ...
SLOW_SPACING = 0.004       # ... to this many m per control step (0.08 m/s)
CARRY_PEAK_SPEED = 1.0     # rad/s: the fastest joint's peak speed during the carry (minimum jerk)
CARRY_HOLD_STEPS = 6       # control steps still after the carry, before the second estimate
CARRY_MAX_DIP = 0.02       # m the hand may pass below the lower end of the carry: a joint-space move
#                            between two poses can swing the hand far below both (10 cm seen), sweeping
#                            the held object through the objects of the place zone
OPEN_STEPS = 6             # control steps to open the gripper
RELEASE_DEPENETRATION = 0.1  # m/s: the held object's depenetration speed cap while the hand opens and
#                              backs off (sapien_handles.capped_depenetration): a bowl held by its rim,
#                              squeezed into the pads, left them at 1.6 m/s and slid 36 cm without it
CLOSED = gripper_action(-0.02)
OPEN = gripper_action(0.08)

PLACE_FAILURES = ("unreachable", "dropped")


@dataclass(frozen=True)
class PlaceAction:
    """A validated place: object centre target (m, world) with its surface height, and a yaw (rad)."""

    position: np.ndarray
    yaw: float

    def as_action(self) -> list[float]:
        """The normalised env action this place executes: ``[x, y, z, qw, 0, 0, qz, 0]`` (a pure yaw)."""
        return [*map(float, self.position), *map(float, yaw_quat_wxyz(self.yaw)), 0.0]


@dataclass(frozen=True)
class PlaceOutcome:
    """What one place did. ``released_in_contact``: the descent stopped on contact (not in mid-air)."""

    released: bool
    failure_reason: str  # "" or one of PLACE_FAILURES
    released_in_contact: bool
    wall_time_s: float


def yaw_quat_wxyz(yaw: float) -> np.ndarray:
    """Unit quaternion (wxyz) of a rotation by ``yaw`` radians about world +z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def place_yaw(q_wxyz: np.ndarray) -> float:
    """The twist (rad) about world +z of a unit quaternion (wxyz): its swing–twist decomposition's twist.

    For a rotation about z it is that rotation's angle; tilts (swings about horizontal axes) are
    dropped: the held object is set down upright, as it is held.
    """
    return float(2.0 * np.arctan2(q_wxyz[3], q_wxyz[0]))


def parse_place_action(action) -> PlaceAction:
    """Validate ``[x, y, z, qw, qx, qy, qz(, ignored)]`` and return a :class:`PlaceAction`.

    ``z`` is the height (m) of the surface to set the object on; the object's yaw is the quaternion's
    twist about world z (:func:`place_yaw`). Every element of the env's action space passes; targets
    the arm cannot reach (e.g. high above the table) are failed places ("unreachable").

    Raises:
        ValueError: wrong length, NaN/inf, a (near-)zero quaternion, or a position outside the
            workspace box (which lies inside the table top).
    """
    _, p, q = split_pose_action(action, "place", "_")
    if np.any(p < WORKSPACE_LOW) or np.any(p > WORKSPACE_HIGH):
        raise ValueError(f"place position {np.round(p, 3).tolist()} m is outside the workspace box "
                         f"{WORKSPACE_LOW.tolist()} .. {WORKSPACE_HIGH.tolist()} (world frame)")
    return PlaceAction(p.copy(), place_yaw(q))


def _rot_z(yaw: float) -> np.ndarray:
    return Rotation.from_euler("z", yaw).as_matrix()


def _release_point(place_xy: np.ndarray, surface: float, tcp: np.ndarray, held: HeldPose, Rz: np.ndarray) -> np.ndarray:
    """TCP position at which the held object's centre is over ``place_xy`` (after turning the hand by
    ``Rz`` about world z through the TCP) and its lowest point ``RELEASE_DEPTH`` below ``surface``."""
    xy = place_xy + Rz[:2, :2] @ (tcp[:2] - held.centre[:2])
    return np.array([*xy, surface + (tcp[2] - held.bottom) - RELEASE_DEPTH])


def _descent_line(above: np.ndarray, release: np.ndarray, contact: float | None = None) -> np.ndarray:
    """Waypoints from ``above`` down to ``release``: ``DESCENT_SPACING`` apart, ``SLOW_SPACING`` for the
    last ``SLOW_HEIGHT + RELEASE_DEPTH`` — or from ``SLOW_HEIGHT`` above ``contact`` (m above
    ``release``: where the held object is expected to meet something first) when that is higher."""
    slow = max(SLOW_HEIGHT + RELEASE_DEPTH, SLOW_HEIGHT + (contact or 0.0))
    slow_start = release + [0.0, 0.0, min(slow, float(above[2] - release[2]))]
    fast = straight_line(above, slow_start, DESCENT_SPACING) if slow_start[2] < above[2] - 1e-6 else np.zeros((0, 3))
    return np.concatenate([fast, straight_line(slow_start if len(fast) else above, release, SLOW_SPACING)])


def _held_local(pose: HeldPose, p_tcp: np.ndarray, R_tcp: np.ndarray) -> np.ndarray:
    """(K, 3) points of the held object's pose estimate in the TCP frame (empty without any)."""
    if pose.cloud is None:
        return np.zeros((0, 3))
    return (np.asarray(pose.cloud, np.float64) - p_tcp) @ R_tcp


def _held_contact(obstacles: np.ndarray, held_local: np.ndarray, R: np.ndarray, above: np.ndarray,
                  release: np.ndarray) -> float | None:
    """m above ``release`` where the held object first meets ``obstacles`` on the straight descent from
    ``above`` (:func:`~graspenvs.hand_clearance.held_contact_height`); None: nowhere."""
    return held_contact_height(obstacles, held_local, R, release, float(above[2] - release[2]))


def plan_place(env, held: int, place: PlaceAction, held_pose: HeldPose | None = None):
    """Joint paths (rise, above, descent) for the place, or None if unreachable.

    ``held_pose`` (default: ``env.held_pose_estimate(held)``) says where the held object is now. The
    requested yaw is tried first, then its 180° twin; when neither is reachable, or the hand or the held
    object coming down at them would pass through an object of the last observation
    (:mod:`graspenvs.hand_clearance`; the held object may touch what it meets in the slow last
    ``SLOW_HEIGHT + RELEASE_DEPTH``), the quarter turns too. Taken: the first reachable yaw where both
    are clear, else the first where the hand is, else the first reachable; when none is reachable with
    the IK started from the current pose, the same from the ready pose (``env.ready_qpos``).
    Returns ``(rise, above_q, above, descent, R)`` with ``R`` the hand rotation of the carry.
    """
    planner, q_now = env.planner, env.agent.robot.get_qpos().clone()
    tcp = env.agent.tcp.pose
    p_tcp = tcp.p[0].numpy().astype(np.float64)
    R_hold = Rotation.from_quat(tcp.q[0].numpy()[[1, 2, 3, 0]]).as_matrix()
    held_pose = env.held_pose_estimate(held) if held_pose is None else held_pose
    obstacles = _obstacles(env, float(place.position[2]))
    boxes = hand_boxes(env.agent) if len(obstacles) else []
    held_local = _held_local(held_pose, p_tcp, R_hold)

    def plan(yaw: float, from_ready: bool):
        Rz = _rot_z(yaw)
        R = Rz @ R_hold
        release = _release_point(place.position[:2], float(place.position[2]), p_tcp, held_pose, Rz)
        above = release + [0.0, 0.0, APPROACH_HEIGHT + RELEASE_DEPTH]
        contact = _held_contact(obstacles, held_local, R, above, release)
        rise: list[torch.Tensor] = []
        seed = q_now.clone()
        if above[2] > p_tcp[2] + 0.01:
            rise = planner.solve_path(straight_line(p_tcp, np.array([*p_tcp[:2], above[2]])), R_hold, q_now)
            if rise is None:
                return None
            seed[0, :7] = rise[-1]
        above_q = planner.ik(above, R, env.ready_qpos if from_ready else seed)
        if above_q is None:
            return None
        seed = seed.clone()
        seed[0, :7] = above_q
        descent = planner.solve_path(_descent_line(above, release, contact), R, seed)
        if descent is None:
            return None
        return rise, above_q, above, descent, R, contact

    def hand_clear(found) -> bool:
        _, _, above, _, R, _ = found
        drop = APPROACH_HEIGHT + RELEASE_DEPTH
        return not boxes or descent_hits(obstacles, boxes, R, above - [0.0, 0.0, drop], drop) == 0

    def held_clear(found) -> bool:
        contact = found[5]
        return contact is None or contact <= SLOW_HEIGHT + RELEASE_DEPTH

    first = first_hand_clear = None
    # pinocchio's solver can stall when started from the lift pose of a tilted grasp although the pose
    # is reachable: when no yaw is reachable from here, every one is tried again from the ready pose
    for from_ready in (False, True):
        for yaw in place.yaw + np.array([0.0, np.pi, 0.5 * np.pi, -0.5 * np.pi]):
            found = plan(float(yaw), from_ready)
            if found is None:
                continue
            if hand_clear(found):
                if held_clear(found):
                    return found[:5]
                first_hand_clear = found if first_hand_clear is None else first_hand_clear
            first = found if first is None else first
        if first is not None:
            break
    chosen = first_hand_clear if first_hand_clear is not None else first
    return None if chosen is None else chosen[:5]


def _obstacles(env, surface: float) -> np.ndarray:
    """Points (world, m) of the objects on the table in the last observation's cloud that rise more than
    ``CLEARANCE_ABOVE_SURFACE`` above ``surface``: what a hand lowered to release there could hit (the
    surface itself is where the descent stops). Empty without an observation."""
    cloud = env.last_pointcloud
    if cloud is None:
        return np.zeros((0, 3))
    pts = env.points_of(env.on_table(), cloud)
    return pts[pts[:, 2] > surface + CLEARANCE_ABOVE_SURFACE]


def _reaim_descent(env, held: int, place: PlaceAction, R: np.ndarray, descent: list):
    """The descent from where the hand is now, aimed by a fresh estimate of the held object's pose
    (after the carry); the planned one when the new one is out of reach."""
    pose = env.held_pose_estimate(held, fresh=True)
    p_tcp = env.tcp_position()
    release = _release_point(place.position[:2], float(place.position[2]), p_tcp, pose, np.eye(3))
    contact = _held_contact(_obstacles(env, float(place.position[2])), _held_local(pose, p_tcp, R), R, p_tcp, release)
    seed = env.agent.robot.get_qpos().clone()
    path = env.planner.solve_path(_descent_line(p_tcp, release, contact), R, seed)
    return descent if path is None else path


def carry_path(env, above_q: torch.Tensor) -> list[torch.Tensor]:
    """Arm joint targets (one per control step) from the current pose to ``above_q``: a minimum-jerk
    joint move (no joint faster than ``CARRY_PEAK_SPEED``, at least ``MOVE_STEPS`` steps). Where its hand
    path dips more than ``CARRY_MAX_DIP`` below the lower of its two ends (forward kinematics), it goes
    through a via pose instead: the path's middle pose raised to the higher end, each half minimum-jerk;
    kept when it dips less."""
    q_full = env.agent.robot.get_qpos().clone()
    q0 = q_full[0, :7].clone()
    dt = 1.0 / env.control_freq

    def move(a: torch.Tensor, b: torch.Tensor) -> list[torch.Tensor]:
        return min_jerk_path(a, b, CARRY_PEAK_SPEED, dt, min_steps=MOVE_STEPS)

    def dip(path: list[torch.Tensor]) -> tuple[float, float]:
        z = np.array([pose.p[2] for pose in env.planner.tcp_poses([q0, *path], q_full)])
        return float(min(z[0], z[-1]) - z.min()), float(max(z[0], z[-1]))

    path = move(q0, above_q)
    depth, top = dip(path)
    if depth <= CARRY_MAX_DIP:
        return path
    middle = path[len(path) // 2]
    pose = env.planner.tcp_poses([middle], q_full)[0]
    seed = q_full.clone()
    seed[0, :7] = middle
    via = env.planner.ik(np.array([*pose.p[:2], top]), Rotation.from_quat(pose.q[[1, 2, 3, 0]]).as_matrix(), seed)
    if via is None:
        return path
    through = move(q0, via) + move(via, above_q)
    return through if dip(through)[0] < depth else path


def _carry(env, above_q: torch.Tensor, gripper: float) -> None:
    """The carry: :func:`carry_path` to ``above_q``, then ``CARRY_HOLD_STEPS`` still."""
    for q in carry_path(env, above_q):
        env.control_step(q, gripper)
    for _ in range(CARRY_HOLD_STEPS):
        env.control_step(above_q, gripper)


@dataclass(frozen=True)
class CarryOutcome:
    """What the test carry did to a lifted object: still ``held`` between the fingers, and how far it
    turned in the hand (``swing_deg``) from before the grasp to the end of the carry."""

    held: bool
    swing_deg: float
    tested: bool  # False: no carry path was reachable (nothing moved; held / swing as after the lift)


CARRY_TEST_DISTANCE = 0.30  # m: the test carry's sideways move (about the pick-n-place zones' distance)


def in_hand_rotation(env, i: int) -> np.ndarray:
    """Scene object ``i``'s rotation in the TCP frame (3×3): ``R_tcp⁻¹ · R_object``."""
    tcp = Rotation.from_quat(env.agent.tcp.pose.q[0].numpy()[[1, 2, 3, 0]])
    obj = Rotation.from_quat(env.objects[i].pose.q[0].numpy()[[1, 2, 3, 0]])
    return (tcp.inv() * obj).as_matrix()


def carry_test(env, held: int, object_rotation_before: np.ndarray) -> CarryOutcome:
    """Carry the just-lifted object ``held`` as a place would (:func:`_carry`) ``CARRY_TEST_DISTANCE``
    sideways (towards the table's centre line) at the lift height, and judge it.

    ``object_rotation_before``: the object's world rotation (3×3) before the grasp; the hand has not
    turned since it closed (the lift is straight up), so its rotation now is the grasp's. Reads the
    simulator's state (physics labels for training data, not a policy's input).
    """
    p = env.tcp_position()
    R = Rotation.from_quat(env.agent.tcp.pose.q[0].numpy()[[1, 2, 3, 0]]).as_matrix()
    rotation_before = R.T @ np.asarray(object_rotation_before)
    q_now = env.agent.robot.get_qpos().clone()
    tested = False
    for dy in ((-1.0, 1.0) if p[1] > 0 else (1.0, -1.0)):
        target_q = env.planner.ik(p + [0.0, dy * CARRY_TEST_DISTANCE, 0.0], R, q_now)
        if target_q is not None:
            _carry(env, target_q, CLOSED)
            tested = True
            break
    still = held in env.objects_between_fingers()
    turned = Rotation.from_matrix(rotation_before.T @ in_hand_rotation(env, held))
    return CarryOutcome(bool(still), float(np.degrees(turned.magnitude())), tested)


def execute_place(env, held: int, place: PlaceAction) -> PlaceOutcome:
    """Run one place of scene object ``held`` (in the hand) in ``env`` (a graspenvs clutter task)."""
    t0 = time.perf_counter()
    plan = plan_place(env, held, place)
    if plan is None:
        return PlaceOutcome(False, "unreachable", False, time.perf_counter() - t0)
    rise, above_q, above, descent, R = plan
    for q in rise:
        env.control_step(q, CLOSED)
    _carry(env, above_q, CLOSED)
    err = float(np.linalg.norm(env.tcp_position() - above))
    for _ in range(MAX_CONVERGE_STEPS):
        if err < CONVERGED:
            break
        env.control_step(above_q, CLOSED)
        err = float(np.linalg.norm(env.tcp_position() - above))
    if held not in env.objects_between_fingers():
        return PlaceOutcome(False, "dropped", False, time.perf_counter() - t0)
    descent = _reaim_descent(env, held, place, R, descent)

    in_contact, reached = False, 0
    for k, q in enumerate(descent):
        env.control_step(q, CLOSED)
        reached = k
        forces = env.contacts_of(held)
        if any(f > CONTACT_FORCE for key, f in forces.items() if key not in ("finger", "robot")):
            in_contact = True
            break
    with capped_depenetration(env.objects[held], RELEASE_DEPENETRATION):
        for _ in range(OPEN_STEPS):
            env.control_step(descent[reached], OPEN)
        for q in reversed(descent[:reached]):  # straight back up the way it came
            env.control_step(q, OPEN)
        env.control_step(above_q, OPEN)
    return PlaceOutcome(True, "", in_contact, time.perf_counter() - t0)
