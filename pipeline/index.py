"""The DuckDB index of a build, its splits, and the read-only SQL/stats commands.

    seamgpt data index data_out
    seamgpt data sql data_out "SELECT split, count(*) FROM splits GROUP BY ALL" --format table
    seamgpt data stats data_out

OUT/index.duckdb holds:
    samples   one row per accepted asset: every shard column but the arrays (tokens, vertices,
              faces), copied into the index so that queries never open the shards
    samples_full  a view over the finished shard files with every column, the arrays included
              (absolute paths: move OUT, re-index)
    assets    the manifest (one row per asset, accepted or not), with its typed metadata:
              origin, license, licenses, face/vertex/animation counts, age_restricted,
              categories, tags (list<string>), lvis_category
    missing   every listed file the manifest did not find: dataset, origin, file_identifier,
              cause, detail (OUT/manifest.missing.parquet)
    rejects   every reject row: asset_id, stage, reason, detail, ...
    splits    (asset_id, split): pretrain = every accepted asset not held out; finetune = those of
              them passing the spec's `finetune_where`; val / test by a stable hash of asset_id,
              disjoint from pretrain and finetune
    build     (key, value): the spec and the build summary
It is written by one writer into a new file, then renamed over the old one; readers open it
read-only, with file access limited to the index and its shards (`connect_ro`), and `data sql`
runs exactly one SELECT-type statement (SELECT, WITH ... SELECT, DESCRIBE, SUMMARIZE, SHOW).

Every shard and reject file is checked against its done marker (size, and the sha256 the
marker records) before it is indexed or summarised: a file truncated or replaced after the
build is reported by name. Markers written before checksums existed are checked by size only.
An unfinished build (fewer done markers than planned shards) is refused unless `--partial`,
which is recorded in `build` (key `partial`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa

from seamgpt.pipeline.expr import ConditionError, column_types, compile_condition
from seamgpt.pipeline.manifest.parquet import read_manifest, read_missing
from seamgpt.pipeline.manifest.schema import MISSING_SCHEMA, ManifestError, missing_path_for
from seamgpt.pipeline.shards import REJECT_SCHEMA, SAMPLE_SCHEMA
from seamgpt.pipeline.spec import SplitConfig
from seamgpt.seam_extract.files import atomic_path, file_sha256, remove_stale_temps, temp_sibling
from seamgpt.seam_extract.limits import resource_limits
from seamgpt.seam_extract.tables import done_markers, table_from_parquet
from seamgpt.tokenizer.splits import SPLITS

LIST_COLUMNS = ("tokens", "vertices", "faces")  # per-sample arrays: in samples_full only


class DataIndexError(ValueError):
    """An OUT that cannot be indexed or queried; the message names the path and the reason."""


def split_hash(asset_id: str, salt: str) -> float:
    """Stable uniform [0, 1) of an asset id (independent of the build, the order, the machine)."""
    return int(hashlib.sha256(f"{salt}:{asset_id}".encode()).hexdigest()[:16], 16) / 2.0**64


def holdout_split(asset_id: str, cfg: SplitConfig, repository: str | None = None, share: float = 0.0) -> str | None:
    """"val", "test" or None (a training asset); with `holdout_by = "repository"` the hash is of
    the asset's repository (its asset_id when it has none). `share`: the fraction of the accepted
    assets its key holds; over `holdout_max_share` it always trains."""
    if share > cfg.holdout_max_share:
        return None
    key = repository if (cfg.holdout_by == "repository" and repository) else asset_id
    h = split_hash(key, cfg.salt)
    if h < cfg.val_fraction:
        return "val"
    if h < cfg.val_fraction + cfg.test_fraction:
        return "test"
    return None


def _done_shards(out: Path) -> list[str]:
    return [n for n in done_markers(out) if (out / "shards" / f"{n}.parquet").is_file()]


# The split rules as one statement: the stable hash of holdout_split (sha256 of "salt:<key>", the key
# the asset_id or, holding out by repository, the asset's repository from `assets`,
# its first 64 bits / 2^64) computed by DuckDB, so a 2M-row index never round-trips asset ids
# through Python. tests/test_index.py checks it against split_hash row by row.
SPLITS_SQL = """
CREATE TABLE splits AS
WITH k AS (
    SELECT samples.*, CASE WHEN $by_repository THEN coalesce(assets.repository, samples.asset_id) ELSE samples.asset_id END AS holdout_key
    FROM samples LEFT JOIN (SELECT asset_id, repository FROM assets) assets USING (asset_id)
), h AS (
    SELECT asset_id,
           -- a key (a repository) holding more than max_share of the accepted assets always trains
           CASE WHEN count(*) OVER (PARTITION BY holdout_key) > $max_share * count(*) OVER () THEN 1.0
                ELSE ('0x' || substr(sha256($salt || ':' || holdout_key), 1, 16))::UBIGINT::DOUBLE / 18446744073709551616.0 END AS h,
           coalesce(({where}), false) AS fine
    FROM k
)
SELECT asset_id, CASE WHEN h < $val THEN 'val' WHEN h < $val_test THEN 'test' ELSE 'pretrain' END AS split FROM h
UNION ALL
SELECT asset_id, 'finetune' AS split FROM h WHERE h >= $val_test AND fine
ORDER BY split, asset_id
"""


def split_params(cfg: SplitConfig) -> dict:
    # the sum in Python, as holdout_split computes it: the same float, the same boundary
    return {"salt": cfg.salt, "val": cfg.val_fraction, "val_test": cfg.val_fraction + cfg.test_fraction,
            "by_repository": cfg.holdout_by == "repository", "max_share": cfg.holdout_max_share}


def _shard_files(out: Path, name: str) -> tuple[tuple[str, Path], tuple[str, Path]]:
    return (("shard", out / "shards" / f"{name}.parquet"),
            ("reject", out / "rejects" / f"{name.replace('shard', 'rejects', 1)}.parquet"))


def verify_shards(out: str | Path, names: list[str] | None = None, checksum: bool = True) -> int:
    """Check each done shard's sample and reject files against its marker; returns how many
    files had no recorded checksum (old markers: size only). Raises DataIndexError naming the
    first file that is missing, of another size, or of another sha256."""
    out = Path(out)
    _refuse_links(out)
    unchecked = 0
    names = names if names is not None else done_markers(out)
    for name in names:
        marker = out / "_done" / f"{name}.json"
        try:
            m = json.loads(marker.read_text())
        except (OSError, ValueError) as exc:
            raise DataIndexError(f"{marker}: unreadable done marker ({exc})") from None
        if not isinstance(m, dict):
            raise DataIndexError(f"{marker}: done marker is not a JSON object")
        for kind, f in _shard_files(out, name):
            fix = f"delete {marker} and rerun `seamgpt data build` to rebuild it"
            if not f.is_file():
                raise DataIndexError(f"{f}: missing, but {marker.name} marks it done; {fix}")
            size, want = f.stat().st_size, m.get(f"{kind}_bytes")
            if want is not None and size != want:
                raise DataIndexError(f"{f}: {size} bytes, its done marker {marker.name} says {want} (truncated or replaced after the build); {fix}")
            want_sha = m.get(f"{kind}_sha256")
            if want_sha is None:
                unchecked += 1
            elif checksum and file_sha256(f) != want_sha:
                raise DataIndexError(f"{f}: sha256 differs from its done marker {marker.name} (modified or replaced after the build); {fix}")
    return unchecked


def planned_shards(out: Path, spec: dict) -> int | None:
    """How many shards the build plans (manifest rows / shard_rows), or None if unknown."""
    import pyarrow.parquet as pq

    try:
        rows = pq.ParquetFile(out / "manifest.parquet").metadata.num_rows
        per = int((spec.get("build") or {}).get("shard_rows", 512))
    except (OSError, ValueError, TypeError, pa.ArrowException):
        return None
    return -(-rows // per) if per > 0 else None


def build_index(out: str | Path, log=print, partial: bool = False, timings: dict | None = None) -> Path:
    """Write OUT/index.duckdb; `timings`, when given, gets the seconds of each step."""
    out = Path(out).resolve()
    timings = {} if timings is None else timings
    t_last = [time.perf_counter()]

    def mark(step: str) -> None:
        now = time.perf_counter()
        timings[step] = round(now - t_last[0], 3)
        t_last[0] = now

    spec_file = out / "spec.json"
    if not spec_file.is_file():
        raise DataIndexError(f"{out}: not a build output (no spec.json); run `seamgpt data build` first")
    try:
        spec = json.loads(spec_file.read_text())["spec"]
        splits_cfg = SplitConfig(**spec.get("splits", {}))
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise DataIndexError(f"{spec_file}: unreadable spec ({exc})") from None
    manifest = out / "manifest.parquet"
    if not manifest.is_file():
        raise DataIndexError(f"{manifest}: missing; the build did not get past its manifest")
    unchecked = verify_shards(out, done_markers(out))
    if unchecked:
        log(f"warning: {unchecked} shard file(s) have done markers without a checksum (written before checksums); checked by size only")
    names = _done_shards(out)
    planned = planned_shards(out, spec)
    unfinished = planned is None or len(names) < planned
    if unfinished and not partial:
        raise DataIndexError(
            f"{out}: unfinished build ({len(names)} of {planned if planned is not None else '?'} shards done); "
            "rerun `seamgpt data build` to finish it, or pass --partial to index what is there"
        )
    if unfinished:
        log(f"WARNING: partial index of an unfinished build: {len(names)} of {planned} shards; recorded in the build table (key 'partial')")
    final = out / "index.duckdb"
    with _index_writer(final) as tmp:  # readers never open a half-written index
        for p in (tmp, Path(str(tmp) + ".wal")):
            if p.exists():
                p.unlink()
        con = duckdb.connect(str(tmp))
        try:
            shard_files = [str(out / "shards" / f"{n}.parquet") for n in names]
            reject_files = [str(out / "rejects" / f"{n.replace('shard', 'rejects', 1)}.parquet") for n in names]
            table_from_parquet(con, "samples_full", shard_files, SAMPLE_SCHEMA, view=True)
            # one scan of the shards' scalar columns into a table: every query over `samples` then
            # reads the index alone, not thousands of shard footers (a view over 4,900 shards spends
            # seconds per query opening them) nor the list columns
            con.execute(f"CREATE TABLE samples AS SELECT * EXCLUDE ({', '.join(LIST_COLUMNS)}) FROM samples_full ORDER BY asset_id")
            mark("samples")
            # through read_manifest: the typed metadata columns exist even in an older build's manifest
            try:
                assets_tbl = read_manifest(manifest)
                missing_file = missing_path_for(manifest)
                missing_tbl = read_missing(missing_file) if missing_file.is_file() else MISSING_SCHEMA.empty_table()
            except ManifestError as exc:
                raise DataIndexError(str(exc)) from None
            for name, tbl in (("assets", assets_tbl), ("missing", missing_tbl)):
                con.register(f"{name}_in", tbl)
                order = "asset_id" if name == "assets" else "dataset, file_identifier"
                con.execute(f"CREATE TABLE {name} AS SELECT * FROM {name}_in ORDER BY {order}")
                con.unregister(f"{name}_in")
            mark("assets")
            table_from_parquet(con, "rejects", [f for f in reject_files if Path(f).is_file()], REJECT_SCHEMA, order=" ORDER BY asset_id")
            mark("rejects")
            try:
                # parsed and checked against the index's scalar columns, literals as parameters
                # (pipeline.expr); its `?` placeholders become named ones beside the split parameters
                cond, params = compile_condition(splits_cfg.finetune_where, {k: v for k, v in column_types(SAMPLE_SCHEMA).items() if k not in LIST_COLUMNS})
                names_iter = iter(range(len(params)))
                cond = re.sub(r"\?", lambda _m: f"$where{next(names_iter)}", cond)
                con.execute(SPLITS_SQL.format(where=cond), {**split_params(splits_cfg), **{f"where{i}": v for i, v in enumerate(params)}})
            except (duckdb.Error, ConditionError) as exc:
                raise DataIndexError(f"{spec_file}: splits.finetune_where {splits_cfg.finetune_where!r} is not a valid condition over samples ({str(exc).splitlines()[0]})") from None
            mark("splits")
            summary = (out / "summary.json").read_text() if (out / "summary.json").is_file() else "{}"
            con.execute("CREATE TABLE build (key VARCHAR, value VARCHAR)")
            con.execute("INSERT INTO build VALUES ('spec', ?), ('summary', ?), ('out', ?), ('partial', ?)",
                        [json.dumps(spec), summary, str(out), json.dumps({"partial": unfinished, "shards_done": len(names), "shards_planned": planned})])
            counts = dict(con.execute("SELECT split, count(*) FROM splits GROUP BY split").fetchall())
            n_rej = con.execute("SELECT count(*) FROM rejects").fetchone()[0]
            n_assets = con.execute("SELECT count(*) FROM assets").fetchone()[0]
            n_samples = con.execute("SELECT count(*) FROM samples").fetchone()[0]
            missing_counts = con.execute("SELECT cause, count(*) FROM missing GROUP BY cause ORDER BY cause").fetchall()
            con.execute("CHECKPOINT")
            mark("checkpoint")
        finally:
            con.close()
    log(
        f"index {final}: {n_samples} samples in {len(names)} shards, {n_rej} rejects, {n_assets} assets, "
        f"{sum(n for _, n in missing_counts)} missing" + (f" ({', '.join(f'{c} {n}' for c, n in missing_counts)})" if missing_counts else "") + "; "
        + ", ".join(f"{s} {counts.get(s, 0)}" for s in SPLITS)
    )
    return final


@contextmanager
def _index_writer(final: Path):
    """atomic_path for the index: the temporary files of an earlier writer that was killed (or
    whose disk filled) are removed first, this one's (its DuckDB .wal included) whatever
    happens, and a write that fails (disk full) is one line; the old index stays."""
    remove_stale_temps(final)
    wal = Path(str(temp_sibling(final)) + ".wal")
    try:
        with atomic_path(final) as tmp:
            yield tmp
    except (duckdb.Error, OSError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        kept = "the previous index is kept" if final.is_file() else "no index written"
        raise DataIndexError(f"{final}: cannot write the index ({why}); {kept}") from None
    finally:
        wal.unlink(missing_ok=True)


def _index_path(out: str | Path) -> Path:
    return Path(out) / "index.duckdb" if Path(out).is_dir() else Path(out)


# `data sql`'s limits (`--max-rows`, `--timeout`, `--memory-mb`, `--threads`): every query
# runs under all of them, set on the connection before its configuration is locked
SQL_MAX_ROWS = 200
SQL_TIMEOUT_S = 60.0
SQL_MEMORY_MB = 2048
SQL_THREADS_MAX = 8  # the default thread count: the CPUs this process may use, at most this
SQL_HEADROOM_MB = 512  # the process's own cap: DuckDB's limit plus this for what it does not track


def default_threads() -> int:
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, min(SQL_THREADS_MAX, n))


def _refuse_links(folder: Path) -> None:
    """A symbolic link planted in shards/ or rejects/ would let a query (or the index) read
    whatever it points at: refused by name."""
    for sub in ("shards", "rejects"):
        d = folder / sub
        if d.is_dir():
            for p in sorted(d.iterdir()):
                if p.is_symlink():
                    raise DataIndexError(f"{p}: a symbolic link in {sub}/ (to {os.readlink(p)}); refusing to read through it "
                                         f"(a build writes plain files there: remove the link)")


def connect_ro(out: str | Path, *, memory_mb: int = SQL_MEMORY_MB, threads: int | None = None) -> duckdb.DuckDBPyConnection:
    """The index, read-only, reading no file but its own shards: external access off except
    for OUT/shards/*.parquet (plain files: a link there is refused), no extension installed or
    loaded, DuckDB's memory limit and thread count set, nothing spilled to disk, and the
    configuration locked so a query cannot undo any of it."""
    path = _index_path(out)
    if not path.is_file():
        raise DataIndexError(f"{path}: no index; run `seamgpt data index {out}` first")
    if memory_mb < 1 or (threads is not None and threads < 1):
        raise DataIndexError(f"memory limit ({memory_mb} MB) and threads ({threads}) must be >= 1")
    folder = path.resolve().parent
    _refuse_links(folder)
    shards = sorted(str(p) for p in (folder / "shards").glob("shard-*.parquet"))
    try:
        con = duckdb.connect(str(path), read_only=True, config={
            "autoinstall_known_extensions": False,
            "autoload_known_extensions": False,
            "allow_community_extensions": False,
        })
    except duckdb.Error as exc:
        raise DataIndexError(f"{path}: cannot open ({str(exc).splitlines()[0]})") from None
    # allowed_paths can only be set once the database runs, so these go after connect
    con.execute("SET enable_progress_bar = false")
    con.execute(f"SET memory_limit = '{int(memory_mb)}MB'")
    con.execute(f"SET threads = {int(threads or default_threads())}")
    con.execute("SET temp_directory = ''")  # a query never writes a file, spilled or not
    con.execute("SET allowed_paths = ?", [shards])
    con.execute("SET allowed_directories = ?", [[]])
    con.execute("SET enable_external_access = false")
    con.execute("SET lock_configuration = true")
    return con


READ_ONLY_HINT = "only one SELECT, WITH ... SELECT, DESCRIBE, SUMMARIZE or SHOW statement is allowed"


def read_only_statement(sql: str) -> duckdb.Statement:
    """Exactly one statement of SELECT type, by DuckDB's own parser (DESCRIBE, SUMMARIZE and
    SHOW parse as SELECT); anything else is refused with its statement type."""
    try:
        stmts = duckdb.extract_statements(sql)
    except duckdb.Error as exc:
        raise DataIndexError(f"query failed: {str(exc).splitlines()[0]}") from None
    if len(stmts) != 1:
        raise DataIndexError(f"query refused: {len(stmts)} statements given; {READ_ONLY_HINT}")
    st = stmts[0]
    if st.type != duckdb.StatementType.SELECT:
        raise DataIndexError(f"query refused: {st.type.name} statement; {READ_ONLY_HINT}")
    return st


def _cell(v, width: int = 48) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        items = list(v)
        shown = ", ".join(_cell(x, 12) for x in items[:6])
        s = f"[{shown}{', ...' if len(items) > 6 else ''}] ({len(items)})" if len(items) > 6 else f"[{shown}]"
    elif isinstance(v, float):
        s = f"{v:.6g}" if math.isfinite(v) else str(v)
    elif v is None:
        s = "NULL"
    else:
        s = str(v)
    return s if len(s) <= width else s[: width - 3] + "..."


def format_rows(columns: list[str], rows: list[tuple], fmt: str = "table", max_rows: int = 200, more: bool = False) -> str:
    """Rows as a table, CSV or JSON. `more`: rows past these were not fetched (the table's last
    line says so; `data sql` tells it on stderr for CSV and JSON, whose text stays parseable)."""
    if fmt == "json":
        def conv(v):
            if isinstance(v, (np.ndarray,)):
                return v.tolist()
            if isinstance(v, (bytes, bytearray)):
                return v.hex()
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v
        return json.dumps([{c: conv(v) for c, v in zip(columns, r)} for r in rows], default=str, indent=1)
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([json.dumps(v) if isinstance(v, (list, dict)) else ("" if v is None else v) for v in r])
        return buf.getvalue().rstrip("\n")
    shown = rows[:max_rows]
    cells = [[_cell(v) for v in r] for r in shown]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    line = "  ".join(c.ljust(w) for c, w in zip(columns, widths))
    out = [line, "  ".join("-" * w for w in widths)]
    for r in cells:
        out.append("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    if more:
        out.append(f"(first {len(shown)} rows shown; the query stopped there: --max-rows {max_rows})")
    else:
        out.append(f"({len(rows)} row{'s' if len(rows) != 1 else ''}{f', first {max_rows} shown' if len(rows) > max_rows else ''})")
    return "\n".join(out)


def query_rows(out: str | Path, sql: str, *, max_rows: int = SQL_MAX_ROWS, timeout_s: float = SQL_TIMEOUT_S,
               memory_mb: int = SQL_MEMORY_MB, threads: int | None = None) -> tuple[list[str], list[tuple], bool]:
    """(columns, at most `max_rows` rows, whether more were left unfetched) of one read-only
    query. Rows are streamed (fetchmany) and the query stops at `max_rows`; it runs under
    DuckDB's memory limit and thread count, and is interrupted past `timeout_s` (0: none).
    Each limit ends in one line naming it."""
    if max_rows < 1 or timeout_s < 0:
        raise DataIndexError(f"--max-rows must be >= 1 and --timeout >= 0 (got {max_rows}, {timeout_s:g})")
    st = read_only_statement(sql)
    index = _index_path(out)
    folder = index.resolve().parent
    if (folder / "_done").is_dir():
        verify_shards(folder, checksum=False)  # sizes only: cheap enough for every query
    con = connect_ro(out, memory_mb=memory_mb, threads=threads)
    expired = threading.Event()

    def expire() -> None:
        expired.set()
        con.interrupt()

    timer = threading.Timer(timeout_s, expire) if timeout_s else None
    rows: list[tuple] = []
    cols: list[str] = []
    # what DuckDB allocates outside its buffer manager (a repeat() of 500 MB) and the rows held
    # here are capped too: private memory (RLIMIT_DATA; DuckDB's threads keep working under it)
    try:
        with resource_limits(str(index), timeout_s=0, memory_mb=memory_mb + SQL_HEADROOM_MB, memory_mode="data"):
            if timer is not None:
                timer.daemon = True
                timer.start()
            try:
                cur = con.execute(st.query)
                cols = [d[0] for d in cur.description] if cur.description is not None else []
                while cols and len(rows) <= max_rows:
                    chunk = cur.fetchmany(min(2048, max_rows + 1 - len(rows)))
                    if not chunk:
                        break
                    rows.extend(chunk)
            except duckdb.InterruptException:
                raise DataIndexError(f"{index}: query stopped at the {timeout_s:g} s time limit (--timeout)") from None
            except duckdb.OutOfMemoryException:
                raise DataIndexError(f"{index}: query over the {memory_mb} MB memory limit (--memory-mb)") from None
            except duckdb.Error as exc:
                if expired.is_set():
                    raise DataIndexError(f"{index}: query stopped at the {timeout_s:g} s time limit (--timeout)") from None
                why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise DataIndexError(f"{index}: query failed: {why}") from None
            except MemoryError:
                raise DataIndexError(f"{index}: out of memory holding the query's rows (lower --max-rows)") from None
            except RecursionError:
                raise DataIndexError(f"{index}: query failed: nested too deeply") from None
    finally:
        if timer is not None:
            timer.cancel()
        con.close()
    return cols, rows[:max_rows], len(rows) > max_rows


def run_sql(out: str | Path, sql: str, fmt: str = "table", max_rows: int = SQL_MAX_ROWS, **limits) -> str:
    """The query's rows as text (format_rows); `limits`: query_rows' timeout_s, memory_mb, threads."""
    cols, rows, more = query_rows(out, sql, max_rows=max_rows, **limits)
    if not cols:
        return ""
    return format_rows(cols, rows, fmt, max_rows, more=more)


def _histogram(values: np.ndarray, title: str, log_bins: bool, n_bins: int = 10, width: int = 40) -> list[str]:
    values = np.asarray(values, np.float64)  # NULLs arrive as NaN
    values = values[np.isfinite(values)]
    if not len(values):
        return [f"{title}: (no data)"]
    lo, hi = float(values.min()), float(values.max())
    lines = [f"{title} (n={len(values)}, min {lo:.4g}, median {float(np.median(values)):.4g}, max {hi:.4g})"]
    uniq = np.unique(values)
    if len(uniq) <= n_bins + 2 and np.all(uniq == np.round(uniq)):
        # few integer values (islands of simple meshes): one bar per value
        counts = [(float(u), int((values == u).sum())) for u in uniq]
        top = max(c for _, c in counts)
        for u, c in counts:
            lines.append(f"  {u:>23.0f} {'#' * int(round(width * c / top)):<{width}} {c}")
        return lines
    if log_bins and lo > 0 and hi / lo > 20:
        edges = np.geomspace(lo, hi, n_bins + 1)
    else:
        edges = np.linspace(lo, hi if hi > lo else lo + 1, n_bins + 1)
    counts, _ = np.histogram(values, edges)
    top = max(1, int(counts.max()))
    for c, a, b in zip(counts, edges[:-1], edges[1:]):
        lines.append(f"  {a:>10.4g} - {b:<10.4g} {'#' * int(round(width * c / top)):<{width}} {c}")
    return lines


def stats_text(out: str | Path) -> str:
    folder = _index_path(out).resolve().parent
    if (folder / "_done").is_dir():
        verify_shards(folder)
    con = connect_ro(out)
    try:
        lines = []
        n_assets = con.execute("SELECT count(*) FROM assets").fetchone()[0]
        n_samples = con.execute("SELECT count(*) FROM samples").fetchone()[0]
        n_rej = con.execute("SELECT count(*) FROM rejects").fetchone()[0]
        lines.append(f"assets {n_assets}: {n_samples} samples, {n_rej} rejects" + ("" if n_samples + n_rej == n_assets else "  (build unfinished: not every asset accounted for)"))
        lines.append("")
        lines.append("per split and source:")
        rows = con.execute(
            "SELECT sp.split, s.source, count(*) AS n, sum(s.n_tokens) AS tokens FROM splits sp JOIN samples s USING (asset_id) "
            "GROUP BY sp.split, s.source ORDER BY array_position(['pretrain','finetune','val','test'], sp.split), s.source"
        ).fetchall()
        lines.append(format_rows(["split", "source", "assets", "tokens"], rows))
        lines.append("")
        lines.append("rejects by stage and reason:")
        rows = con.execute("SELECT stage, reason, count(*) AS n FROM rejects GROUP BY ALL ORDER BY n DESC, stage, reason").fetchall()
        lines.append(format_rows(["stage", "reason", "assets"], rows))
        lines.append("")
        asset_cols = {r[0] for r in con.execute("SELECT column_name FROM duckdb_columns() WHERE table_name = 'assets'").fetchall()}
        if "repository" in asset_cols and con.execute("SELECT count(repository) FROM assets").fetchone()[0]:
            # a corpus of repositories: what each one and each license gave (indexes before 2026-12 lack the column)
            lines.append("per repository (assets after dedup, accepted, held out as, top reject reasons):")
            rows = con.execute(
                "WITH r AS (SELECT asset_id, reason FROM rejects), "
                "top AS (SELECT repository, string_agg(reason || ' ' || n, ', ' ORDER BY n DESC, reason) AS reasons FROM "
                "  (SELECT a.repository, r.reason, count(*) AS n FROM assets a JOIN r USING (asset_id) GROUP BY ALL) GROUP BY repository) "
                "SELECT a.repository, count(*) AS assets, count(s.asset_id) AS accepted, "
                "  coalesce(any_value(sp.split) FILTER (WHERE sp.split IN ('val', 'test')), '') AS held_out, "
                "  coalesce(any_value(top.reasons), '') AS rejects "
                "FROM assets a LEFT JOIN samples s USING (asset_id) LEFT JOIN splits sp ON sp.asset_id = s.asset_id AND sp.split IN ('val', 'test') "
                "LEFT JOIN top ON top.repository = a.repository "
                "GROUP BY a.repository ORDER BY accepted DESC, assets DESC, a.repository"
            ).fetchall()
            n_repos = len(rows)
            n_with = sum(1 for r in rows if r[2])
            lines.append(format_rows(["repository", "assets", "accepted", "held_out", "rejects"], rows, max_rows=1000))
            lines.append(f"{n_repos} repositories, {n_with} with accepted assets")
            lines.append("")
            lines.append("per license (assets, accepted):")
            rows = con.execute(
                "SELECT coalesce(a.license, '(none)') AS license, coalesce(a.license_terms, '') AS terms, count(*) AS assets, count(s.asset_id) AS accepted "
                "FROM assets a LEFT JOIN samples s USING (asset_id) GROUP BY ALL ORDER BY accepted DESC, assets DESC, license"
            ).fetchall()
            lines.append(format_rows(["license", "terms", "assets", "accepted"], rows, max_rows=1000))
            lines.append("")
        has_missing = con.execute("SELECT count(*) FROM duckdb_tables() WHERE table_name = 'missing'").fetchone()[0]
        if has_missing:  # an index written before the missing table had none
            lines.append("listed files not found (missing) by dataset and cause:")
            rows = con.execute("SELECT dataset, cause, count(*) AS n FROM missing GROUP BY ALL ORDER BY n DESC, dataset, cause").fetchall()
            lines.append(format_rows(["dataset", "cause", "files"], rows))
            lines.append("")
        # column arrays straight from DuckDB: no Python object per value at 2M rows
        cols = con.execute("SELECT n_faces_orig::DOUBLE AS a, n_faces::DOUBLE AS b, islands::DOUBLE AS c, R::DOUBLE AS d, n_tokens::DOUBLE AS e FROM samples").fetchnumpy()
        if len(cols["a"]):
            for title, key, lg in (
                ("faces (input)", "a", True),
                ("faces (after remesh)", "b", True),
                ("islands", "c", True),
                ("R = seam segments / vertices", "d", False),
                ("tokens", "e", True),
            ):
                vals = cols[key]
                vals = vals.filled(np.nan) if np.ma.isMaskedArray(vals) else vals
                lines.extend(_histogram(vals, title, lg))
                lines.append("")
        return "\n".join(lines).rstrip()
    finally:
        con.close()


ATTRIBUTION_SQL = """
SELECT a.repository, json_extract_string(a.metadata, '$.metadata.path') AS path,
       json_extract_string(a.metadata, '$.metadata.commit') AS commit, a.license, a.license_terms,
       json_extract_string(a.metadata, '$.metadata.author') AS author,
       json_extract_string(a.metadata, '$.metadata.title') AS title,
       json_extract_string(a.metadata, '$.metadata.source_url') AS source_url,
       json_extract_string(a.metadata, '$.metadata.license_source') AS license_source,
       a.source_uid AS file_identifier, sp.split
FROM splits sp JOIN assets a USING (asset_id)
WHERE list_contains($splits, sp.split)
ORDER BY a.repository, path, a.source_uid
"""


def attribution_rows(out: str | Path, splits: list[str]) -> tuple[list[str], list[tuple]]:
    """(columns, rows): every asset of `splits` with what attribution needs (repository, path,
    commit, licence, author, title, source URL), from the manifest's metadata; for a model card."""
    bad = sorted(set(splits) - set(SPLITS))
    if bad:
        raise DataIndexError(f"unknown split(s) {bad}; known: {list(SPLITS)}")
    con = connect_ro(out)
    try:
        cur = con.execute(ATTRIBUTION_SQL, {"splits": list(splits)})
        cols = [d[0] for d in cur.description]
        return cols, cur.fetchall()
    finally:
        con.close()
