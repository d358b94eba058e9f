"""What the grasp evaluator sees of one grasp: a crop of the cloud in the grasp's TCP frame.

For each grasp (position (3,) m, rotation 3×3 with TCP +z approach / +y closing, width m) the crop is the
cloud points (the voxelised above-table cloud of :meth:`GraspConstraints.cloud`) inside the TCP-frame
box ``CROP_LOW`` … ``CROP_HIGH`` — the hand, its closing volume and 2–3 cm around them — of which at most
``num_points`` are kept, a uniform random subset (one random order of the cloud per call, drawn from
``rng``, shared by all grasps). Per point (``POINT_FEATURES``, lengths in units of ``LENGTH_SCALE``):
TCP-frame x, y, z; |y| − width/2 (signed distance outward from the pad faces); 1 if between the pads
(the closing region of :class:`~grasp_models.panda_hand.PandaHandModel`); world height; with
``normals`` (unoriented PCA normals of the cloud, :func:`cloud_normals`) also the absolute TCP-frame
components of the normal and the surface variation × 10 (``NORMAL_FEATURES``). Per grasp
(``GRASP_FEATURES``): width / 0.08 m, the approach's and the closing axis' world z-components, TCP
height, points between the pads / 32 (clipped at 2), crop fill (points kept / ``num_points``), and
where the grasp is for the arm — TCP world x, y / 0.3 m, the approach's world x, y and the closing
axis' sign-free products cx², cy², cx·cy (a parallel jaw is the same grasp turned 180° about its
approach; the primitive's IK tries both) — from which the evaluator learns IK reachability.
"""

from __future__ import annotations

import numpy as np

from grasp_models.panda_hand import between_pads, local_planes
from graspenvs.grasp_set import PANDA_MAX_WIDTH

CROP_LOW = np.array([-0.05, -0.065, -0.07], np.float32)   # m, TCP frame
CROP_HIGH = np.array([0.05, 0.065, 0.035], np.float32)
LENGTH_SCALE = 0.05  # m
POINT_FEATURES = ("x", "y", "z", "pad_offset", "between_pads", "height")
NORMAL_FEATURES = ("abs_nx", "abs_ny", "abs_nz", "curvature")
NORMAL_K = 12  # neighbours of the PCA normals
GRASP_FEATURES = ("width", "approach_z", "closing_z", "tcp_height", "support", "fill", "x", "y",
                  "approach_x", "approach_y", "closing_xx", "closing_yy", "closing_xy")
REACH_SCALE = 0.3  # m
NUM_POINTS = 128
CHUNK = 256  # grasps per GEMM


def cloud_normals(cloud: np.ndarray) -> np.ndarray:
    """(N, 4) float32: unoriented PCA normal (world frame) and surface variation of each cloud point."""
    from grasp_models.pointcloud import estimate_normals

    n, curv = estimate_normals(np.asarray(cloud, np.float64), k=NORMAL_K, return_curvature=True)
    return np.concatenate([n, curv[:, None]], 1).astype(np.float32)


def grasp_crops(cloud: np.ndarray, positions: np.ndarray, rotations: np.ndarray, widths: np.ndarray,
                rng: np.random.Generator, num_points: int = NUM_POINTS,
                normals: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluator inputs for K grasps: ``points`` (K, M, F) f32, ``mask`` (K, M) bool, ``grasp`` (K, 6) f32.

    ``cloud`` (N, 3) world points, metres; ``positions`` (K, 3), ``rotations`` (K, 3, 3), ``widths`` (K,);
    ``normals`` (N, 4) from :func:`cloud_normals` or None. F = 6, or 10 with normals.
    Empty slots (fewer than M points in the crop) are zeros with ``mask`` False.
    """
    pos = np.asarray(positions, np.float64).reshape(-1, 3)
    rot = np.asarray(rotations, np.float64).reshape(-1, 3, 3)
    w = np.asarray(widths, np.float32).reshape(-1)
    k, m = len(pos), int(num_points)
    nf = len(POINT_FEATURES) + (len(NORMAL_FEATURES) if normals is not None else 0)
    feats = np.zeros((k, m, nf), np.float32)
    mask = np.zeros((k, m), bool)
    support = np.zeros(k, np.float32)
    cloud = np.asarray(cloud, np.float32).reshape(-1, 3)
    if len(cloud) and k:
        order = rng.permutation(len(cloud))
        cloud = cloud[order]
        nrm = None if normals is None else np.asarray(normals, np.float32)[order]
        pt = np.ascontiguousarray(cloud.T)
        for s in range(0, k, CHUNK):
            sl = slice(s, min(k, s + CHUNK))
            lx, ly, lz = local_planes(pt, pos[sl], rot[sl])
            inside = ((lx >= CROP_LOW[0]) & (lx <= CROP_HIGH[0]) & (ly >= CROP_LOW[1]) & (ly <= CROP_HIGH[1])
                      & (lz >= CROP_LOW[2]) & (lz <= CROP_HIGH[2]))
            half = 0.5 * w[sl, None]
            between = inside & between_pads(lx, ly, lz, w[sl, None])
            support[sl] = between.sum(1)
            rank = np.cumsum(inside, axis=1)
            ci, pi = np.nonzero(inside & (rank <= m))
            slot = rank[ci, pi] - 1
            x, y, z = lx[ci, pi], ly[ci, pi], lz[ci, pi]
            gi = ci + s
            f = np.stack([x, y, z, np.abs(y) - half[ci, 0]], 1) / LENGTH_SCALE
            feats[gi, slot, :4] = f
            feats[gi, slot, 4] = between[ci, pi]
            feats[gi, slot, 5] = cloud[pi, 2] / LENGTH_SCALE
            if nrm is not None:
                r = rot[gi].astype(np.float32)                                  # local normal = n R
                feats[gi, slot, 6:9] = np.abs(np.einsum("ij,ijk->ik", nrm[pi, :3], r))
                feats[gi, slot, 9] = 10.0 * nrm[pi, 3]
            mask[gi, slot] = True
    a, c = rot[:, :, 2], rot[:, :, 1]  # approach, closing axes (world)
    grasp = np.stack([w / PANDA_MAX_WIDTH, a[:, 2], c[:, 2], pos[:, 2] / LENGTH_SCALE,
                      np.minimum(support / 32.0, 2.0), mask.sum(1) / m, pos[:, 0] / REACH_SCALE,
                      pos[:, 1] / REACH_SCALE, a[:, 0], a[:, 1], c[:, 0] ** 2, c[:, 1] ** 2, c[:, 0] * c[:, 1]],
                     1).astype(np.float32)
    return feats, mask, grasp
