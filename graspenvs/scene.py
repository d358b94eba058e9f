"""Clutter scenes as data: which objects, where they settled, what to pick.

A :class:`ClutterScene` is what a benchmark case stores: the catalogue object ids, their **settled**
poses (world frame, metres, quaternion **wxyz**), the instruction and the acceptable targets. Loading
one reproduces the scene without re-dropping, so cases are independent of physics-engine timing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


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
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.shape != (len(self.object_ids), 7):
            raise ValueError(f"poses must have shape ({len(self.object_ids)}, 7), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("scene poses contain NaN or inf")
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
        return cls(**d)
