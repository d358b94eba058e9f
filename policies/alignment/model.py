"""The A²-style alignment network: candidate actions attend to language-weighted point features.

Inputs (batched, world frame, metres — the arrays :class:`graspenvs.proposal_wrapper.ProposalActionWrapper`
observes):

* ``proposals`` (B, K, 13) in the :data:`graspenvs.proposals.PROPOSAL_FIELDS` layout, ``proposal_mask`` (B, K);
* ``points`` (B, M, 6) xyz + rgb (0–1), ``point_mask`` (B, M);
* ``instruction`` (B, 384): the instruction clause's MiniLM embedding projected onto the seen
  sentences (:meth:`grasp_models.language.grounding.SeenProjection.project`);
* ``colour`` (B, M, 2): each point's match to the instruction's colour name
  (:func:`grasp_models.language.grounding.colour_features`; zeros without a colour word).

Steps:

1. **Point features** (keys / values). Each point's 8 nearest neighbours (among the M) give an
   edge feature GELU(W·[p_j − p_i, c_j, f(p_i, c_i)]) → max over neighbours (one EdgeConv layer,
   its linear map factored into per-point terms so no (M × 8)-row matrix product is needed), so a
   point's feature describes its local shape and colour, not just its own xyz and rgb.
2. **Language weighting.** The instruction → MLP → t; each point's similarity to it,
   s_i = ⟨W f_i, t⟩ / √d, is appended to the point feature together with the point's colour match
   (A² uses CLIP similarity here; ours is learned from the behaviour-cloning data, over a
   pretrained sentence encoder, and the colour match comes from a colour-name table, so colour words
   never seen in training still ground).
3. **Cross-attention**, one layer, H heads: queries from the candidates (position, approach and
   closing axes, width, score standardised within the set, kind one-hot), keys / values from the
   points. Each head's logits get a learned spatial bias −β_h‖p_cand − p_point‖² (initial radii
   2, 5, 10, 20 cm), so heads look at the candidate's own object and at its neighbourhood (what an
   out-region relation is about).
4. **One logit per candidate**: MLP([attention output, candidate embedding, t]); masked candidates
   get −inf.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn

from grasp_models.language.grounding import COLOUR_FEATURES
from grasp_models.language.text_embedding import EMBEDDING_DIM

POSITION_SCALE = 0.2   # m: positions are divided by this before the MLPs
INITIAL_RADII = (0.02, 0.05, 0.10, 0.20)  # m: one per attention head (spatial bias)


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear → LayerNorm → GELU blocks; the last layer is a plain Linear."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers += [nn.LayerNorm(b), nn.GELU()]
    return nn.Sequential(*layers)


def quat_wxyz_to_axes(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(…, 4) wxyz → the TCP approach (+z) and closing (+y) axes, each (…, 3), in the world frame."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    w, x, y, z = q.unbind(-1)
    approach = torch.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], dim=-1)
    closing = torch.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], dim=-1)
    return approach, closing


class AlignmentNet(nn.Module):
    """See the module docstring. ``forward`` returns (B, K) logits (−inf where the mask is 0)."""

    def __init__(self, dim: int = 64, heads: int = 4, neighbours: int = 8):
        super().__init__()
        if heads != len(INITIAL_RADII):
            raise ValueError(f"heads must be {len(INITIAL_RADII)} (one initial radius each), got {heads}")
        self.dim, self.heads, self.neighbours = dim, heads, neighbours
        self.point_in = mlp([6, dim, dim])
        # one EdgeConv layer, factored: W·[p_j − p_i, c_j, f_i] = (A p_j + B c_j) + (C f_i − A p_i)
        self.edge_xyz = nn.Linear(3, dim, bias=False)
        self.edge_rgb = nn.Linear(3, dim, bias=False)
        self.edge_centre = nn.Linear(dim, dim)
        self.point_out = mlp([2 * dim, dim, dim])
        self.text = mlp([EMBEDDING_DIM, dim, dim])
        self.sim_proj = nn.Linear(dim, dim, bias=False)
        self.key = nn.Linear(dim + 1 + COLOUR_FEATURES, dim)
        self.value = nn.Linear(dim + 1 + COLOUR_FEATURES, dim)
        # candidate: xyz, approach, closing, width, standardised score, 4 kind one-hots
        self.cand = mlp([3 + 3 + 3 + 1 + 1 + 4, dim, dim])
        self.query = nn.Linear(dim + dim, dim)
        self.log_beta = nn.Parameter(torch.log(torch.tensor([1.0 / r ** 2 for r in INITIAL_RADII])))
        self.out = mlp([dim + dim + dim, dim, 1])

    # -------------------------------------------------------------- parts
    def point_features(self, points: torch.Tensor, point_mask: torch.Tensor) -> torch.Tensor:
        """(B, M, dim) local shape + colour feature of every point (masked points never neighbours)."""
        xyz = points[..., :3] / POSITION_SCALE
        rgb = points[..., 3:]
        f0 = self.point_in(torch.cat([xyz, rgb], dim=-1))
        d = torch.cdist(xyz, xyz)
        d = d.masked_fill(point_mask[:, None, :] < 0.5, float("inf"))
        k = min(self.neighbours, points.shape[1])
        idx = d.topk(k, dim=-1, largest=False).indices                   # (B, M, k)
        a = self.edge_xyz(xyz)
        own = a + self.edge_rgb(rgb)                                      # neighbour-side term
        centre = self.edge_centre(f0) - a                                 # centre-side term
        b, m, dim = own.shape
        nb = torch.gather(own, 1, idx.reshape(b, m * k, 1).expand(-1, -1, dim)).view(b, m, k, dim)
        edge = nn.functional.gelu(nb + centre[:, :, None]).max(dim=2).values
        return self.point_out(torch.cat([f0, edge], dim=-1))

    def candidate_features(self, proposals: torch.Tensor, proposal_mask: torch.Tensor) -> torch.Tensor:
        approach, closing = quat_wxyz_to_axes(proposals[..., 3:7])
        score = proposals[..., 8]
        m = proposal_mask
        n = m.sum(-1, keepdim=True).clamp_min(1.0)
        mean = (score * m).sum(-1, keepdim=True) / n
        std = (((score - mean) ** 2 * m).sum(-1, keepdim=True) / n).sqrt().clamp_min(1e-3)
        z = ((score - mean) / std).clamp(-5, 5)
        return torch.cat([proposals[..., :3] / POSITION_SCALE, approach, closing,
                          proposals[..., 7:8] / 0.08, z[..., None], proposals[..., 9:13]], dim=-1)

    # -------------------------------------------------------------- forward
    def forward(self, proposals: torch.Tensor, proposal_mask: torch.Tensor, points: torch.Tensor,
                point_mask: torch.Tensor, instruction: torch.Tensor, colour: torch.Tensor) -> torch.Tensor:
        hidden = self.candidate_hidden(proposals, proposal_mask, points, point_mask, instruction, colour)
        return self.logits(hidden, proposal_mask)

    def logits(self, hidden: torch.Tensor, proposal_mask: torch.Tensor, masked: float = float("-inf")) -> torch.Tensor:
        """(B, K) logits from :meth:`candidate_hidden`'s output; ``masked`` where the mask is 0."""
        return self.out(hidden).squeeze(-1).masked_fill(proposal_mask < 0.5, masked)

    def candidate_hidden(self, proposals: torch.Tensor, proposal_mask: torch.Tensor, points: torch.Tensor,
                         point_mask: torch.Tensor, instruction: torch.Tensor, colour: torch.Tensor) -> torch.Tensor:
        """(B, K, 3·dim): each candidate's [attention output, candidate embedding, t] — the input of
        the logit MLP (steps 1–3 of the module docstring; the RL critic pools it)."""
        b, kc, _ = proposals.shape
        t = self.text(instruction)                                          # (B, d)
        f = self.point_features(points, point_mask)                         # (B, M, d)
        sim = (self.sim_proj(f) * t[:, None]).sum(-1, keepdim=True) / math.sqrt(self.dim)
        kv_in = torch.cat([f, sim, colour], dim=-1)
        h, dh = self.heads, self.dim // self.heads
        keys = self.key(kv_in).view(b, -1, h, dh).transpose(1, 2)          # (B, H, M, dh)
        values = self.value(kv_in).view(b, -1, h, dh).transpose(1, 2)
        c = self.cand(self.candidate_features(proposals, proposal_mask))    # (B, K, d)
        q = self.query(torch.cat([c, t[:, None].expand(-1, kc, -1)], dim=-1)).view(b, kc, h, dh).transpose(1, 2)
        logits = q @ keys.transpose(-1, -2) / math.sqrt(dh)                # (B, H, K, M)
        d2 = torch.cdist(proposals[..., :3], points[..., :3]) ** 2          # (B, K, M), m²
        logits = logits - self.log_beta.exp()[None, :, None, None] * d2[:, None]
        logits = logits.masked_fill(point_mask[:, None, None, :] < 0.5, float("-inf"))
        attn = torch.softmax(logits, dim=-1).nan_to_num(0.0)
        o = (attn @ values).transpose(1, 2).reshape(b, kc, self.dim)
        return torch.cat([o, c, t[:, None].expand(-1, kc, -1)], dim=-1)
