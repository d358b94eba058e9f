"""Baseline policies: uniform random, highest proposer score, and the privileged oracle."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from grasp_models.grasp_ops import attribute_to_objects
from graspenvs.grasp_set import JAW_FLIP, GraspSet

FAILS_BEFORE_OTHER_TARGETS = 2  # failed grasps of one target after which the oracle tries another one first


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

    def fallback(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any],
                 allowed: np.ndarray) -> np.ndarray:
        """Mask to choose among when no allowed proposal is :meth:`preferred` (all allowed ones here)."""
        return allowed

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        self.memory.update(info)
        allowed = self.memory.allowed(proposals)
        pool = self.preferred(obs, proposals, info) & allowed
        if not pool.any():
            pool = self.fallback(obs, proposals, info, allowed) & allowed
        scores = np.where(pool if pool.any() else allowed, proposals.scores, -np.inf)
        return self.memory.chose(proposals, int(np.argmax(scores)))


class OraclePolicy(TopScorePolicy):
    """Privileged: the best-scored proposal on an acceptable target.

    A proposal's object is the one it was made for (``proposals.object_ids``, which proposers fill
    from the segmentation); a proposer that leaves them all −1 has its grasps attributed here from the
    privileged segmentation (:func:`~grasp_models.grasp_ops.attribute_to_objects`), so the oracle does
    not silently become ``top_score``. If no proposal lies on a target, it clears the way: the
    best-scored proposal on the object that comes nearest to a target in the cloud
    (:func:`nearest_to_targets`; a thin object lying flat between neighbours gets no collision-free
    grasp until one of them is gone, and a lifted object is removed). Targets with no visible
    point: the best-scored proposal. Grasps that already failed in this episode are skipped while
    other proposals remain (:class:`FailedGraspMemory`); a target that failed
    :data:`FAILS_BEFORE_OTHER_TARGETS` grasps gives way to the other acceptable targets that have
    proposals (a heavy box whose grasps all slip would otherwise take every attempt while a second
    acceptable object waits).
    """

    name = "oracle"
    privileged = True

    def __init__(self) -> None:
        super().__init__()
        self.failures: Counter[int] = Counter()  # failed grasps per target object this episode
        self._last_object: int | None = None

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.failures.clear()
        self._last_object = None

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        if self._last_object is not None and info.get("attempts", 0) > 0 and info.get("lifted_object", -1) < 0:
            self.failures[self._last_object] += 1
        i = super().act(obs, proposals, info)
        self._last_object = int(attribute_to_objects(obs, proposals).object_ids[i])
        return i

    def preferred(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> np.ndarray:
        ids = attribute_to_objects(obs, proposals).object_ids
        on_target = np.isin(ids, np.asarray(info["target_indices"], dtype=np.int64))
        fresh = on_target & np.array([self.failures[int(o)] < FAILS_BEFORE_OTHER_TARGETS for o in ids], dtype=bool)
        return fresh if fresh.any() else on_target

    def fallback(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any],
                 allowed: np.ndarray) -> np.ndarray:
        ids = attribute_to_objects(obs, proposals).object_ids
        candidates = np.unique(ids[allowed & (ids >= 0)])
        nearest = nearest_to_targets(obs, info["target_indices"], candidates)
        return allowed if nearest is None else ids == nearest


def nearest_to_targets(obs: dict[str, Any], targets, candidates: np.ndarray) -> int | None:
    """The object of ``candidates`` (segmentation ids) whose valid cloud points come nearest (3-D, m)
    to a point of a ``targets`` object; None when no target or no candidate has a visible point, or the
    observation has no segmentation. Ties: the lower id."""
    if "segmentation" not in obs or len(candidates) == 0:
        return None
    valid = obs["valid"] > 0
    points, seg = obs["points"][valid], np.asarray(obs["segmentation"])[valid]
    on_target = np.isin(seg, np.asarray(targets, dtype=np.int64))
    if not on_target.any():
        return None
    tree = cKDTree(points[on_target])
    best, best_d = None, np.inf
    for obj in np.sort(candidates):
        mine = seg == obj
        if mine.any():
            d = float(tree.query(points[mine], k=1)[0].min())
            if d < best_d:
                best, best_d = int(obj), d
    return best
