"""The distortion metric of ../shared/DESIGN.md ("Distortion metric").

Per face: the Jacobian J of the 3D -> UV map, singular values s1 >= s2, energy
|log s1| + |log s2|. UVs are first rescaled so that the total UV area equals the total 3D area
(atlases come packed into [0, 1]), so a chart that is only uniformly scaled scores 0. The mean
over faces is the headline figure; median, p95 and the fraction of flipped faces sit beside it.

    python -c "from seamgpt.infer.backend.metrics import distortion; from seamgpt.seam_extract.procedural import uv_cube; \
print(distortion(uv_cube().vertices, uv_cube().faces, uv_cube().corner_uv))"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from seamgpt.seam_extract.geometry import cross

# A UV triangle this small relative to its 3D triangle is "collapsed": its energy is finite
# (log of the floor) instead of infinite, so one palette face cannot make the mean inf.
_SV_FLOOR = 1e-8


@dataclass(frozen=True)
class DistortionStats:
    mean: float
    median: float
    p95: float
    flipped_frac: float
    n_faces: int  # faces measured (3D-degenerate faces and faces without UV are left out)
    n_skipped: int

    def to_dict(self) -> dict:
        return asdict(self)


def jacobian_singular_values(
    vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Singular values of each face's 3D -> UV Jacobian.

    vertices  : (V, 3) float64
    faces     : (F, 3) int64
    corner_uv : (F, 3, 2) float
    returns (s1 (F,), s2 (F,), det (F,) signed Jacobian determinant, area3d (F,); 0 for a face of
    zero 3D area, which no figure measures)
    """
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]  # (F, 3, 3)
    uv = np.asarray(corner_uv, np.float64)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    l1 = np.linalg.norm(e1, axis=1)
    n = cross(e1, e2)
    area2 = np.linalg.norm(n, axis=1)  # twice the 3D area
    # "zero 3D area" is relative: a face under 1e-12 of the median face's area is rounding noise
    # (faces.glb: two faces of 1e-17 in a mesh whose median face is 6e-4), no shape to keep
    pos = area2[area2 > 0]
    tiny = 1e-12 * float(np.median(pos)) if len(pos) else 0.0
    ok = (l1 > 0) & (area2 > tiny)
    # Face-local orthonormal frame: x along e1, y in the face plane, so P is upper triangular.
    x = np.divide(e1, l1[:, None], out=np.zeros_like(e1), where=l1[:, None] > 0)
    y = cross(np.divide(n, area2[:, None], out=np.zeros_like(n), where=area2[:, None] > 0), x)
    p11, p12, p22 = l1, np.einsum("ij,ij->i", e2, x), np.einsum("ij,ij->i", e2, y)
    q1 = uv[:, 1] - uv[:, 0]  # (F, 2)
    q2 = uv[:, 2] - uv[:, 0]
    # J = Q P^-1 with P = [[p11, p12], [0, p22]]
    inv11 = np.divide(1.0, p11, out=np.zeros_like(p11), where=ok)
    inv22 = np.divide(1.0, p22, out=np.zeros_like(p22), where=ok)
    inv12 = -p12 * inv11 * inv22
    a = q1[:, 0] * inv11
    b = q1[:, 0] * inv12 + q2[:, 0] * inv22
    c = q1[:, 1] * inv11
    d = q1[:, 1] * inv12 + q2[:, 1] * inv22
    # closed-form singular values of [[a, b], [c, d]]
    e_ = (a + d) / 2
    f_ = (a - d) / 2
    g_ = (c + b) / 2
    h_ = (c - b) / 2
    qq = np.hypot(e_, h_)
    rr = np.hypot(f_, g_)
    s1 = qq + rr
    s2 = np.abs(qq - rr)
    det = a * d - b * c
    return s1, s2, det, np.where(ok, area2 / 2, 0.0)


