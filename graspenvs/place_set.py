"""The value that carries place candidates between packages (the place-phase twin of GraspSet).

A place candidate is a pose **for the held object**, not for the gripper (see
:mod:`graspenvs.place_primitive`): ``positions`` = where the object's centre should rest in xy, with
z = the height of the surface under it (world frame, m); ``quats_wxyz`` = a rotation about world +z
(**wxyz**) applied to the object as held. ``object_ids`` is the scene object the candidate was made
for (its *reference*; -1 for a free spot on the table), ``kinds`` says how it relates to that object.
It is a :class:`GraspSet` (``widths`` are 0), so every consumer of proposal sets handles it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspenvs.grasp_set import GraspSet

KIND_IN = "in"      # inside the reference's footprint (for on / in / to ...)
KIND_NEAR = "near"  # in the free ring around the reference (for near / next to ...)
KIND_FREE = "free"  # a free spot on the table, no reference
PLACE_KINDS = (KIND_IN, KIND_NEAR, KIND_FREE)


@dataclass
class PlaceSet(GraspSet):
    """K scored place candidates (module docstring: frames and units).

    Attributes (beyond :class:`GraspSet`'s): ``kinds`` (K,) str, one of :data:`PLACE_KINDS`.
    """

    kinds: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        super().__post_init__()
        k = len(self.positions)
        self.kinds = np.asarray(self.kinds if self.kinds is not None else [KIND_FREE] * k, dtype="<U4").reshape(k)
        bad = sorted(set(self.kinds.tolist()) - set(PLACE_KINDS))
        if bad:
            raise ValueError(f"unknown place kinds {bad}; expected {PLACE_KINDS}")

    @classmethod
    def from_yaws(cls, positions: np.ndarray, yaws: np.ndarray, scores: np.ndarray, object_ids: np.ndarray,
                  kinds) -> PlaceSet:
        yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
        quats = np.stack([np.cos(yaws / 2), np.zeros_like(yaws), np.zeros_like(yaws), np.sin(yaws / 2)], axis=-1)
        return cls(positions, quats.reshape(-1, 4), np.zeros(len(yaws)), scores, object_ids, kinds)

    @classmethod
    def empty(cls) -> PlaceSet:
        return cls.from_yaws(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64), [])

    def __getitem__(self, idx) -> PlaceSet:
        if isinstance(idx, (int, np.integer)):
            idx = [int(idx)]
        return PlaceSet(self.positions[idx], self.quats_wxyz[idx], self.widths[idx], self.scores[idx],
                        self.object_ids[idx], self.kinds[idx])

    @property
    def yaws(self) -> np.ndarray:
        """(K,) yaw angles, radians about world +z."""
        return 2.0 * np.arctan2(self.quats_wxyz[:, 3], self.quats_wxyz[:, 0])
