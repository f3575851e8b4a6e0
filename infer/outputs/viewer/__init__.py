"""The web viewer: one self-contained HTML file per unwrapped mesh (no server, no network).

    seamgpt infer ../shared/meshes/fam/common3d/spot.obj --seams artist -o seamgpt_out/spot.glb   # + spot.html
    seamgpt infer MESH --seams xatlas --compare artist -o seamgpt_out/m.glb   # toggle between two sources
    python -m seamgpt.infer.outputs.viewer /tmp/torus.html        # CPU smoke run (a second): a procedural torus

The page shows the mesh with a checker texture, or coloured by the per-face distortion of the
report (`infer.backend.metrics.face_distortion`: the same area-normalised |log s1| + |log s2|), or by
chart, in the PNG previews' palette (`infer.outputs.preview.palette`: the same ramp, fold and seam
colours, given as sRGB and shown as sRGB); the seams as lines; the camera first on the mesh's
broadest side (`view_direction`); the UV layout, where hovering a chart (or clicking a face on the
mesh) highlights it in both; orbit / zoom / pan; and one button per seam source.

three.js is a dependency, not copied code: `infer/outputs/viewer/three/` holds the minified
module build of the npm package `three` and its OrbitControls (version, tarball and sha256 of
each in `three/SOURCE.json`), unmodified, with its LICENSE, and the page embeds them as text.
0.185.1 is the newest release with a minified build (0.186.0 on ship `build/` unminified only).
"""

from __future__ import annotations

import base64
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seamgpt.infer.backend.metrics import TEXTURABLE
from seamgpt.infer.outputs.preview import STRETCH_MAX, palette  # one colour scale and palette for the PNGs and the page
from seamgpt.seam_extract.files import write_text_atomic

HERE = Path(__file__).resolve().parent
THREE_DIR = HERE / "three"
THREE_FILES = {"__THREE_CORE__": "three.core.min.js", "__THREE_MODULE__": "three.module.min.js",
               "__THREE_ORBIT__": "OrbitControls.js"}
CHECKER_SQUARES = 32  # checker squares along the mesh's bounding-box diagonal
# The default camera (y up) looks from +z, glTF's front, unless the side (+x) shows this much more
# surface: a model facing -z or +-x (spot, an animal, a car) then opens in profile, not from behind
SIDE_VIEW_RATIO = 1.15
FLAT_VIEW_RATIO = 2.0  # ... and from above (60 degrees up) when the top shows this much more than both


@dataclass
class Variant:
    """One seam source's atlas on the shared mesh.

    corner_uv : (F, 3, 2) float  UVs per face corner (any scale: measured area-normalised)
    chart     : (F,) int64       chart id per face
    seams     : (S, 2) int64     seam edges as vertex pairs into the shared vertices
    """

    name: str
    corner_uv: np.ndarray
    chart: np.ndarray
    seams: np.ndarray
    note: str = ""
    extra: dict = field(default_factory=dict)


def variant_from_unwrap(name: str, mesh, result, note: str = "") -> Variant:
    """A Variant from `infer.backend.unwrap.unwrap(mesh, ...)`; its faces must be mesh.faces, in order."""
    if not np.array_equal(result.parent[result.faces], mesh.faces):
        raise ValueError(f"{mesh.source or 'mesh'}: unwrap result does not keep the input faces in order")
    return Variant(name, result.uv[result.faces], result.chart, mesh.topology.edges[result.seams], note)


def variant_from_mask(name: str, mesh, corner_uv: np.ndarray, seams: np.ndarray, note: str = "") -> Variant:
    """A Variant from corner UVs and a seam mask over mesh.topology.edges (xatlas, input UVs)."""
    from seamgpt.infer.backend.cut import chart_labels

    return Variant(name, np.asarray(corner_uv), chart_labels(mesh.faces, mesh.topology, seams),
                   mesh.topology.edges[seams], note)


