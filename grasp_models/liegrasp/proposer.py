"""LieGraspProposer: LieGrasPFormer's one-shot grasps behind the common proposer interface.

``propose`` (world frame, metres, wxyz, TCP +z approach / +y closing as in :mod:`graspenvs.grasp_set`):

1. sample the model input (1 024 object + 256 table points) with ``rng``; one forward pass gives a
   grasp (twist about its grasp point), a quality and an opening for each of the 256 grasp points —
   no sampling loop;
2. **approach refinement** (paper, GraspIt!-style): each of the ``refine_top`` best-scored grasps
   (spread over the objects like the final NMS; the feasibility test is the call's main cost) is moved along its approach axis to the
   deepest of ``approach_offsets`` (m, + = towards the fingertips) at which it passes the
   :class:`~grasp_models.constraints.GraspConstraints` (no hand–cloud collision, points between the
   pads, hand above the table, approach cone, workspace) — i.e. until the hand meets the object;
   grasps feasible at no offset are dropped;
3. rank by the predicted quality; greedy NMS (with a segmentation, object-balanced:
   :func:`~grasp_models.grasp_ops.grasp_nms`); the top ``num_grasps``.

The network is deterministic; all randomness is the point sample, drawn from ``rng``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from grasp_models.constraints import GraspConstraints
from grasp_models.diffusion.points import sample_model_points
from grasp_models.grasp_ops import grasp_nms, majority_object_ids
from grasp_models.liegrasp.checkpoint import DEFAULT_CHECKPOINT, load_liegrasp
from grasp_models.liegrasp.model import grasp_poses
from grasp_models.pointcloud import validate_point_attributes, validate_points
from graspenvs.grasp_set import PANDA_MAX_WIDTH, GraspSet
from graspenvs.threads import compute_threads

APPROACH_OFFSETS = (0.02, 0.01, 0.0, -0.01, -0.02)  # m along the approach, deepest first
REFINE_TOP = 128  # grasps (best quality, spread over the objects) that go through the approach refinement


class LieGraspProposer:
    """Grasp proposals regressed by LieGrasPFormer.

    The defaults are the ``liegrasp`` preset's (:mod:`grasp_models.presets`), except the bare
    ``checkpoint`` and ``constraints`` (None: the shipped file, the default :class:`GraspConstraints`).

    Args:
        checkpoint: model file (default: the shipped ``grasp_models/checkpoints/liegrasp_v1.pt``).
        num_grasps: K, the most grasps returned.
        approach_offsets: metres along each grasp's approach axis tried in order (deepest first);
            ``(0.0,)`` disables the approach refinement (then infeasible grasps are just dropped).
        refine_top: how many of the network's grasps are refined and tested (the rest are dropped).
        constraints: the feasibility test (default :class:`GraspConstraints`).
        min_width: m, floor of the predicted opening.
        nms_distance, nms_angle_deg: duplicate suppression; balance_objects: spread the K slots over
            the objects when a segmentation is given.
        seed: seed of the default rng; threads: torch and numpy BLAS threads while proposing (None: leave).
    """

    def __init__(self, checkpoint: str | Path | None = None, num_grasps: int = 64, *,
                 approach_offsets: tuple[float, ...] = APPROACH_OFFSETS, refine_top: int = REFINE_TOP,
                 constraints: GraspConstraints | None = None,
                 min_width: float = 0.02, nms_distance: float = 0.01, nms_angle_deg: float = 20.0,
                 balance_objects: bool = True, seed: int = 0, threads: int | None = 1) -> None:
        if num_grasps < 1:
            raise ValueError(f"num_grasps must be ≥ 1, got {num_grasps}")
        if not approach_offsets:
            raise ValueError("approach_offsets needs at least one offset (0.0: no refinement)")
        self.checkpoint = DEFAULT_CHECKPOINT if checkpoint is None else Path(checkpoint)
        self.model, self.meta = load_liegrasp(self.checkpoint)
        self.num_grasps = int(num_grasps)
        self.approach_offsets = tuple(float(d) for d in approach_offsets)
        self.refine_top = int(refine_top)
        self.constraints = constraints or GraspConstraints()
        self.min_width = float(min_width)
        self.nms_distance, self.nms_angle_deg = float(nms_distance), float(nms_angle_deg)
        self.nms_cos = float(np.cos(np.deg2rad(nms_angle_deg)))
        self.balance_objects = bool(balance_objects)
        self.seed, self.threads = int(seed), threads

    def raw(self, points: np.ndarray, colors: np.ndarray | None, rng: np.random.Generator):
        """The network's grasps before refinement: (positions (M, 3), rotations (M, 3, 3), widths, qualities),
        world frame; None when the cloud has no object points."""
        c = self.model.config
        mp = sample_model_points(points, colors, rng, c["num_object_points"], c["num_table_points"])
        if mp is None:
            return None
        with compute_threads(self.threads), torch.no_grad():
            out = self.model(torch.from_numpy(mp.features())[None])
            R, p = grasp_poses(out, torch.from_numpy(mp.centre).float()[None])
        q = torch.sigmoid(out["quality_logit"])[0].double().numpy()
        w = np.clip(out["width"][0].double().numpy(), self.min_width, PANDA_MAX_WIDTH)
        return p[0].double().numpy(), R[0].double().numpy(), w, q

    def propose(self, points: np.ndarray, normals: np.ndarray | None = None,
                segmentation: np.ndarray | None = None, rng: np.random.Generator | None = None,
                colors: np.ndarray | None = None) -> GraspSet:
        """Up to ``num_grasps`` feasible grasps for a world-frame cloud, sorted by predicted quality.

        ``normals`` is unused (shared proposer signature); ``segmentation`` (N,) only fills
        ``object_ids`` and balances the NMS; ``colors`` (N, 3) uint8 are part of the model input.
        """
        pts = validate_points(points)
        seg, colors = validate_point_attributes(len(pts), segmentation, colors)
        rng = np.random.default_rng(self.seed) if rng is None else rng
        raw = self.raw(pts, colors, rng)
        if raw is None:
            return GraspSet.empty()
        pos, rot, width, q = raw
        balance = self.balance_objects and seg is not None
        ids = majority_object_ids(pts, seg, pos, rot, width)
        top = grasp_nms(pos, rot, q, self.refine_top, 0.0, 1.0, ids if balance else None)
        pos, rot, width, q = pos[top], rot[top], width[top], q[top]
        with compute_threads(self.threads):
            pos, keep = self.refine_approach(pts, pos, rot, width)
        pos, rot, width, q = pos[keep], rot[keep], width[keep], q[keep]
        ids = majority_object_ids(pts, seg, pos, rot, width)
        sel = grasp_nms(pos, rot, q, self.num_grasps, self.nms_distance, self.nms_cos, ids if balance else None)
        return GraspSet.from_matrices(pos[sel], rot[sel], width[sel], q[sel], ids[sel])

    def refine_approach(self, points: np.ndarray, pos: np.ndarray, rot: np.ndarray,
                        width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(moved positions, indices of the grasps feasible at some offset): step 2 of the module docstring."""
        cloud = self.constraints.cloud(points)
        out = pos.copy()
        done = np.zeros(len(pos), dtype=bool)
        for d in self.approach_offsets:
            todo = np.flatnonzero(~done)
            if len(todo) == 0:
                break
            cand = pos[todo] + d * rot[todo, :, 2]
            ok = self.constraints.check(cloud, cand, rot[todo], width[todo]).passed
            out[todo[ok]] = cand[ok]
            done[todo[ok]] = True
        return out, np.flatnonzero(done)
