"""Duplicates by geometry: the same model as .glb and .gltf, Draco or not, re-exported, moved,
rotated, rescaled or with its vertices in another order.

    python -c "from seamgpt.pipeline.dedup import geometry_descriptor; from seamgpt.seam_extract.procedural import uv_torus; \\
print(geometry_descriptor(uv_torus()))"

The sha256 of the main file (the asset id) collapses byte-identical copies; this collapses
copies whose *geometry* is the same. Each manifest row's main file is loaded by the build's own
loader in the isolated child (pipeline.isolate, the build's per-asset time and memory limits),
and described by:

- the key: face and vertex counts after the loader's welding and its dropping of degenerate
  faces (exact: re-exports of one model keep them; vertex order, file format and Draco do not
  change them);
- the descriptor, invariant to vertex and face order, translation, rotation, reflection and
  uniform scale: the sorted eigenvalues of the area-weighted second moment of the face
  centroids, and the area-weighted quantiles (10%, ..., 90%) of their distance from the area
  centroid, both in units of sqrt(surface area).

Two rows are the same geometry when their keys are equal and every descriptor entry agrees
within `DESC_RTOL` (relative) + `DESC_ATOL`: Draco's 11-14 bit quantisation moves them by
about 1e-4, different models with equal counts by far more. Within a group the kept row is the
best by the stated rule: license class first (pipeline.licenses.TERMS order: open, then
non-commercial, ...), then completeness (more faces with UVs, a license stated, more
companion files), then the sources' order and the asset id. The others are listed in the kept
row's `duplicates` ("source:source_uid") and their licenses in its `licenses`; the manifest's
`geometry` column holds the group's fingerprint (key and the kept row's rounded descriptor).
A row whose file does not load keeps `geometry` null and goes on to the build, which rejects it
with its reason.
"""

from __future__ import annotations

import hashlib
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pyarrow as pa

from seamgpt.pipeline.licenses import TERMS, license_terms

DESC_RTOL = 2e-3
DESC_ATOL = 1e-5
QUANTILES = np.linspace(0.1, 0.9, 9)


def geometry_descriptor(mesh) -> dict | None:
    """{key "F:V", desc (12,) float64 as a list, uv_frac} of a loaded mesh, or None without area.

    mesh : seam_extract.mesh.Mesh (vertices (V, 3) float64, faces (F, 3) int64, corner_uv (F, 3, 2) or None)
    """
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    if len(f) == 0:
        return None
    used = np.unique(f)
    tri = v[f]  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    if not np.isfinite(total) or total <= 0:
        return None
    w = area / total
    cen = tri.mean(1)  # (F, 3)
    c = (w[:, None] * cen).sum(0)
    p = (cen - c) / np.sqrt(total)
    cov = (w[:, None, None] * (p[:, :, None] * p[:, None, :])).sum(0)
    eig = np.sort(np.linalg.eigvalsh(cov))
    r = np.linalg.norm(p, axis=1)
    order = np.argsort(r, kind="stable")
    cw = np.cumsum(w[order])
    q = r[order][np.minimum(np.searchsorted(cw, QUANTILES), len(r) - 1)]
    uv = getattr(mesh, "corner_uv", None)
    if uv is None:
        uv_frac = 0.0
    else:
        uv_frac = float(np.isfinite(np.asarray(uv)).all(axis=(1, 2)).mean())
    return {"key": f"{len(f)}:{len(used)}", "desc": np.concatenate([eig, q]).tolist(), "uv_frac": uv_frac}


def same_geometry(a: dict, b: dict) -> bool:
    if a["key"] != b["key"]:
        return False
    x, y = np.asarray(a["desc"]), np.asarray(b["desc"])
    return bool(np.all(np.abs(x - y) <= DESC_RTOL * 0.5 * (np.abs(x) + np.abs(y)) + DESC_ATOL))


def fingerprint_string(d: dict) -> str:
    digest = hashlib.sha256(np.round(np.asarray(d["desc"]), 3).tobytes()).hexdigest()[:16]
    return f"{d['key']}:{digest}"


