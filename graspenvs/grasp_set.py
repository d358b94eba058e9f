"""The one value that carries grasps between packages.

Frame and convention (used by every proposer, policy and env in this project):

* Poses are **gripper TCP poses at closure**, in the **world frame**, metres.
* Quaternions are **wxyz** (SAPIEN / ManiSkill order). scipy uses xyzw: convert with
  :func:`quat_wxyz_to_matrix` / :func:`matrix_to_quat_wxyz`, never by hand.
* In the TCP frame, **+z is the approach axis** (from the palm towards the fingertips, into the
  object), **+y is the closing axis** (the line the two fingers move along), and x = y × z. This is
  ManiSkill's Panda ``panda_hand_tcp`` frame (see ``mani_skill.agents.robots.panda.Panda.build_grasp_pose``).
* ``widths`` is the finger opening used for the approach, metres (Panda: 0 … 0.08).
* ``object_ids`` is the scene object a grasp was made for (-1 when unknown).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

PANDA_MAX_WIDTH = 0.08  # metres, fully open Panda hand
# A parallel-jaw grasp turned 180° about its approach (+z) axis is the same grasp: R @ JAW_FLIP.
JAW_FLIP = np.diag([-1.0, -1.0, 1.0])
JAW_FLIP.setflags(write=False)

# Env action layout: [x, y, z, qw, qx, qy, qz, width]
ACTION_DIM = 8


def quat_wxyz_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz quaternions → (..., 3, 3) rotation matrices."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]]).as_matrix()


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices → (..., 4) unit wxyz quaternions with w ≥ 0."""
    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()[..., [3, 0, 1, 2]]
    return np.where(q[..., :1] < 0, -q, q)


def frame_from_axes(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) whose columns are [x, closing, approach].

    ``closing`` is orthogonalised against ``approach``; both are normalised.
    """
    a = np.asarray(approach, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    c = np.asarray(closing, dtype=np.float64)
    c = c - np.sum(c * a, axis=-1, keepdims=True) * a
    c = c / np.linalg.norm(c, axis=-1, keepdims=True)
    x = np.cross(c, a)
    return np.stack([x, c, a], axis=-1)


@dataclass
class GraspSet:
    """K scored 6-DoF parallel-jaw grasps (see the module docstring for frames and units).

    Attributes:
        positions: (K, 3) TCP positions, world frame, metres.
        quats_wxyz: (K, 4) TCP orientations, unit quaternions, **wxyz**.
        widths: (K,) approach opening, metres.
        scores: (K,) proposer score, higher is better (scale is the proposer's own).
        object_ids: (K,) scene object id each grasp was made for, -1 if unknown.
    """

    positions: np.ndarray
    quats_wxyz: np.ndarray
    widths: np.ndarray
    scores: np.ndarray
    object_ids: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        k = len(self.positions)
        self.quats_wxyz = np.asarray(self.quats_wxyz, dtype=np.float64).reshape(k, 4)
        self.widths = np.asarray(self.widths, dtype=np.float64).reshape(k)
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(k)
        if self.object_ids is None:
            self.object_ids = np.full(k, -1, dtype=np.int64)
        self.object_ids = np.asarray(self.object_ids, dtype=np.int64).reshape(k)

    @classmethod
    def empty(cls) -> GraspSet:
        return cls(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))

    @classmethod
    def from_matrices(cls, positions: np.ndarray, rotations: np.ndarray, widths: np.ndarray,
                      scores: np.ndarray, object_ids: np.ndarray | None = None) -> GraspSet:
        """Build from (K, 3) positions and (K, 3, 3) rotation matrices (columns x, closing, approach)."""
        rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        quats = matrix_to_quat_wxyz(rotations) if len(rotations) else np.zeros((0, 4))
        return cls(positions, quats, widths, scores, object_ids)

    @classmethod
    def concat(cls, parts: list[GraspSet]) -> GraspSet:
        """The grasps of ``parts`` in order, as one set."""
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, f) for p in parts])
                     for f in ("positions", "quats_wxyz", "widths", "scores", "object_ids")))

    def __len__(self) -> int:
        return len(self.positions)

    def __getitem__(self, idx) -> GraspSet:
        """Subset by an index array, slice or boolean mask (always returns a GraspSet)."""
        if isinstance(idx, (int, np.integer)):
            idx = [int(idx)]
        return GraspSet(self.positions[idx], self.quats_wxyz[idx], self.widths[idx], self.scores[idx],
                        self.object_ids[idx])

    @property
    def rotations(self) -> np.ndarray:
        """(K, 3, 3) rotation matrices, columns [x, closing, approach]."""
        return quat_wxyz_to_matrix(self.quats_wxyz) if len(self) else np.zeros((0, 3, 3))

    @property
    def approach_dirs(self) -> np.ndarray:
        """(K, 3) unit approach directions (TCP +z) in the world frame."""
        return self.rotations[:, :, 2]

    def action(self, i: int) -> np.ndarray:
        """The env action for grasp ``i``: float32 [x, y, z, qw, qx, qy, qz, width]."""
        if not 0 <= i < len(self):
            raise IndexError(f"grasp index {i} out of range for a GraspSet of {len(self)} grasps")
        return np.concatenate([self.positions[i], self.quats_wxyz[i], [self.widths[i]]]).astype(np.float32)
