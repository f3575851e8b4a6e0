"""Seams <-> token sequences.

    python -m seamgpt.tokenizer.tokens            (no CLI here; use `seamgpt tokens MESH`)

Conventions (DESIGN.md "Tokens"):
- coordinates are normalised to [-1, 1]^3 (`fit_normalization`: bounding-box centre, largest
  half-extent -> 1) and quantised to N_BINS = 1024 bins;
- a vertex is written as three tokens in (y, z, x) order: the sort key order, y vertical, so
  comparing token prefixes compares vertices;
- within a segment the lower endpoint (by (y, z, x)) comes first; segments are sorted by
  (head, tail); degenerate segments (both ends in one bin) and duplicates are dropped;
- sequence = BOS, 6 coordinate tokens per segment, EOS.  The single BOS before the first
  coordinate keeps the hourglass groups (x3 vertex, x2 segment) aligned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_BINS = 1024
BOS = N_BINS
EOS = N_BINS + 1
PAD = N_BINS + 2
VOCAB_SIZE = N_BINS + 3
TOKENS_PER_VERTEX = 3
TOKENS_PER_SEGMENT = 6
# xyz index of each token within a vertex triple: y, z, x
AXIS_ORDER = (1, 2, 0)


@dataclass(frozen=True)
class Normalization:
    """Similarity transform input frame -> [-1, 1]^3: x_norm = (x - center) / scale."""

    center: np.ndarray  # (3,) float64
    scale: float

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(c)) or not np.isfinite(self.scale) or self.scale <= 0:
            raise ValueError(f"invalid normalization center={c} scale={self.scale}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "scale", float(self.scale))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) input frame -> (..., 3) normalised frame."""
        return (np.asarray(x, dtype=np.float64) - self.center) / self.scale

    def invert(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) normalised frame -> (..., 3) input frame."""
        return np.asarray(x, dtype=np.float64) * self.scale + self.center

    def to_list(self) -> list[float]:
        return [*map(float, self.center), self.scale]

    @classmethod
    def from_list(cls, values) -> "Normalization":
        values = list(values)
        return cls(center=np.asarray(values[:3], dtype=np.float64), scale=float(values[3]))

    @classmethod
    def identity(cls) -> "Normalization":
        return cls(center=np.zeros(3), scale=1.0)


def fit_normalization(vertices: np.ndarray) -> Normalization:
    """Normalization of `vertices (V, 3)` into [-1, 1]^3 (the largest extent spans it exactly)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"cannot normalise vertices of shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("cannot normalise non-finite vertices")
    lo, hi = v.min(0), v.max(0)
    half = float((hi - lo).max()) / 2.0
    return Normalization(center=(lo + hi) / 2.0, scale=half if half > 0 else 1.0)


def quantize(x: np.ndarray) -> np.ndarray:
    """(...) float in [-1, 1] -> (...) int64 bins in [0, N_BINS)."""
    q = np.floor((np.asarray(x, dtype=np.float64) + 1.0) * (N_BINS / 2.0))
    return np.clip(q, 0, N_BINS - 1).astype(np.int64)


def dequantize(q: np.ndarray) -> np.ndarray:
    """(...) int bins -> (...) float64 bin centres in [-1, 1]."""
    return (np.asarray(q, dtype=np.float64) + 0.5) * (2.0 / N_BINS) - 1.0


def token_order_key(y, z, x):
    """The vertex key of bins given in token order: (y * 1024 + z) * 1024 + x, so that comparing
    keys compares vertices in the token order (y, z, x). Plain arithmetic: ints, numpy and torch
    integer arrays alike (the decoder's order mask and the model's copy head use it on tensors)."""
    return (y * N_BINS + z) * N_BINS + x


def vertex_keys(q: np.ndarray) -> np.ndarray:
    """(..., 3) int bins xyz -> (...) int64 keys (`token_order_key`)."""
    q = np.asarray(q, dtype=np.int64)
    return token_order_key(q[..., 1], q[..., 2], q[..., 0])


def bin_lookup(query_q: np.ndarray, table_q: np.ndarray) -> np.ndarray:
    """Index of a row of `table_q` whose quantised bins equal each row of `query_q` ((N, 3) and
    (M, 3) int64), -1 where none; the first such row where the table repeats one."""
    if len(table_q) == 0 or len(query_q) == 0:
        return np.full(len(query_q), -1, dtype=np.int64)
    kt, kq = vertex_keys(table_q), vertex_keys(query_q)
    order = np.argsort(kt, kind="stable")
    sorted_kt = kt[order]
    pos = np.searchsorted(sorted_kt, kq).clip(0, len(kt) - 1)
    return np.where(sorted_kt[pos] == kq, order[pos], -1)


