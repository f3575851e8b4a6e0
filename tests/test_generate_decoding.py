"""Order mask and on-mesh constraint: exactly the prefixes the tokenizer can emit."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from seamgpt.train.decoding import SeamConstraint, mesh_keys, sequence_admitted
from conftest import inventory_rows, shared_meshes_or_skip
from seamgpt.tokenizer import BOS, EOS, N_BINS, PAD, VOCAB_SIZE, canonical_segments, decode, encode, tokenize_mesh, vertex_keys


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _key_to_yzx(k: int) -> list[int]:
    return [k // (N_BINS * N_BINS), (k // N_BINS) % N_BINS, k % N_BINS]


def _all_sequences(keys: list[int]) -> list[tuple[int, ...]]:
    """Every token sequence the tokenizer can emit over these vertices: every subset of the
    segments (a < b), sorted, as [BOS, coords..., EOS]."""
    segs = sorted((a, b) for a, b in itertools.combinations(sorted(keys), 2))
    out = []
    for r in range(len(segs) + 1):
        for subset in itertools.combinations(segs, r):
            toks = [BOS]
            for a, b in subset:
                toks += _key_to_yzx(a) + _key_to_yzx(b)
            out.append(tuple(toks + [EOS]))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_on_mesh_mask_admits_exactly_the_prefixes_of_emittable_sequences(seed):
    """Exhaustive on a small vertex set whose keys share prefixes (same y, same (y, z))."""
    rng = np.random.default_rng(seed)
    ys = rng.choice(N_BINS, 2, replace=False)
    pts = {(int(rng.choice(ys)), int(rng.integers(0, 3)), int(rng.choice([0, 1, N_BINS - 1]))) for _ in range(8)}
    keys = sorted({(y * N_BINS + z) * N_BINS + x for y, z, x in pts})[:5]
    seqs = _all_sequences(keys)
    nexts: dict[tuple, set] = {}
    for s in seqs:
        for i in range(1, len(s)):
            nexts.setdefault(s[:i], set()).add(s[i])
    for prefix, expected in nexts.items():
        con = SeamConstraint(1, np.array(keys))
        for tok in prefix[1:]:
            con.update(np.array([tok]))
        got = set(np.flatnonzero(con.allowed()[0]).tolist())
        assert got == expected, (prefix, sorted(got ^ expected))


def _random_walk(rng, keys=None, n_steps=400, order=True) -> list[int]:
    con = SeamConstraint(1, keys, order=order)
    seq = [BOS]
    for _ in range(n_steps):
        allowed = np.flatnonzero(con.allowed()[0])
        if EOS in allowed and len(seq) > 200:
            tok = EOS
        else:
            coords = allowed[allowed < N_BINS]
            # favour the smallest allowed values: ties with the previous segment are the hard cases
            if len(coords) and rng.random() < 0.7:
                tok = int(coords[min(len(coords) - 1, int(rng.integers(0, 2)))])
            else:
                tok = int(rng.choice(allowed))
        seq.append(tok)
        con.update(np.array([tok]))
        if tok == EOS:
            break
    return seq


@pytest.mark.parametrize("seed", range(6))
def test_order_mask_only_admits_canonical_sequences(seed):
    rng = np.random.default_rng(seed)
    seq = _random_walk(rng)
    assert BOS not in seq[1:] and PAD not in seq
    if seq[-1] == EOS:
        assert (len(seq) - 2) % 6 == 0  # EOS only between segments
    q = decode(np.array(seq))
    canon, n_deg, n_dup = canonical_segments(q)
    assert n_deg == 0 and n_dup == 0
    assert np.array_equal(canon, q), "generated segments out of the tokenizer's order"
    if seq[-1] == EOS:
        assert np.array_equal(encode(canon), np.array(seq))


def test_order_mask_edge_cases():
    con = SeamConstraint(1)
    m = con.allowed()[0]
    assert m[EOS] and m[:N_BINS].all() and not m[BOS] and not m[PAD]  # an empty seam set is legal
    # head at the largest y, z: its x cannot be the largest bin (no tail could follow)
    for tok in (N_BINS - 1, N_BINS - 1):
        con.update(np.array([tok]))
    m = con.allowed()[0]
    assert not m[N_BINS - 1] and m[N_BINS - 2] and not m[EOS]
    # after EOS only PAD
    con = SeamConstraint(1)
    con.update(np.array([EOS]))
    assert np.flatnonzero(con.allowed()[0]).tolist() == [PAD]
    assert con.allowed().shape == (1, VOCAB_SIZE)


def test_procedural_ground_truth_is_never_blocked():
    from seamgpt.seam_extract.procedural import PROCEDURAL

    for name, make in PROCEDURAL.items():
        mesh = make()
        tok = tokenize_mesh(mesh)
        assert sequence_admitted(tok.tokens), name
        # the on-mesh constraint admits it too: ground-truth seams run along mesh edges
        keys = mesh_keys(tok.normalization.apply(mesh.vertices))
        assert sequence_admitted(tok.tokens, keys), name


@pytest.mark.shared
def test_real_mesh_ground_truth_is_never_blocked():
    root = shared_meshes_or_skip()
    from seamgpt.seam_extract.io import load_mesh

    rows = [r for r in inventory_rows() if r["has_uv"] == "True" and 0 < int(r["n_faces"]) <= 6000]
    rows = sorted(rows, key=lambda r: r["path"])[:: max(1, len(rows) // 8)][:8]
    if not rows:
        pytest.skip("no small UV meshes in the inventory")
    checked = 0
    for row in rows:
        try:
            mesh = load_mesh(root / row["path"])
        except ValueError:
            continue  # loader rejections are the loader's tests' business
        tok = tokenize_mesh(mesh)
        assert sequence_admitted(tok.tokens), row["path"]
        checked += 1
    assert checked > 0


def test_mesh_keys_are_the_quantised_vertices():
    v = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [0.0, 0.5, -0.5], [0.0, 0.5, -0.5]])
    keys = mesh_keys(v)
    assert len(keys) == 3 and np.all(np.diff(keys) > 0)
    assert vertex_keys(np.array([1, 2, 3])) == (2 * N_BINS + 3) * N_BINS + 1
