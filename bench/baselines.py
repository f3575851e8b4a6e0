"""Counting baselines the model must beat, fitted on a training split and scored per token.

    python bench/bench_learn.py --config tiny --data data_out --steps 300    # model vs these, same run

Both score the targets of a token sequence ([BOS, 6 coordinates per segment, EOS]): target p
(1 <= p < n) is token p, and its slot is (p - 1) mod 6 (head y, z, x, tail y, z, x; EOS only
ever stands at slot 0, a segment boundary).

- `OffsetBaseline`: each coordinate from a per-slot histogram of its offset to the same
  coordinate one endpoint earlier (the segment's head for a tail coordinate, the previous
  segment's head for a head coordinate), with 10% of a per-slot unigram mixed in; EOS at a
  segment boundary with its training frequency there.
- `CopyBaseline`: mixes into that a copy of an earlier vertex of the sequence whose already
  written coordinates match the endpoint's known prefix (uniform over the distinct matching
  vertices), with one mixing weight per slot fitted by likelihood on the training split. Most
  heads are an earlier segment's tail, so this is what a decoder gets from copying alone.
"""

from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np

from seamgpt.tokenizer import EOS, N_BINS

SLOT_NAMES = ("y1", "z1", "x1", "y2", "z2", "x2")
_UNIGRAM_MIX = 0.1
_ALPHA = 0.01  # add-alpha smoothing of the histograms (every bin keeps a finite probability)


def _check(seq: np.ndarray, where: str) -> np.ndarray:
    s = np.asarray(seq, dtype=np.int64).reshape(-1)
    if len(s) < 2:
        raise ValueError(f"{where}: a sequence needs BOS and at least one target, got {len(s)} tokens")
    return s


class OffsetBaseline:
    name = "offset"

    def __init__(self) -> None:
        self.offset_hist = np.zeros((6, 2 * N_BINS - 1))  # offset d + N_BINS - 1
        self.unigram = np.zeros((6, N_BINS))
        self.p_eos = 0.0
        self._fitted = False

    @staticmethod
    def _reference(s: np.ndarray, p: int) -> int | None:
        """Token the target at p is an offset from: the same coordinate one endpoint earlier."""
        slot = (p - 1) % 6
        ref = p - 3 if slot >= 3 else p - 6
        if ref < 1 or s[ref] >= N_BINS:
            return None
        return int(s[ref])

    def fit(self, seqs) -> "OffsetBaseline":
        boundaries = eos = 0
        for i, seq in enumerate(seqs):
            s = _check(seq, f"train sequence {i}")
            for p in range(1, len(s)):
                slot, tok = (p - 1) % 6, int(s[p])
                if slot == 0:
                    boundaries += 1
                if tok == EOS:
                    eos += 1
                    continue
                if tok >= N_BINS:
                    continue
                self.unigram[slot, tok] += 1
                ref = self._reference(s, p)
                if ref is not None:
                    self.offset_hist[slot, tok - ref + N_BINS - 1] += 1
        self.unigram = (self.unigram + _ALPHA) / (self.unigram + _ALPHA).sum(1, keepdims=True)
        self.offset_hist = self.offset_hist + _ALPHA
        self.p_eos = eos / max(boundaries, 1)
        self.p_eos = float(np.clip(self.p_eos, 1e-6, 1 - 1e-6))
        self._fitted = True
        return self

    def coord_dist(self, s: np.ndarray, p: int) -> np.ndarray:
        """(N_BINS,) probabilities of the coordinate at target p, given it is a coordinate."""
        slot = (p - 1) % 6
        uni = self.unigram[slot]
        ref = self._reference(s, p)
        if ref is None:
            return uni
        h = self.offset_hist[slot, N_BINS - 1 - ref : 2 * N_BINS - 1 - ref]  # bins 0..1023
        return (1 - _UNIGRAM_MIX) * h / h.sum() + _UNIGRAM_MIX * uni

    def _coord_dists(self, s: np.ndarray):
        """Yields (p, coordinate distribution) for every target; subclasses refine it."""
        for p in range(1, len(s)):
            yield p, self.coord_dist(s, p)

    def token_logprobs(self, seq) -> np.ndarray:
        """(n - 1,) natural-log probability of each target of one sequence."""
        if not self._fitted:
            raise RuntimeError("fit the baseline first")
        s = _check(seq, "sequence")
        out = np.zeros(len(s) - 1)
        for p, dist in self._coord_dists(s):
            tok, slot = int(s[p]), (p - 1) % 6
            boundary = 1.0 - self.p_eos if slot == 0 else 1.0
            if tok == EOS:
                out[p - 1] = np.log(self.p_eos) if slot == 0 else np.log(1e-12)
            elif tok < N_BINS:
                out[p - 1] = np.log(boundary * dist[tok])
            else:
                raise ValueError(f"token {tok} at position {p} is neither a coordinate nor EOS")
        return out


