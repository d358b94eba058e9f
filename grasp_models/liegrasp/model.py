"""The LieGrasPFormer network: PointNet++ set abstraction with skip-connected offset-attention
(point-transformer) blocks, per-point heads for an se(3) grasp twist, a quality and an opening.

Scaled to a 2-core CPU (the paper's sizes in brackets):

* input: 1 024 object + 256 table points of the fused cloud (:func:`~grasp_models.diffusion.points.sample_model_points`)
  in the scene frame (xyz / 0.15 m around the objects' centroid, rgb, table flag) [2 000 points, xyz];
* SA1: 256 farthest-point centroids over all points, 16 nearest neighbours, shared MLP 7 → 32 → 64
  (no normalisation inside the grouped MLPs: on a CPU it cost more than the matrix products), max-pool;
* offset-attention block on the 256 features (PCT: attention weights softmax-normalised over keys,
  then L1-normalised over queries; the block outputs x + LBR(x − attention(x)) — the "offset" is the
  Laplacian-like difference between a feature and its attention-weighted average);
* SA2: ``num_grasp_points`` = 256 farthest-point **object** points as grasp points [256 of all points],
  16 nearest SA1 centroids, MLP 67 → 128 → 128, max-pool; a second offset-attention block;
* heads on [grasp-point feature, global max-pool]: twist v = [ρ, ω] (6; ρ in units of
  ``OFFSET_SCALE`` = 3 cm), quality (sigmoid), opening (sigmoid × 0.08 m) — the paper regresses no
  opening (its gripper closes until contact); the Panda primitive needs one.

``use_transformer=False`` drops both offset-attention blocks (the paper's plain PointNet++ ablation).
The grasp pose of grasp point x is T = (R, x + t) with (R, t) = exp(v): the twist is relative to the
point, which is the paper's "ground truth shifted by the point offset".
"""

from __future__ import annotations

import itertools
from typing import Any

import torch
from torch import nn

from grasp_models.diffusion.points import COORD_SCALE, OFFSET_SCALE, fps, gather, knn
from grasp_models.liegrasp.lie import se3_exp
from graspenvs.grasp_set import PANDA_MAX_WIDTH

DEFAULT_CONFIG: dict[str, Any] = {
    "num_object_points": 1024, "num_table_points": 256, "sa1_centroids": 256, "sa1_k": 16, "sa1_dims": [32, 64],
    "num_grasp_points": 256, "sa2_k": 16, "sa2_dims": [128, 128], "head_hidden": 128, "use_transformer": True,
}


def mlp(dims: list[int], last_act: bool = True, norm: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(dims)):
        layers.append(nn.Linear(a, b))
        if last_act or i < len(dims) - 2:
            layers += [nn.LayerNorm(b), nn.ReLU()] if norm else [nn.ReLU()]
    return nn.Sequential(*layers)


class OffsetAttention(nn.Module):
    """PCT offset-attention over a point set's features (B, N, d) → (B, N, d), with a skip connection."""

    def __init__(self, d: int):
        super().__init__()
        self.q = nn.Linear(d, d // 4, bias=False)
        self.k = nn.Linear(d, d // 4, bias=False)
        self.v = nn.Linear(d, d)
        self.lbr = nn.Sequential(nn.Linear(d, d), nn.LayerNorm(d), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        energy = self.q(x) @ self.k(x).transpose(1, 2)                  # (B, N, N)
        attn = torch.softmax(energy, dim=-1)
        attn = attn / (1e-9 + attn.sum(dim=1, keepdim=True))             # L1 over queries (PCT)
        return x + self.lbr(x - attn @ self.v(x))


class SetAbstraction(nn.Module):
    """Group the k nearest ``ref`` points of each centroid, MLP on [relative xyz, features], max-pool."""

    def __init__(self, in_dim: int, dims: list[int], k: int):
        super().__init__()
        self.k = k
        self.mlp = mlp([in_dim + 3, *dims], norm=False)

    def forward(self, centre: torch.Tensor, ref: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
        idx = knn(centre, ref, self.k)                                    # (B, M, k)
        rel = gather(ref, idx) - centre[:, :, None]                        # (B, M, k, 3)
        return self.mlp(torch.cat([rel, gather(feats, idx)], -1)).max(dim=2).values


class LieGrasPFormer(nn.Module):
    """See the module docstring. ``forward(x)`` takes (B, N, 7) scene-frame inputs whose first
    ``num_object_points`` rows are object points; returns a dict of per-grasp-point tensors."""

    def __init__(self, config: dict[str, Any] | None = None):
        super().__init__()
        self.config = {**DEFAULT_CONFIG, **(config or {})}
        c = self.config
        d1, d2 = c["sa1_dims"][-1], c["sa2_dims"][-1]
        self.sa1 = SetAbstraction(4, c["sa1_dims"], c["sa1_k"])          # rgb + table flag as features
        self.sa2 = SetAbstraction(d1, c["sa2_dims"], c["sa2_k"])
        self.oa1 = OffsetAttention(d1) if c["use_transformer"] else nn.Identity()
        self.oa2 = OffsetAttention(d2) if c["use_transformer"] else nn.Identity()
        h = c["head_hidden"]
        self.pose_head = mlp([2 * d2, h, 6], last_act=False)
        self.quality_head = mlp([2 * d2, h, 1], last_act=False)
        self.width_head = mlp([2 * d2, h, 1], last_act=False)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        c = self.config
        xyz, feats = x[..., :3], x[..., 3:7]
        with torch.no_grad():
            i1 = fps(xyz, c["sa1_centroids"])
            i2 = fps(xyz[:, : c["num_object_points"]], c["num_grasp_points"])
        p1 = gather(xyz, i1)
        f1 = self.oa1(self.sa1(p1, xyz, feats))
        p2 = gather(xyz, i2)
        f2 = self.oa2(self.sa2(p2, p1, f1))
        h = torch.cat([f2, f2.max(dim=1, keepdim=True).values.expand_as(f2)], -1)
        twist = self.pose_head(h)
        return {"points": p2, "point_index": i2, "twist": twist,
                "quality_logit": self.quality_head(h)[..., 0],
                "width": torch.sigmoid(self.width_head(h)[..., 0]) * PANDA_MAX_WIDTH}


def twist_pose(out: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """(R (B, M, 3, 3), t (B, M, 3) m) = exp(v) of the network's twists, relative to their grasp points."""
    v = out["twist"]
    return se3_exp(torch.cat([v[..., :3] * OFFSET_SCALE, v[..., 3:]], -1))


def grasp_poses(out: dict[str, torch.Tensor], centre: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """World-frame (R (B, M, 3, 3), TCP (B, M, 3) m) of the network's grasps; ``centre`` (B, 3) is the
    scene-frame origin in the world (z = 0)."""
    R, t = twist_pose(out)
    return R, out["points"] * COORD_SCALE + centre[:, None] + t