def face_distortion(
    vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, *, normalize: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-face energy |log s1| + |log s2|.

    returns (energy (F,) float64, flipped (F,) bool, measured (F,) bool); energy is NaN where
    not measured (zero 3D area or a NaN UV).
    """
    corner_uv = np.asarray(corner_uv, np.float64)
    s1, s2, det, area3d = jacobian_singular_values(vertices, faces, corner_uv)
    measured = (area3d > 0) & np.isfinite(corner_uv).all(axis=(1, 2))
    if normalize and measured.any():
        uv_area = np.abs(det[measured]) * area3d[measured]
        total_uv = float(uv_area.sum())
        if total_uv > 0:
            k = np.sqrt(float(area3d[measured].sum()) / total_uv)
            s1, s2, det = s1 * k, s2 * k, det * k * k
    with np.errstate(divide="ignore", invalid="ignore"):
        energy = np.abs(np.log(np.maximum(s1, _SV_FLOOR))) + np.abs(np.log(np.maximum(s2, _SV_FLOOR)))
    energy = np.where(measured, energy, np.nan)
    flipped = measured & (det <= 0)
    return energy, flipped, measured


def folded_fraction(vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, chart: np.ndarray) -> float:
    """Fraction of measured faces that are folded (`orientation`: turned over or collapsed
    inside their own chart; a chart mirrored as a whole is not folded).

    chart : (F,) int64 chart id per face
    """
    _, folded, _ = orientation(vertices, faces, corner_uv, chart)
    _, _, _, area3d = jacobian_singular_values(vertices, faces, corner_uv)
    measured = (area3d > 0) & np.isfinite(np.asarray(corner_uv, np.float64)).all(axis=(1, 2))
    return float(folded[measured].mean()) if measured.any() else float("nan")


def mean_distortion(vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray) -> float:
    """Just the mean of `distortion` (area-normalised), without the percentiles."""
    energy, _, measured = face_distortion(vertices, faces, corner_uv)
    return float(energy[measured].mean()) if measured.any() else float("nan")


def distortion(
    vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, *, normalize: bool = True
) -> DistortionStats:
    """Summary of `face_distortion`: mean, median, p95 and flipped fraction over measured faces."""
    energy, flipped, measured = face_distortion(vertices, faces, corner_uv, normalize=normalize)
    m = int(measured.sum())
    if m == 0:
        return DistortionStats(float("nan"), float("nan"), float("nan"), float("nan"), 0, len(faces))
    e = energy[measured]
    return DistortionStats(
        mean=float(e.mean()),
        median=float(np.median(e)),
        p95=float(np.percentile(e, 95)),
        flipped_frac=float(flipped[measured].mean()),
        n_faces=m,
        n_skipped=int(len(faces) - m),
    )


def chart_distortion(vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, chart: np.ndarray,
                     n_charts: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bound's per-chart metric: the mean over a chart's measured faces of the per-face
    energy |log s1| + |log s2|, with the chart's UVs scaled to its own 3D area (a packed atlas
    has one common scale and every chart flattened at its 3D area, so the atlas's mean is the
    face-weighted mean of its charts').

    vertices (V, 3), faces (F, 3), corner_uv (F, 3, 2), chart (F,) int64 ids 0..C-1
    returns (mean (C,) float64, NaN for a chart with no measured face; energy (F,) float64,
    NaN where not measured; flipped (C,) bool, a measured face with signed UV area <= 0)
    """
    chart = np.asarray(chart, np.int64)
    n_c = int(chart.max()) + 1 if n_charts is None and len(chart) else (n_charts or 0)
    corner_uv = np.asarray(corner_uv, np.float64)
    s1, s2, det, area3d = jacobian_singular_values(vertices, faces, corner_uv)
    measured = (area3d > 0) & np.isfinite(corner_uv).all(axis=(1, 2))
    a3 = np.bincount(chart, np.where(measured, area3d, 0.0), minlength=n_c)
    auv = np.bincount(chart, np.where(measured, np.abs(det) * area3d, 0.0), minlength=n_c)
    k = np.sqrt(np.divide(a3, auv, out=np.ones(n_c), where=auv > 0))[chart]
    with np.errstate(divide="ignore", invalid="ignore"):
        energy = np.abs(np.log(np.maximum(s1 * k, _SV_FLOOR))) + np.abs(np.log(np.maximum(s2 * k, _SV_FLOOR)))
    energy = np.where(measured, energy, np.nan)
    cnt = np.bincount(chart, measured, minlength=n_c)
    total = np.bincount(chart, np.where(measured, energy, 0.0), minlength=n_c)
    mean = np.divide(total, cnt, out=np.full(n_c, np.nan), where=cnt > 0)
    flipped = np.bincount(chart, measured & (det <= 0), minlength=n_c) > 0
    return mean, energy, flipped


def angle_area_distortion(vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray) -> tuple[float, float]:
    """(angular, area) distortion, means over measured faces after the atlas's area
    normalisation: angular |log(s1 / s2)| (0 for a conformal map), area |log(s1 s2)| (0 for
    an area-preserving one). The paper's energy |log s1| + |log s2| is the larger of the two
    per face, so each is at most the headline figure."""
    corner_uv = np.asarray(corner_uv, np.float64)
    s1, s2, det, area3d = jacobian_singular_values(vertices, faces, corner_uv)
    measured = (area3d > 0) & np.isfinite(corner_uv).all(axis=(1, 2))
    if not measured.any():
        return float("nan"), float("nan")
    uv_area = float((np.abs(det) * area3d)[measured].sum())
    k = np.sqrt(float(area3d[measured].sum()) / uv_area) if uv_area > 0 else 1.0
    a, b = np.log(np.maximum(s1[measured] * k, _SV_FLOOR)), np.log(np.maximum(s2[measured] * k, _SV_FLOOR))
    return float(np.abs(a - b).mean()), float(np.abs(a + b).mean())


def orientation(vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, chart: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The two orientation counts of an atlas, one definition each (README, "flipped and folded"):

    flipped : a measured face whose signed UV area is <= 0 (mirrored, or collapsed to zero
              area): what a renderer's tangent frame sees. xatlas mirrors whole charts, so its
              atlases have many.
    folded  : a measured face whose signed UV area, times its chart's orientation (the sign of
              the chart's total signed UV area), is <= 0: a face turned over inside its chart,
              or collapsed. A chart mirrored as a whole has no fold.

    Both are read from the UVs as given (pass what is written, float32). In a chart that is
    not mirrored the two are the same faces; `check_orientation` asserts that on every atlas.
    returns (flipped (F,) bool, folded (F,) bool, mirrored (C,) bool per chart id)
    """
    corner_uv = np.asarray(corner_uv, np.float64)
    _, _, det, area3d = jacobian_singular_values(vertices, faces, corner_uv)
    measured = (area3d > 0) & np.isfinite(corner_uv).all(axis=(1, 2))
    chart = np.asarray(chart, np.int64)
    n_c = int(chart.max()) + 1 if len(chart) else 0
    signed = np.bincount(chart[measured], (det * area3d)[measured], minlength=n_c)
    mirrored = signed < 0
    sign = np.where(mirrored, -1.0, 1.0)[chart]
    flipped = measured & (det <= 0)
    folded = measured & (det * sign <= 0)
    return flipped, folded, mirrored


def check_orientation(flipped: np.ndarray, folded: np.ndarray, mirrored: np.ndarray, chart: np.ndarray) -> None:
    """Raise if the two counts of `orientation` contradict each other: outside mirrored charts
    they must mark the same faces (a fold is always also a flipped face there)."""
    plain = ~np.asarray(mirrored, bool)[np.asarray(chart, np.int64)]
    if not np.array_equal(flipped[plain], folded[plain]):
        raise AssertionError(f"flipped and folded disagree on {int((flipped[plain] != folded[plain]).sum())} faces of unmirrored charts")


# An atlas whose mean distortion is over this is one a user could not texture with: at 0.5 a
# face's texels are stretched (or squashed) by a factor e^0.5 = 1.65 in area or in aspect, where
# painted or baked detail visibly smears; the bound's default keeps every chart under 0.175, and
# xatlas's atlases measure 0.02-0.17 on the FAM meshes. `infer` and `eval` warn above it.
TEXTURABLE = 0.5


def packing_efficiency(corner_uv: np.ndarray) -> float:
    """Total UV area over the area of the UVs' bounding rectangle (the smallest texture that
    holds the atlas, its margins included): 1 is a texture with no texel left unused."""
    uv = np.asarray(corner_uv, np.float64).reshape(-1, 3, 2)
    ok = np.isfinite(uv).all(axis=(1, 2))
    if not ok.any():
        return float("nan")
    p = uv[ok].reshape(-1, 2)
    box = float(np.prod(p.max(0) - p.min(0)))
    e1, e2 = uv[ok, 1] - uv[ok, 0], uv[ok, 2] - uv[ok, 0]
    area = float(np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() / 2)
    return area / box if box > 0 else float("nan")


def atlas_metrics(vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, chart: np.ndarray) -> dict:
    """The figures users compare atlases by, on the UVs as given (pass what is written):
    charts, the paper's mean distortion, angular and area distortion (`angle_area_distortion`),
    the worst chart's figure (`chart_distortion`), flipped and folded fractions (`orientation`,
    checked against each other) and packing efficiency."""
    chart = np.asarray(chart, np.int64)
    energy, _, measured = face_distortion(vertices, faces, corner_uv)
    ang, area = angle_area_distortion(vertices, faces, corner_uv)
    per_chart, _, _ = chart_distortion(vertices, faces, corner_uv, chart)
    flipped, folded, mirrored = orientation(vertices, faces, corner_uv, chart)
    check_orientation(flipped, folded, mirrored, chart)
    m = max(int(measured.sum()), 1)
    return {
        "charts": int(len(np.unique(chart))),
        "mean": float(energy[measured].mean()) if measured.any() else float("nan"),
        "angular": ang, "area": area,
        "worst_chart": float(np.nanmax(per_chart)) if np.isfinite(per_chart).any() else float("nan"),
        "flipped_frac": float(flipped.sum() / m), "folded_frac": float(folded.sum() / m),
        "packing": packing_efficiency(corner_uv),
    }
