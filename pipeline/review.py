"""A contact sheet of a build's assets for one reason: check a filter's rejects at a glance.

    seamgpt data review /tmp/shared_out --reason overlapping_uv -o /tmp/overlap.html
    seamgpt data review /tmp/shared_out --reason accepted --order uv_stacked_frac -o /tmp/stacked.html

Per asset: its UV layout (each texture in its own panel; triangles that overlap only copies
stacked on purpose tinted blue, damaged overlaps - folds, partly overlapping islands - red),
the mesh from a three-quarter view with its seams in red, and the filter's metrics and reject
detail. The assets are loaded again from the manifest paths (archive members included) and
measured with the build's own filter configuration (OUT/spec.json). One self-contained HTML
file (PNG images inline).
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from seamgpt.seam_extract.files import write_text_atomic
from seamgpt.seam_extract.geometry import triangle_normals

ACCEPTED = ("accepted", "ok")
_TINT = np.array([[200, 200, 200], [60, 120, 230], [230, 40, 40]], np.uint8)  # none, stacked, damaged
_SHOWN = ("n_faces", "islands", "uv_overlap_frac", "uv_damaged_overlap_frac", "uv_cross_overlap_frac",
          "uv_self_overlap_frac", "uv_stacked_frac", "stacked_islands", "mirrored_islands", "uv_zero_area_frac",
          "islands_per_face", "single_tri_island_frac", "R", "seam_junction_frac", "quality")


class ReviewError(ValueError):
    """A review that cannot be made; the message names the path and the reason."""


def _png(img) -> str:
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def uv_panels(corner_uv: np.ndarray, codes: np.ndarray, groups: np.ndarray, size: int = 240, max_panels: int = 4) -> list:
    """One PIL image per texture group: UV triangles filled by overlap code (corner_uv (F,3,2),
    codes (F,) int8, groups (F,) int64); damaged triangles drawn last so they stay visible."""
    from PIL import Image, ImageDraw

    out = []
    finite = np.isfinite(corner_uv).all(axis=(1, 2))
    gs = np.unique(groups[finite])
    # textures with damage first, then the largest
    worst = [(-int(codes[finite & (groups == g)].max(initial=0)), -int((groups == g).sum()), int(g)) for g in gs]
    for _, _, g in sorted(worst)[:max_panels]:
        sel = np.flatnonzero(finite & (groups == g))
        uv = corner_uv[sel].astype(np.float64)
        lo = uv.reshape(-1, 2).min(0)
        span = float(np.max(uv.reshape(-1, 2).max(0) - lo)) or 1.0
        px = (uv - lo) / span * (size - 8) + 4
        px[..., 1] = size - px[..., 1]  # v up
        img = Image.new("RGB", (size, size), (255, 255, 255))
        d = ImageDraw.Draw(img)
        order = np.argsort(codes[sel], kind="stable")
        for k in order:
            c = tuple(int(x) for x in _TINT[codes[sel][k]])
            d.polygon([tuple(p) for p in px[k]], fill=c, outline=(90, 90, 90) if len(sel) < 3000 else None)
        out.append(img)
    return out


def mesh_view(vertices: np.ndarray, faces: np.ndarray, seam_edges: np.ndarray, size: int = 240):
    """The mesh from a three-quarter view, flat shaded, painter's order, seams (E, 2) in red."""
    from PIL import Image, ImageDraw

    yaw, pitch = np.radians(35.0), np.radians(20.0)
    ry = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    rx = np.array([[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)], [0, np.sin(pitch), np.cos(pitch)]])
    v = (vertices - vertices.mean(0)) @ (rx @ ry).T
    scale = (size - 12) / max(float(np.ptp(v[:, :2], axis=0).max()), 1e-12)
    p = v[:, :2] * scale
    p = p - (p.max(0) + p.min(0)) / 2 + size / 2
    p[:, 1] = size - p[:, 1]
    tri = v[faces]
    n = triangle_normals(tri)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    shade = (60 + 170 * np.abs(n @ np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8]))).astype(int)
    img = Image.new("RGB", (size, size), (255, 255, 255))
    d = ImageDraw.Draw(img)
    for k in np.argsort(tri[:, :, 2].mean(1)):  # far to near (the camera looks down -z)
        s = int(shade[k])
        d.polygon([tuple(p[i]) for i in faces[k]], fill=(s, s, s))
    for a, b in seam_edges:
        d.line([tuple(p[a]), tuple(p[b])], fill=(220, 30, 30), width=2)
    return img


def _rows(out: Path, reason: str) -> list[dict]:
    if reason in ACCEPTED:
        files = sorted((out / "shards").glob("shard-*.parquet"))
        cols = ["asset_id", "source", "source_uid", "path", "metrics_json"]
        rows = [r for f in files for r in pq.read_table(f, columns=cols).to_pylist()]
        for r in rows:
            r.update(stage="", reason="accepted", detail="")
        return rows
    files = sorted((out / "rejects").glob("rejects-*.parquet"))
    rows = [r for f in files for r in pq.read_table(f).to_pylist()]
    known = sorted({r["reason"] for r in rows})
    sel = [r for r in rows if r["reason"] == reason]
    if not sel:
        raise ReviewError(f"{out}: no asset rejected as {reason!r}; reasons in this build: {', '.join(known) or 'none'} (or 'accepted')")
    return sel


