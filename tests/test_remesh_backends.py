"""The other decimators: the shape-only simplifier (fast-simplification) for meshes with no
seams to keep, and the optional pymeshlab backend of the remesh (the `meshlab` extra)."""

from __future__ import annotations

import numpy as np
import pytest

from seamgpt.seam_extract.procedural import uv_cylinder, uv_sphere, uv_torus
from seamgpt.seam_extract.remesh.config import RemeshConfig
from seamgpt.seam_extract.remesh.decimate import decimate, remesh_if_needed
from seamgpt.seam_extract.remesh.distance import surface_distance
from seamgpt.seam_extract.remesh.shape import simplify_shape
from seamgpt.seam_extract.seams import seam_stats, uv_islands


def test_surface_distance_measures_an_offset():
    m = uv_sphere(32, 16)
    d0 = surface_distance(m, m, 2000)
    assert d0["hausdorff"] < 1e-9
    moved = m.with_(vertices=m.vertices + np.array([0.0, 0.01, 0.0]))
    d = surface_distance(m, moved, 2000)
    # a rigid shift of 0.01 moves every point by at most 0.01 (less where the surface slides along itself)
    assert 0.3 * 0.01 / m.bbox_diagonal < d["a_to_b"] <= 0.01 / m.bbox_diagonal + 1e-9
    assert 0.3 * 0.01 / m.bbox_diagonal < d["b_to_a"] <= 0.01 / m.bbox_diagonal + 1e-9


def test_simplify_shape_reaches_the_budget_and_keeps_the_shape():
    m = uv_torus(200, 100)  # 40K faces
    s = simplify_shape(m, 4000)
    assert 0.9 * 4000 <= s.n_faces <= 4000
    assert s.corner_uv is None and s.stats["remesh_backend"] == "fast-simplification"
    assert s.stats["remesh_faces_before"] == m.n_faces and s.stats["remesh_faces_after"] == s.n_faces
    d = surface_distance(m, s, 5000)
    assert d["hausdorff"] < 0.01 and d["a_to_b_mean"] < 0.001
    assert not s.topology.nonmanifold.any()


def test_simplify_shape_clusters_big_meshes_first():
    """Over SIMPLIFY_CLUSTER_OVER x the target, a vertex clustering to about
    SIMPLIFY_CLUSTER_FACES x the target runs before the quadric collapse; the result still reaches
    the budget and stays on the surface, and the input's face order hardly matters to it."""
    from seamgpt.seam_extract.remesh.shape import SIMPLIFY_CLUSTER_FACES, SIMPLIFY_CLUSTER_OVER

    m = uv_torus(400, 200)  # 160K faces
    target = 4000
    assert m.n_faces > SIMPLIFY_CLUSTER_OVER * target
    s = simplify_shape(m, target)
    assert 0.9 * target <= s.n_faces <= target
    clustered = s.stats["remesh_clustered_faces"]
    assert 0.5 * SIMPLIFY_CLUSTER_FACES * target < clustered < 2 * SIMPLIFY_CLUSTER_FACES * target
    d = surface_distance(m, s, 5000)
    assert d["hausdorff"] < 0.01 and d["a_to_b_mean"] < 0.001
    shuffled = m.with_(faces=m.faces[np.random.default_rng(0).permutation(m.n_faces)])
    t = simplify_shape(shuffled, target)
    # the cell size comes from a strided sample of the faces' area: a few cells more or fewer
    assert abs(t.stats["remesh_clustered_faces"] - clustered) < 0.02 * clustered
    assert surface_distance(m, t, 5000)["hausdorff"] < 0.01
    assert "remesh_clustered_faces" not in simplify_shape(uv_torus(200, 100), 4000).stats  # 10x: no clustering


def test_simplify_shape_does_not_depend_on_the_model_size():
    """fast-simplification's thresholds are absolute; simplify_shape works at a fixed size, so a
    model in millimetres and the same model in metres decimate alike."""
    m = uv_torus(200, 100)
    a = simplify_shape(m, 2000)
    b = simplify_shape(m.with_(vertices=m.vertices * 1e-3), 2000)
    assert a.n_faces == b.n_faces <= 2000
    np.testing.assert_allclose(b.vertices * 1e3, a.vertices, atol=1e-9 * m.bbox_diagonal)


