"""The streaming shard reader: membership-only memory, a bounded shuffle buffer, disjoint lanes
over ranks and loader workers, order as a pure function of (seed, epoch), exact restore."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from seamgpt.train.data import BatchStream, SampleConfig, ShardSource, iter_samples, procedural_records

pytestmark = pytest.mark.usefixtures("one_torch_thread")

_BASE = procedural_records(8)  # eight small meshes, repeated under distinct ids


def _write_out(root: Path, n_rows: int, *, rows_per_group: int = 20, rows_per_shard: int = 100,
               holdout_every: int = 10) -> dict[str, list[str]]:
    """A data-engine OUT folder: shards with row groups, done markers, index.duckdb splits."""
    import duckdb
    import pyarrow as pa
    import pyarrow.parquet as pq

    (root / "shards").mkdir(parents=True)
    (root / "_done").mkdir()
    splits: dict[str, list[str]] = {"pretrain": [], "val": []}
    for s0 in range(0, n_rows, rows_per_shard):
        idx = range(s0, min(n_rows, s0 + rows_per_shard))
        recs = [_BASE[i % len(_BASE)][0] for i in idx]
        ids = [f"a{i:07d}" for i in idx]
        table = pa.table({
            "asset_id": ids,
            "tokens": pa.array([r.tokens.astype(np.uint16) for r in recs], type=pa.list_(pa.uint16())),
            "n_tokens": pa.array([len(r.tokens) for r in recs], pa.int32()),
            "vertices": pa.array([r.vertices.reshape(-1) for r in recs], type=pa.list_(pa.float32())),
            "faces": pa.array([r.faces.reshape(-1).astype(np.int32) for r in recs], type=pa.list_(pa.int32())),
            "R": [r.r for r in recs],
        })
        name = f"shard-{s0 // rows_per_shard:05d}"
        pq.write_table(table, root / "shards" / f"{name}.parquet", row_group_size=rows_per_group)
        (root / "_done" / f"{name}.json").write_text("{}")
        for i, a in zip(idx, ids):
            splits["val" if i % holdout_every == holdout_every - 1 else "pretrain"].append(a)
    con = duckdb.connect(str(root / "index.duckdb"))
    con.execute("CREATE TABLE splits (asset_id VARCHAR, split VARCHAR)")
    con.register("s", pa.table({"asset_id": [a for v in splits.values() for a in v],
                                "split": [k for k, v in splits.items() for _ in v]}))
    con.execute("INSERT INTO splits SELECT * FROM s")
    con.close()
    return splits


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    root = tmp_path_factory.mktemp("out")
    return root, _write_out(root, 600)


CFG = SampleConfig(n_vertex_points=16, n_edge_points=16, max_window=60, augment=True)


def _gids(stream, steps):
    return [[g for micro in stream.samples(s) for _, g, _ in micro] for s in steps]


def test_membership_is_the_split_in_storage_order_and_holds_no_samples(out):
    root, splits = out
    for split in ("pretrain", "val"):
        src = ShardSource(root, split)
        assert len(src) == len(splits[split])
        assert [r.asset_id for r in src.iter_records()] == splits[split]  # file, then row order
        held = sum(a.nbytes for a in (src.unit_file, src.unit_rg, src.unit_start, src.members, src.n_tokens))
        assert held <= 16 * len(src) + 16 * len(src.unit_sizes) + 64
        assert src._cache is None  # nothing read yet
    src = ShardSource(root, "val")
    assert src[5].asset_id == splits["val"][5] and src[0].tokens[0] == _BASE[9 % 8][0].tokens[0]
    assert all(len(src.read_unit(u)) == n for u, n in enumerate(src.unit_sizes))


def test_lanes_split_row_groups_disjointly_over_ranks_and_workers(out):
    root, _ = out
    src = ShardSource(root, "pretrain")
    world, workers = 2, 2
    streams = [BatchStream(src, CFG, batch_size=3, grad_accum=2, rank=r, world=world, workers=workers,
                           shuffle_buffer=32) for r in range(world)]
    lanes = streams[0].lane_units
    assert sorted(np.concatenate(lanes)) == list(range(len(src.unit_sizes)))
    assert max(streams[0].lane_len) - min(streams[0].lane_len) <= max(src.unit_sizes)  # balanced
    for r, st in enumerate(streams):
        for step in range(12):
            lane = r * workers + step % workers
            gids = [g for micro in st.samples(step) for _, g, _ in micro]
            units = set(np.searchsorted(src.unit_start, gids, side="right") - 1)
            assert units <= set(lanes[lane].tolist())  # only the lane's own row groups are read


def test_order_is_a_pure_function_of_seed_and_epoch(out):
    root, _ = out
    a = BatchStream(ShardSource(root, "pretrain"), CFG, batch_size=4, grad_accum=1, shuffle_buffer=50)
    b = BatchStream(ShardSource(root, "pretrain"), CFG, batch_size=4, grad_accum=1, shuffle_buffer=50)
    steps = range(0, 300, 7)  # across epochs (540 members, 4 per step)
    assert _gids(a, steps) == _gids(b, steps)
    other = SampleConfig(n_vertex_points=16, n_edge_points=16, max_window=60, augment=True, seed=1)
    c = BatchStream(ShardSource(root, "pretrain"), other, batch_size=4, grad_accum=1, shuffle_buffer=50)
    assert _gids(c, steps) != _gids(a, steps)
    # each epoch is a permutation of the split, and epochs differ
    n = len(a.source)
    flat = [g for s in range(2 * n // 4) for g in _gids(a, [s])[0]]
    e0, e1 = flat[:n], flat[n : 2 * n]
    assert sorted(e0) == sorted(e1) == list(range(n)) and e0 != e1
    # the buffer shuffles: not storage order, but a block stays within ~buffer + one row group
    assert e0 != sorted(e0)
    src = a.source
    for i in range(0, n - 50, 50):  # 50 consecutive samples mix several row groups
        assert len(set(np.searchsorted(src.unit_start, e0[i : i + 50], side="right"))) >= 2
    blk = a._block[0]
    assert len(blk[4]) <= 50 + max(a.source.unit_sizes)


@pytest.mark.parametrize("budget", [0, 200])
def test_restore_continues_exactly_at_the_saved_position(out, budget):
    root, _ = out
    src = ShardSource(root, "pretrain")
    kw = dict(batch_size=4, grad_accum=2, workers=2, shuffle_buffer=40, token_budget=budget)
    ref = BatchStream(src, CFG, **kw)
    steps = list(range(0, 40))
    want = _gids(ref, steps)
    for s0 in (7, 23):
        pos = json.loads(json.dumps(ref.position(s0)))  # as a checkpoint stores it
        fresh = BatchStream(ShardSource(root, "pretrain"), CFG, **kw)
        assert fresh.restore(pos) == s0
        assert _gids(fresh, steps[s0:]) == want[s0:]
        assert fresh.position(31) == ref.position(31)
        # and the samples themselves (augmentation, points) are identical
        a, b = ref[s0 + 1][0], fresh[s0 + 1][0]
        assert np.array_equal(a["tokens"].numpy(), b["tokens"].numpy()) and np.array_equal(a["points"], b["points"])
    if budget:  # packed micro-batches: count * longest stored window stays within the budget
        for s in steps:
            for micro in ref.samples(s):
                assert len(micro) * max(min(len(r.tokens), CFG.max_window) for _, _, r in micro) <= budget
    other = BatchStream(ShardSource(root, "val"), CFG, **kw)
    with pytest.raises(ValueError, match="fingerprint"):
        other.restore(ref.position(7))


def test_memory_does_not_grow_with_the_split(tmp_path):
    """Python-side peak while opening a split and streaming 30 steps: 8x the rows, same buffer."""
    peaks = {}
    for n in (400, 3200):
        root = tmp_path / f"out{n}"
        _write_out(root, n, rows_per_group=20, rows_per_shard=200)
        tracemalloc.start()
        src = ShardSource(root, "pretrain")
        st = BatchStream(src, CFG, batch_size=4, grad_accum=1, shuffle_buffer=40)
        for step in range(30):
            st[step]
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    membership = 16 * 3200  # what the larger split may add: its membership arrays
    assert peaks[3200] <= peaks[400] * 1.25 + membership, peaks


def test_unfinished_and_replaced_shards(tmp_path):
    root = tmp_path / "out"
    splits = _write_out(root, 200, rows_per_shard=100)
    (root / "_done" / "shard-00001.json").unlink()  # unfinished: its rows do not count
    src = ShardSource(root, "pretrain")
    assert [r.asset_id for r in src.iter_records()] == [a for a in splits["pretrain"] if int(a[1:]) < 100]
    (root / "_done" / "shard-00001.json").write_text("{}")
    (root / "shards" / "shard-00001.parquet").write_bytes(b"PAR1 not a parquet file PAR1")
    with pytest.raises(ValueError, match="shard-00001.parquet"):
        ShardSource(root, "pretrain")


def test_iter_samples_yields_training_windows(out):
    root, _ = out
    src = ShardSource(root, "pretrain")
    got = [s for _, s in zip(range(10), iter_samples(src, CFG, shuffle_buffer=32))]
    assert all(len(s["tokens"]) <= CFG.max_window and s["points"].shape == (32, 7) for s in got)
    assert len({s["asset_id"] for s in got}) == 10
    from seamgpt.tokenizer import BOS, N_BINS

    for s in got:  # each is a window of its own asset's seams, cut at a segment boundary
        rec = _BASE[int(s["asset_id"][1:]) % len(_BASE)][0]
        assert s["r"] == np.float32(rec.r)
        assert s["start"] % 6 == 0 and (s["tokens"][0] == BOS) == (s["start"] == 0)
        coords = s["tokens"][1:]
        assert (coords < N_BINS).all() or (coords[-1] > N_BINS and (coords[:-1] < N_BINS).all())
        # augmentation moves the mesh, never the number of segments: the window is as long as
        # the asset's sequence allows from its start
        assert len(s["tokens"]) == min(CFG.max_window, len(rec.tokens) - s["start"])


def test_one_lane_whose_epoch_fits_the_buffer_keeps_the_in_memory_order():
    """Small splits (the demo build, procedural data) read in the order of the stream before
    streaming: the split permuted by (seed, epoch), global sample k at perm_e[k mod n]."""
    from seamgpt.train.data import ProceduralSource

    src = ProceduralSource("pretrain", 24)
    st = BatchStream(src, CFG, batch_size=3, grad_accum=2)
    n = len(src)
    got = [g for s in range(10) for g in _gids(st, [s])[0]]
    want = [int(np.random.default_rng([CFG.seed, k // n, 3]).permutation(n)[k % n]) for k in range(60)]
    assert got == want


def test_read_records_by_id_equal_the_streamed_ones(out):
    from seamgpt.train.data import read_records

    root, splits = out
    want = [splits["val"][5], splits["pretrain"][0], splits["val"][5], splits["pretrain"][-1]]
    got = read_records(root, want)
    assert [r.asset_id for r in got] == want
    streamed = {r.asset_id: r for r in ShardSource(root, "pretrain").iter_records()}
    streamed.update({r.asset_id: r for r in ShardSource(root, "val").iter_records()})
    for r in got:
        s = streamed[r.asset_id]
        assert r.r == s.r and np.array_equal(r.tokens, s.tokens) and r.tokens.dtype == s.tokens.dtype
        assert np.array_equal(r.vertices, s.vertices) and r.vertices.dtype == s.vertices.dtype
        assert np.array_equal(r.faces, s.faces) and r.faces.dtype == s.faces.dtype
    with pytest.raises(ValueError, match="no finished shard holds asset nope"):
        read_records(root, [splits["val"][0], "nope"])
