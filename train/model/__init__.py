"""The SeamGPT model: point encoder, length-control embedding, hourglass decoder.

    python -m pytest tests/test_train_model.py -q        # causality / alignment / cache tests (CPU)

Glossary (see ../shared/DESIGN.md): a *segment* is one seam edge written as 6 coordinate
tokens (head y,z,x then tail y,z,x); *R* = seam segments / mesh vertices.

    configs.py    EncoderConfig, DecoderConfig, ModelConfig (imported here: train.model's configs)
    layers.py     rotary positions, attention and its KV cache, the block, Fourier/value features
    encoder.py    the point encoder
    decoder.py    the hourglass decoder (levels, shift-before-shortening, the cached step)
    copy_head.py  the copy and anchor head, one softmax with the token distribution

Parallelism, mixed precision and compilation live in the trainer, not here.
"""

from __future__ import annotations

import torch
from torch import nn

from seamgpt.train.model.configs import DecoderConfig, EncoderConfig, ModelConfig
from seamgpt.train.model.decoder import HourglassDecoder
from seamgpt.train.model.encoder import PointEncoder
from seamgpt.train.model.layers import fourier

__all__ = ["DecoderConfig", "EncoderConfig", "ModelConfig", "SeamGPT", "count_parameters", "inference_activation_bytes"]


class SeamGPT(nn.Module):
    """Point condition + R -> memory; tokens + memory -> next-token logits."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        e, d = cfg.encoder, cfg.decoder
        self.encoder = PointEncoder(e)
        self.latent_proj = nn.Linear(e.latent_dim, d.width)
        self.r_freqs = 8
        self.r_embed = nn.Sequential(
            nn.Linear(1 + 2 * self.r_freqs, d.width), nn.SiLU(), nn.Linear(d.width, d.width * d.n_r_tokens)
        ) if d.n_r_tokens else None
        self.decoder = HourglassDecoder(d)
        self.apply(self._init)
        if e.logvar_init:
            with torch.no_grad():
                self.encoder.moments.bias[e.latent_dim :] = e.logvar_init

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, std=0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Embedding):
            nn.init.normal_(m.weight, std=0.02)

    def memory(self, points: torch.Tensor, r: torch.Tensor, *, sample: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """points : (B, N, 7), r : (B,) -> memory (B, M, W), kl : () mean KL per latent channel.
        `sample` draws the latent from the posterior (training); otherwise its mean."""
        mean, logvar = self.encoder(points)
        z = mean + torch.randn_like(mean) * (0.5 * logvar).exp() if sample else mean
        m32, lv32 = mean.float(), logvar.float()  # the KL in fp32 also under bf16 autocast
        kl = 0.5 * (m32.pow(2) + lv32.exp() - 1.0 - lv32).mean()
        mem = self.latent_proj(z)
        if self.r_embed is not None:
            rf = fourier(r.to(mem.dtype)[:, None], self.r_freqs)  # (B, 1+2f)
            rt = self.r_embed(rf).view(mem.shape[0], self.cfg.decoder.n_r_tokens, -1)
            mem = torch.cat([mem, rt], dim=1)
        return mem, kl

    def forward(self, tokens: torch.Tensor, points: torch.Tensor, r: torch.Tensor, *,
                sample: bool = True, anchors: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """tokens : (B, L) int64, points : (B, N, 7) float32, r : (B,), anchors : (B, K, 4) or None
        (see `anchors`) -> (log-probabilities (B, L, V) of the next token, kl)."""
        mem, kl = self.memory(points, r, sample=sample)
        return self.decoder(tokens, mem, self.anchors(points, anchors)), kl

    def anchors(self, points: torch.Tensor, anchors: torch.Tensor | None = None) -> torch.Tensor | None:
        """What the anchor head points at, (B, K, 4 [+ neighbours]) xyz + valid flag, or None for a
        model without the head: `anchors` as given (train.data pad_anchors of
        tokenizer.vertex_anchors), or without them the condition's vertex points stand in (points
        (B, N, 7), vertex points first; what the trainer and the generator pass is the clean
        vertex set)."""
        d = self.cfg.decoder
        if not d.anchor_pointer:
            return None
        if anchors is not None:
            if anchors.ndim != 3 or anchors.shape[-1] < 4 or anchors.shape[0] != points.shape[0]:
                raise ValueError(f"anchors must be (B={points.shape[0]}, K, 4 [+ neighbours]), got {tuple(anchors.shape)}")
            return anchors
        k = min(self.cfg.encoder.n_vertex_points, d.anchor_max, points.shape[1])
        return points[:, :k, [0, 1, 2, 6]]


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def inference_activation_bytes(cfg: ModelConfig, batch: int = 1, n_tokens: int | None = None) -> int:
    """About the float32 bytes one generation needs beside the weights, from the config alone
    (train.checkpoint refuses a checkpoint over the memory cap with it, before building the
    model): the point condition as sampled on the host, the encoder's activations over every
    point (embedding, the cross-attention block's keys and values, farthest-point distances)
    and over its latents, the decoder's KV caches for `n_tokens` positions (default
    max_positions) at every level, the memory's keys and values in each decoder layer, and
    the logits. An estimate to refuse what cannot fit, not a measurement."""
    e, d = cfg.encoder, cfg.decoder
    n = e.n_points
    d_in = 3 * (1 + 2 * e.n_freqs) + 4
    enc = n * (7 * 8 * 4 + 4 * (d_in + 3 * e.width) + 8) + e.n_latents * e.width * 4 * 8
    t = min(n_tokens or d.max_positions, d.max_positions)
    position_layers = 0
    for i, k in enumerate(d.shortening):
        position_layers += (d.pre[i] + d.post[i]) * t
        t = -(-t // k)
    position_layers += d.mid * t
    hd = d.n_heads * d.head_dim
    kv = position_layers * 2 * hd * 4
    mem_len = e.n_latents + d.n_r_tokens
    cross = d.n_layers * 2 * mem_len * hd * 4
    return int(batch * (enc + kv + cross + 8 * d.vocab_size * 4))