def canonical_segments(q: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Canonical order of quantised segments.

    q : (S, 2, 3) int64 bins, xyz
    returns (segments (S', 2, 3) int64, n_degenerate, n_duplicate)
    """
    q = np.asarray(q, dtype=np.int64).reshape(-1, 2, 3)
    keys = vertex_keys(q)  # (S, 2)
    degenerate = keys[:, 0] == keys[:, 1]
    q, keys = q[~degenerate], keys[~degenerate]
    swap = keys[:, 1] < keys[:, 0]
    q = np.where(swap[:, None, None], q[:, ::-1], q)
    keys = np.sort(keys, axis=1)
    # sort by (head, tail) and drop duplicates: each key has 30 bits, the pair fits in int64
    combined = keys[:, 0] * (N_BINS**3) + keys[:, 1]
    uniq, first = np.unique(combined, return_index=True)
    out = q[first]
    return out, int(degenerate.sum()), int(len(combined) - len(uniq))


def encode(q_segments: np.ndarray) -> np.ndarray:
    """(S, 2, 3) int64 canonical segments (xyz bins) -> (6S + 2,) int64 [BOS, coords..., EOS]."""
    q = np.asarray(q_segments, dtype=np.int64).reshape(-1, 2, 3)
    if len(q) and (q.min() < 0 or q.max() >= N_BINS):
        raise ValueError(f"segment bins must lie in [0, {N_BINS})")
    coords = q[:, :, AXIS_ORDER].reshape(-1)
    return np.concatenate([[BOS], coords, [EOS]]).astype(np.int64)


def decode(tokens: np.ndarray) -> np.ndarray:
    """Token sequence -> (S, 2, 3) int64 bins, xyz.

    Strips BOS/EOS/PAD (stops at the first EOS) and drops a trailing incomplete segment, so it
    accepts truncated or generated sequences.
    """
    t = np.asarray(tokens, dtype=np.int64).reshape(-1)
    eos = np.flatnonzero(t == EOS)
    if len(eos):
        t = t[: eos[0]]
    t = t[t < N_BINS]
    n = (len(t) // TOKENS_PER_SEGMENT) * TOKENS_PER_SEGMENT
    yzx = t[:n].reshape(-1, 2, 3)
    q = np.empty_like(yzx)
    q[..., list(AXIS_ORDER)] = yzx
    return q


@dataclass(frozen=True)
class TokenizedSeams:
    tokens: np.ndarray  # (N,) int64
    normalization: Normalization
    n_segments: int
    n_degenerate: int
    n_duplicate: int

    @property
    def n_tokens(self) -> int:
        return len(self.tokens)


def tokenize_segments(segments: np.ndarray, normalization: Normalization) -> TokenizedSeams:
    """segments : (S, 2, 3) float in the input frame -> TokenizedSeams."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)
    q, n_deg, n_dup = canonical_segments(quantize(normalization.apply(seg)))
    return TokenizedSeams(encode(q), normalization, len(q), n_deg, n_dup)


def tokenize_mesh(mesh, normalization: Normalization | None = None) -> TokenizedSeams:
    """The ground-truth seams of `mesh` (a seam_extract.Mesh) as tokens."""
    from seamgpt.seam_extract.seams import seam_segments

    norm = normalization or fit_normalization(mesh.vertices)
    return tokenize_segments(seam_segments(mesh), norm)


def detokenize(tokens: np.ndarray, normalization: Normalization | None = None) -> np.ndarray:
    """Tokens -> (S, 2, 3) float64 segments at bin centres (input frame if a normalization is given)."""
    seg = dequantize(decode(tokens))
    return normalization.invert(seg) if normalization is not None else seg


def segment_windows(n_tokens: int, max_len: int) -> np.ndarray:
    """Start offsets of training windows of at most `max_len` tokens over a sequence.

    Every offset is a multiple of 6: the window's first token is BOS or the last coordinate of
    the previous segment, i.e. exactly one token before a segment's first coordinate, so the
    hourglass groups stay aligned. Offsets run up to the first one whose window reaches the end.
    """
    if max_len < TOKENS_PER_SEGMENT + 1:
        raise ValueError(f"max_len must be at least {TOKENS_PER_SEGMENT + 1}, got {max_len}")
    if n_tokens <= max_len:
        return np.zeros(1, np.int64)
    last = n_tokens - max_len
    last = -(-last // TOKENS_PER_SEGMENT) * TOKENS_PER_SEGMENT  # round up to a segment boundary
    return np.arange(0, last + 1, TOKENS_PER_SEGMENT, dtype=np.int64)
