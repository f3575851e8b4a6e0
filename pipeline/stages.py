"""Per-asset stages: load -> filter -> seams -> remesh -> tokenize -> shard row.

    python -m pytest tests/test_pipeline.py -q

Each stage is a module-level callable class (STYLE.md 9): configuration in `__init__`,
`__call__(row: dict) -> dict` on a plain dict, no Ray needed to test it. A stage that refuses
an asset raises `Reject(stage, reason, detail, metrics)`; `process_asset` turns that (and any
other exception) into a reject record, so one bad asset never stops a build. The isolated
child (pipeline.isolate) runs `process_asset`; crashes, timeouts and memory blow-ups are
turned into reject records by the parent.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import traceback

import numpy as np

from seamgpt.filters import METRIC_COLUMNS, run_filters
from seamgpt.pipeline.archives import ArchiveError, RepoArchive, member_leaves, split_archive_path
from seamgpt.seam_extract.files import json_default
from seamgpt.seam_extract.io import FaceLimitError, load_mesh
from seamgpt.seam_extract.remesh.decimate import remesh_if_needed
from seamgpt.seam_extract.seams import seam_stats, uv_islands
from seamgpt.pipeline.spec import BuildSpec

# Reason codes the pipeline adds to the filters' (filters.REASONS).
PIPELINE_REASONS = (
    "load_error",  # the file could not be read as a mesh (message in detail)
    "too_large",  # main file over build.max_file_mb
    "face_limit",  # main file over build.max_file_faces, refused before its arrays are built
    "remesh_failed",  # decimation raised, or could not reach the budget
    "seams_lost",  # the decimated mesh does not separate the same islands
    "no_seams",  # fewer than build.min_segments seam segments
    "too_many_tokens",  # over build.max_tokens
    "crash",  # the isolated child died (segfault, abort, killed)
    "timeout",  # over build.asset_timeout_s
    "out_of_memory",  # MemoryError in the child (build.asset_memory_mb)
    "error",  # any other exception (type and message in detail)
)
STAGES = ("load", "filter", "seams", "remesh", "tokenize", "row")
ARCHIVES_OPEN = 4  # repository archives the load stage keeps open (LoadStage._archive)


class Reject(Exception):
    def __init__(self, stage: str, reason: str, detail: str = "", metrics: dict | None = None):
        super().__init__(f"{stage}: {reason}: {detail}")
        self.stage, self.reason, self.detail, self.metrics = stage, reason, detail, metrics or {}


class LoadStage:
    """row {path, ...} -> + mesh."""

    def __init__(self, spec: BuildSpec):
        self.max_bytes = spec.build.max_file_mb * 1024 * 1024
        self.max_faces = spec.build.max_file_faces
        self._archives: dict = {}  # path -> ((size, mtime), RepoArchive), oldest first

    def __call__(self, row: dict) -> dict:
        path = row["path"]
        split = split_archive_path(path)
        if split is not None:
            return self._from_archive(row, *split)
        try:
            size = os.stat(path).st_size
        except OSError as exc:
            raise Reject("load", "load_error", f"{path}: {exc.strerror or exc}") from None
        if size > self.max_bytes:
            raise Reject("load", "too_large", f"{path}: {size} bytes, over build.max_file_mb")
        return self._load(row, path)

    def _archive(self, path) -> RepoArchive:
        """The open archive at `path`, from a few kept open (ARCHIVES_OPEN): reading a tar.gz's
        member list means decompressing all of it, so a repository of 200K files is opened
        once for all its assets that the child sees, not once per asset. An archive replaced
        on disk (size or mtime) is opened again."""
        st = os.stat(path)
        key, stamp = str(path), (st.st_size, st.st_mtime_ns)
        hit = self._archives.pop(key, None)
        if hit is not None and hit[0] == stamp:
            self._archives[key] = hit
            return hit[1]
        if hit is not None:
            hit[1].close()
        ar = RepoArchive(path)
        self._archives[key] = (stamp, ar)
        while len(self._archives) > ARCHIVES_OPEN:
            self._archives.pop(next(iter(self._archives)))[1].close()
        return ar

    def _from_archive(self, row: dict, archive, member: str) -> dict:
        """A repository archive's member (pipeline.archives), read in place: it and its
        companions are extracted to a temporary folder, loaded, and the folder removed."""
        if member_leaves(member):
            raise Reject("load", "load_error", f"{row['path']}: archive member {member!r} leaves {archive.name} (refused)")
        try:
            ar = self._archive(archive)
            if member not in ar.names():
                raise Reject("load", "load_error", f"{row['path']}: no such member in {archive}")
            size = ar.size(member)
            if size > self.max_bytes:
                raise Reject("load", "too_large", f"{row['path']}: {size} bytes, over build.max_file_mb")
            with tempfile.TemporaryDirectory(prefix="seamgpt-archive-") as tmp:
                local = ar.extract(member, tmp, self.max_bytes)
                try:
                    return self._load(row, str(local))
                except Reject as r:
                    # name the archive member, not the temporary copy
                    raise Reject(r.stage, r.reason, r.detail.replace(str(local), row["path"]), r.metrics) from None
        except ArchiveError as exc:
            raise Reject("load", "load_error", str(exc)) from None
        except OSError as exc:
            raise Reject("load", "load_error", f"{row['path']}: {exc.strerror or exc}") from None

    def _load(self, row: dict, path: str) -> dict:
        try:
            mesh = load_mesh(path, max_faces=self.max_faces)
        except MemoryError:
            raise Reject("load", "out_of_memory", f"{path}: out of memory while loading") from None
        except FaceLimitError as exc:
            raise Reject("load", "face_limit", f"{exc} (build.max_file_faces)") from None
        except (ValueError, OSError) as exc:
            raise Reject("load", "load_error", str(exc)) from None
        if mesh.n_faces == 0:
            raise Reject("load", "load_error", f"{path}: no faces")
        return {**row, "mesh": mesh}


class FilterStage:
    """row {mesh} -> + metrics, quality; Reject("filter", <filter reason>)."""

    def __init__(self, spec: BuildSpec):
        self.cfg = spec.filters

    def __call__(self, row: dict) -> dict:
        res = run_filters(row["mesh"], self.cfg)
        if not res.keep:
            raise Reject("filter", res.reason, _metric_summary(res.metrics), res.metrics)
        return {**row, "metrics": res.metrics, "quality": res.metrics["quality"]}


class SeamStage:
    """row {mesh} -> + islands_orig (ground-truth island count before any remesh)."""

    def __init__(self, spec: BuildSpec):
        pass

    def __call__(self, row: dict) -> dict:
        labels = uv_islands(row["mesh"])
        return {**row, "islands_orig": int(labels.max() + 1) if len(labels) else 0}


class RemeshStage:
    """row {mesh} -> mesh decimated to the budget if over it, + remesh info; the result must
    still separate the same islands (each new island descends from exactly one old one)."""

    def __init__(self, spec: BuildSpec):
        self.cfg = spec.remesh

    def __call__(self, row: dict) -> dict:
        mesh = row["mesh"]
        try:
            out, info = remesh_if_needed(mesh, self.cfg)
        except MemoryError:
            raise
        except Exception as exc:
            raise Reject("remesh", "remesh_failed", f"{type(exc).__name__}: {exc}") from None
        if info["remeshed"]:
            if out.n_faces > 1.5 * self.cfg.target_faces:
                raise Reject("remesh", "remesh_failed", f"stopped at {out.n_faces} faces (target {self.cfg.target_faces})")
            before = uv_islands(mesh)
            after = uv_islands(out)
            pairs = np.unique(np.stack([after, before[out.stats["birth_face"]]], 1), axis=0)
            n_after = int(after.max() + 1)
            if len(pairs) != n_after or n_after != row["islands_orig"]:
                raise Reject("remesh", "seams_lost", f"islands {row['islands_orig']} -> {n_after} ({len(pairs)} island pairs)")
        return {**row, "mesh": out, "remesh": info}


class TokenizeStage:
    """row {mesh} -> + normalisation, tokens, seam statistics of the final mesh."""

    def __init__(self, spec: BuildSpec):
        self.max_tokens = spec.build.max_tokens
        self.min_segments = spec.build.min_segments

    def __call__(self, row: dict) -> dict:
        from seamgpt.tokenizer import fit_normalization, tokenize_mesh

        mesh = row["mesh"]
        norm = fit_normalization(mesh.vertices)
        tok = tokenize_mesh(mesh, norm)
        if tok.n_segments < self.min_segments:
            raise Reject("tokenize", "no_seams", f"{tok.n_segments} seam segments (min {self.min_segments})")
        if self.max_tokens and len(tok.tokens) > self.max_tokens:
            raise Reject("tokenize", "too_many_tokens", f"{len(tok.tokens)} tokens (max {self.max_tokens})")
        st = seam_stats(mesh, chains=False)
        vn = norm.apply(mesh.vertices)
        return {
            **row,
            "norm": norm,
            "tokens": tok,
            "seams": st,
            "seam_length_norm": st.seam_length / float(norm.scale),
            "vertices_norm": vn,
        }


class RowStage:
    """row {everything} -> the shard row (plain Python values in pipeline.shards' schema)."""

    def __init__(self, spec: BuildSpec):
        self.spec_hash = spec.content_hash

    def __call__(self, row: dict) -> dict:
        mesh, st, tok, info, m = row["mesh"], row["seams"], row["tokens"], row["remesh"], row["metrics"]
        out = {k: row.get(k) for k in ("asset_id", "source", "source_uid", "path", "file_type", "license")}
        out.update(
            n_faces_orig=int(info["n_faces_orig"]),
            n_vertices_orig=int(info["n_vertices_orig"]),
            n_faces=int(mesh.n_faces),
            n_vertices=int(mesh.n_vertices),
            remeshed=bool(info["remeshed"]),
            norm_center=[float(x) for x in np.asarray(row["norm"].center).tolist()],
            norm_scale=float(row["norm"].scale),
            vertices=np.asarray(row["vertices_norm"], np.float32).reshape(-1),
            faces=np.asarray(mesh.faces, np.int32).reshape(-1),
            tokens=np.asarray(tok.tokens, np.uint16),
            n_tokens=int(len(tok.tokens)),
            n_segments=int(tok.n_segments),
            n_degenerate=int(tok.n_degenerate),
            n_duplicate=int(tok.n_duplicate),
            islands=int(st.islands),
            islands_orig=int(row["islands_orig"]),
            seam_edges=int(st.seam_edges),
            seam_length=float(row["seam_length_norm"]),
            R=float(st.R),
            boundary_edges=int(st.boundary_edges),
            quality=float(row["quality"]),
            metrics_json=json.dumps(_metrics_record(m), sort_keys=True),
            spec_hash=self.spec_hash,
        )
        for k in METRIC_COLUMNS:
            out[k] = float(m.get(k, 0.0))
        return out


def _metrics_record(m: dict) -> dict:
    """Metrics as the `metrics_json` column holds them: numbers as JSON numbers (floats rounded
    to 9 decimals), anything else as its str."""
    out = {}
    for k, v in m.items():
        if isinstance(v, np.generic):
            v = json_default(v)
        if isinstance(v, float):
            out[k] = round(v, 9)
        elif isinstance(v, (bool, int)):
            out[k] = v
        else:
            out[k] = str(v)
    return out


def _metric_summary(m: dict) -> str:
    keys = ("n_faces", "uv_missing_frac", "uv_zero_area_frac", "islands_per_face", "single_tri_island_frac", "R",
            "seam_junction_frac", "uv_overlap_frac", "degenerate_frac", "nonmanifold_edge_frac", "scan_score")
    parts = []
    for k in keys:
        if k in m:
            v = m[k]
            parts.append(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}")
    return " ".join(parts)


class AssetPipeline:
    """All stages in order; `__call__(manifest_row) -> ("sample", row) | ("reject", record)`.

    `on_stage(name)` is called before each stage (the isolated child reports it to the parent,
    so a crash or timeout is attributed to the stage that was running)."""

    def __init__(self, spec: BuildSpec):
        self.stages = [
            ("load", LoadStage(spec)),
            ("filter", FilterStage(spec)),
            ("seams", SeamStage(spec)),
            ("remesh", RemeshStage(spec)),
            ("tokenize", TokenizeStage(spec)),
            ("row", RowStage(spec)),
        ]

    def __call__(self, manifest_row: dict, on_stage=None) -> tuple[str, dict, dict]:
        row = dict(manifest_row)
        timing: dict[str, float] = {}
        stage = "load"
        try:
            for stage, fn in self.stages:
                if on_stage is not None:
                    on_stage(stage)
                t0 = time.perf_counter()
                row = fn(row)
                timing[stage] = time.perf_counter() - t0
            return "sample", row, timing
        except Reject as r:
            timing[stage] = time.perf_counter() - t0
            return "reject", reject_record(manifest_row, r.stage, r.reason, r.detail, r.metrics, row), timing
        except MemoryError:
            return "reject", reject_record(manifest_row, stage, "out_of_memory", "MemoryError", {}, row), timing
        except Exception as exc:
            tb = traceback.extract_tb(exc.__traceback__)
            where = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
            detail = f"{type(exc).__name__}: {exc}{where}"
            return "reject", reject_record(manifest_row, stage, "error", detail, {}, row), timing


def reject_record(manifest_row: dict, stage: str, reason: str, detail: str, metrics: dict | None = None, row: dict | None = None) -> dict:
    mesh = (row or {}).get("mesh")
    return {
        "asset_id": manifest_row.get("asset_id"),
        "source": manifest_row.get("source"),
        "source_uid": manifest_row.get("source_uid"),
        "path": manifest_row.get("path"),
        "file_type": manifest_row.get("file_type"),
        "license": manifest_row.get("license"),
        "stage": stage,
        "reason": reason,
        "detail": str(detail)[:2000],
        "n_faces": int(mesh.n_faces) if mesh is not None else None,
        "metrics_json": json.dumps(_metrics_record(metrics or {}), sort_keys=True),
    }
