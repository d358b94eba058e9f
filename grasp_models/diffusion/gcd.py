"""Global conditional diffusion (GCD): the stochastic scene latent h_diffused.

Training target: z ~ N(μ(h_fixed, c), σ²(h_fixed, c)) from a learned Gaussian head (reparameterised, so
the downstream grasp losses shape μ and σ). The denoiser learns ε-prediction on x_0 = sg(z) (stop-gradient:
the diffusion loss must fit the target distribution, not drag it towards what is easy to denoise).

Choice (paper silent): a weak KL(N(μ, σ²) ‖ N(0, I)) (weight ``kl_weight``) keeps σ away from zero and the
latent at unit scale, which the DDPM forward process assumes; without it σ → 0 and h_diffused would
carry no stochasticity, i.e. no diverse grasp sets.

Denoiser: input projection, ``depth`` residual MLP blocks with adaptive LayerNorm whose scale/shift come
from [sinusoidal(t) → MLP, cond], output projection.
"""

from __future__ import annotations

import torch
from torch import nn

from grasp_models.diffusion.ddpm import AdaLNBlock, Schedule, mlp, timestep_embedding


class GaussianTarget(nn.Module):
    """μ, log σ of the GCD target distribution from the condition vector."""

    def __init__(self, cond_dim: int, latent_dim: int) -> None:
        super().__init__()
        self.net = mlp(cond_dim, 128, 2 * latent_dim)

    def forward(self, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, log_sigma = self.net(cond).chunk(2, dim=-1)
        return mu, log_sigma.clamp(-5.0, 1.0)


class ConditionalDenoiser(nn.Module):
    """ε̂(x_t, t, cond) for vector latents: residual MLP + adaptive LayerNorm."""

    def __init__(self, latent_dim: int, cond_dim: int, hidden: int = 192, depth: int = 3, t_dim: int = 64) -> None:
        super().__init__()
        self.t_dim = t_dim
        self.t_mlp = mlp(t_dim, hidden, hidden)
        self.c_mlp = nn.Linear(cond_dim, hidden)
        self.inp = nn.Linear(latent_dim, hidden)
        self.blocks = nn.ModuleList(AdaLNBlock(hidden, hidden) for _ in range(depth))
        self.out = nn.Sequential(nn.LayerNorm(hidden), nn.Linear(hidden, latent_dim))

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        c = torch.nn.functional.silu(self.t_mlp(timestep_embedding(t, self.t_dim)) + self.c_mlp(cond))
        h = self.inp(x)
        for blk in self.blocks:
            h = blk(h, c)
        return self.out(h)


class GlobalConditionalDiffusion(nn.Module):
    """GCD: learned target Gaussian + conditional DDPM over a ``latent_dim`` scene latent."""

    def __init__(self, cond_dim: int, latent_dim: int = 32, steps: int = 100, kl_weight: float = 1e-3,
                 hidden: int = 192, depth: int = 3) -> None:
        super().__init__()
        self.latent_dim = latent_dim
        self.target = GaussianTarget(cond_dim, latent_dim)
        self.denoiser = ConditionalDenoiser(latent_dim, cond_dim, hidden, depth)
        self.schedule = Schedule(steps)
        self.kl_weight = kl_weight

    def training_sample(self, cond: torch.Tensor, gen: torch.Generator | None = None
                        ) -> tuple[torch.Tensor, torch.Tensor]:
        """(z, loss): a reparameterised target sample and L_GCD = ε-MSE on sg(z) + kl_weight·KL."""
        mu, log_sigma = self.target(cond)
        z = mu + log_sigma.exp() * torch.randn(mu.shape, generator=gen)
        eps_loss = self.schedule.loss(lambda x, t: self.denoiser(x, t, cond), z.detach(), gen)
        kl = 0.5 * (mu ** 2 + (2 * log_sigma).exp() - 1 - 2 * log_sigma).sum(-1).mean()
        return z, eps_loss + self.kl_weight * kl

    @torch.no_grad()
    def sample(self, cond: torch.Tensor, noise: torch.Tensor, steps: int,
               negative_cond: torch.Tensor | None = None, guidance: float = 0.0) -> torch.Tensor:
        """DDIM sample (B, latent_dim) from starting noise (B, latent_dim).

        With ``negative_cond`` and ``guidance`` w > 0: negative-prompt guidance (LGrasp6D),
        ε̂ = ε(x, cond) + w·(ε(x, cond) − ε(x, negative_cond)).
        """
        if negative_cond is None or not guidance:
            return self.schedule.ddim(lambda x, t: self.denoiser(x, t, cond), noise, steps)

        def guided(x, t):
            eps = self.denoiser(x, t, cond)
            return eps + guidance * (eps - self.denoiser(x, t, negative_cond))

        return self.schedule.ddim(guided, noise, steps)
