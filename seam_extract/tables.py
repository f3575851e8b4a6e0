"""Parquet and DuckDB helpers of every layer that writes rows: the data engine's shards and
manifests (pipeline) and the preference pairs (infer.pairs) are written and indexed the same
way, from here.

    python -c "from seamgpt.seam_extract.tables import rows_to_table; import pyarrow as pa; \
print(rows_to_table([{'a': 1}], pa.schema([('a', pa.int32())])))"
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from seamgpt.seam_extract.files import atomic_path


def write_table_atomic(table: pa.Table, path: Path, **kw) -> None:
    """Write Parquet (zstd) to a temporary name in the same folder, fsync, rename."""
    with atomic_path(path, fsync=True) as tmp:
        pq.write_table(table, tmp, compression="zstd", **kw)


def _column(rows: list[dict], field: pa.Field) -> pa.Array:
    vals = [r.get(field.name) for r in rows]
    if pa.types.is_list(field.type) or pa.types.is_fixed_size_list(field.type):
        # numpy arrays go in without a Python round trip
        import numpy as np

        value_type = field.type.value_type
        if vals and all(isinstance(v, np.ndarray) for v in vals):
            lengths = np.array([len(v) for v in vals], np.int64)
            offsets = np.zeros(len(vals) + 1, np.int32)
            np.cumsum(lengths, out=offsets[1:])
            flat = np.concatenate(vals) if len(vals) else np.zeros(0)
            arr = pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), pa.array(flat, value_type))
            return arr.cast(field.type) if arr.type != field.type else arr
    return pa.array(vals, type=field.type)


def rows_to_table(rows: list[dict], schema: pa.Schema) -> pa.Table:
    """Rows (dicts; a key the schema lacks is ignored, a missing one is null) as a table of
    exactly `schema`."""
    return pa.Table.from_arrays([_column(rows, f) for f in schema], schema=schema)


def write_shard(rows: list[dict], path: Path, schema: pa.Schema, row_group_rows: int) -> int:
    """Rows sorted by asset_id -> Parquet (zstd, explicit schema), temp then rename; returns bytes."""
    rows = sorted(rows, key=lambda r: r["asset_id"])
    table = rows_to_table(rows, schema)
    write_table_atomic(table, path, row_group_size=max(1, row_group_rows), write_statistics=True)
    return Path(path).stat().st_size


def done_markers(out: Path) -> list[str]:
    """The shard names (`shard-*`) of a build OUT with a completion marker OUT/_done/NAME.json,
    sorted: what `seamgpt data index` and the trainer count as finished."""
    return sorted(p.stem for p in (Path(out) / "_done").glob("shard-*.json"))


def sql_str(s) -> str:
    """A SQL string literal of `s` (quotes doubled)."""
    return "'" + str(s).replace("'", "''") + "'"


def table_from_parquet(con, name: str, files: list, schema: pa.Schema, *, view: bool = False, order: str = "",
                       columns: str = "*") -> None:
    """DuckDB `name` over the Parquet files (a view, or a table in `order`, e.g. " ORDER BY
    asset_id"), their `columns`; an empty table of `schema` when there are none."""
    if files:
        lst = ", ".join(sql_str(f) for f in files)
        con.execute(f"CREATE {'VIEW' if view else 'TABLE'} {name} AS SELECT {columns} FROM read_parquet([{lst}]){order}")
    else:
        con.register(f"empty_{name}", schema.empty_table())
        con.execute(f"CREATE TABLE {name} AS SELECT {columns} FROM empty_{name}")
        con.unregister(f"empty_{name}")
