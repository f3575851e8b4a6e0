"""Distortion metric invariants (../shared/DESIGN.md, "Distortion metric")."""

import numpy as np
import pytest

from infer.metrics import distortion, face_distortion
from seam_extract.procedural import PROCEDURAL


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


@pytest.mark.parametrize("name", sorted(PROCEDURAL))
def test_procedural_artist_uvs_are_measurable(name):
    m = PROCEDURAL[name]()
    st = distortion(m.vertices, m.faces, m.corner_uv)
    assert np.isfinite(st.mean) and st.mean >= 0 and st.median <= st.p95 + 1e-12
