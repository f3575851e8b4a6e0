"""Mesh model, welding, seam edges and UV islands on procedural meshes with known seams."""

from __future__ import annotations

import numpy as np
import pytest

from seamgpt.seam_extract.mesh import Mesh, edge_topology
from seamgpt.seam_extract.procedural import PROCEDURAL, expected_seams, uv_cube, uv_cylinder, uv_sphere, uv_torus
from seamgpt.seam_extract.seams import seam_chains, seam_edge_mask, seam_segments, seam_stats, uv_islands
from seamgpt.seam_extract.weld import weld_mesh

CASES = [
    ("cube", {"n": 1}), ("cube", {"n": 3}),
    ("cylinder", {"n_around": 12, "n_height": 3}), ("cylinder", {}),
    ("sphere", {"n_lon": 10, "n_lat": 6}), ("sphere", {}),
    ("torus", {"n_major": 12, "n_minor": 5}), ("torus", {}),
]


@pytest.mark.parametrize("name,params", CASES)
def test_procedural_seams_and_islands_exact(name, params):
    mesh = PROCEDURAL[name](**params)
    want = expected_seams(name, **params)
    stats = seam_stats(mesh)
    assert mesh.n_vertices == want["vertices"]
    assert mesh.n_faces == want["faces"]
    assert stats.seam_edges == want["seam_edges"]
    assert stats.islands == want["islands"]
    assert stats.boundary_edges == 0  # all four are closed
    assert stats.R == pytest.approx(want["seam_edges"] / want["vertices"])
    # every chain is made of seam edges and chains partition them
    assert sum(len(c) - 1 for c in stats.chains) == stats.seam_edges


def test_closed_meshes_have_consistent_orientation():
    for make in (uv_cube, uv_cylinder, uv_sphere, uv_torus):
        m = make()
        # each directed edge appears once in a consistently oriented closed manifold
        d = np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]], m.faces[:, [2, 0]]])
        assert len(np.unique(d, axis=0)) == len(d)
        assert np.all(m.face_areas > 0)


def test_uv_islands_match_connected_components_without_seams():
    """With the UVs removed every closed procedural mesh is one component."""
    for make in PROCEDURAL.values():
        m = make()
        assert uv_islands(m.with_(corner_uv=None)).max() == 0
        assert not seam_edge_mask(m.with_(corner_uv=None)).any()


def test_open_boundary_is_not_a_seam():
    # a cylinder side without caps: the rims are open boundaries, only the cut is a seam
    cyl = uv_cylinder(n_around=8, n_height=2)
    side = cyl.corner_uv[:, :, 0].max(axis=1) <= 0.6 + 1e-6  # side island lives in u <= 0.6
    open_mesh = weld_mesh(cyl.vertices, cyl.faces[side], cyl.corner_uv[side], weld_tol=0)
    st = seam_stats(open_mesh)
    assert st.boundary_edges == 16
    assert st.seam_edges == 2
    assert st.islands == 1


def test_nonmanifold_edge_any_disagreeing_pair_is_a_seam():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    uv = np.zeros((3, 3, 2), np.float32)
    uv[:, :, 0] = [[0, 1, 0], [1, 0, 0], [0, 1, 0]]  # edge (0,1) has matching UVs on all faces
    m = Mesh(v, f, uv)
    assert m.topology.nonmanifold.sum() == 1
    assert not seam_edge_mask(m).any()
    assert uv_islands(m).max() == 0
    uv2 = uv.copy()
    uv2[2, 1] = [5, 5]  # third face disagrees on vertex 1
    m2 = Mesh(v, f, uv2)
    e01 = np.flatnonzero((m2.topology.edges == [0, 1]).all(1))[0]
    assert seam_edge_mask(m2)[e01]
    labels = uv_islands(m2)
    assert labels[0] == labels[1] != labels[2]  # the agreeing pair stays joined


def test_weld_merges_within_relative_tolerance_and_keeps_corner_uvs():
    cube = uv_cube(n=2)
    rng = np.random.default_rng(1)
    # unweld: one copy of each corner, jittered far below the tolerance
    p = cube.vertices[cube.faces].reshape(-1, 3) + rng.normal(0, 1e-12, (cube.n_faces * 3, 3))
    f = np.arange(len(p)).reshape(-1, 3)
    m = weld_mesh(p, f, cube.corner_uv, weld_tol=1e-8)
    assert m.n_vertices == cube.n_vertices
    assert seam_stats(m).seam_edges == seam_stats(cube).seam_edges
    assert np.array_equal(m.corner_uv, cube.corner_uv)


def test_degenerate_faces_dropped_and_counted():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], float)
    f = np.array([[0, 1, 2], [0, 0, 1], [0, 1, 3]])  # repeated index; collinear (zero area)
    m = weld_mesh(v, f, None)
    assert m.n_faces == 1 and m.stats["degenerate_faces"] == 2
    assert m.n_vertices == 3  # the vertex used only by a dropped face goes too
    kept = weld_mesh(v, f, None, drop_degenerate=False)
    assert kept.n_faces == 3 and kept.stats["degenerate_faces"] == 2


def test_edge_topology_invariants():
    m = uv_torus()
    t = edge_topology(m.faces)
    assert (t.edges[:, 0] < t.edges[:, 1]).all()
    assert t.face_count.sum() == 3 * m.n_faces
    # V - E + F = 0 for a torus
    assert m.n_vertices - len(t.edges) + m.n_faces == 0
    for fi in range(0, m.n_faces, 37):
        for c in range(3):
            e = t.face_edges[fi, c]
            assert fi in t.faces_of(e)
            assert set(t.edges[e]) == {m.faces[fi, c], m.faces[fi, (c + 1) % 3]}


def test_seam_segments_lie_on_mesh_edges():
    m = uv_cylinder()
    seg = seam_segments(m)
    keys = {tuple(np.round(np.sort(s, axis=0).ravel(), 9)) for s in seg}
    assert len(keys) == len(seg)
    verts = {tuple(np.round(v, 9)) for v in m.vertices}
    assert all(tuple(np.round(p, 9)) in verts for p in seg.reshape(-1, 3))


def test_chains_split_at_junctions_and_close_loops():
    edges = np.array([[0, 1], [1, 2], [2, 3], [1, 4], [5, 6], [6, 7], [7, 5]])
    chains = seam_chains(edges)
    lengths = sorted(len(c) - 1 for c in chains)
    assert lengths == [1, 1, 2, 3]  # three branches at junction 1, one closed triangle
    loop = [c for c in chains if len(c) == 4][0]
    assert loop[0] == loop[-1]


def test_mesh_validates_shapes():
    with pytest.raises(ValueError, match="out of range"):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="corner_uv"):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), np.zeros((2, 3, 2)))
