"""The hourglass decoder (Meshtron): levels, shortening and upsampling, the cached step.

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

import torch
import torch.utils.checkpoint
from torch import nn

from seamgpt.tokenizer.tokens import N_BINS
from seamgpt.train.model.configs import DecoderConfig
from seamgpt.train.model.copy_head import CopyHead
from seamgpt.train.model.layers import Block, KVCache, rope_table, value_features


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


class HourglassDecoder(CopyHead, nn.Module):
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
        self._build_copy_head(cfg, w)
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
        -> log-probabilities (B, L, vocab) of the next token: the token head's, or with the copy
        head the mixture's. Without anchors the anchor head is left out (SeamGPT.forward and
        train.generate pass them)."""
        if tokens.shape[1] > self.cfg.max_positions:
            raise ValueError(f"sequence of {tokens.shape[1]} tokens exceeds max_positions {self.cfg.max_positions}")
        x = self._embed(tokens, torch.arange(tokens.shape[1], device=tokens.device))
        h = self.norm(self._level(0, x, mem))
        logits = self._logits(h)
        if not self.cfg.pointer:
            return torch.log_softmax(logits, -1)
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
        """Feed one token per sequence, token : (B,) int64 -> log-probabilities (B, vocab) of the next one (as `forward`).
        A level advances only when its group of k positions below completes."""
        x = self._embed(token[:, None], torch.tensor([cache.t], device=token.device))
        x = self._step_level(0, x, cache)
        t = cache.t
        cache.t += 1
        h = self.norm(x)
        logits = self._logits(h)
        if not self.cfg.pointer:
            return torch.log_softmax(logits[:, 0], -1)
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
