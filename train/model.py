"""The SeamGPT model: point encoder, length-control embedding, hourglass decoder.

    python -m pytest tests/test_train_model.py -q        # causality / alignment / cache tests (CPU)

Glossary (see ../shared/DESIGN.md): a *segment* is one seam edge written as 6 coordinate
tokens (head y,z,x then tail y,z,x); *R* = seam segments / mesh vertices.

Decoder levels. Level 0 runs on tokens; level i+1 runs on groups of `shortening[i]` level-i
positions. Before shortening by k, the level-i sequence is shifted right by k-1 (zero pad in
front) so that group g holds level-i positions g*k-k+1 .. g*k: the last position it contains is
the first position it feeds after upsampling (g*k .. g*k+k-1). That is the shift-before-
shortening rule of Hourglass Transformers (Nawrot et al.) / Meshtron, and it keeps every level
causal: the output at position t only depends on tokens <= t. With one token (BOS, or the last
coordinate of the previous segment in a window) before the first coordinate, the level-1 group
g >= 1 is exactly vertex g-1 and the level-2 group h >= 1 is exactly segment h-1.

The flat comparison decoder is the same class with no shortening (`shortening=()`).

Parallelism, mixed precision and compilation live in the trainer, not here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch
import torch.nn.functional as F
import torch.utils.checkpoint
from torch import nn

from seam_extract.options import check_keys, from_mapping
from tokenizer.tokens import N_BINS, VOCAB_SIZE, token_order_key  # tokens 0..N_BINS-1 are coordinate bins, then BOS, EOS, PAD


# ----------------------------------------------------------------------------------- configs


# The defaults are the trained model (the shipped weights' options) at the paper's size; the
# presets (train/config.py) change only the size fields: the point counts, latents, widths, heads,
# depths, Fourier frequencies of the points, mlp_ratio, max_positions and anchor_max. What each
# option brought, and the options measured worse and deleted, is in bench/RESULTS.md.


@dataclass
class EncoderConfig:
    """Point encoder (Hunyuan3D-2 ShapeVAE style)."""

    n_vertex_points: int = 30720
    n_edge_points: int = 30720
    n_latents: int = 3072
    width: int = 1024
    n_heads: int = 16
    n_self_layers: int = 8
    latent_dim: int = 64
    n_freqs: int = 8
    # the log-variance head's bias at init: 0 (std 1) drowns the latent in sampling noise at the
    # start; a low value starts near a deterministic auto-encoder and lets the KL term open it
    logvar_init: float = -6.0

    def __post_init__(self) -> None:
        for name in ("n_vertex_points", "n_edge_points", "n_latents", "width", "n_heads", "latent_dim"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"EncoderConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.n_self_layers < 0 or self.n_freqs < 0:
            raise ValueError("EncoderConfig.n_self_layers and n_freqs must be >= 0")
        if self.width % self.n_heads:
            raise ValueError(f"EncoderConfig.width {self.width} not divisible by n_heads {self.n_heads}")
        if self.n_latents > self.n_vertex_points + self.n_edge_points:
            raise ValueError("EncoderConfig.n_latents must not exceed the number of points")

    @property
    def n_points(self) -> int:
        return self.n_vertex_points + self.n_edge_points


@dataclass
class DecoderConfig:
    """Hourglass decoder. `pre[i]` / `post[i]` layers run at level i before / after the
    shortened levels, `mid` layers at the shortest level. Flat: shortening=(), pre=post=()."""

    width: int = 1536
    n_heads: int = 16
    head_dim: int = 64
    shortening: tuple = (3, 2)
    pre: tuple = (2, 4)
    mid: int = 12
    post: tuple = (4, 2)
    max_positions: int = 36864
    mlp_ratio: float = 4.0
    vocab_size: int = VOCAB_SIZE
    n_r_tokens: int = 1
    n_slots: int = 6  # learned embedding of the coordinate slot (head/tail x y/z/x); 0 disables
    # coordinates as values: sin/cos of the bin value at this many frequencies, with learned
    # projections, added to the input embedding and to the output logits of the 1024 bins (so
    # that bin 500 starts out next to 501); 0 disables
    value_freqs: int = 32
    # copy head: a pointer over the vertices already written in the window, mixed with the token
    # distribution (see `HourglassDecoder` "Copy head"); pointer_dim is its key/query width
    pointer: bool = True
    pointer_dim: int = 64
    # anchor head (needs pointer): the same softmax also points at the mesh's own distinct
    # vertices ("anchors", at their bin centres, passed beside the points: train.data
    # SampleConfig.n_anchors, tokenizer.vertex_anchors), at most anchor_max of them, each
    # spreading its mass over the bins within anchor_radius of its own by a learned Gaussian
    anchor_pointer: bool = True
    anchor_radius: int = 2
    anchor_freqs: int = 10
    anchor_max: int = 8192
    anchor_sigma: float = 0.5  # initial width of the anchor kernel, in bins (learned per coordinate)
    # an anchor stays a candidate for coordinate j of an endpoint only while each coordinate
    # already written for that endpoint is within this many bins of the anchor's (the copy head's
    # exact-prefix rule, with slack)
    anchor_match: int = 1
    # the copy and anchor candidates of an endpoint are only those that keep the tokenizer's
    # order (train/decoding.py): a tail above its head (and above the previous tail under the same
    # head), a head not below the previous head. Every training target keeps it, so this only
    # removes mass from endpoints the tokenizer never writes
    pointer_order: bool = True
    # > 0: each anchor comes with up to this many neighbours (the
    # anchors a mesh edge joins it to, tokenizer.anchor_neighbours), and at a tail's coordinates
    # the neighbours of its head's anchor get a learned score bias per coordinate (every artist
    # seam segment is a mesh edge); 0: off
    anchor_adjacent: int = 12
    anchor_adjacent_init: float = 2.0  # the bias at init, in nats
    # the copy head's score tensors are (B, T, candidates): computed in chunks of this many
    # positions (recomputed in the backward pass) so that paper-length windows fit in memory
    pointer_chunk: int = 2048

    def __post_init__(self) -> None:
        self.shortening = tuple(int(k) for k in self.shortening)
        self.pre = tuple(int(n) for n in self.pre)
        self.post = tuple(int(n) for n in self.post)
        if not (len(self.pre) == len(self.post) == len(self.shortening)):
            raise ValueError("DecoderConfig: pre, post and shortening must have one entry per level")
        if any(k < 2 for k in self.shortening):
            raise ValueError(f"DecoderConfig.shortening factors must be >= 2, got {self.shortening}")
        if any(n < 0 for n in self.pre + self.post) or self.mid < 1:
            raise ValueError("DecoderConfig: layer counts must be >= 0 and mid >= 1")
        for name in ("width", "n_heads", "head_dim", "max_positions", "vocab_size"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"DecoderConfig.{name} must be > 0")
        if self.head_dim % 2:
            raise ValueError("DecoderConfig.head_dim must be even (rotary positions)")
        if self.n_r_tokens < 0 or self.mlp_ratio <= 0 or self.n_slots < 0:
            raise ValueError("DecoderConfig: n_r_tokens >= 0, mlp_ratio > 0, n_slots >= 0")
        self.pointer = bool(self.pointer)
        if self.value_freqs < 0 or self.pointer_dim < 1:
            raise ValueError("DecoderConfig: value_freqs >= 0 and pointer_dim >= 1")
        self.anchor_pointer = bool(self.anchor_pointer)
        if self.anchor_pointer and not self.pointer:
            raise ValueError("DecoderConfig.anchor_pointer needs pointer")
        if self.anchor_radius < 0 or self.anchor_freqs < 0 or self.anchor_max < 1:
            raise ValueError("DecoderConfig: anchor_radius >= 0, anchor_freqs >= 0, anchor_max >= 1")
        if self.anchor_adjacent < 0 or (self.anchor_adjacent and not self.anchor_pointer):
            raise ValueError("DecoderConfig.anchor_adjacent >= 0, and > 0 only with anchor_pointer")
        if self.anchor_match < 0 or self.pointer_chunk < 1 or not self.anchor_sigma > 0:
            raise ValueError("DecoderConfig: anchor_match >= 0, pointer_chunk >= 1 and anchor_sigma > 0")
        if self.pointer and (self.vocab_size < N_BINS + 1 or self.n_slots not in (0, 6)):
            raise ValueError("DecoderConfig.pointer needs the coordinate vocabulary (1024 bins first)")

    @property
    def n_layers(self) -> int:
        return sum(self.pre) + self.mid + sum(self.post)

    @property
    def group(self) -> int:
        """Tokens per position of the shortest level (6 for the paper's (3, 2))."""
        return math.prod(self.shortening) if self.shortening else 1


@dataclass
class ModelConfig:
    name: str = "paper"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)

    def __post_init__(self) -> None:
        if isinstance(self.encoder, dict):
            self.encoder = from_mapping(EncoderConfig, self.encoder, "model config encoder")
        if isinstance(self.decoder, dict):
            self.decoder = from_mapping(DecoderConfig, self.decoder, "model config decoder")

    def to_dict(self) -> dict:
        d = asdict(self)
        for key in ("shortening", "pre", "post"):
            d["decoder"][key] = list(d["decoder"][key])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        check_keys(d, ("name", "encoder", "decoder"), "model config")
        return cls(name=d.get("name", "custom"), encoder=dict(d["encoder"]), decoder=dict(d["decoder"]))


