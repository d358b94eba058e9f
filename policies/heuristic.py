"""Baseline policies: uniform random, highest proposer score, and the privileged oracle."""

from __future__ import annotations

from typing import Any

import numpy as np

from grasp_models.grasp_ops import attribute_to_objects
from graspenvs.grasp_set import JAW_FLIP, GraspSet


class FailedGraspMemory:
    """Remembers grasps that failed in this episode, so a deterministic policy does not retry them.

    A failed attempt usually leaves the scene unchanged; a proposer then offers the same grasp again,
    and a policy without memory would spend the whole attempt budget on it. Proposals within
    ``radius`` metres and ``angle`` radians of a failed grasp are avoided while others remain.
    """

    def __init__(self, radius: float = 0.01, angle: float = np.deg2rad(20)):
        self.radius, self.angle = radius, angle
        self.failed: list[tuple[np.ndarray, np.ndarray]] = []
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        self.failed.clear()
        self._last = None

    def update(self, info: dict[str, Any]) -> None:
        """Call at the start of ``act``: files the previous choice as failed if nothing was lifted."""
        if self._last is not None and info.get("attempts", 0) > 0 and info.get("lifted_object", -1) < 0:
            self.failed.append(self._last)
        self._last = None  # each choice is judged once

    def allowed(self, proposals: GraspSet) -> np.ndarray:
        ok = np.ones(len(proposals), dtype=bool)
        if not self.failed or len(proposals) == 0:
            return ok
        R = proposals.rotations
        for p, Rf in self.failed:
            near = np.linalg.norm(proposals.positions - p, axis=1) < self.radius
            cos = (np.einsum("kij,ij->k", R, Rf) - 1.0) / 2.0
            similar = np.arccos(np.clip(cos, -1.0, 1.0)) < self.angle
            # A parallel-jaw grasp turned 180° about its approach axis is the same grasp.
            cos_flip = (np.einsum("kij,ij->k", R, Rf @ JAW_FLIP) - 1.0) / 2.0
            similar |= np.arccos(np.clip(cos_flip, -1.0, 1.0)) < self.angle
            ok &= ~(near & similar)
        return ok if ok.any() else np.ones(len(proposals), dtype=bool)

    def chose(self, proposals: GraspSet, i: int) -> int:
        self._last = (proposals.positions[i].copy(), proposals.rotations[i].copy())
        return i


class RandomPolicy:
    """Uniform over the proposals (seeded)."""

    name = "random"
    privileged = False

    def __init__(self, seed: int | None = None):
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        return int(self.rng.integers(len(proposals)))


class TopScorePolicy:
    """The proposal with the highest proposer score (first on ties), skipping grasps that already failed."""

    name = "top_score"
    privileged = False

    def __init__(self) -> None:
        self.memory = FailedGraspMemory()

    def reset(self, seed: int | None = None) -> None:
        self.memory.reset()

    def preferred(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> np.ndarray:
        """Mask of proposals to choose among when any is left (all of them here)."""
        return np.ones(len(proposals), dtype=bool)

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        self.memory.update(info)
        allowed = self.memory.allowed(proposals)
        pool = self.preferred(obs, proposals, info) & allowed
        scores = np.where(pool if pool.any() else allowed, proposals.scores, -np.inf)
        return self.memory.chose(proposals, int(np.argmax(scores)))


class OraclePolicy(TopScorePolicy):
    """Privileged: the best-scored proposal on an acceptable target.

    A proposal's object is the one it was made for (``proposals.object_ids``, which proposers fill
    from the segmentation); a proposer that leaves them all −1 has its grasps attributed here from the
    privileged segmentation (:func:`~grasp_models.grasp_ops.attribute_to_objects`), so the oracle does
    not silently become ``top_score``. If no proposal lies on a target, falls back to the best-scored proposal
    (a wrong object lifted is removed, which may uncover a target). Grasps that already failed in
    this episode are skipped while other proposals remain (:class:`FailedGraspMemory`).
    """

    name = "oracle"
    privileged = True

    def preferred(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> np.ndarray:
        ids = attribute_to_objects(obs, proposals).object_ids
        return np.isin(ids, np.asarray(info["target_indices"], dtype=np.int64))
