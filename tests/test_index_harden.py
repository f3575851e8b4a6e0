"""`data sql` is read-only for real; shards are checked against their done markers; an
unfinished build is not indexed silently (issue 11)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import duckdb
import pytest

from seamgpt.pipeline.index import DataIndexError, build_index, connect_ro, run_sql, stats_text
from seamgpt.cli import main

from conftest import demo_index


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    return demo_index(tmp_path_factory.mktemp("harden_idx"), "harden", 12, 7, "[build]\nshard_rows = 4\nrow_group_rows = 4\n")


@pytest.fixture
def copy(built, tmp_path) -> Path:
    """A private copy of the build, re-indexed so its view points at the copy's shards."""
    out = tmp_path / "out"
    shutil.copytree(built, out)
    build_index(out, log=lambda *a: None)
    return out


@pytest.mark.parametrize(
    "sql",
    [
        "COPY (SELECT 1) TO '{target}'",
        "EXPORT DATABASE '{target}'",
        "SELECT 1; COPY (SELECT 1) TO '{target}'",
        "SELECT 1; SELECT 2",
        "CREATE TABLE x AS SELECT 1",
        "INSERT INTO splits VALUES ('a', 'b')",
        "ATTACH '{target}' AS other",
        "INSTALL httpfs",
        "LOAD httpfs",
        "SET enable_external_access = true",
        "PRAGMA enable_profiling",
        "CALL pragma_version()",
        "EXPLAIN ANALYZE SELECT 1",
        "WITH a AS (SELECT 1) INSERT INTO splits SELECT 'x', 'y' FROM a",
    ],
)
def test_sql_refuses_anything_but_one_select(built, tmp_path, sql):
    target = tmp_path / "written"
    with pytest.raises(DataIndexError, match="statement"):
        run_sql(built, sql.format(target=target))
    assert not target.exists()
    assert main(["data", "sql", str(built), sql.format(target=target)]) == 2
    assert not target.exists()


def test_sql_copy_cannot_replace_a_shard(copy):
    shard = sorted((copy / "shards").glob("shard-*.parquet"))[0]
    before = shard.read_bytes()
    with pytest.raises(DataIndexError):
        run_sql(copy, f"COPY (SELECT * FROM samples LIMIT 1) TO '{shard}' (FORMAT parquet)")
    assert shard.read_bytes() == before
    assert int(run_sql(copy, "SELECT count(*) AS n FROM samples", "csv").splitlines()[1]) > 0


@pytest.mark.parametrize(
    "sql",
    [
        "SELECT 1 AS one",
        "WITH a AS (SELECT count(*) AS n FROM samples) SELECT n FROM a",
        "DESCRIBE samples",
        "SUMMARIZE splits",
        "SHOW TABLES",
        "SELECT split, count(*) FROM splits GROUP BY ALL;",
    ],
)
def test_sql_runs_the_read_only_kinds(built, sql):
    assert run_sql(built, sql, "csv")


def test_sql_reads_no_file_but_the_index_and_its_shards(built, tmp_path):
    outside = tmp_path / "outside.csv"
    outside.write_text("secret\n42\n")
    for sql in (f"SELECT * FROM read_csv('{outside}')", f"SELECT * FROM read_text('{outside}')",
                f"SELECT * FROM glob('{tmp_path}/*')", "SELECT * FROM read_csv('/etc/passwd')",
                f"SELECT * FROM read_blob('{outside}')", "SELECT * FROM read_parquet('https://example.com/x.parquet')",
                f"SELECT * FROM query('COPY (SELECT 1) TO ''{tmp_path}/q.csv''')"):
        with pytest.raises(DataIndexError, match="query failed"):
            run_sql(built, sql)
    assert not (tmp_path / "q.csv").exists()
    con = connect_ro(built)
    try:
        settings = dict(con.execute(
            "SELECT name, value FROM duckdb_settings() WHERE name IN ('enable_external_access', 'lock_configuration', "
            "'allow_community_extensions', 'autoinstall_known_extensions', 'autoload_known_extensions')").fetchall())
        assert settings == {"enable_external_access": "false", "lock_configuration": "true", "allow_community_extensions": "false",
                            "autoinstall_known_extensions": "false", "autoload_known_extensions": "false"}
        with pytest.raises(duckdb.Error, match="locked"):
            con.execute("SET enable_external_access = true")
        assert con.execute("SELECT count(*) FROM samples").fetchone()[0] > 0  # the shards stay readable
    finally:
        con.close()


def _first(out: Path, sub: str) -> Path:
    return sorted((out / sub).glob("*.parquet"))[0]


def test_truncated_shard_is_reported_by_name(copy, capsys):
    shard = _first(copy, "shards")
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 2])
    for fn in (build_index, stats_text, lambda o: run_sql(o, "SELECT count(*) FROM samples")):
        with pytest.raises(DataIndexError, match=rf"{shard.name}: \d+ bytes, its done marker"):
            fn(copy)
    assert main(["data", "stats", str(copy)]) == 2
    assert shard.name in capsys.readouterr().err


def test_replaced_shard_of_the_same_size_fails_the_checksum(copy):
    rej = _first(copy, "rejects")
    data = bytearray(rej.read_bytes())
    data[len(data) // 2] ^= 0xFF
    rej.write_bytes(bytes(data))
    for fn in (build_index, stats_text):
        with pytest.raises(DataIndexError, match=rf"{rej.name}: sha256 differs"):
            fn(copy)


def test_old_markers_without_checksums_are_checked_by_size(copy):
    logs = []
    for m in (copy / "_done").glob("shard-*.json"):
        d = json.loads(m.read_text())
        assert len(d["shard_sha256"]) == 64 and len(d["reject_sha256"]) == 64
        d.pop("shard_sha256"), d.pop("reject_sha256")
        m.write_text(json.dumps(d))
    build_index(copy, log=logs.append)
    assert any("without a checksum" in line for line in logs)
    assert "assets" in stats_text(copy)
    shard = _first(copy, "shards")
    shard.write_bytes(shard.read_bytes()[:-10])
    with pytest.raises(DataIndexError, match=shard.name):
        build_index(copy, log=logs.append)


def test_unfinished_build_needs_partial(copy, capsys):
    marker = sorted((copy / "_done").glob("shard-*.json"))[-1]
    marker.unlink()
    with pytest.raises(DataIndexError, match=r"unfinished build \(2 of 3 shards done\).*--partial"):
        build_index(copy, log=lambda *a: None)
    assert main(["data", "index", str(copy)]) == 2
    assert "--partial" in capsys.readouterr().err
    logs = []
    build_index(copy, log=logs.append, partial=True)
    assert any("WARNING: partial index" in line for line in logs)
    con = connect_ro(copy)
    try:
        rec = json.loads(con.execute("SELECT value FROM build WHERE key = 'partial'").fetchone()[0])
    finally:
        con.close()
    assert rec == {"partial": True, "shards_done": 2, "shards_planned": 3}
    assert "build unfinished" in stats_text(copy)
    assert main(["data", "index", str(copy), "--partial"]) == 0
