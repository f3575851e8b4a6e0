"""The manifest table and the missing table: their columns, the missing causes, and the
candidate a scanner finds (one file, before hashing)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa

ORIGINS = ("github", "thingiverse", "sketchfab", "smithsonian")

MANIFEST_SCHEMA = pa.schema(
    [
        pa.field("asset_id", pa.string(), nullable=False),  # sha256 hex of the main file
        pa.field("source", pa.string(), nullable=False),
        pa.field("source_uid", pa.string(), nullable=False),
        pa.field("path", pa.string(), nullable=False),  # absolute; "<archive>/<member>" inside an archive
        pa.field("file_type", pa.string(), nullable=False),
        pa.field("license", pa.string()),  # normalised (SPDX id where recognised, else as given)
        pa.field("companions", pa.list_(pa.string())),  # absolute paths of files the main file references
        pa.field("metadata", pa.string()),  # raw source metadata, JSON
        pa.field("size_bytes", pa.int64()),
        pa.field("duplicates", pa.list_(pa.string())),  # "source:source_uid" of collapsed duplicates
        # typed metadata (null where the source does not say)
        pa.field("origin", pa.string()),  # github | thingiverse | sketchfab | smithsonian
        pa.field("licenses", pa.list_(pa.string())),  # normalised licenses of this row and its duplicates
        pa.field("face_count", pa.int64()),
        pa.field("vertex_count", pa.int64()),
        pa.field("animation_count", pa.int64()),
        pa.field("age_restricted", pa.bool_()),
        pa.field("categories", pa.list_(pa.string())),
        pa.field("tags", pa.list_(pa.string())),
        pa.field("lvis_category", pa.string()),
        # derived: pipeline.licenses.license_terms(license); "<org>/<repo>" of a GitHub file;
        # the geometry fingerprint of pipeline.dedup (null unless the manifest was deduplicated by geometry)
        pa.field("license_terms", pa.string()),
        pa.field("repository", pa.string()),
        pa.field("geometry", pa.string()),
    ]
)
TYPED_FIELDS = ("face_count", "vertex_count", "animation_count", "age_restricted", "categories", "tags", "lvis_category")

MISSING_CAUSES = (
    "not_downloaded",  # listed, no file where the downloader puts it (a deleted repo, a 404, not fetched)
    "partial_download",  # only the downloader's "<path>.tmp" is there
    "sha256_mismatch",  # the file is not the one the annotation hashed (upstream changed it)
    "unsupported_type",  # a file type the loader does not read (fbx, usdz, blend, dae, ...)
    "unreadable_archive",  # the repository archive cannot be opened or the member read
    "outside_root",  # the file (a symlink target, a local_path) is outside ROOT
    "ambiguous",  # more than one file could be it, or annotations disagree on its sha256
    "no_metadata",  # (older manifests) a 3D-FUTURE model folder with no model_info.json entry: now kept, counted
)
MISSING_SCHEMA = pa.schema(
    [
        pa.field("dataset", pa.string(), nullable=False),  # the source name (spec `name`, else kind)
        pa.field("origin", pa.string()),
        pa.field("file_identifier", pa.string(), nullable=False),
        pa.field("cause", pa.string(), nullable=False),
        pa.field("detail", pa.string()),
    ]
)


@dataclass
class Candidate:
    source: str
    source_uid: str
    path: Path  # a file, or "<archive>/<member>"
    license: str | None = None
    companions: tuple[str, ...] = ()
    metadata: dict | None = None
    origin: str | None = None
    typed: dict = field(default_factory=dict)  # TYPED_FIELDS values
    digest: str | None = None  # sha256 when the scanner already hashed the file
    size: int | None = None
    notes: tuple[str, ...] = ()  # what a found file lacks, counted in the summary ("no_metadata")


class ManifestError(ValueError):
    """A layout that cannot be read; the message names the file and the reason."""


def missing_row(dataset: str, origin: str | None, file_identifier: str, cause: str, detail: str = "") -> dict:
    if cause not in MISSING_CAUSES:
        raise ValueError(f"unknown missing cause {cause!r}; known: {MISSING_CAUSES}")
    return {"dataset": dataset, "origin": origin, "file_identifier": str(file_identifier), "cause": cause, "detail": detail[:2000]}


def missing_table(rows: list[dict]) -> pa.Table:
    rows = sorted(rows, key=lambda r: (r["dataset"], r["file_identifier"], r["cause"]))
    return pa.Table.from_pylist(rows, schema=MISSING_SCHEMA)


def missing_path_for(manifest_path: str | Path) -> Path:
    """M.parquet -> M.missing.parquet (the missing table written beside a manifest)."""
    p = Path(manifest_path)
    stem = p.name[: -len(".parquet")] if p.name.endswith(".parquet") else p.name
    return p.with_name(stem + ".missing.parquet")


def cause_counts(rows: list[dict]) -> dict[str, int]:
    c = Counter(r["cause"] for r in rows)
    return {k: c[k] for k in MISSING_CAUSES if c[k]}
