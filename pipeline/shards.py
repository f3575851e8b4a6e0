"""Shard and reject Parquet schemas (explicit, STYLE.md 8); they are written with
seam_extract.tables.write_shard.

    python -c "from seamgpt.pipeline.shards import SAMPLE_SCHEMA; print(SAMPLE_SCHEMA)"

Shard rows are what the trainer reads: ids and provenance, face/vertex counts before and after
remesh, the normalisation (x_norm = (x - norm_center) / norm_scale), the geometry in the
normalised [-1, 1]^3 frame (`vertices` V*3 float32 flattened, `faces` F*3 int32 flattened) to
sample the point condition at training time, the seam tokens (`tokens` list<uint16>,
`n_tokens`), seam statistics of the final mesh (seam_length in the normalised frame), the
filter metrics and the quality score.
"""

from __future__ import annotations

import pyarrow as pa

from seamgpt.filters import METRIC_COLUMNS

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
