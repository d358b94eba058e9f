"""GraspEvaluator: a PointNet over the grasp-frame crop plus per-grasp features → P(lift and hold).

Shared per-point MLP (``POINT_FEATURES`` → ``hidden`` → ``width``), masked max- and mean-pooling over
the crop, concatenated with the ``GRASP_FEATURES``, then an MLP head to one logit. Default config:
≈ 60 k parameters — small enough to score a few hundred grasps in a few ms on one CPU thread.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from grasp_models.evaluator.features import (
    CONTACT_FEATURES,
    GRASP_FEATURES,
    NORMAL_FEATURES,
    NUM_POINTS,
    POINT_FEATURES,
    cloud_normals,
    grasp_crops,
)

DEFAULT_CONFIG: dict[str, Any] = {"point_hidden": 64, "point_width": 128, "head_hidden": 128,
                                  "num_points": NUM_POINTS, "normals": True, "contact": False}


class GraspEvaluator(nn.Module):
    def __init__(self, config: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.config = {**DEFAULT_CONFIG, **(config or {})}
        c = self.config
        c["point_features"] = len(POINT_FEATURES) + (len(NORMAL_FEATURES) if c["normals"] else 0)
        c["grasp_features"] = len(GRASP_FEATURES) + (len(CONTACT_FEATURES) if c["contact"] else 0)
        self.point_mlp = nn.Sequential(nn.Linear(c["point_features"], c["point_hidden"]), nn.ReLU(),
                                       nn.Linear(c["point_hidden"], c["point_width"]), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(2 * c["point_width"] + c["grasp_features"], c["head_hidden"]), nn.ReLU(),
                                  nn.Linear(c["head_hidden"], c["head_hidden"] // 2), nn.ReLU(),
                                  nn.Linear(c["head_hidden"] // 2, 1))

    def forward(self, points: torch.Tensor, mask: torch.Tensor, grasp: torch.Tensor) -> torch.Tensor:
        """Logits (B,) from crops (B, M, F_p), mask (B, M) bool and grasp features (B, F_g)."""
        h = self.point_mlp(points)
        m = mask.unsqueeze(-1)
        hm = h * m  # empty slots → 0; features are ≥ 0 after ReLU, so 0 never wins the max
        mx = hm.amax(1)
        mean = hm.sum(1) / m.sum(1).clamp(min=1)
        return self.head(torch.cat([mx, mean, grasp], dim=1)).squeeze(-1)

    def cloud_features(self, cloud: np.ndarray) -> np.ndarray | None:
        """What :meth:`score` needs of the cloud beyond its points (the normals), computed once per scene."""
        return cloud_normals(cloud) if self.config["normals"] else None

    @torch.no_grad()
    def score(self, cloud: np.ndarray, positions: np.ndarray, rotations: np.ndarray, widths: np.ndarray,
              rng: np.random.Generator, cloud_features: np.ndarray | None = None) -> np.ndarray:
        """P(lift and hold) (K,) float64 for K grasps on ``cloud`` (see :func:`grasp_crops`);
        ``cloud_features`` from :meth:`cloud_features` (computed here when None)."""
        positions, rotations, widths = (np.asarray(a, np.float64) for a in (positions, rotations, widths))
        k = len(positions)
        if positions.shape != (k, 3) or rotations.shape != (k, 3, 3) or widths.shape != (k,):
            raise ValueError(f"expected positions (K, 3), rotations (K, 3, 3), widths (K,); got {positions.shape}, "
                             f"{rotations.shape}, {widths.shape}")
        if not (np.isfinite(positions).all() and np.isfinite(rotations).all() and np.isfinite(widths).all()):
            raise ValueError("grasp positions, rotations and widths must be finite (got NaN or inf)")
        if k == 0:
            return np.zeros(0)
        if cloud_features is None:
            cloud_features = self.cloud_features(cloud)
        p, m, g = grasp_crops(cloud, positions, rotations, widths, rng, self.config["num_points"], cloud_features,
                              contact=self.config["contact"])
        logits = self(torch.from_numpy(p), torch.from_numpy(m), torch.from_numpy(g))
        return torch.sigmoid(logits).double().numpy()
