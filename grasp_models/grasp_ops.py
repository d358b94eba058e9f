"""Operations on sets of Panda grasps shared by the proposers: non-maximum suppression, object ids.

Grasps are world-frame positions (K, 3) m and rotations (K, 3, 3) (TCP +z approach, +y closing).
"""

from __future__ import annotations

import numpy as np

from grasp_models.panda_hand import between_pads, local_planes


def grasp_nms(pos: np.ndarray, rot: np.ndarray, score: np.ndarray, k: int, distance: float,
              cos_angle: float) -> np.ndarray:
    """Indices of at most ``k`` grasps in descending ``score``, greedily skipping duplicates.

    A duplicate of a kept grasp lies within ``distance`` metres of it with the approach axes and the
    (sign-symmetric) closing axes both within the angle whose cosine is ``cos_angle``.
    """
    order = np.argsort(-np.asarray(score), kind="stable")
    kept: list[int] = []
    for i in order:
        if len(kept) >= k:
            break
        if kept:
            j = np.asarray(kept)
            close = np.sum((pos[j] - pos[i]) ** 2, axis=1) < distance ** 2
            same = close & (rot[j, :, 2] @ rot[i, :, 2] >= cos_angle) \
                & (np.abs(rot[j, :, 1] @ rot[i, :, 1]) >= cos_angle)
            if same.any():
                continue
        kept.append(int(i))
    return np.asarray(kept, dtype=np.int64)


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
