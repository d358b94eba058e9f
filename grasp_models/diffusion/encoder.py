"""Fixed latent h_fixed: a PointNet++-style set-abstraction encoder and its multi-view MAE pre-training.

Input: (B, N, 4) per point [scene-frame xyz, table flag] (see :mod:`.points`); colour is *not* used
here — it is the separate conditioning feature c (:class:`ColourEncoder`), so h_fixed is geometry only.

* SA1: FPS → ``patches`` (128) centres, k-NN groups of ``k1`` points, shared MLP, max-pool → 64-D patch
  features. These groups are the MAE patches.
* SA2: FPS over the SA1 centres → ``tokens`` (32), k-NN groups of ``k2`` patches → 128-D tokens; their
  max-pool through an MLP is h_fixed (128-D). The tokens are also the keys/values the LCD attends to.
* Per-point features: SA1 features interpolated back to every point (inverse-distance, 3-NN).

Pre-training (:class:`MultiViewMAE`): two partial views of the same scene (single cameras or the fused
cloud), 50–70 % of the SA1 patches masked; the visible patches are encoded, a decoder predicts the
points of every masked patch from (h_view, patch centre) — Chamfer loss — and an InfoNCE loss pulls the
latents of the two views of one scene together against the other scenes of the batch. Then frozen.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from grasp_models.diffusion.ddpm import mlp
from grasp_models.diffusion.points import fps, gather, knn

REL_SCALE = 5.0  # neighbour offsets (scene units, ≈ 0.15 m) are multiplied by this before the MLP


class SetAbstraction(nn.Module):
    """Group k neighbours around each centre, run a shared MLP on [relative xyz, features], max-pool."""

    def __init__(self, in_dim: int, dims: tuple[int, ...], k: int) -> None:
        super().__init__()
        self.k = k
        self.net = mlp(3 + in_dim, *dims, last_act=True)

    def forward(self, xyz: torch.Tensor, feat: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
        nb = knn(centres, xyz, min(self.k, xyz.shape[1]))
        rel = (gather(xyz, nb) - centres[:, :, None]) * REL_SCALE
        return self.net(torch.cat([rel, gather(feat, nb)], dim=-1)).max(dim=2).values


class PointEncoder(nn.Module):
    """The fixed encoder. ``forward`` returns a dict (shapes for B scenes, N points):

    ``centres`` (B, P, 3), ``patch_feat`` (B, P, 64), ``tok_xyz`` (B, T, 3), ``tokens`` (B, T, 128),
    ``h_fixed`` (B, 128), ``point_feat`` (B, N, 64) (only when ``per_point``).
    """

    def __init__(self, patches: int = 128, tokens: int = 32, k1: int = 24, k2: int = 8,
                 patch_dim: int = 64, token_dim: int = 128, latent_dim: int = 128) -> None:
        super().__init__()
        self.patches, self.num_tokens = patches, tokens
        self.sa1 = SetAbstraction(1, (32, patch_dim), k1)
        self.sa2 = SetAbstraction(patch_dim, (token_dim, token_dim), k2)
        self.head = mlp(token_dim, latent_dim, latent_dim)
        self.k1 = k1
        self.patch_dim, self.token_dim, self.latent_dim = patch_dim, token_dim, latent_dim

    def patchify(self, x: torch.Tensor) -> torch.Tensor:
        """(B, P, 3) FPS patch centres of the clouds x (B, N, 4)."""
        xyz = x[..., :3]
        return gather(xyz, fps(xyz, self.patches))

    def encode_patches(self, x: torch.Tensor, centres: torch.Tensor) -> dict[str, torch.Tensor]:
        xyz, flag = x[..., :3], x[..., 3:4]
        patch_feat = self.sa1(xyz, flag, centres)
        tok_xyz = gather(centres, fps(centres, min(self.num_tokens, centres.shape[1])))
        tokens = self.sa2(centres, patch_feat, tok_xyz)
        return {"centres": centres, "patch_feat": patch_feat, "tok_xyz": tok_xyz, "tokens": tokens,
                "h_fixed": self.head(tokens.max(dim=1).values)}

    def forward(self, x: torch.Tensor, per_point: bool = True) -> dict[str, torch.Tensor]:
        out = self.encode_patches(x, self.patchify(x))
        if per_point:
            out["point_feat"] = interpolate(x[..., :3], out["centres"], out["patch_feat"])
        return out


def interpolate(xyz: torch.Tensor, centres: torch.Tensor, feat: torch.Tensor, k: int = 3) -> torch.Tensor:
    """Inverse-distance interpolation of centre features (B, P, C) onto points (B, N, 3)."""
    d = torch.cdist(xyz, centres)
    dk, ik = d.topk(k, dim=-1, largest=False)
    w = 1.0 / (dk + 1e-3)
    w = w / w.sum(-1, keepdim=True)
    return (gather(feat, ik) * w[..., None]).sum(2)


class ColourEncoder(nn.Module):
    """The conditioning feature c: per-point colour MLP, mean- and max-pooled over object points (32-D)."""

    def __init__(self, dim: int = 32) -> None:
        super().__init__()
        self.point = mlp(3, 32, dim, last_act=True)
        self.out = nn.Linear(2 * dim, dim)
        self.dim = dim

    def forward(self, rgb: torch.Tensor, is_table: torch.Tensor) -> torch.Tensor:
        f = self.point(rgb)
        w = (~is_table).float()[..., None]
        mean = (f * w).sum(1) / w.sum(1).clamp(min=1.0)
        mx = (f - 1e4 * (1 - w)).max(dim=1).values
        return self.out(torch.cat([mean, mx], dim=-1))


def chamfer(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Symmetric mean squared Chamfer distance between point sets (…, A, 3) and (…, B, 3)."""
    d = torch.cdist(pred, target) ** 2
    return d.min(-1).values.mean() + d.min(-2).values.mean()


