"""Tokenizer round trips and ordering invariants; the point condition."""

from __future__ import annotations

import numpy as np
import pytest

from seamgpt.seam_extract.procedural import PROCEDURAL, uv_cylinder, uv_torus
from seamgpt.seam_extract.seams import seam_segments
from seamgpt.tokenizer import (
    BOS, EOS, N_BINS, PAD, TOKENS_PER_SEGMENT, canonical_segments, decode, dequantize, detokenize,
    encode, fit_normalization, quantize, sample_point_condition, sample_points, segment_windows,
    tokenize_mesh, tokenize_segments,
)


def _key(v):
    return (v[1], v[2], v[0])


def test_round_trip_exact_on_quantised_input():
    rng = np.random.default_rng(0)
    q = rng.integers(0, N_BINS, (300, 2, 3))
    canon, _, _ = canonical_segments(q)
    assert np.array_equal(decode(encode(canon)), canon)
    # and through the float path: bin centres quantise back to themselves
    assert np.array_equal(quantize(dequantize(canon)), canon)
    again = tokenize_segments(dequantize(canon), fit_normalization(np.array([[-1.0] * 3, [1.0] * 3])))
    assert np.array_equal(again.tokens, encode(canon))


@pytest.mark.parametrize("name", sorted(PROCEDURAL))
def test_mesh_tokens_ordering_invariants(name):
    mesh = PROCEDURAL[name]()
    ts = tokenize_mesh(mesh)
    t = ts.tokens
    assert t[0] == BOS and t[-1] == EOS
    assert len(t) == TOKENS_PER_SEGMENT * ts.n_segments + 2
    assert ((t[1:-1] >= 0) & (t[1:-1] < N_BINS)).all()
    seg = decode(t)
    heads = [_key(s[0]) for s in seg]
    tails = [_key(s[1]) for s in seg]
    assert all(h < tl for h, tl in zip(heads, tails))  # lower endpoint first, none degenerate
    pairs = list(zip(heads, tails))
    assert pairs == sorted(pairs) and len(set(pairs)) == len(pairs)  # sorted, no duplicates
    # tokens map back to the input frame within half a bin
    back = detokenize(t, ts.normalization)
    half_bin = ts.normalization.scale / N_BINS * 1.0001
    orig = seam_segments(mesh)
    assert len(orig) == ts.n_segments + ts.n_degenerate + ts.n_duplicate
    from scipy.spatial import cKDTree

    d, _ = cKDTree(back.reshape(-1, 3)).query(orig.reshape(-1, 3))
    assert d.max() <= np.sqrt(3) * half_bin


def test_vertex_tokens_are_in_yzx_order():
    q = np.array([[[1, 2, 3], [4, 5, 6]]])
    t = encode(canonical_segments(q)[0])
    assert t[1:7].tolist() == [2, 3, 1, 5, 6, 4]


def test_degenerate_and_duplicate_segments_dropped():
    q = np.array([[[1, 1, 1], [1, 1, 1]], [[0, 0, 0], [1, 1, 1]], [[1, 1, 1], [0, 0, 0]]])
    canon, n_deg, n_dup = canonical_segments(q)
    assert len(canon) == 1 and n_deg == 1 and n_dup == 1


def test_normalization_fits_unit_cube_and_inverts():
    v = np.random.default_rng(2).normal(size=(100, 3)) * [3, 1, 0.2] + [5, -2, 1]
    n = fit_normalization(v)
    x = n.apply(v)
    assert np.isclose(np.abs(x).max(), 1.0) and x.min() >= -1 - 1e-12
    assert np.allclose(n.invert(x), v)
    m = type(n).from_list(n.to_list())
    assert np.array_equal(m.center, n.center) and m.scale == n.scale
    with pytest.raises(ValueError):
        fit_normalization(np.array([[np.nan, 0, 0]]))


def test_decode_tolerates_truncation_and_padding():
    canon, _, _ = canonical_segments(np.random.default_rng(3).integers(0, N_BINS, (5, 2, 3)))
    t = encode(canon)
    assert np.array_equal(decode(np.concatenate([t, [PAD] * 4])), canon)
    assert np.array_equal(decode(t[:-4]), canon[:-1])  # trailing partial segment dropped


def test_segment_windows_start_on_segment_boundaries():
    for n_seg in (1, 7, 100):
        n = n_seg * 6 + 2
        for max_len in (7, 30, 61, 1000):
            w = segment_windows(n, max_len)
            assert (w % TOKENS_PER_SEGMENT == 0).all() and w[0] == 0
            assert w[-1] + max_len >= n  # the last window reaches the end
            assert (w < n - 1).all()
    with pytest.raises(ValueError):
        segment_windows(100, 3)


def test_point_condition_counts_flags_and_edge_points_on_edges():
    mesh = uv_torus()
    pc = sample_point_condition(mesh, n_vertex=1000, n_edge=2000, seed=7)
    assert pc.points.shape == (3000, 3) and pc.normals.shape == (3000, 3)
    assert pc.is_vertex.sum() == 1000 and pc.as_array().shape == (3000, 7)
    assert np.allclose(np.linalg.norm(pc.normals, axis=1), 1, atol=1e-5)
    # vertex points: every vertex appears (oversampled: 1000 > 128 vertices)
    vp = pc.points[pc.is_vertex].astype(np.float64)
    assert len(np.unique(vp, axis=0)) == mesh.n_vertices
    # edge points: distance to the nearest edge segment is ~0
    e = mesh.topology.edges
    a, b = mesh.vertices[e[:, 0]], mesh.vertices[e[:, 1]]
    p = pc.points[~pc.is_vertex].astype(np.float64)
    ab = b - a
    t = np.clip(np.einsum("pkj,kj->pk", p[:, None] - a[None], ab) / (ab * ab).sum(1), 0, 1)
    d = np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=2).min(1)
    assert d.max() < 1e-6


def test_point_condition_deterministic_and_proportional():
    mesh = uv_cylinder()
    a = sample_point_condition(mesh, seed=3)
    b = sample_point_condition(mesh, seed=3)
    c = sample_point_condition(mesh, seed=4)
    assert len(a) == 61_440 and a.is_vertex.sum() == 30_720
    assert np.array_equal(a.points, b.points) and not np.array_equal(a.points, c.points)
    # edge counts follow length: a two-edge mesh with lengths 1 and 3
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 3, 0]], float)
    pc = sample_points(v, np.array([[0, 1, 2]]), n_vertex=3, n_edge=10_000, seed=0,
                       edges=np.array([[0, 1], [0, 2]]))
    on_x = np.isclose(pc.points[~pc.is_vertex][:, 1], 0).sum()
    assert abs(on_x / 10_000 - 0.25) < 0.001
    with pytest.raises(ValueError, match="without faces"):
        sample_points(np.zeros((0, 3)), np.zeros((0, 3), int))
