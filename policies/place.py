"""Place-phase policies, and the composition of a grasp policy with a place policy by phase."""

from __future__ import annotations

from typing import Any

import numpy as np

from graspenvs.grasp_set import GraspSet
from graspenvs.place_set import KIND_IN, KIND_NEAR
from policies.heuristic import TopScorePolicy


class OraclePlacePolicy(TopScorePolicy):
    """Privileged: the best-scored candidate made for a valid reference with the relation's kind.

    In-region relations (on / in / to ...) take an ``in`` candidate of an object with the reference's
    label, out-region ones (near / next to ...) a ``near`` candidate. When none fits (a crowded ring),
    an out-region relation takes the table spot nearest to a reference, else the best-scored candidate.
    """

    name = "oracle"
    privileged = True

    def preferred(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> np.ndarray:
        kinds = getattr(proposals, "kinds", None)
        if kinds is None:
            return np.zeros(len(proposals), dtype=bool)
        kind = KIND_IN if info["relation_region"] == "in" else KIND_NEAR
        on_ref = np.isin(proposals.object_ids, np.asarray(info["reference_indices"], dtype=np.int64))
        mask = (kinds == kind) & on_ref
        if mask.any() or kind == KIND_IN:
            return mask
        centres = proposals.positions[(kinds == KIND_IN) & on_ref, :2]
        table = np.flatnonzero(kinds != KIND_IN)
        if len(centres) and len(table):
            d = np.linalg.norm(proposals.positions[table, None, :2] - centres[None], axis=-1).min(axis=1)
            mask[table[int(np.argmin(d))]] = True
        return mask


class PhasePolicy:
    """One policy name, two halves: ``grasp`` acts in the grasp phase, ``place`` in the place phase.

    The phase is ``info["phase"]`` ("grasp" when absent, e.g. in ClutterPick).
    """

    def __init__(self, grasp, place):
        self.grasp, self.place = grasp, place
        self.name, self.privileged = grasp.name, grasp.privileged or place.privileged

    def reset(self, seed: int | None = None) -> None:
        self.grasp.reset(seed)
        self.place.reset(None if seed is None else seed + 1)

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        half = self.place if info.get("phase", "grasp") == "place" else self.grasp
        return half.act(obs, proposals, info)

