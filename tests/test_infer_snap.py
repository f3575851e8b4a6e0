"""Seams onto the mesh: snapping to vertices and shortest paths along edges."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from seamgpt.infer.backend.snap import SnapConfig, edge_lookup, snap_segments
from seamgpt.seam_extract.procedural import PROCEDURAL, uv_sphere, uv_torus
from seamgpt.seam_extract.seams import seam_chains, seam_edge_mask, seam_segments


@pytest.mark.parametrize("name", sorted(PROCEDURAL))
def test_exact_and_jittered_segments_give_the_artist_seams(name):
    m = PROCEDURAL[name]()
    mask = seam_edge_mask(m)
    seg = seam_segments(m)
    assert np.array_equal(snap_segments(m, seg).cut, mask)
    # noise well below half an edge length snaps to the same vertices
    h = np.linalg.norm(m.vertices[m.topology.edges[:, 0]] - m.vertices[m.topology.edges[:, 1]], axis=1).min()
    jitter = np.random.default_rng(0).normal(0, 0.05 * h, seg.shape)
    assert np.array_equal(snap_segments(m, seg + jitter).cut, mask)


def test_coarse_segments_are_joined_by_paths():
    """Segments that skip chain vertices: every segment's ends end up joined in the cut graph."""
    m = uv_torus(24, 12)
    mask = seam_edge_mask(m)
    chains = seam_chains(m.topology.edges[mask])
    coarse = []
    for ch in chains:
        idx = list(range(0, len(ch), 3))
        if idx[-1] != len(ch) - 1:
            idx.append(len(ch) - 1)
        coarse += [(ch[a], ch[b]) for a, b in zip(idx[:-1], idx[1:])]
    coarse = np.asarray(coarse)
    res = snap_segments(m, m.vertices[coarse])
    assert res.n_paths > 0 and res.n_unreached == 0
    e = m.topology.edges[res.cut]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(m.n_vertices,) * 2)
    _, lab = connected_components(g, directed=False)
    assert (lab[coarse[:, 0]] == lab[coarse[:, 1]]).all()
    # on this grid the shortest paths are the artist's own chains
    assert np.array_equal(res.cut, mask)


def test_paths_are_shortest():
    m = uv_sphere(16, 8)
    top = int(np.argmax(m.vertices[:, 1]))
    bottom = int(np.argmin(m.vertices[:, 1]))
    res = snap_segments(m, m.vertices[[[top, bottom]]], SnapConfig(path_stretch=4.0))
    e = m.topology.edges[res.cut]
    length = np.linalg.norm(m.vertices[e[:, 0]] - m.vertices[e[:, 1]], axis=1).sum()
    from scipy.sparse.csgraph import dijkstra

    E = m.topology.edges
    w = np.linalg.norm(m.vertices[E[:, 0]] - m.vertices[E[:, 1]], axis=1)
    d = dijkstra(coo_matrix((w, (E[:, 0], E[:, 1])), shape=(m.n_vertices,) * 2).tocsr(), directed=False, indices=top)
    assert length == pytest.approx(d[bottom])


def test_segments_that_do_not_fit_are_refused():
    m = uv_torus()
    seg = seam_segments(m)
    with pytest.raises(ValueError, match="do not fit"):
        snap_segments(m, seg + 5.0, name="seams.ply")
    bad = seg.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        snap_segments(m, bad, name="seams.ply")
    # a few stray points are dropped, not fatal
    stray = seg.copy()
    stray[0] += 5.0
    res = snap_segments(m, stray)
    assert res.n_far == 2 and res.cut.sum() == seam_edge_mask(m).sum() - 1


def test_edge_lookup_roundtrip():
    m = uv_torus()
    e = m.topology.edges
    assert np.array_equal(edge_lookup(e, m.n_vertices, e[:, ::-1]), np.arange(len(e)))
    assert (edge_lookup(e, m.n_vertices, np.array([[0, 0]])) == -1).all()


def test_empty_seams_cut_nothing():
    m = uv_torus()
    res = snap_segments(m, np.zeros((0, 2, 3)))
    assert not res.cut.any() and res.n_segments == 0
