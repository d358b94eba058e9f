"""Arm motion for the primitives: Cartesian waypoints → joint targets by IK, executed by PD control.

ManiSkill's ``pd_ee_pose`` controller re-solves IK from the current joints at every control step and,
when IK fails, silently keeps the old target (docs/platform.md). We instead solve the whole straight-line
path *before* moving (pinocchio IK through ManiSkill's :class:`Kinematics`, each waypoint seeded by the
previous one), so an unreachable grasp is a clean failed attempt with the scene untouched, and then
play the joint targets back straight on the articulation's PhysX drives (:class:`JointDrives`), one
set of targets per 20 Hz control step. Nothing is rendered while moving.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import sapien
import torch
from mani_skill.agents.controllers.utils.kinematics import Kinematics
from mani_skill.utils.gym_utils import clip_and_scale_action
from mani_skill.utils.structs import Pose

from graspenvs.grasp_set import matrix_to_quat_wxyz
from graspenvs.sapien_handles import scene_object

# Panda finger joint range used by ManiSkill's gripper controller (metres per finger).
FINGER_LOWER, FINGER_UPPER = -0.01, 0.04
WAYPOINT_SPACING = 0.02  # metres between IK waypoints on a straight segment (docs/platform.md: ~2 cm)


def gripper_action(width: float) -> float:
    """Normalised gripper action in [-1, 1] for a total finger opening ``width`` (metres)."""
    q = np.clip(width / 2.0, FINGER_LOWER, FINGER_UPPER)
    return float(2.0 * (q - FINGER_LOWER) / (FINGER_UPPER - FINGER_LOWER) - 1.0)


def straight_line(start: np.ndarray, end: np.ndarray, spacing: float = WAYPOINT_SPACING) -> np.ndarray:
    """Points from ``start`` (excluded) to ``end`` (included), at most ``spacing`` metres apart."""
    n = max(1, int(np.ceil(np.linalg.norm(end - start) / spacing)))
    return start + (end - start) * (np.arange(1, n + 1) / n)[:, None]


def min_jerk_path(q0: torch.Tensor, q1: torch.Tensor, peak_speed: float, dt: float,
                  min_steps: int = 1) -> list[torch.Tensor]:
    """Joint targets from ``q0`` (excluded) to ``q1`` (included), one per control step of ``dt`` s, on a
    minimum-jerk time scaling (10τ³ − 15τ⁴ + 6τ⁵: zero velocity and acceleration at both ends), with the
    fastest joint's peak speed at most ``peak_speed`` rad/s (the scaling peaks at 1.875 × the mean)."""
    spread = float(torch.max(torch.abs(q1 - q0)))
    n = max(int(min_steps), int(np.ceil(1.875 * spread / (peak_speed * dt))))
    tau = np.arange(1, n + 1) / n
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return [q0 + (q1 - q0) * float(x) for x in s]


def within_limits(q: torch.Tensor, limits: torch.Tensor) -> torch.Tensor | None:
    """``q`` (rad) with each joint outside ``limits`` ((n, 2) rad) turned by ±2π into them, or None when
    a joint cannot be brought inside."""
    low, high = limits[:, 0], limits[:, 1]
    two_pi = 2.0 * np.pi
    q = torch.where(q > high, q - two_pi, torch.where(q < low, q + two_pi, q))
    return q if bool(torch.all((q >= low) & (q <= high))) else None