class ReviewCard:
    """One asset's card (HTML): loaded again, measured with the build's filter configuration,
    its UV panels and view drawn. Run by the isolated child (pipeline.isolate) like the build's
    own per-asset work, so an asset the build stopped for time, memory or a crash is stopped
    again here under the same limits; `__call__(row, on_stage)` -> ("card", html, timing)."""

    def __init__(self, spec) -> None:
        from seamgpt.pipeline.stages import LoadStage

        self.spec = spec
        self.loader = LoadStage(spec)

    def __call__(self, r: dict, on_stage=None) -> tuple[str, str, dict]:
        from seamgpt.filters import run_filters
        from seamgpt.filters.uv import MeshFacts, texture_groups, uv_overlap_metrics
        from seamgpt.pipeline.stages import Reject
        from seamgpt.seam_extract.seams import seam_edge_mask

        spec = self.spec
        title = html.escape(f"{r['source']}: {r['source_uid']}")
        if on_stage is not None:
            on_stage("load")
        try:
            mesh = self.loader({"path": r["path"]})["mesh"]
        except Reject as exc:
            return "card", f"<div class=card><h3>{title}</h3><p class=err>cannot load: {html.escape(exc.detail)}</p></div>", {}
        if on_stage is not None:
            on_stage("filter")
        res = run_filters(mesh, spec.filters)
        m = dict(res.metrics)
        m["n_faces"] = mesh.n_faces
        facts = MeshFacts(mesh)
        m["islands"] = facts.n_islands
        imgs = []
        if mesh.has_uv:
            use = facts.uv_valid & ~facts.uv_zero_area
            codes = np.zeros(mesh.n_faces, np.int8)
            if use.any():
                _, c = uv_overlap_metrics(mesh.corner_uv[use], facts.islands[use], spec.filters.overlap_resolution,
                                          spec.filters.overlap_max_samples, texture_groups(mesh)[use], per_triangle=True)
                codes[use] = c
            imgs += uv_panels(np.where(use[:, None, None], mesh.corner_uv, np.nan), codes, texture_groups(mesh))
        seams = mesh.topology.edges[seam_edge_mask(mesh)] if mesh.has_uv else np.zeros((0, 2), np.int64)
        imgs.append(mesh_view(mesh.vertices, mesh.faces, seams))
        pics = "".join(f"<img src='{_png(i)}'>" for i in imgs)
        table = "".join(
            f"<tr><td>{k}</td><td>{(f'{m[k]:.4g}' if isinstance(m[k], float) else m[k])}</td></tr>" for k in _SHOWN if k in m
        )
        verdict = "kept" if res.keep else f"rejected now: {res.reason}"
        detail = html.escape(f"{r.get('stage') or ''} {r.get('reason') or ''}: {r.get('detail') or ''}".strip(": "))
        return "card", f"<div class=card><h3>{title}</h3><div>{pics}</div><p>{detail}<br><b>{verdict}</b></p><table>{table}</table></div>", {}


def review_sheet(out: str | Path, reason: str, output: str | Path, limit: int = 60, order: str = "", log=print) -> int:
    """Write the contact sheet of `reason` (a reject reason, or 'accepted') of build OUT to
    `output`; returns the number of assets shown. Each card is made in the isolated child under
    the build's per-asset limits (build.asset_timeout_s, build.asset_memory_mb): an asset over
    them gets a card that says so."""
    from seamgpt.pipeline.isolate import IsolatedRunner
    from seamgpt.pipeline.spec import BuildSpec

    out = Path(out)
    spec_file = out / "spec.json"
    if not spec_file.is_file():
        raise ReviewError(f"{out}: not a build output (no spec.json)")
    try:
        spec_dict = json.loads(spec_file.read_text())["spec"]
        spec = BuildSpec.from_dict(spec_dict)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise ReviewError(f"{spec_file}: unreadable spec ({exc})") from None
    rows = _rows(out, reason)
    if order:
        def key(r):
            v = json.loads(r.get("metrics_json") or "{}").get(order)
            return -(v if isinstance(v, (int, float)) else float("-inf"))
        rows.sort(key=key)
    else:
        rows.sort(key=lambda r: r["source_uid"] or "")
    total = len(rows)
    rows = rows[: max(1, limit)]
    cards = []
    with IsolatedRunner(spec, task="review") as runner:
        for r in rows:
            kind, payload, _ = runner.run({k: r.get(k) for k in ("asset_id", "source", "source_uid", "path", "file_type",
                                                                 "license", "stage", "reason", "detail")})
            if kind == "card":
                cards.append(payload)
            else:  # the child was stopped: timeout, out_of_memory or crash, as in the build
                title = html.escape(f"{r['source']}: {r['source_uid']}")
                cards.append(f"<div class=card><h3>{title}</h3><p class=err>not reviewed: {html.escape(payload['reason'])} "
                             f"({html.escape(payload['detail'])}; the build's per-asset limits)</p></div>")
            log(f"review: {r['source_uid']}")
    shown = len(rows)
    page = (
        "<!doctype html><meta charset=utf-8><title>seamgpt review: " + html.escape(reason) + "</title>"
        "<style>body{font:13px sans-serif;margin:16px}.card{display:inline-block;vertical-align:top;border:1px solid #ccc;"
        "margin:6px;padding:8px;max-width:760px}img{border:1px solid #eee;margin:2px}h3{font-size:13px;margin:2px 0;word-break:break-all}"
        "td{padding:0 8px 0 0}.err{color:#c00}</style>"
        f"<h2>{html.escape(str(out))}: {html.escape(reason)} ({shown} of {total} shown)</h2>"
        "<p>UV panels, one per texture: grey = no overlap, <span style='color:#3c78e6'>blue</span> = shares texels only with "
        "a copy stacked on purpose (kept), <span style='color:#e62828'>red</span> = damaged overlap (a fold, or islands "
        "partly over each other). Last image: the mesh with its seams in red.</p>" + "".join(cards)
    )
    write_text_atomic(output, page)
    return shown