class FingerprintPipeline:
    """What the isolated child runs for dedup: `(manifest_row, on_stage) -> ("fingerprint",
    descriptor | None, timing)`, or ("reject", record, timing) when the file does not load
    (the same signature as pipeline.stages.AssetPipeline)."""

    def __init__(self, spec):
        from seamgpt.pipeline.stages import LoadStage

        self.load = LoadStage(spec)

    def __call__(self, manifest_row: dict, on_stage=None) -> tuple[str, dict | None, dict]:
        from seamgpt.pipeline.stages import Reject, reject_record

        if on_stage is not None:
            on_stage("load")
        t0 = time.perf_counter()
        try:
            row = self.load(dict(manifest_row))
            desc = geometry_descriptor(row["mesh"])
        except Reject as r:
            return "reject", reject_record(manifest_row, r.stage, r.reason, r.detail), {"load": time.perf_counter() - t0}
        except MemoryError:
            return "reject", reject_record(manifest_row, "load", "out_of_memory", "MemoryError"), {"load": time.perf_counter() - t0}
        except Exception as exc:  # any loader failure: the row goes on to the build, which names it
            return "reject", reject_record(manifest_row, "load", "error", f"{type(exc).__name__}: {exc}"), {"load": time.perf_counter() - t0}
        return "fingerprint", desc, {"load": time.perf_counter() - t0}


def fingerprint_rows(rows: list[dict], spec, workers: int = 2, log=None) -> list[dict | None]:
    """Descriptors of manifest rows (None where the file did not load), each computed in an
    isolated child under the build's (`spec`, a pipeline.spec.BuildSpec) per-asset timeout and
    memory limit, `workers` at a time. The spec is serialised only where it crosses into the child."""
    from seamgpt.pipeline.isolate import IsolatedRunner

    workers = max(1, min(int(workers), len(rows) or 1))
    out: list[dict | None] = [None] * len(rows)
    chunks = [list(range(i, len(rows), workers)) for i in range(workers)]
    done = [0]

    def work(idx: list[int]) -> None:
        with IsolatedRunner(spec, task="fingerprint") as runner:
            for i in idx:
                kind, payload, _ = runner.run(rows[i])
                out[i] = payload if kind == "fingerprint" else None
                done[0] += 1
                if log is not None and done[0] % 500 == 0:
                    log(f"geometry fingerprints: {done[0]} of {len(rows)}")

    with ThreadPoolExecutor(workers) as ex:
        list(ex.map(work, chunks))
    return out


def _rank(row: dict, desc: dict | None, source_order: dict[str, int]) -> tuple:
    terms = license_terms(row.get("license"))
    return (
        TERMS.index(terms),
        -(desc or {}).get("uv_frac", 0.0),
        row.get("license") is None,
        -len(row.get("companions") or []),
        source_order.get(row.get("source"), len(source_order)),
        row["asset_id"],
    )


def collapse_geometry(table: pa.Table, descs: list[dict | None], source_order: list[str] | None = None) -> tuple[pa.Table, int]:
    """Collapse the rows of `table` (a manifest, one row per descriptor) that share geometry;
    returns (table with the kept rows, sorted by asset_id, and its `geometry` column filled;
    the number of rows collapsed)."""
    rows = table.to_pylist()
    if len(rows) != len(descs):
        raise ValueError(f"{len(rows)} manifest rows but {len(descs)} descriptors")
    order = {s: i for i, s in enumerate(source_order or [])}
    groups: dict[str, list[list[int]]] = {}
    for i, d in enumerate(descs):
        if d is None:
            continue
        clusters = groups.setdefault(d["key"], [])
        for cl in clusters:
            if same_geometry(descs[cl[0]], d):
                cl.append(i)
                break
        else:
            clusters.append([i])
    drop: set[int] = set()
    for clusters in groups.values():
        for cl in clusters:
            best = min(cl, key=lambda i: _rank(rows[i], descs[i], order))
            kept = rows[best]
            kept["geometry"] = fingerprint_string(descs[best])
            for i in sorted(cl):
                if i == best:
                    continue
                r = rows[i]
                drop.add(i)
                kept["duplicates"] = list(kept.get("duplicates") or []) + [f"{r['source']}:{r['source_uid']}"] + list(r.get("duplicates") or [])
                kept["licenses"] = sorted(set(kept.get("licenses") or []) | set(r.get("licenses") or []) | ({r["license"]} if r.get("license") else set()))
    keep = [r for i, r in enumerate(rows) if i not in drop]
    keep.sort(key=lambda r: r["asset_id"])
    return pa.Table.from_pylist(keep, schema=table.schema), len(drop)


def deduplicate(table: pa.Table, counts: dict, spec, workers: int = 2, source_order: list[str] | None = None, log=None) -> pa.Table:
    """Fingerprint every row of a manifest (pipeline.manifest.table.build_manifest's table) and
    collapse its geometry duplicates; `counts` gets `geometry_duplicates` and its `assets` updated."""
    descs = fingerprint_rows(table.to_pylist(), spec, workers=workers, log=log)
    out, n = collapse_geometry(table, descs, source_order)
    counts["geometry_duplicates"] = n
    counts["unfingerprinted"] = sum(d is None for d in descs)
    counts["assets"] = out.num_rows
    return out
