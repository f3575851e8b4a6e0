"""PNG previews with Pillow: the UV layout, and the mesh with its seams from a few views.

A small software renderer: orthographic views with y up, faces drawn far to near (painter's
algorithm) in Lambert grey, seams in red where no nearer surface hides them (a per-pixel
face-id buffer gives the depth to compare against).

    python -c "from infer.preview import *; from seam_extract.procedural import uv_torus; \
m = uv_torus(); from seam_extract.seams import seam_segments; \
mesh_views_png(m.vertices, m.faces, seam_segments(m), '/tmp/torus_views.png')"
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# (yaw degrees) of the four views around the vertical y axis: front, right, back, left
VIEW_YAWS = (0.0, 90.0, 180.0, 270.0)


def _pil():
    try:
        from PIL import Image, ImageDraw
    except ImportError as exc:  # pillow is a core dependency; say so if it is missing
        raise ImportError("previews need Pillow: pip install 'pillow>=10'") from exc
    return Image, ImageDraw


def _chart_colours(n: int) -> np.ndarray:
    """(n, 3) uint8 pastel colours, neighbours in id order far apart in hue."""
    h = (np.arange(n) * 0.618034) % 1.0
    k = np.stack([(5 + h * 6) % 6, (3 + h * 6) % 6, (1 + h * 6) % 6], 1)
    rgb = 1 - 0.45 * np.clip(np.minimum(k, 4 - k), 0, 1)
    return (rgb * 235).astype(np.uint8)


def uv_layout_png(uv: np.ndarray, faces: np.ndarray, chart: np.ndarray, path: str | Path, size: int = 1024) -> None:
    """Draw the atlas: faces filled by chart, flipped faces in red, the unit square outlined.

    uv : (V, 2) float in [0, 1]; faces : (F, 3) int64; chart : (F,) int64
    """
    Image, ImageDraw = _pil()
    img = Image.new("RGB", (size, size), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    pts = np.asarray(uv, np.float64)[faces] * (size - 1)
    pts[..., 1] = (size - 1) - pts[..., 1]  # v up
    t = np.asarray(uv, np.float64)[faces]
    area = (t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0])
    colours = _chart_colours(int(chart.max()) + 1 if len(chart) else 1)
    outline = len(faces) <= 40000  # beyond that the wireframe is just grey noise
    for i, tri in enumerate(pts):
        fill = (220, 30, 30) if area[i] <= 0 else tuple(int(c) for c in colours[chart[i]])
        draw.polygon([tuple(p) for p in tri], fill=fill, outline=(120, 120, 120) if outline else None)
    draw.rectangle([0, 0, size - 1, size - 1], outline=(0, 0, 0))
    img.save(path)


def _rotation(yaw_deg: float, pitch_deg: float = 15.0) -> np.ndarray:
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return rx @ ry


def _render_view(vertices, faces, segments, yaw, size, Image, ImageDraw):
    centre = (vertices.max(0) + vertices.min(0)) / 2
    scale = 0.9 * size / max(float(np.linalg.norm(vertices.max(0) - vertices.min(0))), 1e-12)
    r = _rotation(yaw)
    p = (vertices - centre) @ r.T  # camera frame: x right, y up, z towards the viewer
    xy = np.stack([size / 2 + p[:, 0] * scale, size / 2 - p[:, 1] * scale], 1)
    tri = p[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    light = np.array([0.3, 0.5, 0.81])
    shade = np.clip(np.abs(n @ light), 0, 1) * 0.75 + 0.2  # two-sided: open meshes show both sides
    depth = tri[:, :, 2].mean(1)
    order = np.argsort(depth)  # far (small z) first
    img = Image.new("RGB", (size, size), (255, 255, 255))
    ids = Image.new("I", (size, size), -1)
    d_img, d_ids = ImageDraw.Draw(img), ImageDraw.Draw(ids)
    fxy = xy[faces]
    for i in order:
        poly = [tuple(q) for q in fxy[i]]
        g = int(255 * shade[i])
        d_img.polygon(poly, fill=(g, g, g))
        d_ids.polygon(poly, fill=int(i))
    if len(segments):
        idbuf = np.asarray(ids, np.int64)
        zmax = np.where(idbuf >= 0, depth[np.clip(idbuf, 0, None)], -np.inf)
        tol = 0.02 * float(np.ptp(p[:, 2]) or 1.0)
        s = (segments.reshape(-1, 3) - centre) @ r.T
        s = s.reshape(-1, 2, 3)
        for t0, t1 in ((0.0, 0.5), (0.5, 1.0)):
            a = s[:, 0] + (s[:, 1] - s[:, 0]) * t0
            b = s[:, 0] + (s[:, 1] - s[:, 0]) * t1
            mid = (a + b) / 2
            px = np.clip((size / 2 + mid[:, 0] * scale).astype(int), 0, size - 1)
            py = np.clip((size / 2 - mid[:, 1] * scale).astype(int), 0, size - 1)
            visible = mid[:, 2] >= zmax[py, px] - tol
            for u, v in zip(a[visible], b[visible]):
                d_img.line(
                    [(size / 2 + u[0] * scale, size / 2 - u[1] * scale), (size / 2 + v[0] * scale, size / 2 - v[1] * scale)],
                    fill=(230, 20, 20), width=2,
                )
    return img


def mesh_views_png(vertices: np.ndarray, faces: np.ndarray, segments: np.ndarray, path: str | Path, size: int = 512) -> None:
    """Four orthographic views (front, right, back, left; y up) in a 2x2 grid, seams in red.

    vertices : (V, 3) float64; faces : (F, 3) int64; segments : (S, 2, 3) float64
    """
    Image, ImageDraw = _pil()
    vertices = np.asarray(vertices, np.float64)
    segments = np.asarray(segments, np.float64).reshape(-1, 2, 3)
    sheet = Image.new("RGB", (2 * size, 2 * size), (255, 255, 255))
    for k, yaw in enumerate(VIEW_YAWS):
        view = _render_view(vertices, np.asarray(faces, np.int64), segments, yaw, size, Image, ImageDraw)
        sheet.paste(view, ((k % 2) * size, (k // 2) * size))
    sheet.save(path)
