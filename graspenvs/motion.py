"""Arm motion for the primitives: Cartesian waypoints → joint targets by IK, executed by PD control.

ManiSkill's ``pd_ee_pose`` controller re-solves IK from the current joints at every control step and,
when IK fails, silently keeps the old target (platform-notes). We instead solve the whole straight-line
path *before* moving (pinocchio IK through ManiSkill's :class:`Kinematics`, each waypoint seeded by the
previous one), so an unreachable grasp is a clean failed attempt with the scene untouched, and then
stream the joint targets to the ``pd_joint_pos`` controller. Nothing is rendered while moving.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
import torch
from mani_skill.agents.controllers.utils.kinematics import Kinematics
from mani_skill.utils.structs import Pose

from graspenvs.grasp_set import matrix_to_quat_wxyz

# Panda finger joint range used by ManiSkill's gripper controller (metres per finger).
FINGER_LOWER, FINGER_UPPER = -0.01, 0.04
WAYPOINT_SPACING = 0.02  # metres between IK waypoints on a straight segment (platform-notes: ~2 cm)


def gripper_action(width: float) -> float:
    """Normalised gripper action in [-1, 1] for a total finger opening ``width`` (metres)."""
    q = np.clip(width / 2.0, FINGER_LOWER, FINGER_UPPER)
    return float(2.0 * (q - FINGER_LOWER) / (FINGER_UPPER - FINGER_LOWER) - 1.0)


def straight_line(start: np.ndarray, end: np.ndarray, spacing: float = WAYPOINT_SPACING) -> np.ndarray:
    """Points from ``start`` (excluded) to ``end`` (included), at most ``spacing`` metres apart."""
    n = max(1, int(np.ceil(np.linalg.norm(end - start) / spacing)))
    return start + (end - start) * (np.arange(1, n + 1) / n)[:, None]


@dataclass
class ArmPlanner:
    """IK for the Panda TCP (``panda_hand_tcp``) in the world frame."""

    kinematics: Kinematics
    root_pose: Pose  # robot base pose in the world

    @classmethod
    def for_agent(cls, agent) -> ArmPlanner:
        arm = agent.controller.controllers["arm"]
        kin = Kinematics(agent.urdf_path, agent.ee_link_name, agent.robot, arm.active_joint_indices)
        return cls(kin, agent.robot.pose)

    def ik(self, position: np.ndarray, rotation: np.ndarray, q_seed: torch.Tensor) -> torch.Tensor | None:
        """Arm joints (7,) putting the TCP at ``position`` (m) with ``rotation`` (3×3), or None.

        ``q_seed`` is the full robot qpos (1, 9) the solver starts from.
        """
        q = matrix_to_quat_wxyz(rotation)
        target = self.root_pose.inv() * Pose.create(sapien.Pose(p=np.asarray(position, np.float32), q=q))
        sol = self.kinematics.compute_ik(target, q_seed)
        if sol is None:
            return None
        return sol[0]

    def solve_path(self, positions: np.ndarray, rotation: np.ndarray, q_seed: torch.Tensor,
                   max_step: float = 0.6) -> list[torch.Tensor] | None:
        """IK for every waypoint, each seeded by the previous; None if any fails or jumps > max_step rad.

        pinocchio's IK can converge to a configuration far from its seed (a wrist flip); on a
        "straight" segment that would swing the arm through the pile, so such a path is rejected.
        """
        q = q_seed.clone()
        out: list[torch.Tensor] = []
        for p in positions:
            sol = self.ik(p, rotation, q)
            if sol is None:
                return None
            prev = out[-1] if out else q_seed[0, : sol.shape[0]]
            if torch.max(torch.abs(sol - prev)) > max_step:
                return None
            out.append(sol)
            q = q.clone()
            q[0, : sol.shape[0]] = sol
        return out
