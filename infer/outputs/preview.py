"""PNG previews with Pillow: the UV layout, and the mesh with its seams from a few views.

A small software renderer: orthographic views with y up, faces drawn far to near (painter's
algorithm), seams where no nearer surface hides them (a per-pixel face-id buffer gives the
depth to compare against). Given the per-face distortion (`infer.backend.metrics.face_distortion`),
faces are coloured by it (white = isometric, dark red = STRETCH_MAX and above) under Lambert
shading, and a legend strip gives the distortion figures; without it, Lambert grey. Seams are
SEAM_RGB (blue) in every picture, folded or flipped faces FOLD_RGB (magenta): one palette,
which the web viewer (`infer.outputs.viewer`) is given too. Each view is scaled to fill its quadrant and labelled. The UV
layout outlines chart boundaries, and single faces only below a face budget (beyond it a
wireframe is grey noise).

    python -c "from seamgpt.infer.outputs.preview import *; from seamgpt.seam_extract.procedural import uv_torus; \
m = uv_torus(); from seamgpt.seam_extract.seams import seam_segments; \
mesh_views_png(m.vertices, m.faces, seam_segments(m), '/tmp/torus_views.png')"
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seamgpt.seam_extract.files import atomic_path
from seamgpt.seam_extract.geometry import signed_uv_areas, triangle_normals

# (yaw degrees) of the four views around the vertical y axis: front, right, back, left
VIEW_YAWS = (0.0, 90.0, 180.0, 270.0)
VIEW_NAMES = ("front", "right", "back", "left")
STRETCH_MAX = 0.5  # the distortion colour scale saturates here (a good unwrap is mostly below 0.1)
OUTLINE_FACES = 20000  # face outlines in the UV layout only up to this many faces
LEGEND_H = 56  # pixels of the legend strip under a sheet
# The palette of every preview and of the web viewer, sRGB in [0, 1]: the distortion ramp's stops
# (white -> yellow -> orange -> red -> dark red at STRETCH_MAX and above), folded / flipped faces,
# seam lines. The fold colour sits between the ramp's reds and the seam blue, far from both.
STRETCH_STOPS = ((1.0, 1.0, 1.0), (1.0, 0.92, 0.3), (1.0, 0.55, 0.1), (0.85, 0.1, 0.08), (0.45, 0.0, 0.05))
FOLD_RGB = (0.9, 0.0, 0.8)
SEAM_RGB = (20 / 255, 70 / 255, 230 / 255)
_HEAT = np.array(STRETCH_STOPS)


def rgb8(rgb) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in rgb)


def palette() -> dict:
    """The palette as the viewer page takes it."""
    return {"stretch_stops": [list(c) for c in STRETCH_STOPS], "fold": list(FOLD_RGB), "seam": list(SEAM_RGB)}


def stretch_rgb(energy: np.ndarray, vmax: float = STRETCH_MAX) -> np.ndarray:
    """(F, 3) float in [0, 1]: white (0) -> yellow -> orange -> red -> dark red (>= vmax); grey for NaN.

    energy : (F,) float per-face distortion
    """
    e = np.asarray(energy, np.float64)
    t = np.clip(np.nan_to_num(e, nan=0.0) / vmax, 0, 1) * (len(_HEAT) - 1)
    i = np.minimum(t.astype(int), len(_HEAT) - 2)
    f = (t - i)[:, None]
    rgb = _HEAT[i] * (1 - f) + _HEAT[i + 1] * f
    rgb[~np.isfinite(e)] = 0.6
    return rgb


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)  # a scalable font where Pillow has FreeType
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def _legend(width: int, text: str, Image, ImageDraw):
    """A strip with the distortion colour bar and a line of figures."""
    img = Image.new("RGB", (width, LEGEND_H), (255, 255, 255))
    d = ImageDraw.Draw(img)
    bar_w = min(256, width // 3)
    ramp = (stretch_rgb(np.linspace(0, STRETCH_MAX, bar_w)) * 255).astype(np.uint8)
    img.paste(Image.fromarray(np.repeat(ramp[None], 14, 0)), (10, 8))
    d.rectangle([9, 7, 10 + bar_w, 22], outline=(90, 90, 90))
    f = _font(13)
    d.text((10, 26), "0", fill=(0, 0, 0), font=f)
    d.text((bar_w - 20, 26), f"{STRETCH_MAX:g}+", fill=(0, 0, 0), font=f)
    d.text((24 + bar_w, 6), "distortion per face |log s1| + |log s2| (0 = isometric)", fill=(60, 60, 60), font=f)
    d.text((24 + bar_w, 26), text, fill=(0, 0, 0), font=_font(15))
    d.line([(0, 0), (width, 0)], fill=(180, 180, 180))
    return img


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


def uv_layout_png(uv: np.ndarray, faces: np.ndarray, chart: np.ndarray, path: str | Path, size: int = 1024,
                  energy: np.ndarray | None = None, legend: str | None = None) -> None:
    """Draw the atlas: faces filled by distortion (or by chart), flipped faces in FOLD_RGB, chart
    boundaries outlined, the unit square framed; with `legend`, a strip of figures below.

    uv : (V, 2) float in [0, 1]; faces : (F, 3) int64; chart : (F,) int64; energy : (F,) float
    """
    Image, ImageDraw = _pil()
    img = Image.new("RGB", (size, size), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    faces = np.asarray(faces, np.int64)
    pts = np.asarray(uv, np.float64)[faces] * (size - 1)
    pts[..., 1] = (size - 1) - pts[..., 1]  # v up
    area = signed_uv_areas(np.asarray(uv, np.float64)[faces])
    if energy is not None:
        fill_rgb = (stretch_rgb(energy) * 255).astype(np.uint8)
    else:
        fill_rgb = _chart_colours(int(chart.max()) + 1 if len(chart) else 1)[chart]
    outline = len(faces) <= OUTLINE_FACES
    fill_rgb = np.where((area <= 0)[:, None], np.array(rgb8(FOLD_RGB), np.uint8), fill_rgb)  # flipped
    for poly, fill in zip(pts.reshape(-1, 6).tolist(), map(tuple, fill_rgb.tolist())):
        # a face's own colour as its outline above the budget closes the hairline gaps between faces
        draw.polygon(poly, fill=fill, outline=(150, 150, 150) if outline else fill)
    # chart boundaries: edges of the split mesh used by one face only
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    q = np.asarray(uv, np.float64)[uniq[count == 1]] * (size - 1)
    q[..., 1] = (size - 1) - q[..., 1]
    for seg in q.reshape(-1, 4).tolist():
        draw.line(seg, fill=(40, 40, 40), width=1)
    draw.rectangle([0, 0, size - 1, size - 1], outline=(0, 0, 0))
    if legend is not None:
        sheet = Image.new("RGB", (size, size + LEGEND_H), (255, 255, 255))
        sheet.paste(img, (0, 0))
        sheet.paste(_legend(size, legend, Image, ImageDraw), (0, size))
        img = sheet
    with atomic_path(path) as tmp:  # the temporary name has no suffix: the format is named
        img.save(tmp, format="PNG")


def _rotation(yaw_deg: float, pitch_deg: float = 15.0) -> np.ndarray:
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return rx @ ry


def _render_view(vertices, faces, segments, yaw, size, Image, ImageDraw, colours=None, seam_rgb=rgb8(SEAM_RGB), label=None):
    top = 22 if label else 0  # room for the label
    pad = 0.04 * size
    r = _rotation(yaw)
    p0 = vertices @ r.T  # camera frame: x right, y up, z towards the viewer
    lo, hi = p0.min(0), p0.max(0)
    centre_2d = (lo + hi) / 2
    # fill the quadrant: the view's own projected extent, not the bounding-box diagonal
    scale = min((size - 2 * pad) / max(float(hi[0] - lo[0]), 1e-12), (size - 2 * pad - top) / max(float(hi[1] - lo[1]), 1e-12))
    p = p0 - centre_2d
    cx, cy = size / 2, top + (size - top) / 2
    xy = np.stack([cx + p[:, 0] * scale, cy - p[:, 1] * scale], 1)
    tri = p[faces]
    n = triangle_normals(tri)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    light = np.array([0.3, 0.5, 0.81])
    shade = np.clip(np.abs(n @ light), 0, 1) * 0.75 + 0.2  # two-sided: open meshes show both sides
    if colours is None:
        rgb = np.repeat(shade[:, None], 3, 1) * 255  # Lambert grey
    else:
        rgb = colours * (0.35 + 0.65 * shade[:, None]) * 255  # the colour stays readable in shadow
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    depth = tri[:, :, 2].mean(1)
    order = np.argsort(depth)  # far (small z) first
    img = Image.new("RGB", (size, size), (255, 255, 255))
    ids = Image.new("I", (size, size), -1)
    d_img, d_ids = ImageDraw.Draw(img), ImageDraw.Draw(ids)
    fxy = xy[faces][order].reshape(-1, 6).tolist()  # plain floats: PIL is slow on numpy scalars
    fills = [tuple(c) for c in rgb[order].tolist()]
    for poly, fill, i in zip(fxy, fills, order.tolist()):
        d_img.polygon(poly, fill=fill)
        d_ids.polygon(poly, fill=i)
    if len(segments):
        idbuf = np.asarray(ids, np.int64)
        zmax = np.where(idbuf >= 0, depth[np.clip(idbuf, 0, None)], -np.inf)
        tol = 0.02 * float(np.ptp(p[:, 2]) or 1.0)
        s = ((segments.reshape(-1, 3) @ r.T) - centre_2d).reshape(-1, 2, 3)
        for t0, t1 in ((0.0, 0.5), (0.5, 1.0)):
            a = s[:, 0] + (s[:, 1] - s[:, 0]) * t0
            b = s[:, 0] + (s[:, 1] - s[:, 0]) * t1
            mid = (a + b) / 2
            px = np.clip((cx + mid[:, 0] * scale).astype(int), 0, size - 1)
            py = np.clip((cy - mid[:, 1] * scale).astype(int), 0, size - 1)
            visible = mid[:, 2] >= zmax[py, px] - tol
            for u, v in zip(a[visible], b[visible]):
                d_img.line([(cx + u[0] * scale, cy - u[1] * scale), (cx + v[0] * scale, cy - v[1] * scale)],
                           fill=seam_rgb, width=2)
    if label:
        d_img.text((8, 4), label, fill=(0, 0, 0), font=_font(16))
    d_img.rectangle([0, 0, size - 1, size - 1], outline=(210, 210, 210))
    return img


def mesh_views_png(vertices: np.ndarray, faces: np.ndarray, segments: np.ndarray, path: str | Path, size: int = 512,
                   energy: np.ndarray | None = None, legend: str | None = None) -> None:
    """Four labelled orthographic views (front, right, back, left; y up) in a 2x2 grid, each
    filling its quadrant. With `energy`, faces coloured by distortion; else grey. Seams in
    SEAM_RGB either way. With `legend`, a strip of figures below.

    vertices : (V, 3) float64; faces : (F, 3) int64; segments : (S, 2, 3) float64; energy : (F,) float
    """
    Image, ImageDraw = _pil()
    vertices = np.asarray(vertices, np.float64)
    segments = np.asarray(segments, np.float64).reshape(-1, 2, 3)
    colours = stretch_rgb(energy) if energy is not None else None
    seam_rgb = rgb8(SEAM_RGB)
    sheet = Image.new("RGB", (2 * size, 2 * size + (LEGEND_H if legend is not None else 0)), (255, 255, 255))
    for k, yaw in enumerate(VIEW_YAWS):
        view = _render_view(vertices, np.asarray(faces, np.int64), segments, yaw, size, Image, ImageDraw,
                            colours=colours, seam_rgb=seam_rgb, label=f"{VIEW_NAMES[k]} (yaw {yaw:.0f})")
        sheet.paste(view, ((k % 2) * size, (k // 2) * size))
    if legend is not None:
        sheet.paste(_legend(2 * size, legend, Image, ImageDraw), (0, 2 * size))
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="PNG")
