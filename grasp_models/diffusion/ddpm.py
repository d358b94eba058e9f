"""DDPM noise schedule, ε-prediction loss, DDIM sampling, and the shared denoiser building blocks.

Choices (the paper gives none): T = 100 training steps with the cosine ᾱ schedule (Nichol & Dhariwal),
which keeps the last steps informative for low-dimensional latents; DDIM with η = 0 for sampling, so a
fixed starting noise gives a fixed sample (the proposer draws that noise from its ``rng``).
"""

from __future__ import annotations

import math

import torch
from torch import nn


def cosine_alpha_bar(num_steps: int, s: float = 0.008) -> torch.Tensor:
    """ᾱ_t for t = 0 … T−1 (cosine schedule), clipped so β_t ≤ 0.999."""
    t = torch.arange(num_steps + 1, dtype=torch.float64) / num_steps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    ab = f / f[0]
    beta = (1 - ab[1:] / ab[:-1]).clamp(max=0.999)
    return torch.cumprod(1 - beta, dim=0).float()


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding (…, dim) of integer or real timesteps t (…,)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    ang = t.float()[..., None] * freqs
    return torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)


class Schedule(nn.Module):
    """Forward process q(x_t | x_0) and DDIM reverse steps for ε-prediction denoisers."""

    def __init__(self, num_steps: int) -> None:
        super().__init__()
        self.num_steps = int(num_steps)
        self.register_buffer("alpha_bar", cosine_alpha_bar(self.num_steps), persistent=False)

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        ab = self.alpha_bar[t].view(-1, *([1] * (x0.dim() - 1)))
        return ab.sqrt() * x0 + (1 - ab).sqrt() * eps

    def loss(self, denoise, x0: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Mean ε-prediction MSE with t ~ U{0 … T−1} per row; ``denoise(x_t, t) -> ε̂``."""
        t = torch.randint(0, self.num_steps, (x0.shape[0],), generator=generator)
        eps = torch.randn(x0.shape, generator=generator)
        return ((denoise(self.q_sample(x0, t, eps), t) - eps) ** 2).mean()

    @torch.no_grad()
    def ddim(self, denoise, x_T: torch.Tensor, num_steps: int) -> torch.Tensor:
        """Deterministic DDIM (η = 0) from x_T over ``num_steps`` evenly spaced timesteps."""
        ts = torch.linspace(self.num_steps - 1, 0, num_steps).round().long().tolist()
        x = x_T
        for i, t in enumerate(ts):
            ab = self.alpha_bar[t]
            eps = denoise(x, torch.full((x.shape[0],), t, dtype=torch.long))
            x0 = (x - (1 - ab).sqrt() * eps) / ab.sqrt()
            x0 = x0.clamp(-6.0, 6.0)  # latents are ~unit scale; guards the first, noisiest steps
            ab_next = self.alpha_bar[ts[i + 1]] if i + 1 < len(ts) else torch.tensor(1.0)
            x = ab_next.sqrt() * x0 + (1 - ab_next).sqrt() * eps
        return x


class AdaLNBlock(nn.Module):
    """Residual MLP block with adaptive LayerNorm: LN(x)·(1+scale(c)) + shift(c) → MLP, gated residual."""

    def __init__(self, dim: int, cond_dim: int, hidden: int | None = None) -> None:
        super().__init__()
        hidden = hidden or dim
        self.norm = nn.LayerNorm(dim, elementwise_affine=False)
        self.mod = nn.Linear(cond_dim, 3 * dim)
        nn.init.zeros_(self.mod.weight)
        nn.init.zeros_(self.mod.bias)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.SiLU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None = None,
                modulation: torch.Tensor | None = None) -> torch.Tensor:
        """``cond`` (…, cond_dim), or its ``modulation`` = ``self.mod(cond)`` (…, 3·dim) already computed
        (broadcast against ``x``)."""
        scale, shift, gate = (self.mod(cond) if modulation is None else modulation).chunk(3, dim=-1)
        h = self.norm(x) * (1 + scale) + shift
        return x + (1 + gate) * self.mlp(h)


def mlp(*dims: int, act: type[nn.Module] = nn.SiLU, last_act: bool = False) -> nn.Sequential:
    """Linear layers with ``act`` between them (and after the last one if ``last_act``)."""
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2 or last_act:
            layers.append(act())
    return nn.Sequential(*layers)