def view_direction(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(3,) unit vector from the mesh's centre to the viewer's default camera (y up).

    The camera looks at the side of the mesh that shows it broadest, as projected surface
    (half the sum over faces of |area-weighted normal . d|, the silhouette area of a closed
    convex mesh): from +z slightly above (9 degrees), from +x instead when that side shows at
    least SIDE_VIEW_RATIO times more, and from 60 degrees above when the top shows
    FLAT_VIEW_RATIO times more than both (a mesh lying flat). Front and back of a closed mesh
    always show the same area, so the sign is glTF's convention (+z, +x), not a guess.

    vertices : (V, 3) float; faces : (F, 3) int64
    """
    from seamgpt.seam_extract.geometry import triangle_normals

    n = np.abs(triangle_normals(np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)])).sum(0)  # (3,) x, y, z
    ax, ay, az = (float(a) for a in n)
    side = np.array([1.0, 0.0, 0.0]) if ax >= SIDE_VIEW_RATIO * az and ax > 0 else np.array([0.0, 0.0, 1.0])
    up = np.radians(60.0) if ay >= FLAT_VIEW_RATIO * max(ax, az) and ay > 0 else np.arctan2(0.25, 1.55)
    return np.cos(up) * side + np.sin(up) * np.array([0.0, 1.0, 0.0])


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def variant_payload(vertices: np.ndarray, faces: np.ndarray, v: Variant) -> dict:
    """What the page needs of one variant, with the report's per-face distortion."""
    from seamgpt.infer.backend.metrics import face_distortion, jacobian_singular_values

    f = len(faces)
    uv = np.asarray(v.corner_uv, np.float64).reshape(f, 3, 2)
    chart = np.asarray(v.chart, np.int64).reshape(-1)
    if len(chart) != f:
        raise ValueError(f"{v.name}: {len(chart)} chart ids for {f} faces")
    if not np.isfinite(uv).all():
        raise ValueError(f"{v.name}: UVs with NaN or inf")
    from seamgpt.infer.backend.metrics import atlas_metrics, orientation

    energy, _, measured = face_distortion(vertices, faces, uv)
    # folded and flipped: `infer.backend.metrics.orientation`, one definition each, on the UVs as written
    # (float32); a chart mirrored as a whole is no fold (shown as its stretch, counted in flipped)
    uv32 = uv.astype(np.float32).astype(np.float64)
    _, folded, _ = orientation(vertices, faces, uv32, chart)
    _, _, det, area3d = jacobian_singular_values(vertices, faces, uv)
    mt = atlas_metrics(vertices, faces, uv32, chart)
    e = energy[measured]
    dist = {"mean": float(e.mean()) if len(e) else float("nan"), "median": float(np.median(e)) if len(e) else float("nan"),
            "p95": float(np.percentile(e, 95)) if len(e) else float("nan"),
            **{k: mt[k] for k in ("flipped_frac", "folded_frac", "angular", "area", "worst_chart", "packing")}}
    lo, hi = uv.reshape(-1, 2).min(0), uv.reshape(-1, 2).max(0)
    span = float(max(hi[0] - lo[0], hi[1] - lo[1], 1e-12))
    lo = (lo + hi) / 2 - span / 2  # a square box, centred: the layout keeps its aspect
    box = [float(lo[0]), float(lo[1]), float(lo[0] + span), float(lo[1] + span)]
    q = np.round((uv - lo) / span * 65535).clip(0, 65535).astype(np.uint16)
    # checker repeat per UV unit: squares of diag / CHECKER_SQUARES in 3D after area normalisation
    uv_area = float((np.abs(det) * area3d).sum())
    k = np.sqrt(float(area3d.sum()) / uv_area) if uv_area > 0 else 1.0
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    # `uv` in the page spans box, so one page UV unit is `k` 3D units; the texture tile has 8 squares
    repeat = k * CHECKER_SQUARES / diag / 8
    seams = np.asarray(v.seams, np.int64).reshape(-1, 2)
    return {
        "name": v.name, "note": v.note, "uv": _b64(q), "uv_box": box, "chart": _b64(chart.astype(np.uint32)),
        "n_charts": int(chart.max()) + 1 if f else 0, "stretch": _b64(energy.astype(np.float32)),
        "folded": _b64(folded.astype(np.uint8)), "seams": _b64(seams.astype(np.uint32)), "distortion": dist,
        "checker_repeat": float(repeat), **v.extra,
    }


def _embed_json(obj) -> str:
    # inside <script>: "<" never appears raw, so no "</script>" can end the block early
    return json.dumps(obj, allow_nan=True).replace("<", "\\u003c")


def _embed_text(path: Path) -> str:
    text = path.read_text(encoding="utf-8")
    if "</script" in text.lower():
        raise ValueError(f"{path}: contains '</script', cannot be embedded as text")
    return text


def viewer_html(vertices: np.ndarray, faces: np.ndarray, variants: list[Variant], title: str = "mesh") -> str:
    """The page as a string. vertices : (V, 3) float; faces : (F, 3) int64; variants: at least one."""
    if not variants:
        raise ValueError("the viewer needs at least one seam source")
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    data = {
        "title": title, "positions": _b64(vertices.astype(np.float32)), "faces": _b64(faces.astype(np.uint32)),
        "stretch_max": STRETCH_MAX, "texturable": TEXTURABLE, "palette": palette(),
        "view": [float(x) for x in view_direction(vertices, faces)],
        "variants": [variant_payload(vertices, faces, v) for v in variants],
    }
    parts = {"__TITLE__": _html_escape(title), "__APP__": _embed_text(HERE / "viewer.js"), "__DATA__": _embed_json(data)}
    parts.update({key: _embed_text(THREE_DIR / name) for key, name in THREE_FILES.items()})
    template = (HERE / "viewer.html").read_text(encoding="utf-8")
    # one pass over the template: text that is substituted in is never searched again
    return re.sub("|".join(parts), lambda m: parts[m.group(0)], template)


def _html_escape(s: str) -> str:
    return str(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def write_viewer(path: str | Path, vertices: np.ndarray, faces: np.ndarray, variants: list[Variant], title: str = "mesh") -> Path:
    """Write the page to `path` (through a temporary name); returns the path."""
    path = Path(path)
    write_text_atomic(path, viewer_html(vertices, faces, variants, title))
    return path