# ------------------------------------------------------------------------------ building blocks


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


# ---------------------------------------------------------------------------------- point encoder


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


# ---------------------------------------------------------------------------------------- decoder


class LevelCache:
    """Generation state of one hourglass level: KV caches of its layers, the last k inputs to the
    shortening (the shift's zero pad at the start) and the upsampled output of the current group."""

    def __init__(self, pre: list, post: list, hist: torch.Tensor | None, up: torch.Tensor | None) -> None:
        self.pre, self.post, self.hist, self.up = pre, post, hist, up
        self.pos = 0


class DecoderCache:
    """Per-level caches plus the cross-attention keys/values of the memory (computed once)."""

    def __init__(self, levels: list[LevelCache], mid: list, mem_kv: dict) -> None:
        self.levels, self.mid, self.mem_kv = levels, mid, mem_kv
        self.t = 0

    def select(self, rows: torch.Tensor) -> None:
        """Row i of every per-sequence state becomes old row rows[i], in place (beam search:
        rows (B,) int64 parent indices). Rows must share the memory and anchors they were
        built from (beams of one sample), which are therefore left as they are."""
        def take(x: torch.Tensor | None, length: int | None = None) -> None:
            if x is None:
                return
            if length is None:
                x.copy_(x[rows])
            elif length:
                x[:, :, :length] = x[rows, :, :length]

        for lv in self.levels:
            for kvc in lv.pre + lv.post:
                take(kvc.k, kvc.length), take(kvc.v, kvc.length)
            take(lv.hist), take(lv.up)
        for kvc in self.mid:
            take(kvc.k, kvc.length), take(kvc.v, kvc.length)
        for name in ("tokens", "ptr_keys", "ptr_coords"):
            take(getattr(self, name, None))


