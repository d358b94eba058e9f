"""Operations on sets of Panda grasps shared by the proposers: non-maximum suppression, object ids
(and attribution of a plug-in's grasps to objects, for the rollout and the oracle).

Grasps are world-frame positions (K, 3) m and rotations (K, 3, 3) (TCP +z approach, +y closing).
"""

from __future__ import annotations

import numpy as np

from grasp_models.panda_hand import between_pads, local_planes
from graspenvs.grasp_set import GraspSet


def grasp_nms(pos: np.ndarray, rot: np.ndarray, score: np.ndarray, k: int, distance: float,
              cos_angle: float, groups: np.ndarray | None = None) -> np.ndarray:
    """Indices of at most ``k`` grasps in descending ``score``, greedily skipping duplicates.

    A duplicate of a kept grasp lies within ``distance`` metres of it with the approach axes and the
    (sign-symmetric) closing axes both within the angle whose cosine is ``cos_angle``.

    ``groups`` (optional (n,) int, e.g. object ids): a first pass keeps at most ⌈k / #groups⌉ grasps per
    group, so every object gets a share of the K slots before the best-scored ones fill the rest — an
    instruction may name any object, and a top-K that spends its slots on the two easiest objects leaves
    the target without a single proposal. The result is sorted by score either way.
    """
    score = np.asarray(score)
    order = np.argsort(-score, kind="stable")
    n_groups = 1 if groups is None else max(len(np.unique(groups)), 1)
    quotas = (k,) if groups is None else (int(np.ceil(k / n_groups)), k)
    kept: list[int] = []
    kept_pos, kept_a, kept_c = np.zeros((k, 3)), np.zeros((k, 3)), np.zeros((k, 3))
    taken = np.zeros(len(order), dtype=bool)
    for quota in quotas:
        counts: dict[int, int] = {}
        if groups is not None:
            for gid in groups[kept]:
                counts[int(gid)] = counts.get(int(gid), 0) + 1
        for j, i in enumerate(order):
            if len(kept) >= k:
                break
            if taken[j]:
                continue
            gid = 0 if groups is None else int(groups[i])
            if counts.get(gid, 0) >= quota:
                continue
            m = len(kept)
            taken[j] = True
            if m:
                close = np.sum((kept_pos[:m] - pos[i]) ** 2, axis=1) < distance ** 2
                if close.any() and (close & (kept_a[:m] @ rot[i, :, 2] >= cos_angle)
                                    & (np.abs(kept_c[:m] @ rot[i, :, 1]) >= cos_angle)).any():
                    continue
            kept_pos[m], kept_a[m], kept_c[m] = pos[i], rot[i, :, 2], rot[i, :, 1]
            kept.append(int(i))
            counts[gid] = counts.get(gid, 0) + 1
    out = np.asarray(kept, dtype=np.int64)
    return out[np.argsort(-score[out], kind="stable")]


def majority_object_ids(pts: np.ndarray, seg: np.ndarray | None, pos: np.ndarray, rot: np.ndarray,
                        width: np.ndarray) -> np.ndarray:
    """Majority segmentation id of the object points in each grasp's closing region (−1: none / no seg)."""
    out = np.full(len(pos), -1, dtype=np.int64)
    if seg is None or len(pos) == 0:
        return out
    obj = seg >= 0
    P, L = pts[obj].astype(np.float32), seg[obj]
    if len(P) == 0:
        return out
    lx, ly, lz = local_planes(np.ascontiguousarray(P.T), pos, rot)
    inside = between_pads(lx, ly, lz, np.asarray(width, np.float32)[:, None])  # closing region, (K, N)
    gi, pi = np.nonzero(inside)
    if len(gi) == 0:
        return out
    labels, lab = np.unique(L[pi], return_inverse=True)
    counts = np.zeros((len(pos), len(labels)), dtype=np.int64)
    np.add.at(counts, (gi, lab), 1)
    has = counts.sum(axis=1) > 0
    out[has] = labels[np.argmax(counts[has], axis=1)]
    return out


def attribute_to_objects(obs: dict, proposals: GraspSet) -> GraspSet:
    """``proposals`` with ``object_ids`` filled from the observation's segmentation where the proposer
    left all of them −1 (a plug-in that does not know objects): each grasp gets the majority object of
    the valid cloud points between its pads (:func:`majority_object_ids`). Sets with any id, and
    observations without a segmentation, come back unchanged."""
    if len(proposals) == 0 or np.any(proposals.object_ids >= 0) or "segmentation" not in obs:
        return proposals
    valid = obs["valid"] > 0
    ids = majority_object_ids(obs["points"][valid], np.asarray(obs["segmentation"][valid]), proposals.positions,
                              proposals.rotations, proposals.widths)
    return GraspSet(proposals.positions, proposals.quats_wxyz, proposals.widths, proposals.scores, ids)
