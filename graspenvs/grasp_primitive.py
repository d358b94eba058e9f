"""The grasp primitive: one whole grasp attempt, executed in physics, judged on what the hand holds.

Sequence (world frame, metres): IK for the whole path first (unreachable ⇒ a failed attempt, nothing
moves) → joint-space move to the pre-grasp pose ``PREGRASP_OFFSET`` behind the grasp along the
approach axis, fingers open → straight approach along +z of the TCP (approach axis) → close → straight
vertical lift by ``LIFT_HEIGHT`` → check which object is held between both fingers. No rendering.
A blocked approach (hand body pushing on an object, or the TCP held back) aborts the attempt
("collision"); the env then parks the arm (a reset of its joints, not a simulated motion).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from gymnasium import spaces

from graspenvs.grasp_set import JAW_FLIP, PANDA_MAX_WIDTH, matrix_to_quat_wxyz, quat_wxyz_to_matrix
from graspenvs.motion import gripper_action, straight_line

PREGRASP_OFFSET = 0.10      # m behind the grasp pose along the approach axis
LIFT_HEIGHT = 0.12          # m, vertical lift after closing (the protocol asks for >= 0.10)
OPEN_MARGIN = 0.02          # m added to the proposed width when opening for the approach
HELD_MIN_RISE = 0.06        # m an object must have risen with the hand to count as lifted
EMPTY_FINGER_GAP = 0.003    # m: fingers closer than this after closing ⇒ nothing between them
TRACKING_TOLERANCE = 0.01   # m: TCP still this far from the grasp pose after the approach ⇒ blocked
CONVERGED = 0.004           # m: TCP error at which a segment counts as reached
PALM_FORCE_LIMIT = 20.0     # N on the hand body (not the fingers) during approach ⇒ collision abort
MOVE_STEPS = 10             # control steps (20 Hz) for the joint-space move to the pre-grasp
CLOSE_STEPS = 8             # control steps to close the gripper
SETTLE_STEPS = 2            # extra control steps at the end of the lift
MAX_CONVERGE_STEPS = 10     # control steps allowed for the PD arm to catch up at a segment's end

# Action bounds (world frame, m): the table region in front of the Panda (base at x = -0.615),
# generously larger than what IK can reach; a pose inside the box but out of reach is a failed
# attempt ("unreachable"), a pose outside it is an error.
WORKSPACE_LOW = np.array([-0.50, -0.50, -0.005])
WORKSPACE_HIGH = np.array([0.40, 0.50, 0.50])
# Every element of the action space is a valid action (Gymnasium's contract): a quaternion of any
# norm ≥ MIN_QUAT_NORM is normalised; only (near-)zero ones are refused. A Box(-1, 1) sample has a
# norm below 1e-6 with probability ~1e-25.
MIN_QUAT_NORM = 1e-6

FAILURE_REASONS = ("unreachable", "collision", "empty", "slipped")


def pose_action_space() -> spaces.Box:
    """``Box(8)`` of the pose actions ``[x, y, z, qw, qx, qy, qz, width]`` (workspace box, m; quaternion
    components in [-1, 1]; width in [0, PANDA_MAX_WIDTH] m). Every element is a valid action."""
    low = np.concatenate([WORKSPACE_LOW, -np.ones(4), [0.0]]).astype(np.float32)
    high = np.concatenate([WORKSPACE_HIGH, np.ones(4), [PANDA_MAX_WIDTH]]).astype(np.float32)
    return spaces.Box(low, high, (8,), np.float32)


@dataclass(frozen=True)
class GraspAction:
    """A validated grasp: TCP position (m), rotation (3×3, columns x / closing / approach), width (m)."""

    position: np.ndarray
    rotation: np.ndarray
    width: float

    def as_action(self) -> list[float]:
        """The normalised env action this grasp executes: ``[x, y, z, qw, qx, qy, qz, width]``."""
        return [*map(float, self.position), *map(float, matrix_to_quat_wxyz(self.rotation)), float(self.width)]


@dataclass(frozen=True)
class GraspOutcome:
    """What one attempt did. ``lifted`` is the scene object index held after the lift, or -1."""

    lifted: int
    failure_reason: str  # "" when an object was lifted, else one of FAILURE_REASONS
    wall_time_s: float


def split_pose_action(action, kind: str, last: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shared checks of a pose action ``[x, y, z, qw, qx, qy, qz(, last)]``: (the vector, position, unit wxyz
    quaternion — the given one divided by its norm). ``kind`` ("grasp" / "place") and ``last`` (the 8th
    number's name) only word the errors.

    Raises:
        ValueError: not 7 or 8 numbers, NaN/inf, or a quaternion of norm below ``MIN_QUAT_NORM``.
    """
    if action is None or isinstance(action, (str, bytes)):
        raise ValueError(f"{kind} action must be 7 or 8 numbers [x,y,z,qw,qx,qy,qz(,{last})], got {action!r}")
    try:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{kind} action must be 7 or 8 numbers [x,y,z,qw,qx,qy,qz(,{last})] ({exc})") from exc
    if a.shape[0] not in (7, 8):
        raise ValueError(f"{kind} action must have 7 or 8 numbers [x,y,z,qw,qx,qy,qz(,{last})], got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{kind} action contains NaN or inf: {a.tolist()}")
    p, q = a[:3], a[3:7]
    n = np.linalg.norm(q)
    if n < MIN_QUAT_NORM:
        raise ValueError(f"{kind} quaternion has norm {n:.2g} < {MIN_QUAT_NORM}: no rotation to normalise "
                         "(expected a quaternion in wxyz order)")
    return a, p, q / n


