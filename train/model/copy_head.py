"""The copy and anchor head of the hourglass decoder: one softmax over the token distribution,
the vertices already written in the window and the mesh's own vertices (anchors).

    python -m pytest tests/test_learn.py tests/test_anchor_adjacent.py -q

`CopyHead` is a mixin of `HourglassDecoder`, not a submodule: its parameters stay the decoder's
own (`decoder.ptr_key`, `decoder.anchor_prior`, ...), the names every checkpoint, the shipped
weights among them, was written with.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from seamgpt.tokenizer.tokens import N_BINS, token_order_key
from seamgpt.train.model.configs import DecoderConfig
from seamgpt.train.model.layers import fourier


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
# candidate only while the coordinates written for u are within anchor_match bins of its own,
# so that y, z and x of a pointed-at endpoint come from one vertex. With pointer_order, copies
# and anchors that would break the tokenizer's order (`_order_threshold`) are no candidates.


class CopyHead:
    """The decoder's copy and anchor head; `HourglassDecoder` calls `_build_copy_head` where its
    parameters are made (the order fixes their initial values) and `_mix_pointer` on its logits."""

    cfg: DecoderConfig

    def _build_copy_head(self, cfg: DecoderConfig, w: int) -> None:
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
        key = CopyHead._coord_keys(coords)  # (B, Nv)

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
