"""`data sql` under limits (issue 23 item 2): rows streamed and stopped at --max-rows, DuckDB's
memory limit and threads set before the configuration is locked, a timeout through DuckDB's
interrupt, one line per limit, and no reading through a link planted in shards/."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from seamgpt.pipeline.index import DataIndexError, build_index, query_rows, run_sql
from seamgpt.cli import main

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    from conftest import demo_index

    return demo_index(tmp_path_factory.mktemp("sql_limits"), "sql", 8, 5, "[build]\nshard_rows = 4\nrow_group_rows = 4\n")


def _probe(out: Path, *args: str) -> tuple[int, str, str, float, int]:
    """`seamgpt data sql OUT ARGS` in a fresh process: (rc, stdout, stderr, seconds, peak RSS MB)."""
    code = ("import resource, sys, time\nfrom seamgpt.cli import main\nt = time.time()\n"
            "try:\n    rc = main(sys.argv[1:])\nexcept SystemExit as e:\n    rc = e.code\n"
            "sys.stdout.flush()\n"
            # the child's own peak (VmHWM): ru_maxrss carries the parent's across fork and exec
            "hwm = int(next(ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')).split()[1]) // 1024\n"
            "print(f'@@ {rc} {time.time() - t:.2f} {hwm}', file=sys.stderr)\n")
    r = subprocess.run([sys.executable, "-c", code, "data", "sql", str(out), *args], capture_output=True, text=True,
                       cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    err, tail = r.stderr.rsplit("@@ ", 1)
    rc, seconds, peak = tail.split()
    return int(rc), r.stdout, err, float(seconds), int(peak)


def test_rows_are_streamed_and_stop_at_max_rows(built):
    """Before: fetchall of 20M rows (1.9 GB) to print 200 of them."""
    rc, out, err, seconds, peak = _probe(built, "SELECT * FROM range(200000000)")
    assert rc == 0, err
    assert out.rstrip().endswith("(first 200 rows shown; the query stopped there: --max-rows 200)")
    assert len(out.splitlines()) == 2 + 200 + 1
    assert peak < 600 and seconds < 60


def test_csv_and_json_stop_at_max_rows_and_say_so_on_stderr(built, capsys):
    assert main(["data", "sql", str(built), "SELECT range AS i FROM range(1000)", "--format", "csv", "--max-rows", "7"]) == 0
    cap = capsys.readouterr()
    rows = list(csv.DictReader(io.StringIO(cap.out)))
    assert [int(r["i"]) for r in rows] == list(range(7))
    assert "first 7 rows written; the query stopped there (--max-rows 7)" in cap.err
    assert main(["data", "sql", str(built), "SELECT range AS i FROM range(5)", "--format", "json", "--max-rows", "7"]) == 0
    cap = capsys.readouterr()
    assert [r["i"] for r in json.loads(cap.out)] == list(range(5)) and cap.err == ""


def test_a_query_past_the_timeout_is_interrupted_with_one_line(built, capsys):
    """Before: a cross join of two range(1000000) ran until killed."""
    t = time.monotonic()
    assert main(["data", "sql", str(built), "SELECT count(*) FROM range(1000000) a, range(1000000) b", "--timeout", "1"]) == 2
    assert time.monotonic() - t < 30
    err = capsys.readouterr().err
    assert "query stopped at the 1 s time limit (--timeout)" in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize("sql", ["SELECT list(range) FROM range(300000000)", "SELECT repeat('x', 200000000) AS s",
                                 "SELECT * FROM range(100000000) ORDER BY range DESC"])
def test_memory_limits_end_in_one_line(built, sql):
    """Before: an OutOfMemoryException traceback (repeat), or a SIGSEGV under a 4 GB ulimit."""
    rc, out, err, seconds, peak = _probe(built, sql, "--memory-mb", "64")
    assert rc == 2 and out == "", err
    assert "query over the 64 MB memory limit (--memory-mb)" in err and err.count("\n") == 1 and "Traceback" not in err
    assert peak < 1200


def test_limits_are_set_before_the_configuration_is_locked(built):
    cols, rows, more = query_rows(built, "SELECT current_setting('memory_limit'), current_setting('threads'), "
                                         "current_setting('temp_directory')", memory_mb=300, threads=1)
    assert rows[0][1:] == (1, "") and rows[0][0].startswith(("300", "286")) and not more
    for sql in ("SET memory_limit = '100GB'", "SET threads = 64", "RESET memory_limit", "SELECT set_config('threads', '64')"):
        with pytest.raises(DataIndexError):
            run_sql(built, sql)


def test_a_link_planted_in_shards_is_refused(built, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(built, out, symlinks=True)
    build_index(out, log=lambda *a: None)
    secret = tmp_path / "secret.txt"
    secret.write_text("the key\n")
    link = out / "shards" / "shard-99999.parquet"
    link.symlink_to(secret)
    with pytest.raises(DataIndexError, match=r"shard-99999.parquet: a symbolic link in shards/"):
        run_sql(out, f"SELECT * FROM read_text('{link}')")
    with pytest.raises(DataIndexError, match="symbolic link"):
        build_index(out, log=lambda *a: None)
    link.unlink()
    assert run_sql(out, "SELECT count(*) AS n FROM samples", "csv").splitlines()[0] == "n"


def test_sql_help_names_the_tables_as_the_readme_does(capsys):
    with pytest.raises(SystemExit):
        main(["data", "sql", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "tables samples, assets, missing, rejects, splits, build; view samples_full" in text
    for opt in ("--max-rows", "--timeout", "--memory-mb", "--threads"):
        assert opt in text
    readme = (REPO / "README.md").read_text()
    for name in ("samples", "samples_full", "assets", "missing", "rejects", "splits", "build"):
        assert f"`{name}`" in readme or f"`{name}(" in readme
