"""Local conditional diffusion (LCD): per-point local latents h_L, denoised with cross-attention to h_G.

h_L (``latent_dim`` = 32) lives at an anchor point of the cloud; the denoiser sees x_t, the anchor's
point feature and t (adaptive LayerNorm), and attends to the global tokens (the fixed encoder's SA2
tokens and/or tokens projected from h_fixed / h_diffused, depending on the ablation, see :mod:`.model`).

LCD is also the prior of the grasp VAE: its ε-loss on posterior samples h_L ~ q is the cross-entropy
part of KL(q ‖ p_LCD) (the LSGM bound, Vahdat et al. 2021), see :mod:`.vae`.
"""

from __future__ import annotations

import torch
from torch import nn

from grasp_models.diffusion.ddpm import AdaLNBlock, Schedule, mlp, timestep_embedding

UNIFORM_ROWS = 8  # rows the shared timestep conditioning is computed on (LocalDenoiser.forward)


class CrossAttentionBlock(nn.Module):
    """Pre-norm multi-head cross-attention from per-point queries to global tokens, residual."""

    def __init__(self, dim: int, heads: int = 4) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)

    def forward(self, x: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        return x + self.attn(self.norm(x), tokens, tokens, need_weights=False)[0]


class LocalDenoiser(nn.Module):
    """ε̂(x_t (B,G,L), t (B,G), point_feat (B,G,F), tokens (B,T,H))."""

    def __init__(self, latent_dim: int, point_dim: int, hidden: int = 128, depth: int = 2, t_dim: int = 64) -> None:
        super().__init__()
        self.t_dim = t_dim
        self.t_mlp = mlp(t_dim, hidden, hidden)
        self.inp = nn.Linear(latent_dim + point_dim, hidden)
        self.blocks = nn.ModuleList(AdaLNBlock(hidden, hidden) for _ in range(depth))
        self.attn = nn.ModuleList(CrossAttentionBlock(hidden) for _ in range(depth))
        self.out = nn.Sequential(nn.LayerNorm(hidden), nn.Linear(hidden, latent_dim))

    def forward(self, x, t, point_feat, tokens):
        h = self.inp(torch.cat([x, point_feat], dim=-1))
        flat = t.reshape(-1)
        if len(flat) >= UNIFORM_ROWS and bool((flat == flat[0]).all()):
            # Sampling: one timestep for every latent, so its conditioning (t-MLP, each block's
            # modulation) is computed once and broadcast. On a few rows, not one: a one-row product
            # takes another BLAS kernel that rounds differently, and on a small block every row equals
            # the per-latent value (the proposals stay bit-identical, bench/dump_proposals.py).
            c = torch.nn.functional.silu(self.t_mlp(timestep_embedding(flat[:UNIFORM_ROWS], self.t_dim)))
            mods = [blk.mod(c)[:1] for blk in self.blocks]
        else:
            c = torch.nn.functional.silu(self.t_mlp(timestep_embedding(t, self.t_dim)))
            mods = [blk.mod(c) for blk in self.blocks]
        for blk, att, mod in zip(self.blocks, self.attn, mods):
            h = att(blk(h, modulation=mod), tokens)
        return self.out(h)


class LocalConditionalDiffusion(nn.Module):
    """DDPM over per-point latents (B, G, latent_dim)."""

    def __init__(self, latent_dim: int, point_dim: int, steps: int = 100, hidden: int = 128, depth: int = 2) -> None:
        super().__init__()
        self.latent_dim = latent_dim
        self.denoiser = LocalDenoiser(latent_dim, point_dim, hidden, depth)
        self.schedule = Schedule(steps)

    def loss(self, x0: torch.Tensor, point_feat: torch.Tensor, tokens: torch.Tensor,
             weight: torch.Tensor | None = None, gen: torch.Generator | None = None) -> torch.Tensor:
        """ε-MSE per latent (mean over dims), averaged with ``weight`` (B, G) (e.g. a validity mask)."""
        B, G, _ = x0.shape
        t = torch.randint(0, self.schedule.num_steps, (B, G), generator=gen)
        eps = torch.randn(x0.shape, generator=gen)
        ab = self.schedule.alpha_bar[t][..., None]
        xt = ab.sqrt() * x0 + (1 - ab).sqrt() * eps
        per = ((self.denoiser(xt, t, point_feat, tokens) - eps) ** 2).mean(-1)
        if weight is None:
            return per.mean()
        return (per * weight).sum() / weight.sum().clamp(min=1.0)

    @torch.no_grad()
    def sample(self, point_feat: torch.Tensor, tokens: torch.Tensor, noise: torch.Tensor, steps: int) -> torch.Tensor:
        """DDIM sample of (B, G, latent_dim) latents from starting noise of that shape."""
        B, G, L = noise.shape

        def denoise(x_flat, t_flat):
            return self.denoiser(x_flat.view(B, G, L), t_flat.view(B, G), point_feat, tokens).reshape(B * G, L)

        return self.schedule.ddim(denoise, noise.reshape(B * G, L), steps).view(B, G, L)
