"""Building blocks shared by the encoder and the decoder: rotary positions, attention with a KV
cache, the pre-norm block, and the Fourier / value features of coordinates.

    python -m pytest tests/test_train_model.py -q
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from seamgpt.tokenizer.tokens import N_BINS


def rope_table(pos: torch.Tensor, head_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(cos, sin), each (T, head_dim/2) float32, for positions pos : (T,) int64. Computed once
    per level and shared by its layers (they all see the same positions)."""
    inv = 1.0 / (10000.0 ** (torch.arange(0, head_dim, 2, device=pos.device, dtype=torch.float32) / head_dim))
    ang = pos.to(torch.float32)[:, None] * inv[None, :]
    return ang.cos(), ang.sin()


def rotary(x: torch.Tensor, rope: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """Rotary positions. x : (B, H, T, dh), rope from `rope_table`."""
    dh = x.shape[-1]
    cos, sin = rope[0].to(x.dtype), rope[1].to(x.dtype)
    x1, x2 = x[..., : dh // 2], x[..., dh // 2 :]
    return torch.cat([x1 * cos - x2 * sin, x1 * sin + x2 * cos], dim=-1)


class KVCache:
    """Preallocated keys/values of one self-attention layer: (B, H, T_max, dh)."""

    def __init__(self, batch: int, n_heads: int, t_max: int, head_dim: int, device, dtype) -> None:
        self.k = torch.zeros(batch, n_heads, t_max, head_dim, device=device, dtype=dtype)
        self.v = torch.zeros_like(self.k)
        self.length = 0

    def append(self, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        t = k.shape[2]
        if self.length + t > self.k.shape[2]:
            raise ValueError(f"KV cache full ({self.k.shape[2]} positions)")
        self.k[:, :, self.length : self.length + t] = k
        self.v[:, :, self.length : self.length + t] = v
        self.length += t
        return self.k[:, :, : self.length], self.v[:, :, : self.length]


class Attention(nn.Module):
    """Multi-head attention through torch SDPA (flash / memory-efficient kernels where present)."""

    def __init__(self, width: int, n_heads: int, head_dim: int, kv_width: int | None = None,
                 rope: bool = True) -> None:
        super().__init__()
        self.n_heads, self.head_dim, self.rope = n_heads, head_dim, rope
        inner = n_heads * head_dim
        self.q = nn.Linear(width, inner, bias=False)
        self.kv = nn.Linear(kv_width or width, 2 * inner, bias=False)
        self.out = nn.Linear(inner, width, bias=False)

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, t, _ = x.shape
        return x.view(b, t, -1, self.head_dim).transpose(1, 2)  # (B, H, T, dh)

    def kv_of(self, mem: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, v = self.kv(mem).chunk(2, dim=-1)
        return self._heads(k), self._heads(v)

    def forward(self, x: torch.Tensor, *, rope: tuple | None = None, mem: torch.Tensor | None = None,
                mem_kv: tuple | None = None, cache: KVCache | None = None) -> torch.Tensor:
        """Self-attention (causal, rotary) when mem is None and mem_kv is None, else cross-attention.
        With `cache`, x holds only the new positions and attends to everything cached before."""
        q = self._heads(self.q(x))
        if mem is None and mem_kv is None:
            k, v = self.kv_of(x)
            if self.rope:
                q, k = rotary(q, rope), rotary(k, rope)
            if cache is not None:
                if q.shape[2] != 1:
                    raise ValueError("cached attention steps one position at a time")
                k, v = cache.append(k, v)
                causal = False  # one query at the newest position sees every cached key
            else:
                causal = True
        else:
            k, v = mem_kv if mem_kv is not None else self.kv_of(mem)
            causal = False
        y = F.scaled_dot_product_attention(q, k.to(q.dtype), v.to(q.dtype), is_causal=causal)
        b, h, t, dh = y.shape
        return self.out(y.transpose(1, 2).reshape(b, t, h * dh))


class MLP(nn.Module):
    def __init__(self, width: int, ratio: float) -> None:
        super().__init__()
        hidden = int(width * ratio)
        self.fc = nn.Linear(width, hidden)
        self.proj = nn.Linear(hidden, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(F.gelu(self.fc(x)))


class Block(nn.Module):
    """Pre-norm block: causal self-attention (optional), cross-attention to memory, MLP."""

    def __init__(self, width: int, n_heads: int, head_dim: int, mlp_ratio: float, *,
                 self_attn: bool = True, cross: bool = True, kv_width: int | None = None) -> None:
        super().__init__()
        self.n1 = nn.RMSNorm(width) if self_attn else None
        self.attn = Attention(width, n_heads, head_dim) if self_attn else None
        self.n2 = nn.RMSNorm(width) if cross else None
        self.cross = Attention(width, n_heads, head_dim, kv_width=kv_width, rope=False) if cross else None
        self.n3 = nn.RMSNorm(width)
        self.mlp = MLP(width, mlp_ratio)

    def forward(self, x: torch.Tensor, *, rope: tuple | None = None, mem: torch.Tensor | None = None,
                mem_kv: tuple | None = None, cache: KVCache | None = None,
                self_causal: bool = True) -> torch.Tensor:
        if self.attn is not None:
            if self_causal:
                x = x + self.attn(self.n1(x), rope=rope, cache=cache)
            else:  # encoder self-attention: bidirectional, no positions
                h = self.n1(x)
                x = x + self.attn(h, mem=h)
        if self.cross is not None:
            x = x + self.cross(self.n2(x), mem=mem, mem_kv=mem_kv)
        return x + self.mlp(self.n3(x))


def value_features(bins: torch.Tensor, n_freqs: int) -> torch.Tensor:
    """(...) int bins in [0, 1024) -> (..., 2 n_freqs) float32: sin, cos of 2 pi f v, v = bin / 1024,
    f geometric from 1/2 (one half-turn over the range) to 512 (one turn per two bins)."""
    v = bins.to(torch.float64)[..., None] / N_BINS
    f = 0.5 * 1024.0 ** (torch.arange(n_freqs, dtype=torch.float64) / max(1, n_freqs - 1))
    a = 2 * math.pi * v * f
    return torch.cat([a.sin(), a.cos()], dim=-1).to(torch.float32)


def fourier(x: torch.Tensor, n_freqs: int) -> torch.Tensor:
    """(..., C) -> (..., C * (1 + 2 n_freqs)): x, sin(2^i pi x), cos(2^i pi x)."""
    if n_freqs == 0:
        return x
    f = (2.0 ** torch.arange(n_freqs, device=x.device, dtype=x.dtype)) * math.pi
    a = (x[..., None] * f).flatten(-2)
    return torch.cat([x, a.sin(), a.cos()], dim=-1)
