"""The manifest and missing tables on disk: written atomically, read back checked against
their schemas (a hand-made manifest's faults named), within a read budget."""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from seamgpt.pipeline.manifest.schema import MANIFEST_SCHEMA, MISSING_CAUSES, MISSING_SCHEMA, ManifestError


# A manifest (or missing table) may hold at most this many bytes of values once read: the larger
# of a floor and a multiple of its size on disk. Real manifests (JSON metadata under zstd) read
# to a few times their size; a crafted one of repeated dictionary values can read to 100,000x.
READ_BUDGET_FLOOR = 256 << 20
READ_BUDGET_RATIO = 100


def _read_table(path: Path) -> pa.Table:
    try:
        return _read_bounded(path)
    except FileNotFoundError:
        raise ManifestError(f"{path}: no such file") from None
    except ManifestError:
        raise
    except MemoryError:
        raise ManifestError(f"{path}: out of memory reading it") from None
    except Exception as exc:
        raise ManifestError(f"{path}: unreadable Parquet ({type(exc).__name__}: {_one_line(exc)})") from None


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (pyarrow's carry newlines)."""
    return " ".join(str(exc).split())[:500]


def _read_bounded(path: Path) -> pa.Table:
    """The Parquet file, once `check_read_budget` has summed what its values take."""
    check_read_budget(path)
    return pq.read_table(path)


def check_read_budget(path: Path, columns: list[str] | None = None, row_groups: list[int] | None = None) -> None:
    """Refuse a Parquet file whose values would take more than its read budget: each row group
    is read with its string columns kept as dictionaries (about what they cost on disk) and
    the full size of their values summed before any of them is expanded."""
    import pyarrow.compute as pc

    size = Path(path).stat().st_size
    budget = max(READ_BUDGET_FLOOR, READ_BUDGET_RATIO * size)
    schema = pq.ParquetFile(path).schema_arrow
    fields = [f for f in schema if columns is None or f.name in columns]
    strings = [f.name for f in fields if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
    lists = [f"{f.name}.list.element" for f in fields if pa.types.is_list(f.type) and pa.types.is_string(f.type.value_type)]
    pf = pq.ParquetFile(path, read_dictionary=strings + lists)
    used = 0
    for i in range(pf.num_row_groups) if row_groups is None else row_groups:
        rg = pf.read_row_group(i, columns=[f.name for f in fields])
        for name in rg.column_names:
            for chunk in rg.column(name).chunks:
                arr = chunk.flatten() if pa.types.is_list(chunk.type) else chunk
                if pa.types.is_dictionary(arr.type):
                    used += int(pc.sum(pc.binary_length(arr.dictionary).take(arr.indices)).as_py() or 0) + 4 * len(arr)
                else:
                    used += arr.nbytes
        if used > budget:
            raise ManifestError(f"{path}: its values take over {budget >> 20} MB once read (row group {i} of "
                                f"{pf.num_row_groups}), more than {READ_BUDGET_RATIO}x its {size} bytes on disk; "
                                "refusing it (a table of repeated values, not one this engine writes)")


def read_missing(path: str | Path) -> pa.Table:
    """A missing table (M.missing.parquet), checked against MISSING_SCHEMA."""
    path = Path(path)
    t = _read_table(path)
    lacking = [f.name for f in MISSING_SCHEMA if f.name not in t.column_names]
    if lacking:
        raise ManifestError(f"{path}: not a missing table (no column(s) {lacking})")
    t = t.select(MISSING_SCHEMA.names).cast(MISSING_SCHEMA)
    bad = sorted(set(t.column("cause").to_pylist()) - set(MISSING_CAUSES))
    if bad:
        raise ManifestError(f"{path}: unknown cause(s) {bad}; known: {list(MISSING_CAUSES)}")
    return t


def read_manifest(path: str | Path) -> pa.Table:
    path = Path(path)
    t = _read_table(path)
    missing = [f.name for f in MANIFEST_SCHEMA if f.name not in t.column_names and f.name in ("asset_id", "path")]
    if missing:
        raise ManifestError(f"{path}: not a manifest (missing column(s) {missing})")
    # a hand-made manifest: wrong types and NULLs are named, not left to a cast traceback
    for f in MANIFEST_SCHEMA:
        if f.name not in t.column_names:
            continue
        col = t.column(f.name)
        if pa.types.is_string(f.type) and not (pa.types.is_string(col.type) or pa.types.is_large_string(col.type)):
            raise ManifestError(f"{path}: column {f.name!r} must hold strings, not {col.type}")
        if not f.nullable and col.null_count:
            first = next(i for i, v in enumerate(col.to_pylist()) if v is None)
            raise ManifestError(f"{path}: column {f.name!r} has {col.null_count} NULL value(s) (first in row {first})")
    for name in ("asset_id", "path"):  # every asset needs both, and an empty one names nothing
        empty = [i for i, v in enumerate(t.column(name).to_pylist()) if not v.strip()]
        if empty:
            raise ManifestError(f"{path}: column {name!r} is empty in row {empty[0]}")
    # fill optional columns so older/hand-made manifests still build
    cols = []
    for f in MANIFEST_SCHEMA:
        if f.name in t.column_names:
            try:
                cols.append(t.column(f.name).cast(f.type))
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError) as exc:
                raise ManifestError(f"{path}: column {f.name!r} of type {t.column(f.name).type} is not {f.type} ({exc})") from None
        elif f.name == "source":
            cols.append(pa.array(["manifest"] * len(t), f.type))
        elif f.name == "source_uid":
            cols.append(t.column("path").cast(pa.string()))
        elif f.name == "file_type":
            cols.append(pa.array([Path(p).suffix.lower().lstrip(".") for p in t.column("path").to_pylist()], f.type))
        else:
            cols.append(pa.nulls(len(t), f.type))
    t = pa.Table.from_arrays(cols, schema=MANIFEST_SCHEMA)
    t = _relative_to(t, path.parent)
    ids = t.column("asset_id").to_pylist()
    if len(set(ids)) != len(ids):
        raise ManifestError(f"{path}: duplicate asset_id values (a manifest has one row per asset)")
    return t.sort_by("asset_id")


def _relative_to(t: pa.Table, folder: Path) -> pa.Table:
    """A hand-made manifest's relative `path` and `companions` are relative to its own folder
    (resolved here: the build's isolated child runs in another working folder). Joined, not
    normalised: an archive member's name keeps its `..` for the load stage to refuse."""
    base = os.path.abspath(folder)

    def absolute(p):
        return p if p is None or os.path.isabs(p) else os.path.join(base, p)

    paths = t.column("path").to_pylist()
    if all(os.path.isabs(p) for p in paths) and all(os.path.isabs(c) for cs in t.column("companions").to_pylist() for c in cs or ()):
        return t
    i = t.schema.get_field_index("path")
    t = t.set_column(i, t.schema.field(i), pa.array([absolute(p) for p in paths], pa.string()))
    j = t.schema.get_field_index("companions")
    comps = [None if cs is None else [absolute(c) for c in cs] for cs in t.column("companions").to_pylist()]
    return t.set_column(j, t.schema.field(j), pa.array(comps, t.schema.field(j).type))
