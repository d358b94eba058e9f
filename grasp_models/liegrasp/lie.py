"""Exponential and logarithm maps of SO(3) and SE(3) (torch, batched over leading dimensions).

A twist is ``v = [ρ, ω]`` (…, 6): ω the rotation vector (rad), ρ the translational part (m); the pose
is ``exp(v) = (R, t)`` with ``R = exp([ω]×)`` and ``t = V(ω) ρ`` (the standard closed forms, e.g.
Barfoot, *State Estimation for Robotics*, §7.1). ``se3_log`` inverts it for rotation angles < π;
at exactly π the rotation vector's sign is chosen by the largest diagonal entry (any choice is a
valid logarithm). Small angles use Taylor expansions, so the maps and their gradients stay finite
at ω = 0.
"""

from __future__ import annotations

import torch

SMALL_ANGLE = 1e-4  # rad: below this the Taylor forms are used


def hat(w: torch.Tensor) -> torch.Tensor:
    """(…, 3) → (…, 3, 3) skew-symmetric matrices with hat(w) @ x = w × x."""
    z = torch.zeros_like(w[..., 0])
    return torch.stack([torch.stack([z, -w[..., 2], w[..., 1]], -1),
                        torch.stack([w[..., 2], z, -w[..., 0]], -1),
                        torch.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def _coefficients(theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A = sin θ / θ, B = (1 − cos θ) / θ², C = (θ − sin θ) / θ³, with Taylor forms near 0."""
    small = theta < SMALL_ANGLE
    t = torch.where(small, torch.ones_like(theta), theta)
    t2 = theta * theta
    a = torch.where(small, 1 - t2 / 6, torch.sin(t) / t)
    b = torch.where(small, 0.5 - t2 / 24, (1 - torch.cos(t)) / (t * t))
    c = torch.where(small, 1 / 6 - t2 / 120, (t - torch.sin(t)) / (t * t * t))
    return a, b, c


def _norm(w: torch.Tensor) -> torch.Tensor:
    # sqrt with a finite gradient at 0
    return torch.sqrt((w * w).sum(-1) + 1e-18)


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (…, 3) → rotation matrices (…, 3, 3) (Rodrigues)."""
    theta = _norm(w)
    a, b, _ = _coefficients(theta)
    W = hat(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(W.shape)
    return eye + a[..., None, None] * W + b[..., None, None] * (W @ W)


def so3_log(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (…, 3, 3) → rotation vectors (…, 3), angle in [0, π]."""
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos = (tr - 1) / 2
    vee = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    theta = torch.atan2(_norm(vee) / 2, cos)  # accurate over the whole [0, π], unlike acos near 0 and π
    small = theta < SMALL_ANGLE
    s = torch.where(small, torch.ones_like(theta), torch.sin(theta))
    scale = torch.where(small, 0.5 + theta * theta / 12, theta / (2 * s))
    w = scale[..., None] * vee
    # Near π, sin θ → 0 and vee carries no information: the axis from the symmetric part instead.
    near_pi = theta > torch.pi - 1e-3
    if near_pi.any():
        Bm = (R + R.transpose(-1, -2)) / 2 - torch.eye(3, dtype=R.dtype, device=R.device) * cos[..., None, None]
        diag = torch.diagonal(Bm, dim1=-2, dim2=-1).clamp_min(0)
        k = diag.argmax(-1)
        col = torch.gather(Bm, -1, k[..., None, None].expand(*k.shape, 3, 1))[..., 0]
        axis = col / _norm(col)[..., None]
        sign = torch.where((axis * vee).sum(-1) < 0, -1.0, 1.0).to(R.dtype)
        w = torch.where(near_pi[..., None], (sign * theta)[..., None] * axis, w)
    return w


def se3_exp(v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Twists [ρ, ω] (…, 6) → (R (…, 3, 3), t (…, 3))."""
    rho, w = v[..., :3], v[..., 3:]
    theta = _norm(w)
    a, b, c = _coefficients(theta)
    W = hat(w)
    eye = torch.eye(3, dtype=v.dtype, device=v.device).expand(W.shape)
    R = eye + a[..., None, None] * W + b[..., None, None] * (W @ W)
    V = eye + b[..., None, None] * W + c[..., None, None] * (W @ W)
    return R, (V @ rho[..., None])[..., 0]


def se3_log(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """(R (…, 3, 3), t (…, 3)) → twists [ρ, ω] (…, 6), the inverse of :func:`se3_exp`."""
    w = so3_log(R)
    theta = _norm(w)
    a, b, _ = _coefficients(theta)
    small = theta < SMALL_ANGLE
    t2 = torch.where(small, torch.ones_like(theta), theta * theta)
    # V⁻¹ = I − ½ W + (1/θ²)(1 − A / (2B)) W²; the bracket → 1/12 as θ → 0.
    d = torch.where(small, 1 / 12 + theta * theta / 720, (1 - a / (2 * b)) / t2)
    W = hat(w)
    eye = torch.eye(3, dtype=R.dtype, device=R.device).expand(W.shape)
    Vinv = eye - 0.5 * W + d[..., None, None] * (W @ W)
    return torch.cat([(Vinv @ t[..., None])[..., 0], w], -1)