def parse_grasp_action(action) -> GraspAction:
    """Validate an env action ``[x, y, z, qw, qx, qy, qz(, width)]`` and return a :class:`GraspAction`.

    The quaternion (wxyz) is normalised; a width of 0 (or a 7-number action) means "fully open".
    Every element of the env's action space passes.

    Raises:
        ValueError: wrong shape, NaN/inf, a (near-)zero quaternion, a position outside the workspace
            box, or a width outside [0, 0.08] m.
    """
    a, p, q = split_pose_action(action, "grasp", "width")
    if np.any(p < WORKSPACE_LOW) or np.any(p > WORKSPACE_HIGH):
        raise ValueError(f"grasp position {np.round(p, 3).tolist()} m is outside the workspace box "
                         f"{WORKSPACE_LOW.tolist()} .. {WORKSPACE_HIGH.tolist()} (world frame)")
    width = float(a[7]) if a.shape[0] == 8 else 0.0
    if not 0.0 <= width <= PANDA_MAX_WIDTH + 1e-6:
        raise ValueError(f"grasp width must be in [0, {PANDA_MAX_WIDTH}] m (0 = fully open), got {width}")
    return GraspAction(p, quat_wxyz_to_matrix(q), width if width > 0 else PANDA_MAX_WIDTH)



def plan_grasp(planner, grasp: GraspAction, q_ready: torch.Tensor):
    """Joint paths (pregrasp, approach, lift) for the grasp or its 180° twin, or None if unreachable.

    Of the two symmetric hand orientations, the one needing less wrist rotation is tried first.
    """
    candidates = [grasp.rotation, grasp.rotation @ JAW_FLIP]
    # Prefer the orientation whose x axis points like the rest pose's (x ≈ +world x for top-down).
    candidates.sort(key=lambda R: -R[0, 0])
    for R in candidates:
        pre = grasp.position - PREGRASP_OFFSET * R[:, 2]
        pre_q = planner.ik(pre, R, q_ready)
        if pre_q is None:
            continue
        seed = q_ready.clone()
        seed[0, :7] = pre_q
        approach = planner.solve_path(straight_line(pre, grasp.position), R, seed)
        if approach is None:
            continue
        seed[0, :7] = approach[-1]
        lift = planner.solve_path(straight_line(grasp.position, grasp.position + [0, 0, LIFT_HEIGHT]), R, seed)
        if lift is None:
            continue
        return pre_q, approach, lift
    return None


def execute_grasp(env, grasp: GraspAction) -> GraspOutcome:
    """Run one grasp attempt in ``env`` (a :class:`graspenvs.tasks.clutter_pick.ClutterPickEnv`)."""
    t0 = time.perf_counter()
    agent = env.agent
    q_start = agent.robot.get_qpos().clone()
    plan = plan_grasp(env.planner, grasp, env.ready_qpos)
    if plan is None:
        return GraspOutcome(-1, "unreachable", time.perf_counter() - t0)
    pre_q, approach, lift = plan
    open_a = gripper_action(min(PANDA_MAX_WIDTH, grasp.width + OPEN_MARGIN))
    close_a = gripper_action(-0.02)

    q0 = q_start[0, :7]
    for s in np.linspace(0.0, 1.0, MOVE_STEPS + 1)[1:]:
        env.control_step(q0 + (pre_q - q0) * float(s), open_a)
    pre = grasp.position - PREGRASP_OFFSET * grasp.rotation[:, 2]
    _converge(env, pre_q, open_a, pre)

    for q in approach:
        env.control_step(q, open_a)
        if env.palm_contact_force() > PALM_FORCE_LIMIT:
            return GraspOutcome(-1, "collision", time.perf_counter() - t0)
    if _converge(env, approach[-1], open_a, grasp.position) > TRACKING_TOLERANCE:
        return GraspOutcome(-1, "collision", time.perf_counter() - t0)

    heights_before = env.object_heights()
    for _ in range(CLOSE_STEPS):
        env.control_step(approach[-1], close_a)
    empty = env.finger_gap() < EMPTY_FINGER_GAP
    for q in lift:
        env.control_step(q, close_a)
    for _ in range(SETTLE_STEPS):
        env.control_step(lift[-1], close_a)

    held = env.objects_between_fingers()
    rise = env.object_heights() - heights_before
    lifted = [i for i in held if rise[i] >= HELD_MIN_RISE]
    if lifted:
        best = max(lifted, key=lambda i: rise[i])
        return GraspOutcome(int(best), "", time.perf_counter() - t0)
    return GraspOutcome(-1, "empty" if empty else "slipped", time.perf_counter() - t0)


def _converge(env, q, grip: float, target: np.ndarray) -> float:
    """Hold joint target ``q`` until the TCP is within CONVERGED of ``target``; returns the final error (m)."""
    err = float(np.linalg.norm(env.tcp_position() - target))
    for _ in range(MAX_CONVERGE_STEPS):
        if err < CONVERGED:
            break
        env.control_step(q, grip)
        err = float(np.linalg.norm(env.tcp_position() - target))
    return err