class HourglassDecoder(nn.Module):
    def __init__(self, cfg: DecoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.width

        def blocks(n: int) -> nn.ModuleList:
            return nn.ModuleList(Block(w, cfg.n_heads, cfg.head_dim, cfg.mlp_ratio) for _ in range(n))

        self.embed = nn.Embedding(cfg.vocab_size, w)
        if cfg.value_freqs:
            self.register_buffer("value_basis", value_features(torch.arange(N_BINS), cfg.value_freqs), persistent=False)
            self.value_in = nn.Linear(2 * cfg.value_freqs, w, bias=False)
            self.value_out = nn.Linear(w, 2 * cfg.value_freqs, bias=False)
        if cfg.pointer:
            f = 2 * cfg.value_freqs if cfg.value_freqs else w
            self.ptr_key = nn.Sequential(nn.Linear(3 * f + 1, w), nn.GELU(), nn.Linear(w, cfg.pointer_dim))
            self.ptr_query = nn.Linear(w, cfg.pointer_dim, bias=False)
            self.ptr_null = nn.Linear(w, 1)  # score of "do not copy": the token distribution's share
        if cfg.anchor_pointer:
            self.anchor_key = nn.Sequential(nn.Linear(3 * (1 + 2 * cfg.anchor_freqs), w), nn.GELU(),
                                            nn.Linear(w, cfg.pointer_dim))
            self.anchor_log_sigma = nn.Parameter(torch.full((3,), math.log(cfg.anchor_sigma)))  # per coordinate, in bins
            # geometric prior of the anchor scores, per slot (log scales): an endpoint lies near the
            # one written before it (the segment's head for a tail, the previous head for a head),
            # and on the coordinates already written for it (see `_anchor_prior`)
            self.anchor_prior = nn.Parameter(torch.tensor([[math.log(20.0)] * 6, [math.log(1000.0)] * 6]))
            if cfg.anchor_adjacent:  # per tail coordinate y, z, x
                self.anchor_adj_bias = nn.Parameter(torch.full((3,), float(cfg.anchor_adjacent_init)))
        # Which coordinate a token is (head y/z/x, tail y/z/x) is a function of its position alone,
        # because sequences and windows start one token before a segment: slot = (p - 1) mod 6.
        # Rotary positions are relative, so the model gets the slot explicitly (as MeshGPT-style
        # decoders do); it depends on the position only, so causality is untouched.
        self.slot = nn.Embedding(cfg.n_slots, w) if cfg.n_slots else None
        self.pre = nn.ModuleList(blocks(n) for n in cfg.pre)
        self.mid = blocks(cfg.mid)
        self.post = nn.ModuleList(blocks(n) for n in cfg.post)
        self.shorten = nn.ModuleList(nn.Linear(k * w, w) for k in cfg.shortening)
        self.upsample = nn.ModuleList(nn.Linear(w, k * w) for k in cfg.shortening)
        self.norm = nn.RMSNorm(w)
        self.head = nn.Linear(w, cfg.vocab_size, bias=False)

    # -- full (training) forward -------------------------------------------------------------
    def forward(self, tokens: torch.Tensor, mem: torch.Tensor, anchors: torch.Tensor | None = None) -> torch.Tensor:
        """tokens : (B, L) int64, mem : (B, M, W), anchors : (B, K, 4) (xyz, vertex flag) or None
        -> logits (B, L, vocab); with the copy head, log-probabilities of the mixture. Without
        anchors the anchor head is left out (SeamGPT.forward and train.generate pass them)."""
        if tokens.shape[1] > self.cfg.max_positions:
            raise ValueError(f"sequence of {tokens.shape[1]} tokens exceeds max_positions {self.cfg.max_positions}")
        x = self._embed(tokens, torch.arange(tokens.shape[1], device=tokens.device))
        h = self.norm(self._level(0, x, mem))
        logits = self._logits(h)
        if not self.cfg.pointer:
            return logits
        vkeys, akeys = self._vertex_keys(tokens), self._anchor_keys(anchors)
        n, c = h.shape[1], self.cfg.pointer_chunk
        if n <= c:
            return self._mix_pointer(logits, h, tokens, vkeys, 0, akeys)
        # chunks of positions; under autograd each chunk's scores are recomputed in the backward
        # pass instead of kept (exact: the mixture of a position reads nothing of other chunks)
        grad = torch.is_grad_enabled()
        out = []
        for t0 in range(0, n, c):
            args = (logits[:, t0 : t0 + c], h[:, t0 : t0 + c], tokens, vkeys, t0, akeys)
            if grad:
                out.append(torch.utils.checkpoint.checkpoint(self._mix_pointer, *args, use_reentrant=False))
            else:
                out.append(self._mix_pointer(*args))
        return torch.cat(out, dim=1)

    def _coord_values(self, tokens: torch.Tensor) -> torch.Tensor:
        """(...) int64 -> (..., 2F) value features; zero for the special tokens."""
        is_coord = (tokens < N_BINS)[..., None]
        return self.value_basis[tokens.clamp(0, N_BINS - 1)] * is_coord

    def _embed(self, tokens: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        x = self.embed(tokens)
        if self.cfg.value_freqs:
            x = x + self.value_in(self._coord_values(tokens).to(x.dtype))
        if self.slot is not None:
            x = x + self.slot((pos - 1) % self.cfg.n_slots)
        return x

    def _logits(self, h: torch.Tensor) -> torch.Tensor:
        """Token logits (B, T, V) of normed hidden states h (B, T, W)."""
        logits = self.head(h)
        if self.cfg.value_freqs:
            coord = self.value_out(h) @ self.value_basis.to(h.dtype).T  # (B, T, 1024)
            logits = torch.cat([logits[..., :N_BINS] + coord, logits[..., N_BINS:]], dim=-1)
        return logits

    # -- copy head ---------------------------------------------------------------------------
    # The hidden state at position t predicts token t+1: coordinate j = t mod 3 of endpoint
    # u = t // 3 of the window (vertex u = tokens 3u+1 .. 3u+3). Its candidates are the window's
    # complete vertices v < u whose first j coordinates equal the j already written for u, plus
    # a "null" candidate. A softmax over them gives pi; the next-token distribution is
    #     p(tok) = pi_null * softmax(logits)(tok) + sum_v pi_v [coordinate j of v == tok],
    # a proper distribution over the vocabulary, so the loss, the order mask and the sampler
    # work on it unchanged (it is returned as log-probabilities in place of logits). Everything
    # it reads is at positions <= t: causality holds, and the cached step computes the same sum.
    # Anchors join the same softmax: the mesh's vertices (at their bin centres), each spreading
    # its share over the bins near its coordinate j by a narrow learned kernel; an anchor stays a
    # candidate only while the coordinates
    # written for u are within anchor_match bins of its own, so that y, z and x of a pointed-at
    # endpoint come from one vertex. With pointer_order, copies and anchors that would break the
    # tokenizer's order (`_order_threshold`) are no candidates either.
    def _vertex_keys(self, tokens: torch.Tensor, v0: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys of vertices from their coordinates: tokens (B, L) (positions 3*v0 .. 3*v0+L-1) ->
        (keys (B, Nv, P), coords (B, Nv, 3) int64 with -1 for a vertex that is not 3 coordinates)."""
        b, length = tokens.shape
        nv = max(0, (length - 1) // 3)
        c = tokens[:, 1 : 1 + 3 * nv].reshape(b, nv, 3)
        ok = (c < N_BINS).all(-1)
        if self.cfg.value_freqs:
            f = self._coord_values(c).flatten(-2)  # (B, Nv, 3 * 2F)
        else:
            f = self.embed(c.clamp(0, N_BINS - 1)).flatten(-2)
        parity = ((torch.arange(nv, device=tokens.device) + v0) % 2).to(f.dtype)  # head (0) or tail (1)
        f = torch.cat([f, parity[None, :, None].expand(b, nv, 1)], dim=-1)
        keys = self.ptr_key(f.to(self.ptr_query.weight.dtype))
        return keys, torch.where(ok[..., None], c, torch.full_like(c, -1))

    def _anchor_keys(self, anchors: torch.Tensor | None):
        """anchors (B, K, 4 [+ D]) -> (keys (B, K, P), bins (B, K, 3) int64 in token order y, z, x,
        valid (B, K) bool, adjacency or None), or None (no anchors, or a model without the anchor
        head). Adjacency, for a model with anchor_adjacent and anchors with neighbour columns:
        (neighbours (B, K, D') int64, -1 for none, one that is at least anchor_max (a dropped
        anchor) counting as none; the anchors' vertex keys sorted (B, K), invalid ones -2; the
        order that sorts them (B, K)), built once per anchor set (the cache keeps it)."""
        if anchors is None or not self.cfg.anchor_pointer:
            return None
        if anchors.ndim != 3 or anchors.shape[-1] < 4:
            raise ValueError(f"anchors must be (B, K, 4 [+ neighbours]), got {tuple(anchors.shape)}")
        a = anchors[:, : self.cfg.anchor_max]
        xyz = a[..., :3]
        keys = self.anchor_key(fourier(xyz, self.cfg.anchor_freqs).to(self.ptr_query.weight.dtype))
        bins = torch.floor((xyz.double() + 1.0) * (N_BINS / 2)).clamp(0, N_BINS - 1).long()[..., [1, 2, 0]]
        valid = a[..., 3] > 0.5
        adj = None
        if self.cfg.anchor_adjacent and a.shape[-1] > 4:
            nbr = a[..., 4 : 4 + self.cfg.anchor_adjacent].round().long()
            nbr = torch.where((nbr >= 0) & (nbr < a.shape[1]), nbr, torch.full_like(nbr, -1))
            akey = torch.where(valid, self._coord_keys(bins), torch.full_like(bins[..., 0], -2, dtype=torch.int32))
            adj = (nbr, *akey.sort(-1))
        return keys, bins, valid, adj

    def _mix_pointer(self, logits: torch.Tensor, h: torch.Tensor, tokens: torch.Tensor,
                     vkeys: tuple[torch.Tensor, torch.Tensor], t0: int, akeys=None) -> torch.Tensor:
        """Log-probabilities (B, T, V) of the mixture, for hidden states h (B, T, W) at positions
        t0 .. t0+T-1; tokens (B, >= t0+T) holds every input token up to the last of them."""
        keys, coords = vkeys
        b, tq, _ = h.shape
        nv = coords.shape[1]
        t = torch.arange(t0, t0 + tq, device=h.device)
        u, j = t // 3, t % 3  # (T,)
        # the coordinates written so far for endpoint u (at positions 3u+1 .. 3u+j <= t)
        cur = torch.stack([tokens[:, (3 * u + 1 + i).clamp(max=tokens.shape[1] - 1)] for i in range(2)], -1)  # (B, T, 2)
        v = torch.arange(nv, device=h.device)
        ok = (coords[:, None, :, 0] >= 0) & (v[None, None, :] < u[None, :, None])  # (B, T, Nv)
        for i in range(2):
            ok = ok & ((j[None, :, None] <= i) | (coords[:, None, :, i] == cur[:, :, None, i]))
        if self.cfg.pointer_order:
            thr = self._order_threshold(coords, u)  # (B, T)
            ok = ok & (self._candidate_keys(coords, cur, j) >= thr[..., None])
        dt = torch.promote_types(h.dtype, torch.float32)  # fp32 under bf16 autocast, fp64 in tests
        q = self.ptr_query(h).to(dt)
        scores = q @ keys.to(dt).transpose(1, 2) / math.sqrt(self.cfg.pointer_dim)  # (B, T, Nv)
        scores = scores.masked_fill(~ok, float("-inf"))
        null = self.ptr_null(h).to(dt)  # (B, T, 1)
        parts = [null, scores]
        if akeys is not None:
            ak, abins, avalid, adj = akeys
            ascores = q @ ak.to(dt).transpose(1, 2) / math.sqrt(self.cfg.pointer_dim)  # (B, T, K)
            ascores = ascores + self._anchor_prior(abins, coords, cur, t)
            if adj is not None:
                idx, bias = self._anchor_adjacency(*adj, coords, t)
                ascores = ascores.scatter_add(-1, idx, bias.to(dt))
            aok = avalid[:, None, :]
            for i in range(2):
                near = (abins[:, None, :, i] - cur[:, :, None, i]).abs() <= self.cfg.anchor_match
                aok = aok & ((j[None, :, None] <= i) | near)
            if self.cfg.pointer_order:
                aok = aok & (self._candidate_keys(abins, cur, j) >= thr[..., None])
            parts.append(ascores.masked_fill(~aok, float("-inf")))
        pi = torch.softmax(torch.cat(parts, dim=-1), dim=-1)
        target = torch.gather(coords.transpose(1, 2), 1, j[None, :, None].expand(b, tq, nv)).clamp(min=0)
        ptr = torch.zeros(b, tq, logits.shape[-1], device=h.device, dtype=dt)
        ptr = ptr.scatter_add(-1, target, pi[..., 1 : 1 + nv])
        if akeys is not None:
            ptr = ptr + self._anchor_mass(pi[..., 1 + nv :], abins, j)
        # log(ptr) where it has mass; the clamp keeps the gradient of the empty entries at 0
        lp_ptr = torch.where(ptr > 0, ptr.clamp_min(1e-38).log(), torch.full_like(ptr, float("-inf")))
        lp_gen = torch.log_softmax(logits.to(dt), dim=-1) + pi[..., :1].clamp_min(1e-38).log()
        return torch.logaddexp(lp_gen, lp_ptr)

    @staticmethod
    def _candidate_keys(cand: torch.Tensor, cur: torch.Tensor, j: torch.Tensor) -> torch.Tensor:
        """Vertex keys (`token_order_key`, int32; the tokenizer's order) of the endpoint that
        each candidate would complete: the coordinates already written for it (cur (B, T, 2),
        coordinates < j) and the candidate's own from j on. cand (B, K, 3) in y, z, x order,
        j (T,) -> (B, T, K)."""
        c = cand.to(torch.int32)[:, None]  # (B, 1, K, 3)
        w = cur.to(torch.int32)[:, :, None]  # (B, T, 1, 2)
        jj = j[None, :, None]
        y = torch.where(jj > 0, w[..., 0], c[..., 0])
        z = torch.where(jj > 1, w[..., 1], c[..., 1])
        return token_order_key(y, z, c[..., 2])

    @staticmethod
    def _coord_keys(coords: torch.Tensor) -> torch.Tensor:
        """Vertex keys (`token_order_key`, int32) of bins (..., 3) in token order y, z, x; -1 where
        the vertex is not complete (its bins -1)."""
        c = coords.to(torch.int32)
        return torch.where(c[..., 0] >= 0, token_order_key(c[..., 0], c[..., 1], c[..., 2]), torch.full_like(c[..., 0], -1))

    @staticmethod
    def _order_threshold(coords: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """(B, T) smallest vertex key endpoint u(t) may take under the tokenizer's order: a tail
        (u odd) above its head u-1, and above the previous tail u-2 when head u-3 equals u-1; a
        head (u even) not below the previous head u-2. A reference outside the window (or
        incomplete) gives no bound (0). coords (B, Nv, 3) complete window vertices (-1 if not)."""
        b, nv = coords.shape[:2]
        key = HourglassDecoder._coord_keys(coords)  # (B, Nv)

        def at(i: torch.Tensor) -> torch.Tensor:  # key of vertex i (T,) per sequence, -1 if none
            if nv == 0:
                return torch.full((b, len(i)), -1, dtype=torch.int32, device=coords.device)
            k = torch.gather(key, 1, i.clamp(0, nv - 1)[None].expand(b, -1))
            return torch.where((i >= 0)[None] & (i < nv)[None], k, torch.full_like(k, -1))

        tail = (u % 2 == 1)[None]
        head_k, prev2, prev3 = at(u - 1), at(u - 2), at(u - 3)
        tail_thr = torch.where(head_k >= 0, head_k + 1, 0)
        tail_thr = torch.where((prev3 >= 0) & (prev3 == head_k) & (prev2 >= 0),
                               torch.maximum(tail_thr, prev2 + 1), tail_thr)
        head_thr = torch.where(prev2 >= 0, prev2, 0)
        return torch.where(tail, tail_thr, head_thr)

    def _run(self, layers: nn.ModuleList, x: torch.Tensor, mem: torch.Tensor) -> torch.Tensor:
        if len(layers) == 0:
            return x
        rope = rope_table(torch.arange(x.shape[1], device=x.device), self.cfg.head_dim)
        for blk in layers:
            x = blk(x, rope=rope, mem=mem)
        return x

    def _level(self, i: int, x: torch.Tensor, mem: torch.Tensor) -> torch.Tensor:
        if i == len(self.cfg.shortening):
            return self._run(self.mid, x, mem)
        x = self._run(self.pre[i], x, mem)
        b, length, w = x.shape
        k = self.cfg.shortening[i]
        n = -(-length // k)
        # shift right by k-1 (zeros in front), so group g = positions g*k-k+1 .. g*k
        shifted = torch.cat([x.new_zeros(b, k - 1, w), x], dim=1)[:, : n * k]
        if shifted.shape[1] < n * k:
            shifted = torch.cat([shifted, x.new_zeros(b, n * k - shifted.shape[1], w)], dim=1)
        short = self.shorten[i](shifted.reshape(b, n, k * w)).to(x.dtype)  # fp32 residual under autocast
        y = self._level(i + 1, short, mem)  # (B, n, W)
        x = x + self.upsample[i](y).reshape(b, n * k, w)[:, :length]
        return self._run(self.post[i], x, mem)

    def _anchor_prior(self, abins: torch.Tensor, coords: torch.Tensor, cur: torch.Tensor,
                      t: torch.Tensor) -> torch.Tensor:
        """(B, T, K) score bias: -a_s |anchor - reference|^2 - b_s sum_{i<j} (anchor_i - written_i)^2
        in the normalised frame, s = t mod 6 the slot of the target. The reference is the endpoint
        before (vertex u-1 for a tail, u-2 for a head; none for the first head); everything it
        reads is at positions <= t."""
        b, nv = coords.shape[:2]
        slot, u, j = t % 6, t // 3, t % 3
        ref_i = torch.where(slot >= 3, u - 1, u - 2)  # (T,)
        ref = torch.gather(coords, 1, ref_i.clamp(0, max(nv - 1, 0))[None, :, None].expand(b, -1, 3)) if nv else \
            torch.full((b, len(t), 3), -1, dtype=torch.long, device=t.device)
        has_ref = (ref_i >= 0)[None, :] & (ref[..., 0] >= 0)  # (B, T)
        a = abins.to(self.anchor_prior.dtype)  # bins are exact in fp32
        diff = (a[:, None, :, :] - ref[:, :, None, :].to(a.dtype)) / (N_BINS / 2)  # (B, T, K, 3)
        d_ref = diff.pow(2).sum(-1) * has_ref[..., None]
        d_pre = torch.zeros_like(d_ref)
        for i in range(2):
            di = (a[:, None, :, i] - cur[:, :, None, i].to(a.dtype)) / (N_BINS / 2)
            d_pre = d_pre + di.pow(2) * (j > i)[None, :, None]
        w = self.anchor_prior.exp()[:, slot]  # (2, T)
        return -(w[0][None, :, None] * d_ref + w[1][None, :, None] * d_pre)

    def _anchor_adjacency(self, nbr: torch.Tensor, sorted_key: torch.Tensor, order: torch.Tensor, coords: torch.Tensor,
                          t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The anchor score bias as (indices (B, T, D), values (B, T, D)) to scatter-add onto the
        (B, T, K) scores: anchor_adj_bias[j] on the anchors that neighbour the head's anchor where
        the target is coordinate j of a tail (slot 3 + j) and the head (vertex u-1, complete in
        the window) is an anchor; value 0 (at index 0) elsewhere. Reads only the head, at
        positions < t. Neighbours of one anchor are distinct, so no index gets two biases."""
        b, nv = coords.shape[:2]
        k, deg = nbr.shape[1], nbr.shape[2]
        u, slot = t // 3, t % 6
        tail = (slot >= 3) & (u >= 1)  # (T,)
        if nv == 0 or not bool(tail.any()):
            z = torch.zeros(b, len(t), 1, device=t.device, dtype=torch.long)
            return z, torch.zeros(b, len(t), 1, device=t.device, dtype=self.anchor_adj_bias.dtype)
        # the head's anchor: its key looked up among the anchors' (sorted once; bins are distinct)
        head = (u - 1).clamp(0, nv - 1)[None].expand(b, -1)
        hkey = torch.gather(self._coord_keys(coords), 1, head).contiguous()  # (B, T)
        pos = torch.searchsorted(sorted_key, hkey).clamp(max=k - 1)
        has = (torch.gather(sorted_key, 1, pos) == hkey) & (hkey >= 0) & tail[None, :]  # (B, T)
        hidx = torch.gather(order, 1, pos)  # (B, T)
        nb = torch.gather(nbr, 1, hidx[..., None].expand(b, -1, deg))  # (B, T, D)
        live = has[..., None] & (nb >= 0)  # (B, T, D)
        bias = self.anchor_adj_bias[t % 3][None, :, None] * live.to(self.anchor_adj_bias.dtype)
        return nb.clamp(min=0), bias

    def _anchor_mass(self, pi_a: torch.Tensor, abins: torch.Tensor, j: torch.Tensor) -> torch.Tensor:
        """Anchor shares pi_a (B, T, K) spread over the bins around each anchor's coordinate j(t):
        (B, T, V). Each anchor's kernel is a discrete Gaussian over the bins within anchor_radius,
        renormalised where it meets the ends of the range, so each row sums to its anchor share
        and the mixture stays a distribution. The kernel is one per coordinate, so the spread is
        a scatter of the shares onto their anchors' bins (divided by the kernel's in-range sum at
        that bin) followed by a 1-D convolution over the bins (shifted adds): O(B T (K + V R)), not the
        O(B T K V) of a (K, V) spread matrix."""
        b, tq, k = pi_a.shape
        rad = self.cfg.anchor_radius
        d = torch.arange(-rad, rad + 1, device=pi_a.device)
        out = torch.zeros(b, tq, self.cfg.vocab_size, device=pi_a.device, dtype=pi_a.dtype)
        for jj in range(3):
            rows = (j == jj).nonzero()[:, 0]
            if len(rows) == 0:
                continue
            sigma = self.anchor_log_sigma[jj].to(pi_a.dtype).exp()
            w = torch.exp(-0.5 * (d.to(pi_a.dtype) / sigma) ** 2)  # (2R+1,)
            pos = torch.arange(N_BINS, device=pi_a.device)[:, None] + d  # (V, 2R+1)
            inside = ((pos >= 0) & (pos < N_BINS)).to(pi_a.dtype) @ w  # (V,) in-range kernel sum per bin
            share = pi_a[:, rows] / inside[abins[..., jj]][:, None, :]  # (B, Tr, K)
            idx = abins[:, None, :, jj].expand(b, len(rows), k)
            exact = torch.zeros(b, len(rows), N_BINS, device=pi_a.device, dtype=pi_a.dtype).scatter_add(-1, idx, share)
            # out[v] = sum_d exact[v - d] w(d): 2R+1 shifted multiply-adds (a conv1d of one
            # channel costs ~40% of a tiny training step in its CPU backward pass)
            padded = F.pad(exact, (rad, rad))
            spread = sum(w[2 * rad - k] * padded[..., k : k + N_BINS] for k in range(2 * rad + 1))
            out[:, rows, :N_BINS] = spread
        return out

    # -- cached (generation) step ------------------------------------------------------------
    def new_cache(self, mem: torch.Tensor, max_len: int, anchors: torch.Tensor | None = None) -> DecoderCache:
        """Empty generation state for sequences of at most `max_len` tokens (anchors: as in forward)."""
        b, dev, dt = mem.shape[0], mem.device, mem.dtype
        c = self.cfg

        def kv(n_layers: int, t_max: int) -> list:
            return [KVCache(b, c.n_heads, t_max, c.head_dim, dev, dt) for _ in range(n_layers)]

        levels, t_max = [], max_len
        for i, k in enumerate(c.shortening):
            # the residual stream stays in the weights' dtype under autocast (fp32 + bf16 -> fp32)
            hist = torch.zeros(b, k, c.width, device=dev, dtype=self.embed.weight.dtype)
            levels.append(LevelCache(kv(c.pre[i], t_max), kv(c.post[i], t_max), hist, None))
            t_max = -(-t_max // k)
        mem_kv = {}
        for blk in self.modules():
            if isinstance(blk, Block) and blk.cross is not None:
                mem_kv[id(blk)] = blk.cross.kv_of(mem)
        cache = DecoderCache(levels, kv(c.mid, t_max), mem_kv)
        if c.pointer:
            nv = max(1, max_len // 3)
            cache.tokens = torch.zeros(b, max_len, dtype=torch.long, device=dev)
            cache.ptr_keys = torch.zeros(b, nv, c.pointer_dim, device=dev, dtype=self.ptr_query.weight.dtype)
            cache.ptr_coords = torch.full((b, nv, 3), -1, dtype=torch.long, device=dev)
            cache.anchor_kv = self._anchor_keys(anchors)
        return cache

    def step(self, token: torch.Tensor, cache: DecoderCache) -> torch.Tensor:
        """Feed one token per sequence, token : (B,) int64 -> logits (B, vocab) of the next one.
        A level advances only when its group of k positions below completes."""
        x = self._embed(token[:, None], torch.tensor([cache.t], device=token.device))
        x = self._step_level(0, x, cache)
        t = cache.t
        cache.t += 1
        h = self.norm(x)
        logits = self._logits(h)
        if not self.cfg.pointer:
            return logits[:, 0]
        cache.tokens[:, t] = token
        if t >= 3 and t % 3 == 0:  # vertex t//3 - 1 (tokens t-2 .. t) is complete: key it once
            k, c = self._vertex_keys(cache.tokens[:, t - 3 : t + 1], t // 3 - 1)
            cache.ptr_keys[:, t // 3 - 1], cache.ptr_coords[:, t // 3 - 1] = k[:, 0], c[:, 0]
        nv = t // 3
        vk = (cache.ptr_keys[:, :nv], cache.ptr_coords[:, :nv])
        return self._mix_pointer(logits, h, cache.tokens[:, : t + 1], vk, t, cache.anchor_kv)[:, 0]

    def _step_run(self, layers: nn.ModuleList, caches: list, x: torch.Tensor, p: int,
                  cache: DecoderCache) -> torch.Tensor:
        if len(layers) == 0:
            return x
        rope = rope_table(torch.tensor([p], device=x.device), self.cfg.head_dim)
        for blk, kvc in zip(layers, caches):
            x = blk(x, rope=rope, mem_kv=cache.mem_kv[id(blk)], cache=kvc)
        return x

    def _step_level(self, i: int, x: torch.Tensor, cache: DecoderCache) -> torch.Tensor:
        if i == len(self.cfg.shortening):
            p = cache.mid[0].length if cache.mid else 0
            return self._step_run(self.mid, cache.mid, x, p, cache)
        lv = cache.levels[i]
        p = lv.pos
        x = self._step_run(self.pre[i], lv.pre, x, p, cache)
        k = self.cfg.shortening[i]
        lv.hist = torch.cat([lv.hist[:, 1:], x.to(lv.hist.dtype)], dim=1)  # level-i positions p-k+1 .. p
        if p % k == 0:
            b, _, w = x.shape
            short = self.shorten[i](lv.hist.reshape(b, 1, k * w)).to(lv.hist.dtype)
            y = self._step_level(i + 1, short, cache)
            lv.up = self.upsample[i](y).reshape(b, k, w)
        x = x + lv.up[:, p % k : p % k + 1]
        x = self._step_run(self.post[i], lv.post, x, p, cache)
        lv.pos += 1
        return x


# ------------------------------------------------------------------------------------ full model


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
        (see `anchors`) -> (logits (B, L, V), kl)."""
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
