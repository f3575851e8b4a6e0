"""Constrained decoding: the order mask and the on-mesh prefix constraint.

    python -m pytest tests/test_generate_decoding.py -q

A vertex is three coordinate tokens (y, z, x); its *key* is `tokenizer.token_order_key`,
(y * 1024 + z) * 1024 + x, so comparing keys compares vertices in the tokenizer's order. The
tokenizer only ever emits segments (H, T) with T > H (lower endpoint first, degenerate ones
dropped) in strictly increasing (H, T) order (sorted, duplicates dropped). The order mask
admits exactly the next tokens that keep the sequence a prefix of such a sequence, so it
only removes tokens the tokenizer could never emit:

    head H of a new segment: H > H', or H == H' when some tail T > T' is still possible; and
                             some tail T > H must exist (H below the largest key)
    tail T:                  T > H, and T > T' when H == H'
    EOS:                     only between segments;  BOS and PAD: never

With `keys` (the sorted quantised vertex keys of the input mesh) the same rules run over that
finite set instead of all 2^30 keys, a prefix structure over the mesh's vertices: every
endpoint is a quantised mesh vertex (on-mesh decoding).
"""

from __future__ import annotations

import numpy as np

from seamgpt.tokenizer import BOS, EOS, N_BINS, PAD, VOCAB_SIZE, quantize, token_order_key, vertex_keys

_SPAN = (N_BINS * N_BINS, N_BINS, 1)  # weight of coordinate j of a vertex key
_FULL_MAX = N_BINS**3 - 1


def mesh_keys(vertices_normalised: np.ndarray) -> np.ndarray:
    """Sorted unique keys of quantised vertices. vertices_normalised : (V, 3) in [-1, 1]."""
    return np.unique(vertex_keys(quantize(vertices_normalised)))


