"""Grasp VAE: grasp pose ↔ local latent, and the per-point grasp + quality decoder.

* Encoder q(h_gr | g, f_p, h_G): g is the 10-D grasp vector of :func:`.points.encode_grasps` (closing
  and approach axes = continuous 6-D rotation, offset from the anchor point, width). Its sample is the
  local latent h_L of that anchor (h_gr and h_L share one space, so the LCD is the VAE prior).
* Decoder p(g | h'_L, f_p, h_G) → a 10-D grasp vector and a quality logit (probability of a lift-and-hold).
  The anchor's point feature f_p is an extra decoder input (choice: the paper decodes from [h_L, h_G] only;
  with 32-D latents on a CPU budget the local geometry helps the offset).
* ELBO: reconstruction (sign-symmetric closing axis, approach, offset, width) + quality BCE +
  KL(q ‖ p_LCD). The KL is the LSGM bound −H(q) + CE(q, p_LCD) where CE is the LCD ε-loss on samples of
  q (computed in :mod:`.model`), plus a weak KL(q ‖ N(0, I)) that pins the latent scale the forward
  diffusion assumes. Without LCD (ablation) the prior is N(0, I) and the KL is the usual closed form.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from grasp_models.diffusion.ddpm import mlp
from grasp_models.diffusion.points import GRASP_DIM


class GraspVAE(nn.Module):
    def __init__(self, latent_dim: int, point_dim: int, global_dim: int, hidden: int = 192) -> None:
        super().__init__()
        self.latent_dim = latent_dim
        self.enc = mlp(GRASP_DIM + point_dim + global_dim, hidden, hidden, 2 * latent_dim)
        self.dec = mlp(latent_dim + point_dim + global_dim, hidden, hidden, GRASP_DIM + 1)

    def encode(self, g: torch.Tensor, point_feat: torch.Tensor, gvec: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        mu, log_sigma = self.enc(torch.cat([g, point_feat, gvec], dim=-1)).chunk(2, dim=-1)
        return mu, log_sigma.clamp(-6.0, 1.0)

    def decode(self, h_local: torch.Tensor, point_feat: torch.Tensor, gvec: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """(grasp vector (…, 10), quality logit (…,))."""
        out = self.dec(torch.cat([h_local, point_feat, gvec], dim=-1))
        return out[..., :GRASP_DIM], out[..., GRASP_DIM]

    @staticmethod
    def reconstruction(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-grasp reconstruction error (…,): axes (closing axis up to sign), offset, width."""
        a_hat = F.normalize(pred[..., 3:6], dim=-1)
        c_raw = pred[..., 0:3] - (pred[..., 0:3] * a_hat).sum(-1, keepdim=True) * a_hat
        c_hat = F.normalize(c_raw, dim=-1)
        c, a = target[..., 0:3], target[..., 3:6]
        l_c = torch.minimum(((c_hat - c) ** 2).sum(-1), ((c_hat + c) ** 2).sum(-1))
        l_a = ((a_hat - a) ** 2).sum(-1)
        l_off = ((pred[..., 6:9] - target[..., 6:9]) ** 2).sum(-1)
        l_w = (pred[..., 9] - target[..., 9]) ** 2
        return l_c + l_a + l_off + l_w

    @staticmethod
    def neg_entropy(log_sigma: torch.Tensor) -> torch.Tensor:
        """−H(q) per latent, up to a constant, mean over dims (…,)."""
        return -log_sigma.mean(-1)

    @staticmethod
    def kl_standard(mu: torch.Tensor, log_sigma: torch.Tensor) -> torch.Tensor:
        """KL(N(μ, σ²) ‖ N(0, I)) per latent, mean over dims (…,)."""
        return 0.5 * (mu ** 2 + (2 * log_sigma).exp() - 1 - 2 * log_sigma).mean(-1)
