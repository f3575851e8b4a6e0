"""Seam-preserving decimation: the seam set after remesh separates the same islands."""

from __future__ import annotations

import numpy as np
import pytest

from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.procedural import uv_cube, uv_cylinder, uv_sphere, uv_torus
from seamgpt.seam_extract.remesh.config import RemeshConfig
from seamgpt.seam_extract.remesh.decimate import decimate, remesh_if_needed
from seamgpt.seam_extract.remesh.distance import surface_distance
from seamgpt.seam_extract.seams import seam_edge_mask, seam_stats, uv_islands


def _uv_area(uv: np.ndarray) -> np.ndarray:
    a, b = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _plane(n: int = 40) -> Mesh:
    """An open square grid with planar UVs (one island, a boundary loop, no seams)."""
    s = np.linspace(0, 1, n + 1)
    x, y = np.meshgrid(s, s, indexing="ij")
    pos = np.stack([x, y, 0.05 * np.sin(3 * x) * np.cos(2 * y)], -1).reshape(-1, 3)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, d, e = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, d, e], 1), np.stack([a, e, b], 1)])
    uv = np.stack([x, y], -1).reshape(-1, 2)[f]
    return Mesh(pos, f, uv.astype(np.float32), source="plane")


def check_seams_survive(mesh: Mesh, out: Mesh) -> None:
    """Invariants of a seam-preserving decimation of `mesh` into `out`."""
    birth = out.stats["birth_face"]
    before, after = uv_islands(mesh), uv_islands(out)
    # islands correspond one to one: each new island descends from exactly one old island
    pairs = np.unique(np.stack([after, before[birth]], 1), axis=0)
    assert len(pairs) == after.max() + 1 == before.max() + 1
    # every output vertex is an input vertex (half-edge collapses only)
    idx = {tuple(p): i for i, p in enumerate(mesh.vertices.tolist())}
    orig = np.array([idx[tuple(p)] for p in out.vertices.tolist()])
    # every output corner carries a UV that vertex already had in the input
    corners_in = {(int(v), tuple(np.round(uv, 6))) for v, uv in zip(mesh.faces.reshape(-1), mesh.corner_uv.reshape(-1, 2).astype(float))}
    for v, uv in zip(orig[out.faces.reshape(-1)], out.corner_uv.reshape(-1, 2).astype(float)):
        assert (int(v), tuple(np.round(uv, 6))) in corners_in
    # no UV triangle flipped relative to the face it came from, none collapsed to zero area
    # (zero-area UV faces of the input may stay so)
    a_new, a_old = _uv_area(out.corner_uv.astype(float)), _uv_area(mesh.corner_uv.astype(float))[birth]
    np.testing.assert_array_equal(np.sign(a_new), np.sign(a_old))
    # seam edges of the output join vertices that were on seams in the input
    seam_v = np.zeros(mesh.n_vertices, bool)
    seam_v[mesh.topology.edges[seam_edge_mask(mesh)].reshape(-1)] = True
    out_seam = out.topology.edges[seam_edge_mask(out)]
    assert seam_v[orig[out_seam.reshape(-1)]].all()


@pytest.mark.parametrize(
    "mesh,target",
    [(uv_sphere(64, 32), 800), (uv_cylinder(48, 24), 600), (uv_torus(64, 24), 700), (uv_cube(12), 500)],
    ids=lambda x: getattr(x, "source", str(x)),
)
def test_decimation_keeps_islands_and_seams(mesh, target):
    out = decimate(mesh, target)
    assert out.n_faces <= target
    assert out.stats["remesh_faces_before"] == mesh.n_faces and out.stats["remesh_faces_after"] == out.n_faces
    check_seams_survive(mesh, out)
    s0, s1 = seam_stats(mesh), seam_stats(out)
    assert s1.islands == s0.islands
    # seams are simplified polylines of the originals: no longer, and not much shorter
    assert s1.seam_length <= s0.seam_length + 1e-9
    assert s1.seam_length > 0.9 * s0.seam_length
    # the shape stays put: bbox, and sampled Hausdorff distance both ways (fractions of the
    # diagonal; the cube's worst point, 0.039, sits where a fan folds over a sharp non-seam edge)
    np.testing.assert_allclose(out.vertices.min(0), mesh.vertices.min(0), atol=0.05 * mesh.bbox_diagonal)
    np.testing.assert_allclose(out.vertices.max(0), mesh.vertices.max(0), atol=0.05 * mesh.bbox_diagonal)
    d = surface_distance(mesh, out, 5000)
    assert d["hausdorff"] < 0.05
    assert d["a_to_b_mean"] < 0.005 and d["b_to_a_mean"] < 0.005


def test_open_boundary_survives():
    mesh = _plane(40)
    out = decimate(mesh, 400)
    assert out.n_faces <= 400
    check_seams_survive(mesh, out)
    assert out.topology.boundary.sum() > 0
    assert not out.topology.nonmanifold.any()
    # boundary vertices of the output were boundary vertices of the input
    bnd_in = set(map(tuple, mesh.vertices[mesh.topology.edges[mesh.topology.boundary].reshape(-1)].tolist()))
    bnd_out = out.vertices[out.topology.edges[out.topology.boundary].reshape(-1)]
    assert all(tuple(p) in bnd_in for p in bnd_out.tolist())