class _Prefixes:
    """Distinct vertices written so far, indexed by their coordinate prefixes."""

    def __init__(self) -> None:
        self.seen: set = set()
        self.next = [Counter(), defaultdict(Counter), defaultdict(Counter)]

    def add(self, v: tuple) -> None:
        if v in self.seen:
            return
        self.seen.add(v)
        self.next[0][v[0]] += 1
        self.next[1][v[0]][v[1]] += 1
        self.next[2][(v[0], v[1])][v[2]] += 1

    def candidates(self, prefix: tuple) -> Counter | None:
        j = len(prefix)
        c = self.next[0] if j == 0 else self.next[j].get(prefix[0] if j == 1 else prefix)
        return c if c else None


class CopyBaseline(OffsetBaseline):
    name = "copy"

    def __init__(self) -> None:
        super().__init__()
        self.lam = np.zeros(6)

    def _copy_rows(self, s: np.ndarray):
        """Yields (p, offset distribution, copy distribution or None) for every target."""
        pre = _Prefixes()
        for p in range(1, len(s)):
            slot = (p - 1) % 6
            j = slot % 3
            if j == 0 and p >= 4:  # the endpoint before this one is complete
                v = tuple(int(t) for t in s[p - 3 : p])
                if all(t < N_BINS for t in v):
                    pre.add(v)
            prefix = tuple(int(t) for t in s[p - j : p])
            cand = pre.candidates(prefix) if all(t < N_BINS for t in prefix) else None
            copy = None
            if cand is not None:
                copy = np.zeros(N_BINS)
                for tok, n in cand.items():
                    copy[tok] += n
                copy /= copy.sum()
            yield p, self.coord_dist(s, p), copy

    def fit(self, seqs) -> "CopyBaseline":
        seqs = [_check(q, f"train sequence {i}") for i, q in enumerate(seqs)]
        super().fit(seqs)
        # per slot: (offset prob, copy prob) of every coordinate target that has copy candidates
        pairs = [[] for _ in range(6)]
        for s in seqs:
            for p, off, copy in self._copy_rows(s):
                tok = int(s[p])
                if copy is not None and tok < N_BINS:
                    pairs[(p - 1) % 6].append((off[tok], copy[tok]))
        grid = np.linspace(0.0, 0.99, 100)
        for slot in range(6):
            if not pairs[slot]:
                continue
            a = np.array(pairs[slot])
            ll = np.log((1 - grid[:, None]) * a[None, :, 0] + grid[:, None] * a[None, :, 1]).sum(1)
            self.lam[slot] = grid[int(np.argmax(ll))]
        return self

    def _coord_dists(self, s: np.ndarray):
        for p, off, copy in self._copy_rows(s):
            lam = self.lam[(p - 1) % 6]
            yield p, off if copy is None else (1 - lam) * off + lam * copy


def score(baseline: OffsetBaseline, seqs) -> dict:
    """Mean CE (nats/token) over all targets, and per slot (y1..x2 coordinates, eos)."""
    tot, cnt = defaultdict(float), defaultdict(int)
    for seq in seqs:
        s = np.asarray(seq, dtype=np.int64)
        lp = baseline.token_logprobs(s)
        for p in range(1, len(s)):
            key = "eos" if s[p] == EOS else SLOT_NAMES[(p - 1) % 6]
            tot[key] -= lp[p - 1]
            cnt[key] += 1
    n = sum(cnt.values())
    return {"ce": sum(tot.values()) / max(n, 1), "n_tokens": n,
            "per_slot": {k: tot[k] / cnt[k] for k in (*SLOT_NAMES, "eos") if cnt[k]}}
