"""The cut and the disk guarantee: every chart handed to a flattener is a topological disk."""

import numpy as np
import pytest

from seamgpt.infer.backend.cut import chart_labels, cut_faces, orientation_cuts, seam_mask_from_split
from seamgpt.infer.backend.disk import charts_from_cut, ensure_disks
from seamgpt.seam_extract.mesh import Mesh, edge_topology
from seamgpt.seam_extract.procedural import uv_cube, uv_cylinder, uv_sphere, uv_torus


def _euler_and_loops(faces):
    """Independent of infer.backend.disk: V - E + F from numpy, boundary loops from libigl."""
    import igl

    e = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1), axis=0)
    chi = len(np.unique(faces)) - len(e) + len(faces)
    return chi, len(igl.boundary_loop_all(np.ascontiguousarray(faces, np.int64)))


def _open_tube(n_around=16, n_height=4):
    """The side of the capped cylinder: a tube with two boundary loops."""
    m = uv_cylinder(n_around, n_height)
    centre = np.abs(m.vertices[:, [0, 2]]).sum(1) < 1e-9
    keep = ~centre[m.faces].any(1)
    used, f = np.unique(m.faces[keep], return_inverse=True)
    return Mesh(m.vertices[used], f.reshape(-1, 3), source="tube")


def _box():
    """A closed cube of 12 triangles: its longest shortest path is a single edge."""
    v = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return Mesh(v, f, source="box")


def _no_cut(m):
    return np.zeros(len(m.topology.edges), bool)


def _check_disks(mesh, disks):
    covered = np.concatenate([c.face_ids for c in disks])
    assert np.array_equal(np.sort(covered), np.arange(mesh.n_faces)), "every face in exactly one chart"
    for c in disks:
        assert _euler_and_loops(c.faces) == (1, 1)
        # chart vertices map back onto the same 3D corners
        assert np.array_equal(c.parent[c.faces], mesh.faces[c.face_ids])


@pytest.mark.parametrize(
    "make, kind",
    [(uv_sphere, "closed"), (lambda: uv_sphere(24, 12), "closed"), (uv_torus, "genus"), (_open_tube, "loops"), (uv_cube, "closed"), (_box, "closed")],
)
def test_disk_guarantee_on_uncut_meshes(make, kind):
    m = make()
    charts = charts_from_cut(m.vertices, m.faces, _no_cut(m))
    assert len(charts) == 1
    before = _euler_and_loops(charts[0].faces)
    assert before != (1, 1)
    disks, extra = ensure_disks(charts, m.vertices)
    _check_disks(m, disks)
    assert extra[kind]["cuts"] >= 1 and extra[kind]["edges"] >= 1
    assert extra["fallback"]["cuts"] == 0
    # the fixes cut the surface open, they do not shred it
    assert len(disks) == 1


def test_torus_cut_count_matches_genus():
    m = uv_torus(12, 6)
    disks, extra = ensure_disks(charts_from_cut(m.vertices, m.faces, _no_cut(m)), m.vertices)
    _check_disks(m, disks)
    chi, loops = _euler_and_loops(m.faces)
    assert (chi, loops) == (0, 0)  # genus 1 before the cut


def test_tube_loops_joined_by_one_path():
    m = _open_tube()
    disks, extra = ensure_disks(charts_from_cut(m.vertices, m.faces, _no_cut(m)), m.vertices)
    _check_disks(m, disks)
    assert extra["loops"]["cuts"] == 1
    # the joining path runs up the tube: n_height edges
    assert extra["loops"]["edges"] == 4


def test_artist_seams_are_already_disks():
    from seamgpt.seam_extract.seams import seam_edge_mask

    for make in (uv_cube, uv_cylinder, uv_sphere, uv_torus):
        m = make()
        disks, extra = ensure_disks(charts_from_cut(m.vertices, m.faces, seam_edge_mask(m)), m.vertices)
        _check_disks(m, disks)
        assert sum(v["cuts"] for v in extra.values()) == 0