class KeySet:
    """The universe of allowed vertex keys: all of them, or a sorted array (on-mesh)."""

    def __init__(self, keys: np.ndarray | None = None) -> None:
        if keys is None:
            self.keys = None
            self.min, self.max = 0, _FULL_MAX
        else:
            k = np.unique(np.asarray(keys, dtype=np.int64))
            if len(k) == 0:
                raise ValueError("on-mesh decoding needs at least one vertex")
            self.keys = k
            self.min, self.max = int(k[0]), int(k[-1])
            # digit j of each key, and where digit j starts a new value within its prefix
            self.digits = [(k // _SPAN[j]) % N_BINS for j in range(3)]
            self.starts = []
            for j in range(3):
                prefix = k // _SPAN[j]  # digits 0..j
                s = np.ones(len(k), bool)
                s[1:] = prefix[1:] != prefix[:-1]
                self.starts.append(s)

    def next_digits(self, lo: int, hi: int, prefix: int, j: int) -> tuple[int, int] | np.ndarray | None:
        """Digits j of the keys in [lo, hi] whose first j digits equal `prefix` (as a number).
        Returns (first, last) for a contiguous range (full universe), an array, or None if empty."""
        width = _SPAN[j] * N_BINS  # keys spanned by one prefix of j digits
        pmin = prefix * width
        a, b = max(lo, pmin), min(hi, pmin + width - 1)
        if a > b:
            return None
        if self.keys is None:
            return (a // _SPAN[j]) % N_BINS, (b // _SPAN[j]) % N_BINS
        i0, i1 = np.searchsorted(self.keys, a, "left"), np.searchsorted(self.keys, b, "right")
        if i0 >= i1:
            return None
        d = self.digits[j][i0:i1][self.starts[j][i0:i1]]
        if not self.starts[j][i0]:
            d = np.concatenate([[self.digits[j][i0]], d])
        return d


class SeamConstraint:
    """Per-sequence decoding state; `allowed()` gives the mask of the next token.

    Feed it the tokens generated after BOS with `update`. Works for a batch of sequences.
    `min_segments`: EOS is not allowed before a sequence has written that many segments (unless
    nothing else is: the order mask has run out of segments)."""

    def __init__(self, n_seq: int, keys: np.ndarray | None = None, *, order: bool = True, min_segments: int = 0) -> None:
        if min_segments < 0:
            raise ValueError(f"min_segments must be >= 0, got {min_segments}")
        self.universe = KeySet(keys)
        self.order = order or keys is not None
        self.n = n_seq
        self.min_segments = int(min_segments)
        self.coords = [[] for _ in range(n_seq)]  # coordinate tokens of the current segment
        self.prev = [None] * n_seq  # (H', T') keys of the previous segment
        self.segments = np.zeros(n_seq, np.int64)  # segments written so far
        self.done = np.zeros(n_seq, bool)

    def _range(self, i: int) -> tuple[int, int, int, int]:
        """(lo, hi, prefix, j) of the endpoint being written by sequence i."""
        c = self.coords[i]
        u = self.universe
        prev = self.prev[i]
        if len(c) < 3:
            if prev is None:
                lo = u.min
            else:
                hp, tp = prev
                lo = hp if tp < u.max else hp + 1
            hi, digits = u.max - 1, c
        else:
            head = token_order_key(*c[:3])
            lo = head + 1
            if prev is not None and prev[0] == head:
                lo = max(lo, prev[1] + 1)
            hi, digits = u.max, c[3:]
        prefix = 0
        for d in digits:
            prefix = prefix * N_BINS + d
        return lo, hi, prefix, len(digits)

    def allowed(self) -> np.ndarray:
        """(n_seq, VOCAB_SIZE) bool: tokens allowed next."""
        mask = np.zeros((self.n, VOCAB_SIZE), bool)
        for i in range(self.n):
            if self.done[i]:
                mask[i, PAD] = True
                continue
            at_boundary = len(self.coords[i]) == 0
            may_end = self.segments[i] >= self.min_segments
            if not self.order:
                mask[i, :N_BINS] = True
                mask[i, EOS] = at_boundary and may_end
                continue
            digits = self.universe.next_digits(*self._range(i))
            if digits is None:
                pass
            elif isinstance(digits, tuple):
                mask[i, digits[0] : digits[1] + 1] = True
            else:
                mask[i, digits] = True
            if at_boundary:
                mask[i, EOS] = may_end or not mask[i].any()
            elif not mask[i].any():
                # unreachable from a prefix this mask admitted; a foreign prefix ends cleanly
                mask[i, EOS] = True
        mask[:, BOS] = False
        return mask

    def select(self, rows) -> None:
        """Sequence i takes the state of old sequence rows[i] (beam search)."""
        rows = [int(r) for r in np.asarray(rows).reshape(-1)]
        self.coords = [list(self.coords[r]) for r in rows]
        self.prev = [self.prev[r] for r in rows]
        self.segments = self.segments[rows].copy()
        self.done = self.done[rows].copy()

    def update(self, tokens: np.ndarray) -> None:
        """Advance every sequence by one token. tokens : (n_seq,) int."""
        for i, tok in enumerate(np.asarray(tokens).reshape(-1).tolist()):
            if self.done[i]:
                continue
            if tok == EOS or tok == PAD:
                self.done[i] = True
                continue
            if tok >= N_BINS:
                raise ValueError(f"token {tok} is not a coordinate")
            c = self.coords[i]
            c.append(int(tok))
            if len(c) == 6:
                head = token_order_key(*c[:3])
                tail = token_order_key(*c[3:])
                self.prev[i] = (head, tail)
                self.coords[i] = []
                self.segments[i] += 1


def sequence_admitted(tokens: np.ndarray, keys: np.ndarray | None = None) -> bool:
    """Whether every token of `tokens` ([BOS, coords..., EOS]) passes the mask."""
    t = np.asarray(tokens, dtype=np.int64).reshape(-1)
    if len(t) == 0 or t[0] != BOS:
        return False
    con = SeamConstraint(1, keys)
    for tok in t[1:]:
        if not con.allowed()[0, tok]:
            return False
        con.update(np.array([tok]))
    return True
