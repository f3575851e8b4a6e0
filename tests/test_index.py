"""The DuckDB index: views and tables agree with the shards, splits are disjoint and stable,
queries are read-only."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from seamgpt.pipeline.shards import SAMPLE_SCHEMA
from seamgpt.pipeline.index import DataIndexError, build_index, connect_ro, holdout_split, run_sql, stats_text
from seamgpt.pipeline.spec import SplitConfig
from seamgpt.cli import main

from conftest import demo_index


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    return demo_index(tmp_path_factory.mktemp("idx"), "idx", 60, 5,
                      "[build]\nshard_rows = 16\nrow_group_rows = 16\n"
                      "[splits]\nval_fraction = 0.15\ntest_fraction = 0.15\nfinetune_where = \"quality >= 0.8 AND R BETWEEN 0.02 AND 0.5\"\n")


def q(out, sql):
    con = connect_ro(out)
    try:
        return con.execute(sql).fetchall()
    finally:
        con.close()


def test_tables_agree_with_the_shards(built):
    shards = pq.read_table(built / "shards")
    rejects = pq.read_table(built / "rejects")
    manifest = pq.read_table(built / "manifest.parquet")
    assert q(built, "SELECT count(*) FROM samples")[0][0] == shards.num_rows
    assert q(built, "SELECT count(*) FROM rejects")[0][0] == rejects.num_rows
    assert q(built, "SELECT count(*) FROM assets")[0][0] == manifest.num_rows
    # every asset is in exactly one of samples / rejects
    rows = q(built, "SELECT a.asset_id, (s.asset_id IS NOT NULL)::INT + (r.asset_id IS NOT NULL)::INT AS n FROM assets a "
                    "LEFT JOIN samples s USING (asset_id) LEFT JOIN rejects r USING (asset_id)")
    assert rows and all(n == 1 for _, n in rows)
    # samples_full reads the shard files by absolute path; samples is their scalar columns
    sql = q(built, "SELECT sql FROM duckdb_views() WHERE view_name = 'samples_full'")[0][0]
    assert str(built / "shards") in sql
    cols = [c for (c,) in q(built, "SELECT column_name FROM duckdb_columns() WHERE table_name = 'samples' ORDER BY column_index")]
    assert cols == [f.name for f in SAMPLE_SCHEMA if f.name not in ("tokens", "vertices", "faces")]
    keep = ", ".join(cols)
    assert q(built, f"SELECT {keep} FROM samples ORDER BY asset_id") == q(built, f"SELECT {keep} FROM samples_full ORDER BY asset_id")


def test_splits_are_disjoint_and_follow_the_rules(built):
    sets = {s: {a for (a,) in q(built, f"SELECT asset_id FROM splits WHERE split = '{s}'")} for s in ("pretrain", "finetune", "val", "test")}
    samples = {a for (a,) in q(built, "SELECT asset_id FROM samples")}
    train = sets["pretrain"] | sets["finetune"]
    assert not (sets["val"] & train) and not (sets["test"] & train) and not (sets["val"] & sets["test"])
    assert sets["pretrain"] | sets["val"] | sets["test"] == samples
    assert sets["finetune"] <= sets["pretrain"]
    rule = {a for (a,) in q(built, "SELECT asset_id FROM samples WHERE quality >= 0.8 AND R BETWEEN 0.02 AND 0.5")}
    assert sets["finetune"] == rule & sets["pretrain"]
    assert sets["val"] and sets["test"] and sets["finetune"] and sets["finetune"] != sets["pretrain"]
    # the hold-out depends on the asset id alone
    cfg = SplitConfig(val_fraction=0.15, test_fraction=0.15)
    assert all(holdout_split(a, cfg) == "val" for a in sets["val"])
    assert all(holdout_split(a, cfg) is None for a in sets["pretrain"])


def test_holdout_hash_is_stable_and_uniform():
    cfg = SplitConfig(val_fraction=0.05, test_fraction=0.1)
    ids = [f"{i:064x}" for i in np.random.default_rng(0).integers(0, 2**62, 20000)]
    got = [holdout_split(a, cfg) for a in ids]
    assert got == [holdout_split(a, cfg) for a in reversed(ids)][::-1]
    assert abs(got.count("val") / len(ids) - 0.05) < 0.01
    assert abs(got.count("test") / len(ids) - 0.10) < 0.01
    # growing val only moves assets out of training, never between val and test
    bigger = SplitConfig(val_fraction=0.08, test_fraction=0.07)
    assert all(holdout_split(a, bigger) == "val" for a, s in zip(ids, got) if s == "val")


def test_reindex_replaces_the_file_atomically(built):
    first = (built / "index.duckdb").stat().st_ino
    build_index(built, log=lambda *a: None)
    assert (built / "index.duckdb").stat().st_ino != first
    assert not list(built.glob(".index.duckdb.tmp*"))


def test_sql_is_read_only_and_formats(built, capsys):
    with pytest.raises(DataIndexError):
        run_sql(built, "INSERT INTO splits VALUES ('x', 'val')")
    n = q(built, "SELECT count(*) FROM samples")[0][0]
    rows = list(csv.DictReader(io.StringIO(run_sql(built, "SELECT asset_id, n_tokens, R FROM samples", "csv"))))
    assert len(rows) == n and all(int(r["n_tokens"]) > 2 for r in rows)
    js = json.loads(run_sql(built, "SELECT asset_id, tokens FROM samples_full LIMIT 3", "json"))
    assert len(js) == 3 and all(t[0] == 1024 and t[-1] == 1025 for t in (r["tokens"] for r in js))
    assert "(3 rows)" in run_sql(built, "SELECT * FROM samples LIMIT 3", "table")
    assert main(["data", "sql", str(built), "SELECT split, count(*) FROM splits GROUP BY split", "--format", "csv"]) == 0
    assert "pretrain" in capsys.readouterr().out
    assert main(["data", "sql", str(built), "SELEC nonsense"]) == 2
    assert "query failed" in capsys.readouterr().err


def test_stats_mentions_splits_reasons_and_histograms(built):
    text = stats_text(built)
    for word in ("pretrain", "finetune", "val", "test", "rejects by stage and reason", "islands", "R = seam", "tokens"):
        assert word in text
    for (reason,) in q(built, "SELECT DISTINCT reason FROM rejects"):
        assert reason in text


def test_errors_name_the_path(tmp_path):
    with pytest.raises(DataIndexError, match=str(tmp_path)):
        build_index(tmp_path)
    with pytest.raises(DataIndexError, match="index.duckdb"):
        connect_ro(tmp_path)
    assert main(["data", "stats", str(tmp_path)]) == 2


def test_sql_split_rule_equals_the_python_rule_row_by_row(built):
    """The splits table (hash computed in DuckDB) against holdout_split and the finetune rule in
    Python, for every sample: the same assets land in the same splits."""
    cfg = SplitConfig(val_fraction=0.15, test_fraction=0.15)
    fine = {a for (a,) in q(built, "SELECT asset_id FROM samples WHERE quality >= 0.8 AND R BETWEEN 0.02 AND 0.5")}
    want = set()
    for (a,) in q(built, "SELECT asset_id FROM samples"):
        hold = holdout_split(a, cfg)
        want |= {(a, hold)} if hold else {(a, "pretrain")} | ({(a, "finetune")} if a in fine else set())
    assert set(q(built, "SELECT asset_id, split FROM splits")) == want
    assert q(built, "SELECT count(*) FROM splits")[0][0] == len(want)


def test_index_reports_its_step_timings(built):
    t = {}
    build_index(built, log=lambda *a: None, timings=t)
    assert set(t) == {"samples", "assets", "rejects", "splits", "checkpoint"} and all(v >= 0 for v in t.values())
