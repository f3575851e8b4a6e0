"""Distortion metric invariants (../shared/DESIGN.md, "Distortion metric")."""

import numpy as np
import pytest

from seamgpt.infer.backend.metrics import distortion, face_distortion
from seamgpt.seam_extract.procedural import PROCEDURAL


def _planar(seed=0, n=30):
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 2))
    from scipy.spatial import Delaunay

    f = Delaunay(pts).simplices.astype(np.int64)
    # make every face counter-clockwise in the plane
    t = pts[f]
    cross = (t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0])
    f[cross < 0] = f[cross < 0][:, ::-1]
    v = np.concatenate([pts, np.zeros((n, 1))], 1)
    return v, f, pts[f]


def _random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


@pytest.mark.parametrize("seed", range(3))
def test_identity_is_zero_and_rigid_motion_too(seed):
    v, f, uv = _planar(seed)
    assert distortion(v, f, uv).mean == pytest.approx(0, abs=1e-9)
    moved = v @ _random_rotation(seed).T + np.array([3.0, -1.0, 2.0])
    st = distortion(moved, f, uv)
    assert st.mean == pytest.approx(0, abs=1e-9) and st.p95 == pytest.approx(0, abs=1e-9)
    assert st.flipped_frac == 0


@pytest.mark.parametrize("k", [2.0, 0.5, 3.7])
def test_uniform_scale(k):
    v, f, uv = _planar(1)
    raw = distortion(v, f, k * uv, normalize=False)
    assert raw.mean == pytest.approx(2 * abs(np.log(k)), rel=1e-9)
    assert raw.median == pytest.approx(2 * abs(np.log(k)), rel=1e-9)
    assert distortion(v, f, k * uv).mean == pytest.approx(0, abs=1e-9)


def test_anisotropic_stretch_is_sum_of_logs():
    v, f, uv = _planar(2)
    a, b = 3.0, 0.25
    st = distortion(v, f, uv * np.array([a, b]), normalize=False)
    assert st.mean == pytest.approx(abs(np.log(a)) + abs(np.log(b)), rel=1e-9)


def test_mirror_is_flipped_not_distorted():
    v, f, uv = _planar(3)
    st = distortion(v, f, uv * np.array([-1.0, 1.0]))
    assert st.flipped_frac == 1.0
    assert st.mean == pytest.approx(0, abs=1e-9)
    half = uv.copy()
    half[::2] = half[::2] * np.array([-1.0, 1.0])
    assert distortion(v, f, half).flipped_frac == pytest.approx(np.mean(np.arange(len(f)) % 2 == 0))


def test_degenerate_and_nan_faces_are_skipped():
    v, f, uv = _planar(4)
    uv = uv.copy()
    uv[0, 0] = np.nan
    e, flipped, measured = face_distortion(v, f, uv)
    assert not measured[0] and np.isnan(e[0]) and measured[1:].all()
    st = distortion(v, f, uv)
    assert st.n_skipped == 1 and np.isfinite(st.mean)
    collapsed = uv.copy()
    collapsed[1] = collapsed[1, 0]  # a UV triangle with zero area: large, finite energy
    e2, _, _ = face_distortion(v, f, collapsed)
    assert np.isfinite(e2[1]) and e2[1] > 10


def _reference_energy(vertices, faces, corner_uv):
    """Per-face |log s1| + |log s2| written out independently: each triangle in its own
    orthonormal 2D frame, J = UV edges @ inverse(frame edges), numpy's SVD, the atlas scaled
    to the surface's area."""
    v = np.asarray(vertices, np.float64)[faces]
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    x = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    n = np.cross(e1, e2)
    y = np.cross(n / np.linalg.norm(n, axis=1, keepdims=True), x)
    P = np.stack([np.stack([(e1 * x).sum(1), (e2 * x).sum(1)], 1),
                  np.stack([(e1 * y).sum(1), (e2 * y).sum(1)], 1)], 1)      # (F, 2, 2) columns = edges
    uv = np.asarray(corner_uv, np.float64)
    U = np.stack([uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]], 2)             # (F, 2, 2) columns = edges
    J = U @ np.linalg.inv(P)
    s = np.linalg.svd(J, compute_uv=False)
    a3 = 0.5 * np.linalg.norm(n, axis=1)
    k = np.sqrt(a3.sum() / (np.abs(np.linalg.det(J)) * a3).sum())
    return np.abs(np.log(s * k)).sum(1)


@pytest.mark.parametrize("name", sorted(PROCEDURAL))
def test_procedural_artist_uvs_score_as_written_out(name):
    m = PROCEDURAL[name]()
    st = distortion(m.vertices, m.faces, m.corner_uv)
    ref = _reference_energy(m.vertices, m.faces, m.corner_uv)
    assert st.n_skipped == 0
    assert st.mean == pytest.approx(ref.mean(), rel=1e-9, abs=1e-12)
    assert st.median == pytest.approx(np.median(ref), rel=1e-9, abs=1e-12)
    assert st.p95 == pytest.approx(np.percentile(ref, 95), rel=1e-9, abs=1e-12)
