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

With ``contact=True`` (checkpoint config ``"contact": true``) the crop keeps the points between the pads
first (then the rest, each group in the call's random order): a random 128 of the ~1 000 crop points
holds only a handful of the contact faces, and whether the pads meet two opposed faces or an edge and a
corner is what decides a slip. ``CONTACT_FEATURES`` are then appended to the grasp features — for each
pad side (TCP-frame +y / −y), the contact layer = the between-pad points within ``CONTACT_LAYER`` of the
outermost one on that side (what the pad touches first): its point count / 8 (clipped at 2), its mean
|n · closing axis| (1 = a face square to the pad; the antipodality of the analytic sampler, here an
input, not a rule), its flatness 1 − mean depth behind the outermost point / ``CONTACT_LAYER`` (≈ 1 for
a face square to the pad, ≈ 0.6 for an edge or corner, where the PCA normals of a 4 mm cloud blend
the two faces and the alignment alone cannot tell) and its mean TCP-frame height z / ``LENGTH_SCALE``.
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
CONTACT_FEATURES = ("contact_n_pos", "contact_align_pos", "contact_flat_pos", "contact_z_pos",
                    "contact_n_neg", "contact_align_neg", "contact_flat_neg", "contact_z_neg")
CONTACT_LAYER = 0.005  # m, depth of a pad's contact layer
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
                normals: np.ndarray | None = None, contact: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluator inputs for K grasps: ``points`` (K, M, F) f32, ``mask`` (K, M) bool, ``grasp`` (K, G) f32.

    ``cloud`` (N, 3) world points, metres; ``positions`` (K, 3), ``rotations`` (K, 3, 3), ``widths`` (K,);
    ``normals`` (N, 4) from :func:`cloud_normals` or None. F = 6, or 10 with normals; G = 13, or 21 with
    ``contact`` (between-pad points first in the crop, plus ``CONTACT_FEATURES``; module docstring).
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
    contact_f = np.zeros((k, len(CONTACT_FEATURES)), np.float32)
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
            # The crop's (grasp, point) pairs, grasp-major and in the call's point order within a grasp;
            # every further test and rank runs on them (a crop holds a small share of the cloud).
            ci, pi = np.nonzero(inside)
            x, y, z = lx[ci, pi], ly[ci, pi], lz[ci, pi]
            w_pair = w[sl][ci]
            between = between_pads(x, y, z, w_pair)
            c = len(lx)
            n_between = np.bincount(ci[between], minlength=c)
            support[sl] = n_between
            start = np.cumsum(np.bincount(ci, minlength=c)) - np.bincount(ci, minlength=c)  # first pair per grasp
            if contact:  # between-pad points take the first slots, the rest of the crop follows
                nb = np.concatenate([[0], np.cumsum(between)])
                no = np.concatenate([[0], np.cumsum(~between)])
                j = np.arange(1, len(ci) + 1)
                rank = np.where(between, nb[j] - nb[start[ci]], n_between[ci] + no[j] - no[start[ci]])
                contact_f[sl] = _contact_features(c, ci[between], pi[between], y[between], z[between],
                                                  None if nrm is None else nrm[:, :3], rot[sl])
            else:
                rank = np.arange(1, len(ci) + 1) - start[ci]
            keep = rank <= m
            ci, pi, x, y, z, between, w_pair = ci[keep], pi[keep], x[keep], y[keep], z[keep], between[keep], w_pair[keep]
            slot = rank[keep] - 1
            gi = ci + s
            f = np.stack([x, y, z, np.abs(y) - 0.5 * w_pair], 1) / LENGTH_SCALE
            feats[gi, slot, :4] = f
            feats[gi, slot, 4] = between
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
    if contact:
        grasp = np.concatenate([grasp, contact_f], 1)
    return feats, mask, grasp


def _contact_features(c: int, gi: np.ndarray, pi: np.ndarray, y: np.ndarray, z: np.ndarray,
                      normals: np.ndarray | None, rot: np.ndarray) -> np.ndarray:
    """(c, 8) ``CONTACT_FEATURES`` of c grasps from their between-the-pads (grasp, point) pairs — grasp
    indices ``gi`` (ascending), point indices ``pi``, TCP-frame ``y`` / ``z`` — the (N, 3) world normals
    of the (permuted) cloud or None, and the (c, 3, 3) rotations."""
    out = np.zeros((c, len(CONTACT_FEATURES)), np.float32)
    if len(gi) == 0:
        return out
    side = (y < 0).astype(np.int64)                       # 0: the +y pad, 1: the −y pad
    key = 2 * gi + side
    ay = np.abs(y)
    outer = np.zeros(2 * c, np.float32)
    np.maximum.at(outer, key, ay)
    layer = ay >= outer[key] - CONTACT_LAYER
    kl = key[layer]
    n = np.bincount(kl, minlength=2 * c).astype(np.float32)
    safe = np.maximum(n, 1.0)
    zm = np.bincount(kl, weights=z[layer], minlength=2 * c) / safe
    depth = np.bincount(kl, weights=(outer[kl] - ay[layer]) / CONTACT_LAYER, minlength=2 * c) / safe
    if normals is not None:
        closing = rot[gi[layer], :, 1].astype(np.float32)   # world closing axis of each layer point's grasp
        align = np.abs(np.einsum("ij,ij->i", normals[pi[layer]], closing))
        al = np.bincount(kl, weights=align, minlength=2 * c) / safe
    else:
        al = np.zeros(2 * c)
    for s_ in (0, 1):
        has = n[s_::2] > 0
        out[:, 4 * s_] = np.minimum(n[s_::2] / 8.0, 2.0)
        out[:, 4 * s_ + 1] = al[s_::2]
        out[:, 4 * s_ + 2] = np.where(has, 1.0 - depth[s_::2], 0.0)
        out[:, 4 * s_ + 3] = zm[s_::2] / LENGTH_SCALE
    return out
