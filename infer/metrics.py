"""The distortion metric of ../shared/DESIGN.md ("Distortion metric").

Per face: the Jacobian J of the 3D -> UV map, singular values s1 >= s2, energy
|log s1| + |log s2|. UVs are first rescaled so that the total UV area equals the total 3D area
(atlases come packed into [0, 1]), so a chart that is only uniformly scaled scores 0. The mean
over faces is the headline figure; median, p95 and the fraction of flipped faces sit beside it.

    python -c "from infer.metrics import distortion; from seam_extract.procedural import uv_cube; \
print(distortion(uv_cube().vertices, uv_cube().faces, uv_cube().corner_uv))"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from seam_extract.geometry import cross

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
    returns (s1 (F,), s2 (F,), det (F,) signed Jacobian determinant, area3d (F,))
    """
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]  # (F, 3, 3)
    uv = np.asarray(corner_uv, np.float64)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    l1 = np.linalg.norm(e1, axis=1)
    n = cross(e1, e2)
    area2 = np.linalg.norm(n, axis=1)  # twice the 3D area
    ok = (l1 > 0) & (area2 > 0)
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
    """Fraction of measured faces whose orientation disagrees with the (area-weighted) majority
    of their chart: fold-overs, as opposed to a chart that is mirrored as a whole.

    chart : (F,) int64 chart id per face
    """
    _, _, det, area3d = jacobian_singular_values(vertices, faces, corner_uv)
    measured = (area3d > 0) & np.isfinite(np.asarray(corner_uv, np.float64)).all(axis=(1, 2))
    if not measured.any():
        return float("nan")
    chart = np.asarray(chart, np.int64)
    signed = np.zeros(int(chart.max()) + 1)
    np.add.at(signed, chart[measured], (det * area3d)[measured])
    major = np.sign(signed)[chart]
    folded = measured & (np.sign(det) != major)
    return float(folded[measured].mean())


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