def test_cut_splits_vertices_only_along_the_cut():
    m = uv_torus()
    rng = np.random.default_rng(0)
    cut = rng.random(len(m.topology.edges)) < 0.2
    cut &= m.topology.interior
    faces, parent = cut_faces(m.faces, m.topology, cut)
    assert np.array_equal(parent[faces], m.faces)
    new_topo = edge_topology(faces)
    opened = seam_mask_from_split(m.topology, faces)
    assert not (opened & ~cut).any(), "only cut edges open"
    # a cut edge opens iff one of its ends meets another cut (or boundary) edge: a lone
    # one-edge slit has no vertex to split
    deg = np.bincount(m.topology.edges[cut | m.topology.boundary].ravel(), minlength=m.n_vertices)
    e = m.topology.edges
    assert np.array_equal(opened, cut & ((deg[e[:, 0]] >= 2) | (deg[e[:, 1]] >= 2)))
    assert len(new_topo.edges) == len(m.topology.edges) + int(opened.sum())
    labels = chart_labels(m.faces, m.topology, cut)
    assert labels.max() + 1 == chart_labels(faces, new_topo, np.zeros(len(new_topo.edges), bool)).max() + 1


def test_every_face_survives_the_fallback():
    """Charts that need the last-resort cut into triangles are kept, not dropped."""
    m = uv_torus(8, 4)
    disks, extra = ensure_disks(charts_from_cut(m.vertices, m.faces, _no_cut(m)), m.vertices, max_rounds=0)
    _check_disks(m, disks)
    assert extra["fallback"]["cuts"] == 1 and len(disks) == m.n_faces


def test_disk_guarantee_on_random_cuts():
    m = uv_torus(16, 8)
    rng = np.random.default_rng(1)
    for _ in range(5):
        cut = (rng.random(len(m.topology.edges)) < 0.08) & m.topology.interior
        disks, extra = ensure_disks(charts_from_cut(m.vertices, m.faces, cut), m.vertices)
        _check_disks(m, disks)


def test_inconsistent_winding_is_cut():
    m = uv_sphere()
    faces = m.faces.copy()
    faces[:10] = faces[:10, ::-1]
    bad = orientation_cuts(faces, edge_topology(faces))
    assert bad.any()
    assert not orientation_cuts(m.faces, m.topology).any()


def test_batch_disk_flags_match_per_chart_topology():
    from seamgpt.infer.backend.disk import chart_topology, disk_flags

    m = uv_torus(16, 8)
    rng = np.random.default_rng(7)
    for _ in range(5):
        cut = (rng.random(len(m.topology.edges)) < 0.15) & m.topology.interior
        faces, _ = cut_faces(m.faces, m.topology, cut)
        labels = chart_labels(m.faces, m.topology, cut)
        flags = disk_flags(faces, labels)
        for c in range(int(labels.max()) + 1):
            sub = faces[labels == c]
            used, local = np.unique(sub, return_inverse=True)
            local = local.reshape(-1, 3)
            assert flags[c] == chart_topology(local, len(used)).is_disk == (_euler_and_loops(local) == (1, 1))


def test_a_closed_box_opens_as_a_net_through_its_corners_with_the_bound_off():
    """Closed, a box slit along one path keeps its corners' curvature inside the chart; cut along
    a tree through its eight corners (`cone_tree`) it unfolds flat. unwrap does that when the
    bound is off (nothing would split the chart after the disk cut)."""
    from seamgpt.infer.backend.bound import BoundConfig
    from seamgpt.infer.backend.flatten import flatten_chart
    from seamgpt.infer.backend.metrics import mean_distortion
    from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap

    m = uv_cube(4)
    ch = charts_from_cut(m.vertices, m.faces, np.zeros(len(m.topology.edges), bool))
    figures = {}
    for how in ("sweep", "cones"):
        disks, extra = ensure_disks(ch, m.vertices, closed_cut=how)
        assert len(disks) == 1 and disks[0].is_disk and extra["closed"]["cuts"] == 1
        d = disks[0]
        uv = flatten_chart(m.vertices[d.parent], d.faces)
        figures[how] = mean_distortion(m.vertices[d.parent], d.faces, uv[d.faces])
        figures[how + "_edges"] = extra["closed"]["edges"]
    assert figures["cones"] < 0.01 < 0.1 < figures["sweep"], figures
    assert figures["cones_edges"] >= 7  # at least the seven edges of a box's net
    r = unwrap(m, None, UnwrapConfig(bound=BoundConfig(max_distortion=0)))
    assert r.n_charts == 1 and r.distortion.mean < 0.01