@dataclass
class ArmPlanner:
    """IK for the Panda TCP (``panda_hand_tcp``) in the world frame."""

    kinematics: Kinematics
    root_pose: Pose  # robot base pose in the world
    limits: torch.Tensor  # (7, 2) arm joint limits (rad)

    def __post_init__(self) -> None:
        self._world_to_root = self.root_pose.inv()  # the robot does not move: inverted once, not per IK

    @classmethod
    def for_agent(cls, agent) -> ArmPlanner:
        arm = agent.controller.controllers["arm"]
        kin = Kinematics(agent.urdf_path, agent.ee_link_name, agent.robot, arm.active_joint_indices)
        return cls(kin, agent.robot.pose, agent.robot.get_qlimits()[0, arm.active_joint_indices].clone())

    def ik(self, position: np.ndarray, rotation: np.ndarray, q_seed: torch.Tensor) -> torch.Tensor | None:
        """Arm joints (7,) putting the TCP at ``position`` (m) with ``rotation`` (3×3), or None.

        ``q_seed`` is the full robot qpos (1, 9) the solver starts from. pinocchio's solver ignores the
        joint limits: a joint past its limit is turned by a full turn (2π, the same pose) when that brings
        it inside, and the solution is refused (None) when it does not — a drive cannot follow a target
        past its limit, and the hand would end elsewhere (e.g. the wrist joint of a place turned 180°).
        """
        return self._ik(position, matrix_to_quat_wxyz(rotation), q_seed)

    def _ik(self, position: np.ndarray, q_wxyz: np.ndarray, q_seed: torch.Tensor) -> torch.Tensor | None:
        target = self._world_to_root * Pose.create(sapien.Pose(p=np.asarray(position, np.float32), q=q_wxyz))
        sol = self.kinematics.compute_ik(target, q_seed)
        if sol is None:
            return None
        return within_limits(sol[0], self.limits)

    def tcp_poses(self, arm_qs: list[torch.Tensor], q_full: torch.Tensor) -> list[sapien.Pose]:
        """World TCP poses of the arm joint vectors ``arm_qs`` (each (7,), rad; forward kinematics, the
        robot does not move), the other joints (fingers) as in the full qpos ``q_full`` (1, 9)."""
        model, link = self.kinematics.pmodel, self.kinematics.end_link_idx
        full = q_full[0].cpu().numpy().astype(np.float64).copy()
        root = self.root_pose.sp
        out = []
        for q in arm_qs:
            full[: q.shape[-1]] = q.reshape(-1).cpu().numpy()
            model.compute_forward_kinematics(full)
            out.append(root * model.get_link_pose(link))
        return out

    def solve_path(self, positions: np.ndarray, rotation: np.ndarray, q_seed: torch.Tensor,
                   max_step: float = 0.6) -> list[torch.Tensor] | None:
        """IK for every waypoint, each seeded by the previous; None if any fails or jumps > max_step rad.

        pinocchio's IK can converge to a configuration far from its seed (a wrist flip); on a
        "straight" segment that would swing the arm through the pile, so such a path is rejected.
        """
        q = q_seed.clone()
        q_wxyz = matrix_to_quat_wxyz(rotation)  # one hand rotation along the whole path
        out: list[torch.Tensor] = []
        for p in positions:
            sol = self._ik(p, q_wxyz, q)
            if sol is None:
                return None
            prev = out[-1] if out else q_seed[0, : sol.shape[0]]
            if torch.max(torch.abs(sol - prev)) > max_step:
                return None
            out.append(sol)
            q = q.clone()
            q[0, : sol.shape[0]] = sol
        return out


@dataclass
class JointDrives:
    """The Panda's PhysX joint drives, set directly from numpy / torch targets (CPU backend).

    ManiSkill's ``pd_joint_pos`` controller (arm: absolute targets, no interpolation; gripper: one
    normalised action mapped to [FINGER_LOWER, FINGER_UPPER] m and mirrored on both fingers) ends in
    exactly these ``set_drive_target`` calls; going through it costs ~0.3 ms of batched-torch
    bookkeeping per control step (~20 % of a grasp primitive, ``bench/bench_grasp_primitive.py``).
    Targets are rounded to float32 as the controller does, so the simulated motion is the same bit
    for bit.
    """

    arm: list            # sapien.physx.PhysxArticulationJoint, the 7 arm joints
    fingers: list        # the 2 finger joints
    finger_low: float    # m per finger at gripper action -1 (the controller's action-space bounds)
    finger_high: float   # m per finger at gripper action +1

    @classmethod
    def for_agent(cls, agent) -> JointDrives:
        arm = agent.controller.controllers["arm"]
        grip = agent.controller.controllers["gripper"]
        if arm.config.interpolate or arm.config.use_delta or arm.config.normalize_action:
            raise ValueError("JointDrives replays absolute, non-interpolated arm joint targets only")
        return cls([scene_object(j) for j in arm.joints], [scene_object(j) for j in grip.joints],
                   float(grip.action_space_low[0]), float(grip.action_space_high[0]))

    def finger_target(self, gripper: float) -> float:
        """Finger joint target (m per finger) for a normalised gripper action in [-1, 1] (clipped)."""
        return _finger_target(float(gripper), self.finger_low, self.finger_high)

    def set_targets(self, arm_qpos, gripper: float) -> None:
        """Drive targets for the 7 arm joints (rad; torch or numpy) and the gripper (normalised)."""
        q = torch.as_tensor(arm_qpos).reshape(-1).to(torch.float32).tolist()
        if len(q) != len(self.arm):
            raise ValueError(f"expected {len(self.arm)} arm joint targets, got {len(q)}")
        for joint, target in zip(self.arm, q):
            joint.set_drive_target(target)
        g = self.finger_target(gripper)
        for joint in self.fingers:
            joint.set_drive_target(g)


@lru_cache(maxsize=64)
def _finger_target(gripper: float, low: float, high: float) -> float:
    # ManiSkill's clip_and_scale_action in float32, as its gripper controller computes it.
    t = torch.tensor([[gripper]], dtype=torch.float32)
    lo, hi = torch.tensor([low], dtype=torch.float32), torch.tensor([high], dtype=torch.float32)
    return float(clip_and_scale_action(t, lo, hi)[0, 0])
