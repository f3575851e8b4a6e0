"""Shard and reject Parquet schemas (explicit, STYLE.md 8) and their atomic writers.

    python -c "from pipeline.shards import SAMPLE_SCHEMA; print(SAMPLE_SCHEMA)"

Shard rows are what the trainer reads: ids and provenance, face/vertex counts before and after
remesh, the normalisation (x_norm = (x - norm_center) / norm_scale), the geometry in the
normalised [-1, 1]^3 frame (`vertices` V*3 float32 flattened, `faces` F*3 int32 flattened) to
sample the point condition at training time, the seam tokens (`tokens` list<uint16>,
`n_tokens`), seam statistics of the final mesh (seam_length in the normalised frame), the
filter metrics and the quality score.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from filters import METRIC_COLUMNS
from pipeline.manifest.parquet import write_table_atomic

_PROVENANCE = [
    pa.field("asset_id", pa.string(), nullable=False),
    pa.field("source", pa.string()),
    pa.field("source_uid", pa.string()),
    pa.field("path", pa.string()),
    pa.field("file_type", pa.string()),
    pa.field("license", pa.string()),
]

SAMPLE_SCHEMA = pa.schema(
    _PROVENANCE
    + [
        pa.field("n_faces_orig", pa.int32()),
        pa.field("n_vertices_orig", pa.int32()),
        pa.field("n_faces", pa.int32()),
        pa.field("n_vertices", pa.int32()),
        pa.field("remeshed", pa.bool_()),
        pa.field("norm_center", pa.list_(pa.float64(), 3)),
        pa.field("norm_scale", pa.float64()),
        pa.field("vertices", pa.list_(pa.float32())),
        pa.field("faces", pa.list_(pa.int32())),
        pa.field("tokens", pa.list_(pa.uint16())),
        pa.field("n_tokens", pa.int32()),
        pa.field("n_segments", pa.int32()),
        pa.field("n_degenerate", pa.int32()),
        pa.field("n_duplicate", pa.int32()),
        pa.field("islands", pa.int32()),
        pa.field("islands_orig", pa.int32()),
        pa.field("seam_edges", pa.int32()),
        pa.field("seam_length", pa.float64()),
        pa.field("R", pa.float64()),
        pa.field("boundary_edges", pa.int32()),
        pa.field("quality", pa.float64()),
    ]
    + [pa.field(k, pa.float64()) for k in METRIC_COLUMNS]
    + [pa.field("metrics_json", pa.string()), pa.field("spec_hash", pa.string())]
)

REJECT_SCHEMA = pa.schema(
    _PROVENANCE
    + [
        pa.field("stage", pa.string(), nullable=False),
        pa.field("reason", pa.string(), nullable=False),
        pa.field("detail", pa.string()),
        pa.field("n_faces", pa.int32()),
        pa.field("metrics_json", pa.string()),
    ]
)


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
    return pa.Table.from_arrays([_column(rows, f) for f in schema], schema=schema)


def write_shard(rows: list[dict], path: Path, schema: pa.Schema, row_group_rows: int) -> int:
    """Rows sorted by asset_id -> Parquet (zstd, explicit schema), temp then rename; returns bytes."""
    rows = sorted(rows, key=lambda r: r["asset_id"])
    table = rows_to_table(rows, schema)
    write_table_atomic(table, path, row_group_size=max(1, row_group_rows), write_statistics=True)
    return Path(path).stat().st_size