def test_small_meshes_are_left_alone_and_deterministic():
    mesh = uv_sphere(16, 8)
    cfg = RemeshConfig(max_faces=1000, target_faces=500)
    same, info = remesh_if_needed(mesh, cfg)
    assert not info["remeshed"] and same.n_faces == mesh.n_faces
    big = uv_sphere(48, 24)
    a, info = remesh_if_needed(big, cfg)
    b, _ = remesh_if_needed(big, cfg)
    assert info["remeshed"] and info["n_faces_orig"] == big.n_faces and info["n_faces"] == a.n_faces <= 500
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.corner_uv, b.corner_uv)


def test_meshes_without_uvs_decimate():
    mesh = uv_torus(48, 16).with_(corner_uv=None)
    out = decimate(mesh, 300)
    assert out.n_faces <= 300 and out.corner_uv is None
    assert not out.topology.nonmanifold.any()


@pytest.mark.parametrize("bad", [{"max_faces": 0}, {"target_faces": 30000}, {"feature_weight": -1.0}, {"max_normal_turn_deg": 0}])
def test_config_validation(bad):
    with pytest.raises(ValueError):
        RemeshConfig(**bad)


@pytest.mark.shared
def test_real_mesh_islands_survive(shared_meshes):
    from seamgpt.seam_extract.io import load_mesh

    mesh = load_mesh(shared_meshes / "artist/odedstein/human_neutral.obj")  # ~21K faces, 14 islands
    out = decimate(mesh, 8000)
    assert out.n_faces <= 8000
    check_seams_survive(mesh, out)
    d = surface_distance(mesh, out, 10000)
    assert d["hausdorff"] < 0.02 and d["a_to_b_mean"] < 0.001


@pytest.mark.slow
@pytest.mark.shared
@pytest.mark.parametrize("rel", ["artist/bevy/FlightHelmet/FlightHelmet.gltf", "artist/odedstein/pizza.obj", "artist/bevy/MixedLightingExample/MixedLightingExample.gltf"])
def test_large_real_meshes_to_20k(shared_meshes, rel):
    from seamgpt.seam_extract.io import load_mesh

    mesh = load_mesh(shared_meshes / rel)
    out = decimate(mesh, 20_000)
    assert out.n_faces <= 20_000
    check_seams_survive(mesh, out)


@pytest.mark.parametrize("mesh", [uv_cylinder(120, 60), _plane(90)], ids=["cylinder", "plane"])
def test_vectorised_rounds_alone_keep_the_invariants(mesh):
    """cylinder: 14.6K faces, 3 islands joined by seam loops; plane: 16.2K faces, one island
    inside an open boundary loop."""
    from seamgpt.seam_extract.remesh.collapse import _classify, _features
    from seamgpt.seam_extract.remesh.rounds import _parallel_rounds

    cfg = RemeshConfig(max_faces=1000, target_faces=1000)
    mid, birth, state = _parallel_rounds(mesh, 1000, cfg, 100)
    assert 1000 <= mid.n_faces <= 1300  # the rounds did nearly all the work
    assert len(state["q10"]) == mid.n_vertices and len(birth) == len(state["island"]) == mid.n_faces
    check_seams_survive(mesh, mid.with_(stats={"birth_face": birth}))
    # seam and boundary polylines were simplified too, not only the free interior
    s0, s1 = seam_stats(mesh).seam_edges, seam_stats(mid).seam_edges
    assert 0 < s1 < s0 or s0 == 0
    b0, b1 = mesh.topology.boundary.sum(), mid.topology.boundary.sum()
    assert 0 < b1 < b0 or b0 == 0
    # the state the rounds carried is what the heap pass would compute from scratch
    feature = _features(mid)
    got = {tuple(sorted(p)) for p in state["feat_pairs"].tolist()}
    assert got == {tuple(p) for p in mid.topology.edges[feature].tolist()}
    np.testing.assert_array_equal(state["vclass"], _classify(mid, feature))
    isl = uv_islands(mid)
    assert len(np.unique(np.stack([isl, state["island"]], 1), axis=0)) == isl.max() + 1 == len(np.unique(state["island"]))


def test_heap_pass_started_small_pops_in_the_full_heaps_order(monkeypatch):
    """The heap pass starts from the cheapest entries only and merges the rest in before
    anything dearer is popped: the result equals a heap that held every entry from the start."""
    import seamgpt.seam_extract.remesh.heap as heap

    mesh = uv_torus(64, 24)  # 3K faces, ~9K candidate entries
    cfg = RemeshConfig(max_faces=1500, target_faces=1500)
    runs = []
    for first_min, per_face in ((10**9, 0), (1, 0), (300, 0)):  # all entries; merge at once; merge later
        monkeypatch.setattr(heap, "HEAP_FIRST_MIN", first_min)
        monkeypatch.setattr(heap, "HEAP_FIRST_PER_FACE", per_face)
        runs.append(heap._heap_pass(mesh, 1500, cfg))
    (full, keep), *others = runs
    assert full.n_faces <= 1500
    for out, k in others:
        np.testing.assert_array_equal(k, keep)
        np.testing.assert_array_equal(out.faces, full.faces)
        np.testing.assert_array_equal(out.corner_uv, full.corner_uv)
