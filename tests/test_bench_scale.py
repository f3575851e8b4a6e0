"""bench/bench_scale.py writes a build the rest of the data engine reads as a real one: the shard
schema and layout, done markers the resume logic accepts, every asset accounted for, labelled
synthetic, and the README's documented queries all run on it."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

import bench_scale  # noqa: E402

from seamgpt.pipeline.plan import plan_shards, shard_done  # noqa: E402
from seamgpt.pipeline.index import build_index, connect_ro  # noqa: E402
from seamgpt.pipeline.manifest.parquet import read_manifest  # noqa: E402
from seamgpt.pipeline.shards import REJECT_SCHEMA, SAMPLE_SCHEMA  # noqa: E402


@pytest.fixture(scope="module")
def synth(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("scale") / "out"
    info = bench_scale.write_synthetic_build(out, 600, seed=3, shard_rows=128, log=lambda *a: None)
    build_index(out, log=lambda *a: None)
    return out, info


def test_synthetic_build_has_the_real_layout_and_accounts_for_every_asset(synth):
    out, info = synth
    manifest = read_manifest(out / "manifest.parquet")
    assert manifest.num_rows == 750 and info["rows"] == 600 and info["rejects"] == 150
    tasks = plan_shards(manifest, 128)
    assert all(shard_done(out, t.name) for t in tasks)
    shards = [pq.read_table(out / "shards" / f"{t.name}.parquet") for t in tasks]
    assert all(s.schema.equals(SAMPLE_SCHEMA) for s in shards)
    assert pq.read_table(out / "rejects" / "rejects-00000.parquet").schema.equals(REJECT_SCHEMA)
    # shard k holds manifest rows [128 k, 128 (k + 1)), sorted by asset_id, as the build writes them
    for t, s in zip(tasks, shards):
        rej = pq.read_table(out / "rejects" / f"{t.name.replace('shard', 'rejects', 1)}.parquet")
        ids = s.column("asset_id").to_pylist()
        assert ids == sorted(ids)
        assert sorted(ids + rej.column("asset_id").to_pylist()) == manifest.column("asset_id").to_pylist()[t.offset : t.offset + t.length]
    con = connect_ro(out)
    try:
        assert con.execute("SELECT count(*) FROM samples").fetchone()[0] == 600
        assert con.execute("SELECT count(*) FROM assets WHERE source = 'synthetic' AND json_extract(metadata, '$.synthetic')::BOOLEAN").fetchone()[0] == 750
        # token sequences are BOS, 6 per segment, EOS, within the spec's max_tokens
        rows = con.execute("SELECT tokens, n_tokens, n_segments, R, n_vertices FROM samples_full").fetchall()
    finally:
        con.close()
    max_tokens = json.loads((out / "spec.json").read_text())["spec"]["build"]["max_tokens"]
    for tokens, n, seg, r, nv in rows:
        assert len(tokens) == n == 2 + 6 * seg <= max_tokens
        assert tokens[0] == 1024 and tokens[-1] == 1025 and max(tokens[1:-1]) < 1024
        assert r == pytest.approx(seg / nv)


def test_token_lengths_follow_the_profile(synth):
    out, _ = synth
    prof = json.loads(bench_scale.PROFILE.read_text())
    real = np.array([r[prof["columns"].index("n_tokens")] for r in prof["samples"]])
    real = real[real <= 36864]
    con = connect_ro(out)
    got = np.array([n for (n,) in con.execute("SELECT n_tokens FROM samples").fetchall()])
    con.close()
    # medians within a factor of 1.5 (per-row size factor exp(N(0, 0.25)) around bootstrapped rows)
    assert 1 / 1.5 < np.median(got) / np.median(real) < 1.5


def test_every_documented_readme_query_runs(synth):
    out, _ = synth
    queries = bench_scale.readme_queries()
    assert sorted(queries) == [f"q{i}" for i in range(1, 8)]  # the README's seven
    first, again = bench_scale.time_queries(out)
    assert first.keys() == again.keys() == queries.keys()
    # and they answer what they say: checked against the shards and the manifest read directly
    con = connect_ro(out)
    try:
        q1 = con.execute(queries["q1"]).fetchall()
        q2 = con.execute(queries["q2"]).fetchall()
        q3 = con.execute(queries["q3"]).fetchall()
        q7 = con.execute(queries["q7"]).fetchall()
    finally:
        con.close()
    by_split = {split: n for split, n, _, _ in q1}
    # pretrain, val and test partition the 600 accepted assets; finetune is a subset of pretrain
    assert by_split["pretrain"] + by_split.get("val", 0) + by_split.get("test", 0) == 600
    assert by_split.get("finetune", 0) <= by_split["pretrain"]
    assert sum(r[-1] for r in q2) == 150                      # every reject counted once
    assert sum(r[1] for r in q3) == 600
    assert sum(r[2] for r in q7) == read_manifest(out / "manifest.parquet").num_rows == 750
    assert sum(r[3] for r in q7) == 600
