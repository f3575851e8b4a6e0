"""Decimation keeps `face_part`: primitives that share a welded edge with continuous UVs stay
separate islands, and their shared boundary stays a seam (issue 11)."""

from __future__ import annotations

import numpy as np
import pytest

from seamgpt.seam_extract.procedural import uv_sphere
from seamgpt.seam_extract.remesh.config import RemeshConfig
from seamgpt.seam_extract.remesh.decimate import decimate, remesh_if_needed
from seamgpt.seam_extract.seams import seam_edge_mask, seam_stats


def two_part_sphere():
    """A UV sphere whose upper and lower halves are two parts with continuous UVs across the
    equator: 2 islands only because of face_part."""
    m = uv_sphere(96, 64)
    part = (m.vertices[m.faces].mean(1)[:, 1] > 0).astype(np.int32)
    return m.with_(face_part=part)


@pytest.mark.parametrize("target", [5000, 1000])  # heap pass only; vectorised rounds then heap pass
def test_two_part_sphere_keeps_its_islands_and_seams(target):
    m = two_part_sphere()
    assert seam_stats(m.with_(face_part=None)).islands == 1
    before = seam_stats(m)
    assert before.islands == 2
    d = decimate(m, target)
    assert d.n_faces <= target * 1.05
    assert d.face_part is not None and len(d.face_part) == d.n_faces
    assert np.array_equal(d.face_part, m.face_part[d.stats["birth_face"]])
    after = seam_stats(d)
    assert after.islands == 2
    # the equator between the parts is still a closed seam loop
    topo = d.topology
    seam = seam_edge_mask(d)
    inter = topo.face_count == 2
    fe = topo.face_edges.reshape(-1)  # (3F,) edge of each face corner
    fp = np.repeat(d.face_part, 3)
    lo = np.full(len(topo.edges), np.iinfo(np.int32).max)
    hi = np.full(len(topo.edges), -1)
    np.minimum.at(lo, fe, fp)
    np.maximum.at(hi, fe, fp)
    between = lo != hi
    assert between.sum() >= 8 and seam[between & inter].all()
    deg = np.bincount(topo.edges[between].reshape(-1), minlength=d.n_vertices)
    assert set(np.unique(deg[deg > 0])) == {2}
    assert after.seam_edges > 0.3 * before.seam_edges


def test_remesh_stage_path_keeps_parts():
    m = two_part_sphere()
    out, info = remesh_if_needed(m, RemeshConfig(max_faces=3000, target_faces=2000))
    assert info["remeshed"] and seam_stats(out).islands == 2
