"""Candidates -> the manifest table: every main file hashed, rows with the same sha256
collapsed into the first, and the one-line summary (listed = found + missing)."""

from __future__ import annotations

import json
import os
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pyarrow as pa

from seamgpt.pipeline.archives import ArchiveError, RepoArchive, split_archive_path
from seamgpt.pipeline.licenses import license_terms
from seamgpt.pipeline.manifest.files import sha256_file
from seamgpt.pipeline.manifest.objaverse_xl import repository_of
from seamgpt.pipeline.manifest.schema import MANIFEST_SCHEMA, TYPED_FIELDS, Candidate, cause_counts, missing_row


def _licenses(*values) -> list[str]:
    out = []
    for v in values:
        if v is not None and v not in out:
            out.append(v)
    return sorted(out)


def _sha_of(c: Candidate) -> tuple[str | None, int | None]:
    if c.digest is not None:
        return c.digest, c.size
    try:
        split = split_archive_path(c.path)
        if split is not None:
            with RepoArchive(split[0]) as ar:
                return ar.sha256(split[1]), ar.size(split[1])
        return sha256_file(c.path), c.path.stat().st_size
    except (OSError, ArchiveError, KeyError):
        return None, None


def build_manifest(candidates: list[Candidate], threads: int = 4, missing: list[dict] | None = None) -> tuple[pa.Table, dict]:
    """Hash every candidate's main file and collapse duplicates; returns (table sorted by
    asset_id, counters). A candidate that cannot be read is appended to `missing`."""
    with ThreadPoolExecutor(max(1, threads)) as ex:
        hashed = list(ex.map(_sha_of, candidates))
    rows: dict[str, dict] = {}
    unreadable = 0
    for c, (digest, size) in zip(candidates, hashed):
        if digest is None:
            unreadable += 1
            if missing is not None:
                missing.append(missing_row(c.source, c.origin, c.source_uid, "not_downloaded", f"{c.path}: vanished or unreadable while hashing"))
            continue
        if digest in rows:
            kept = rows[digest]
            kept["duplicates"].append(f"{c.source}:{c.source_uid}")
            if kept["license"] is None and c.license is not None:
                kept["license"] = c.license  # a copy without provenance must not hide the license
            kept["licenses"] = _licenses(*kept["licenses"], c.license)
            if kept["origin"] is None:
                kept["origin"] = c.origin
            for k in TYPED_FIELDS:
                if kept[k] is None and c.typed.get(k) is not None:
                    kept[k] = c.typed[k]
            if kept["metadata"] is None and c.metadata is not None:
                kept["metadata"] = json.dumps(c.metadata, sort_keys=True, default=str)
            continue
        # absolute, symlinks kept: a Hugging Face snapshot's file keeps its name (its blob has none)
        p = os.path.abspath(c.path)
        rows[digest] = {
            "asset_id": digest,
            "source": c.source,
            "source_uid": c.source_uid,
            "path": p,
            "file_type": Path(c.path).suffix.lower().lstrip("."),
            "license": c.license,
            "companions": list(c.companions),
            "metadata": json.dumps(c.metadata, sort_keys=True, default=str) if c.metadata is not None else None,
            "size_bytes": int(size),
            "duplicates": [],
            "origin": c.origin,
            "licenses": _licenses(c.license),
            **{k: c.typed.get(k) for k in TYPED_FIELDS},
            "repository": repository_of(c.source_uid) if c.origin == "github" else None,
            "geometry": None,
        }
    ordered = [rows[k] for k in sorted(rows)]
    for r in ordered:
        r["license_terms"] = license_terms(r["license"])
    table = pa.Table.from_pylist(ordered, schema=MANIFEST_SCHEMA)
    n_dup = sum(len(r["duplicates"]) for r in ordered)
    notes = Counter(n for c in candidates for n in c.notes)
    return table, {"candidates": len(candidates), "assets": len(ordered), "duplicates": n_dup, "unreadable": unreadable,
                   "notes": dict(sorted(notes.items()))}


def manifest_summary(path, counts: dict, missing: list[dict]) -> str:
    """One line: assets, files found, duplicates, missing by cause; listed = found + missing."""
    n_found = counts["candidates"] - counts["unreadable"]
    by_cause = cause_counts(missing)
    causes = ", ".join(f"{k} {v}" for k, v in by_cause.items()) or "none"
    listed = n_found + len(missing)
    geo = counts.get("geometry_duplicates")
    dups = (f"{counts['duplicates'] + geo} duplicates collapsed: {counts['duplicates']} same file, {geo} same geometry"
            if geo is not None else f"{counts['duplicates']} duplicates collapsed")
    notes = "".join(f"; {n} kept without {k.removeprefix('no_')} ({k})" for k, n in (counts.get("notes") or {}).items())
    return (
        f"{path}: {counts['assets']} assets from {n_found} files found "
        f"({dups}); listed {listed} = found {n_found} + missing {len(missing)} ({causes})"
        + notes
    )
