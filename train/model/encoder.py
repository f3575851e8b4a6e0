"""The point encoder (Hunyuan3D-2 ShapeVAE style): Fourier features of points sampled on the
mesh's vertices and along its edges, queries by farthest-point sampling, one cross-attention
block and then self-attention, a diagonal Gaussian over the latents.

    python -m pytest tests/test_train_model.py -q
"""

from __future__ import annotations

import torch
from torch import nn

from seamgpt.train.model.configs import EncoderConfig
from seamgpt.train.model.layers import Block, fourier


def farthest_point_sample(x: torch.Tensor, m: int) -> torch.Tensor:
    """Farthest-point sampling, deterministic start at index 0. x : (B, N, 3) -> (B, m) int64."""
    b, n, _ = x.shape
    idx = torch.zeros(b, m, dtype=torch.long, device=x.device)
    dist = torch.full((b, n), float("inf"), device=x.device, dtype=torch.float32)
    far = torch.zeros(b, dtype=torch.long, device=x.device)
    ar = torch.arange(b, device=x.device)
    xf = x.float()
    for i in range(m):
        idx[:, i] = far
        d = ((xf - xf[ar, far][:, None, :]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        far = dist.argmax(-1)
    return idx


class PointEncoder(nn.Module):
    """Points (B, N, 7) [xyz, normal, is_vertex] -> diagonal Gaussian over (B, n_latents, latent_dim).

    Queries are the embeddings of input points picked by farthest-point sampling, vertex and edge
    points in their own proportion; one cross-attention block to all points, then self-attention."""

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d_in = 3 * (1 + 2 * cfg.n_freqs) + 3 + 1
        self.embed = nn.Linear(d_in, cfg.width)
        hd = cfg.width // cfg.n_heads
        self.cross = Block(cfg.width, cfg.n_heads, hd, 4.0, self_attn=False, cross=True)
        self.layers = nn.ModuleList(
            Block(cfg.width, cfg.n_heads, hd, 4.0, self_attn=True, cross=False) for _ in range(cfg.n_self_layers)
        )
        self.norm = nn.RMSNorm(cfg.width)
        self.moments = nn.Linear(cfg.width, 2 * cfg.latent_dim)

    def query_indices(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 7) -> (B, n_latents) int64. Vertex points are expected first (the sampler's
        layout); if a batch does not follow it, FPS runs over all points."""
        xyz, flag = points[..., :3], points[..., 6] > 0.5
        n, m = points.shape[1], self.cfg.n_latents
        nv = int(flag[0].sum())
        layout_ok = bool(flag[:, :nv].all()) and not bool(flag[:, nv:].any())
        if not layout_ok or nv == 0 or nv == n:
            return farthest_point_sample(xyz, m)
        mv = min(nv, max(1, round(m * nv / n)))
        mv = min(mv, m - 1) if n - nv > 0 else m
        iv = farthest_point_sample(xyz[:, :nv], mv)
        ie = farthest_point_sample(xyz[:, nv:], m - mv) + nv
        return torch.cat([iv, ie], dim=1)

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if points.ndim != 3 or points.shape[-1] != 7:
            raise ValueError(f"points must be (B, N, 7), got {tuple(points.shape)}")
        if points.shape[1] < self.cfg.n_latents:
            raise ValueError(f"need at least {self.cfg.n_latents} points, got {points.shape[1]}")
        feat = torch.cat([fourier(points[..., :3], self.cfg.n_freqs), points[..., 3:]], dim=-1)
        h = self.embed(feat)  # (B, N, W)
        with torch.no_grad():
            qi = self.query_indices(points)
        q = torch.gather(h, 1, qi[..., None].expand(-1, -1, h.shape[-1]))  # (B, M, W)
        q = q.to(self.embed.weight.dtype)  # residual stream in the weights' dtype under autocast
        x = self.cross(q, mem=h)
        for blk in self.layers:
            x = blk(x, self_causal=False)
        mean, logvar = self.moments(self.norm(x)).chunk(2, dim=-1)
        return mean, logvar.clamp(-30.0, 20.0)
