"""The place primitive: carry the held object over a target, lower it until it touches, let go.

A place action is a pose **for the held object** ``[x, y, z, qw, qx, qy, qz(, ignored)]``, world
frame, metres, quaternion **wxyz**: ``(x, y)`` is where the object's centre (of its bounding box)
should come to rest, ``z`` the height of the surface it should rest on (0 = the table top), and the
quaternion a rotation about world +z (yaw) applied to the object as it is held. The hand keeps its
grasp orientation, turned by the same yaw.

Sequence (nothing renders): IK for the whole path first (unreachable ⇒ a failed place, nothing
moves); if needed, straight up to the carry height; a joint-space move to ``APPROACH_HEIGHT`` above
the release point; a straight descent that stops as soon as the held object presses on anything but
the fingers (``CONTACT_FORCE``) or reaches the release point ``PLACE_CLEARANCE`` above the surface;
open; retreat straight back up. The 180° twin yaw is tried when the requested one is out of reach (it
changes the object's heading, not where it lands). The env then parks the arm and lets the scene
settle; the relation is judged on the settled poses (:mod:`graspenvs.relations`).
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
from graspenvs.motion import gripper_action, straight_line

PLACE_CLEARANCE = 0.01     # m between the object's lowest point and the target surface at release
APPROACH_HEIGHT = 0.08     # m above the release point where the straight descent starts
CONTACT_FORCE = 1.0        # N on the held object from anything but the fingers ⇒ stop and release
DESCENT_SPACING = 0.01     # m between descent waypoints (one per 20 Hz control step: 0.2 m/s)
OPEN_STEPS = 6             # control steps to open the gripper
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


def plan_place(env, held: int, place: PlaceAction):
    """Joint paths (rise, above, descent) for the place or its 180° twin yaw, or None if unreachable."""
    planner, q_now = env.planner, env.agent.robot.get_qpos().clone()
    tcp = env.agent.tcp.pose
    p_tcp = tcp.p[0].numpy().astype(np.float64)
    R_hold = Rotation.from_quat(tcp.q[0].numpy()[[1, 2, 3, 0]]).as_matrix()
    v = env.object_vertices(held)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    drop = p_tcp[2] - float(v[:, 2].min())  # TCP height above the object's lowest point
    for yaw in (place.yaw, place.yaw + np.pi):
        Rz = _rot_z(yaw)
        R = Rz @ R_hold
        release = np.array([*(place.position[:2] + Rz[:2, :2] @ (p_tcp[:2] - centre[:2])),
                            place.position[2] + drop + PLACE_CLEARANCE])
        above = release + [0.0, 0.0, APPROACH_HEIGHT]
        rise: list[torch.Tensor] = []
        seed = q_now.clone()
        if above[2] > p_tcp[2] + 0.01:
            rise = planner.solve_path(straight_line(p_tcp, np.array([*p_tcp[:2], above[2]])), R_hold, q_now)
            if rise is None:
                continue
            seed[0, :7] = rise[-1]
        above_q = planner.ik(above, R, seed)
        if above_q is None:
            continue
        seed = seed.clone()
        seed[0, :7] = above_q
        descent = planner.solve_path(straight_line(above, release, DESCENT_SPACING), R, seed)
        if descent is None:
            continue
        return rise, above_q, above, descent
    return None


def execute_place(env, held: int, place: PlaceAction) -> PlaceOutcome:
    """Run one place of scene object ``held`` (in the hand) in ``env`` (a graspenvs clutter task)."""
    t0 = time.perf_counter()
    plan = plan_place(env, held, place)
    if plan is None:
        return PlaceOutcome(False, "unreachable", False, time.perf_counter() - t0)
    rise, above_q, above, descent = plan
    for q in rise:
        env.control_step(q, CLOSED)
    q0 = env.agent.robot.get_qpos()[0, :7].clone()
    for s in np.linspace(0.0, 1.0, MOVE_STEPS + 1)[1:]:
        env.control_step(q0 + (above_q - q0) * float(s), CLOSED)
    err = float(np.linalg.norm(env.tcp_position() - above))
    for _ in range(MAX_CONVERGE_STEPS):
        if err < CONVERGED:
            break
        env.control_step(above_q, CLOSED)
        err = float(np.linalg.norm(env.tcp_position() - above))
    if held not in env.objects_between_fingers():
        return PlaceOutcome(False, "dropped", False, time.perf_counter() - t0)

    in_contact, reached = False, 0
    for k, q in enumerate(descent):
        env.control_step(q, CLOSED)
        reached = k
        forces = env.contacts_of(held)
        if any(f > CONTACT_FORCE for key, f in forces.items() if key not in ("finger", "robot")):
            in_contact = True
            break
    for _ in range(OPEN_STEPS):
        env.control_step(descent[reached], OPEN)
    for q in reversed(descent[:reached]):  # straight back up the way it came
        env.control_step(q, OPEN)
    env.control_step(above_q, OPEN)
    return PlaceOutcome(True, "", in_contact, time.perf_counter() - t0)
