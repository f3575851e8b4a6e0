"""Seams <-> token sequences, and the point condition the model reads."""

from seamgpt.tokenizer.points import PointCondition, anchor_neighbours, sample_point_condition, sample_points, vertex_anchors
from seamgpt.tokenizer.tokens import (
    AXIS_ORDER,
    BOS,
    EOS,
    N_BINS,
    PAD,
    TOKENS_PER_SEGMENT,
    TOKENS_PER_VERTEX,
    VOCAB_SIZE,
    Normalization,
    TokenizedSeams,
    canonical_segments,
    decode,
    dequantize,
    detokenize,
    encode,
    fit_normalization,
    quantize,
    segment_windows,
    tokenize_mesh,
    bin_lookup,
    token_order_key,
    tokenize_segments,
    vertex_keys,
)

__all__ = [
    "AXIS_ORDER", "BOS", "EOS", "N_BINS", "PAD", "TOKENS_PER_SEGMENT", "TOKENS_PER_VERTEX",
    "VOCAB_SIZE", "Normalization", "PointCondition", "TokenizedSeams", "canonical_segments",
    "decode", "dequantize", "detokenize", "encode", "fit_normalization", "quantize",
    "sample_point_condition", "sample_points", "segment_windows", "tokenize_mesh",
    "token_order_key", "tokenize_segments", "vertex_anchors", "vertex_keys", "anchor_neighbours", "bin_lookup",
]