class MultiViewMAE(nn.Module):
    """MAE pre-training wrapper around a :class:`PointEncoder` (see the module docstring)."""

    def __init__(self, encoder: PointEncoder, points_per_patch: int = 16, temperature: float = 0.1) -> None:
        super().__init__()
        self.encoder = encoder
        self.ppp = points_per_patch
        self.temperature = temperature
        d = encoder.latent_dim
        self.pos = mlp(3, 64, 64)
        self.decoder = mlp(d + 64, 256, 256, 3 * points_per_patch)
        self.proj = mlp(d, d, 64)

    def view_loss(self, x: torch.Tensor, mask_ratio: float, gen: torch.Generator | None
                  ) -> tuple[torch.Tensor, torch.Tensor]:
        """Chamfer reconstruction loss of the masked patches of clouds x (B, N, 4), and the view latents."""
        enc = self.encoder
        centres = enc.patchify(x)
        B, P, _ = centres.shape
        n_mask = round(mask_ratio * P)
        perm = torch.argsort(torch.rand(B, P, generator=gen), dim=1)
        vis_idx, mask_idx = perm[:, n_mask:], perm[:, :n_mask]
        out = enc.encode_patches(x, gather(centres, vis_idx))
        h = out["h_fixed"]
        m_centres = gather(centres, mask_idx)  # (B, M, 3)
        target = gather(x[..., :3], knn(m_centres, x[..., :3], enc.k1)) - m_centres[:, :, None]
        dec_in = torch.cat([h[:, None].expand(-1, n_mask, -1), self.pos(m_centres)], dim=-1)
        pred = self.decoder(dec_in).view(B, n_mask, self.ppp, 3) / REL_SCALE
        return chamfer(pred * REL_SCALE, target * REL_SCALE), h

    def forward(self, view_a: torch.Tensor, view_b: torch.Tensor, mask_ratio: float,
                gen: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        rec_a, h_a = self.view_loss(view_a, mask_ratio, gen)
        rec_b, h_b = self.view_loss(view_b, mask_ratio, gen)
        za = F.normalize(self.proj(h_a), dim=-1)
        zb = F.normalize(self.proj(h_b), dim=-1)
        logits = za @ zb.T / self.temperature
        labels = torch.arange(len(za))
        nce = 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels))
        return {"chamfer": 0.5 * (rec_a + rec_b), "contrastive": nce}