def test_simplify_shape_small_mesh_and_bad_target():
    m = uv_cylinder()
    same = simplify_shape(m, 10 * m.n_faces)
    assert same.n_faces == m.n_faces and same.corner_uv is None
    with pytest.raises(ValueError, match="target_faces"):
        simplify_shape(m, 0)


def test_backend_is_validated_and_stays_out_of_old_spec_hashes():
    with pytest.raises(ValueError, match="backend"):
        RemeshConfig(backend="blender")
    assert RemeshConfig.from_dict({"backend": "pymeshlab"}).backend == "pymeshlab"
    from seamgpt.pipeline.spec import BuildSpec

    base = {"name": "t", "sources": [{"kind": "folder", "root": "/tmp"}]}
    plain = BuildSpec.from_dict(base)
    ours = BuildSpec.from_dict({**base, "remesh": {"backend": "ours"}})
    other = BuildSpec.from_dict({**base, "remesh": {"backend": "pymeshlab"}})
    assert "backend" not in plain.to_dict()["remesh"]
    assert plain.content_hash == ours.content_hash != other.content_hash
    assert BuildSpec.from_dict(other.to_dict()).remesh.backend == "pymeshlab"


def test_build_cli_takes_the_backend():
    from seamgpt.cli import build_parser

    args = build_parser().parse_args(["data", "build", "spec.toml", "-o", "out", "--remesh-backend", "pymeshlab"])
    assert args.remesh_backend == "pymeshlab"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["data", "build", "spec.toml", "-o", "out", "--remesh-backend", "nope"])


def test_pymeshlab_backend_decimates_with_uvs():
    pytest.importorskip("pymeshlab")
    m = uv_sphere(96, 64)
    cfg = RemeshConfig(max_faces=2000, target_faces=2000, backend="pymeshlab")
    out, info = remesh_if_needed(m, cfg)
    assert info["remeshed"] and out.n_faces <= 2000 and out.stats["remesh_backend"] == "pymeshlab"
    birth = out.stats["birth_face"]
    assert birth.shape == (out.n_faces,) and birth.min() >= 0 and birth.max() < m.n_faces
    assert out.corner_uv is not None and np.isfinite(out.corner_uv).all()
    # UVs stay in the input's range, give or take the optimal placement's small overshoot
    assert out.corner_uv.min() >= m.corner_uv.min() - 0.01 and out.corner_uv.max() <= m.corner_uv.max() + 0.01
    d = surface_distance(m, out, 5000)
    assert d["hausdorff"] < 0.02


def test_pymeshlab_backend_keeps_parts_apart():
    """Two halves with continuous UVs are two islands only by face_part; the backend moves each
    part's UVs apart for MeshLab and back afterwards."""
    pytest.importorskip("pymeshlab")
    m = uv_sphere(96, 64)
    part = (m.vertices[m.faces].mean(1)[:, 1] > 0).astype(np.int32)
    m = m.with_(face_part=part)
    out = decimate(m, 3000, RemeshConfig(max_faces=3000, target_faces=3000, backend="pymeshlab"))
    assert np.array_equal(out.face_part, part[out.stats["birth_face"]])
    lo, hi = m.corner_uv.reshape(-1, 2).min(0), m.corner_uv.reshape(-1, 2).max(0)
    assert (out.corner_uv.reshape(-1, 2) >= lo - 0.01).all() and (out.corner_uv.reshape(-1, 2) <= hi + 0.01).all()
    after = uv_islands(out)
    # no island spans both parts
    pairs = np.unique(np.stack([after, out.face_part], 1), axis=0)
    assert len(pairs) == after.max() + 1 and seam_stats(out).islands >= 2


def test_pymeshlab_backend_without_uvs():
    pytest.importorskip("pymeshlab")
    m = uv_torus(64, 32).with_(corner_uv=None)
    out = decimate(m, 800, RemeshConfig(max_faces=800, target_faces=800, backend="pymeshlab"))
    assert out.n_faces <= 800 and out.corner_uv is None
    assert surface_distance(m, out, 3000)["hausdorff"] < 0.02
