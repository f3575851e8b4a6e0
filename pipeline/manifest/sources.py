"""The sources by kind: one scanner per layout (`scan`), and a build spec's sources into
OUT/manifest.parquet (`manifest_for_spec`)."""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa

from seamgpt.pipeline.manifest.folder import scan_folder
from seamgpt.pipeline.manifest.objaverse import scan_objaverse
from seamgpt.pipeline.manifest.objaverse_xl import scan_objaverse_xl
from seamgpt.pipeline.manifest.parquet import read_manifest, read_missing
from seamgpt.seam_extract.tables import write_table_atomic
from seamgpt.pipeline.manifest.schema import MANIFEST_SCHEMA, Candidate, ManifestError, missing_path_for, missing_table
from seamgpt.pipeline.manifest.table import build_manifest, manifest_summary
from seamgpt.pipeline.manifest.three_d_future import scan_3d_future

SOURCE_KINDS = ("objaverse", "objaverse-xl", "3d-future", "folder")

SCANNERS = {
    "objaverse": scan_objaverse,
    "objaverse-xl": scan_objaverse_xl,
    "3d-future": scan_3d_future,
    "folder": scan_folder,
}


def scan(kind: str, root: str | Path, source: str | None = None, annotations: str | Path | None = None) -> tuple[list[Candidate], list[dict]]:
    """(candidates: the files found, missing rows: the listed files not found). `annotations`
    (objaverse-xl only): an annotation Parquet to read instead of ROOT's own."""
    root = Path(root).expanduser()
    if kind not in SCANNERS:
        raise ManifestError(f"unknown source kind {kind!r}; choose from {', '.join(SOURCE_KINDS)}")
    if not root.is_dir():
        raise ManifestError(f"{root}: not a folder")
    if annotations is not None:
        if kind != "objaverse-xl":
            raise ManifestError(f"annotations are read for kind objaverse-xl only, not {kind!r}")
        return scan_objaverse_xl(root, source or kind, annotations=annotations)
    return SCANNERS[kind](root, source or kind)


def manifest_for_spec(spec, out: Path, log=print) -> pa.Table:
    """Scan a build spec's sources into OUT/manifest.parquet and OUT/manifest.missing.parquet
    (both reused when the manifest is present), keeping only the assets that pass the spec's
    `where` (pipeline.expr). Returns the manifest table."""
    from seamgpt.pipeline.expr import ConditionError, filter_table

    out = Path(out)
    mpath = out / "manifest.parquet"
    if mpath.is_file():
        return read_manifest(mpath)
    candidates: list[Candidate] = []
    tables: list[pa.Table] = []
    missing: list[dict] = []
    for s in spec.sources:
        if s.kind == "demo":
            from seamgpt.pipeline.demo import make_demo_assets

            folder = out / "demo_assets"
            make_demo_assets(folder, s.n_assets, s.seed, s.assemblies)
            c, lost = scan_folder(folder, source=s.name)
        elif s.kind == "manifest":
            tables.append(read_manifest(s.root))
            side = missing_path_for(s.root)
            if side.is_file():
                missing.extend(read_missing(side).to_pylist())
            continue
        else:
            c, lost = scan(s.kind, s.root, source=s.name, annotations=s.annotations or None)
        for x in c:
            x.source = s.name
        candidates.extend(c)
        missing.extend(lost)
    table, counts = build_manifest(candidates, missing=missing)
    if tables:
        merged = pa.concat_tables([table] + [t.select(MANIFEST_SCHEMA.names).cast(MANIFEST_SCHEMA) for t in tables])
        seen, keep = set(), []
        for i, a in enumerate(merged.column("asset_id").to_pylist()):
            if a not in seen:
                seen.add(a)
                keep.append(i)
        table = merged.take(pa.array(keep, pa.int64())).sort_by("asset_id")
    if spec.dedup == "geometry":
        from seamgpt.pipeline.dedup import deduplicate

        workers = spec.build.workers or max(1, min(4, os.cpu_count() or 1))
        table = deduplicate(table, counts, spec, workers=workers, source_order=[s.name for s in spec.sources], log=log)
    excluded = 0
    if spec.where.strip():
        try:
            table, excluded = filter_table(table, spec.where)
        except ConditionError as exc:
            raise ManifestError(f"{spec.spec_path or 'spec'}: where {spec.where!r}: {exc}") from None
    given = sum(t.num_rows for t in tables)
    line = manifest_summary("manifest", counts, missing) if candidates or not tables else \
        f"manifest: {table.num_rows + excluded} assets read from {', '.join(s.root for s in spec.sources if s.kind == 'manifest')}"
    if candidates and tables:
        line += f"; {given} more rows read from manifest file(s)"
    log(line + (f"; {excluded} assets left out by where {spec.where!r}" if spec.where.strip() else ""))
    write_table_atomic(missing_table(missing), missing_path_for(mpath))
    write_table_atomic(table, mpath)
    return table
