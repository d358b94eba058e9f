"""Harmonic grasp field (HGF): a potential Φ ∈ [0, 1] over the cloud's k-NN graph.

Φ is predicted per point by a small head on the point features. It should be harmonic (the
random-walk graph Laplacian (LΦ)_i = Φ_i − mean_{j∈N(i)} Φ_j ≈ 0 away from the boundary), with Dirichlet
boundary values Φ = 0 on obstacle points (the table) and Φ = 1 on contact points. The field's gradient
steers the local latents: h'_L = h_L + λ_h · W ∇Φ.

Choices (paper vague):
* boundary contacts during training are the anchor points of physics-positive grasps (the ground truth
  the graspability head also learns); at inference Φ is just the head's output — no solve needed;
* ∇Φ at a point is the least-squares gradient over its k neighbours (a 3-vector, scene units); a
  learned linear map W (3 → latent_dim, no bias) lifts it to the latent space, since the dimensions differ;
* loss = mean (LΦ)² over interior points + mean squared boundary error + γ‖h'_L − h_L‖²,
  λ_h = 0.5 and γ = 0.05 as published.
"""

from __future__ import annotations

import torch
from torch import nn

from grasp_models.diffusion.ddpm import mlp
from grasp_models.diffusion.points import gather


class HarmonicGraspField(nn.Module):
    def __init__(self, point_dim: int, latent_dim: int, lambda_h: float = 0.5, gamma: float = 0.05) -> None:
        super().__init__()
        self.head = mlp(point_dim, 64, 1)
        self.lift = nn.Linear(3, latent_dim, bias=False)
        self.lambda_h, self.gamma = lambda_h, gamma

    def potential(self, point_feat: torch.Tensor) -> torch.Tensor:
        """Φ (B, N) in [0, 1]."""
        return torch.sigmoid(self.head(point_feat)[..., 0])

    @staticmethod
    def laplacian(phi: torch.Tensor, nbrs: torch.Tensor) -> torch.Tensor:
        """(LΦ) (B, N) for neighbour indices ``nbrs`` (B, N, k) (random-walk Laplacian)."""
        return phi - gather(phi[..., None], nbrs)[..., 0].mean(-1)

    @staticmethod
    def gradient(phi: torch.Tensor, xyz: torch.Tensor, nbrs: torch.Tensor, at: torch.Tensor) -> torch.Tensor:
        """Least-squares ∇Φ (B, G, 3) at point indices ``at`` (B, G); xyz (B, N, 3) scene units."""
        nb = gather(nbrs.float(), at).long()                       # (B, G, k)
        d = gather(xyz, nb) - gather(xyz, at)[:, :, None]          # (B, G, k, 3)
        dphi = gather(phi[..., None], nb)[..., 0] - gather(phi[..., None], at)[..., 0][..., None]
        A = d.transpose(-1, -2) @ d + 1e-4 * torch.eye(3)
        b = (d * dphi[..., None]).sum(-2)
        return torch.linalg.solve(A, b[..., None])[..., 0]

    def shift(self, h_local: torch.Tensor, grad_phi: torch.Tensor) -> torch.Tensor:
        """h'_L = h_L + λ_h · W ∇Φ."""
        return h_local + self.lambda_h * self.lift(grad_phi)

    def loss(self, phi: torch.Tensor, nbrs: torch.Tensor, boundary_value: torch.Tensor,
             boundary_mask: torch.Tensor, h_local: torch.Tensor, h_shifted: torch.Tensor,
             valid: torch.Tensor | None = None) -> torch.Tensor:
        """L_harm = mean (LΦ)² on interior points + boundary MSE + γ‖h'_L − h_L‖² (mean over valid latents)."""
        lap = self.laplacian(phi, nbrs) ** 2
        interior = (~boundary_mask).float()
        l_lap = (lap * interior).sum() / interior.sum().clamp(min=1.0)
        bm = boundary_mask.float()
        l_bnd = (((phi - boundary_value) ** 2) * bm).sum() / bm.sum().clamp(min=1.0)
        reg = ((h_shifted - h_local) ** 2).sum(-1)
        l_reg = reg.mean() if valid is None else (reg * valid).sum() / valid.sum().clamp(min=1.0)
        return l_lap + l_bnd + self.gamma * l_reg
