"""Clutter scenes as data: which objects, where they settled, what to pick.

A :class:`ClutterScene` is what a benchmark case stores: the catalogue object ids, their **settled**
poses (world frame, metres, quaternion **wxyz**), the instruction and the acceptable targets. Loading
one reproduces the scene without re-dropping, so cases are independent of physics-engine timing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

QUAT_TOLERANCE = 1e-3  # stored settled poses are unit quaternions to float32 precision


@dataclass
class ClutterScene:
    """A settled clutter scene.

    Attributes:
        object_ids: catalogue ids, one per scene object (scene object index = list index).
        poses: (len(object_ids), 7) settled poses [x, y, z, qw, qx, qy, qz], world frame, metres.
        instruction: the language instruction.
        target_indices: scene object indices that are acceptable targets.
        object_set: catalogue the ids refer to (e.g. "procedural").
        split: "seen" or "unseen".
        seed: the seed the scene was generated from (None if hand-made).
        case_id: benchmark case name, if this scene is a case.
        meta: free-form extras (instruction template, keyword, catalogue version ...).
        held_index: place task: the scene object the robot starts holding (its pose in ``poses`` is
            informational; the env grasps it again by the scripted grasp).
        relation: place / pick-n-place: the relation word of the place instruction.
        reference_indices: place / pick-n-place: every scene object with the reference's label.
    """

    object_ids: list[str]
    poses: list[list[float]]
    instruction: str
    target_indices: list[int]
    object_set: str = "procedural"
    split: str = "seen"
    seed: int | None = None
    case_id: str | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    held_index: int | None = None
    relation: str | None = None
    reference_indices: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        if isinstance(self.object_ids, str) or not all(isinstance(i, str) for i in self.object_ids):
            raise TypeError(f"object_ids must be a list of catalogue id strings, got {self.object_ids!r:.80}")
        if not isinstance(self.instruction, str):
            raise TypeError(f"instruction must be a string, got {type(self.instruction).__name__}")
        try:
            poses = np.asarray(self.poses, dtype=np.float64)
            targets = [int(i) for i in self.target_indices]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"poses must be numbers [x, y, z, qw, qx, qy, qz] and target_indices integers ({exc})") from exc
        if poses.shape != (len(self.object_ids), 7):
            raise ValueError(f"poses must have shape ({len(self.object_ids)}, 7), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("scene poses contain NaN or inf")
        norms = np.linalg.norm(poses[:, 3:], axis=1)
        if np.any(np.abs(norms - 1.0) > QUAT_TOLERANCE):
            raise ValueError(f"scene pose quaternions (wxyz) must be unit length (±{QUAT_TOLERANCE}); norms "
                             f"{np.round(norms, 4).tolist()}")
        if targets != list(self.target_indices):
            raise ValueError(f"target indices must be integers, got {self.target_indices!r}")
        bad = [i for i in self.target_indices if not 0 <= i < len(self.object_ids)]
        if bad:
            raise ValueError(f"target indices {bad} out of range for {len(self.object_ids)} objects")
        if not self.target_indices:
            raise ValueError("a scene needs at least one acceptable target")
        bad = [i for i in self.reference_indices if not 0 <= i < len(self.object_ids)]
        if bad:
            raise ValueError(f"reference indices {bad} out of range for {len(self.object_ids)} objects")
        if self.held_index is not None and not 0 <= self.held_index < len(self.object_ids):
            raise ValueError(f"held index {self.held_index} out of range for {len(self.object_ids)} objects")
        if self.relation is not None:
            from graspenvs.relations import relation_region

            relation_region(self.relation)  # ValueError for an unknown relation
            if not self.reference_indices:
                raise ValueError(f"relation {self.relation!r} needs at least one reference index")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ClutterScene:
        """The scene of a dict written by :meth:`to_dict`. ValueError for missing or unknown keys and
        invalid contents, TypeError for values of the wrong type (see the constructor's checks)."""
        if not isinstance(d, dict):
            raise TypeError(f"a scene dict is expected, got {type(d).__name__}")
        names = {f.name for f in fields(cls)}
        required = {"object_ids", "poses", "instruction", "target_indices"}
        missing, unknown = sorted(required - set(d)), sorted(set(d) - names)
        if missing or unknown:
            raise ValueError(f"scene dict: missing keys {missing}, unknown keys {unknown} "
                             f"(known: {sorted(names)})")
        return cls(**d)
