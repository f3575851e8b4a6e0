"""The disk guarantee: every chart handed to a flattener is a topological disk.

A chart is a disk when its Euler characteristic V - E + F is 1 and it has exactly one
boundary loop. Otherwise it gets extra cuts, each counted by kind:

    closed   a chart without boundary and genus 0: cut along a long shortest path (its
             approximate diameter), which opens it into a disk
    genus    a chart of genus g > 0: a cut graph from libigl's `cut_to_disk`
    loops    a chart of genus 0 with several boundary loops: shortest paths through the
             interior join every loop to the largest one
    fallback a chart still not a disk after a few rounds: cut into its single triangles

    python -c "from infer.disk import *; from seam_extract.procedural import uv_torus; \
m = uv_torus(); ch = charts_from_cut(m.vertices, m.faces, np.zeros(len(m.topology.edges), bool)); \
print(ensure_disks(ch, m.vertices)[1])"
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from infer.cut import chart_labels, cut_faces
from seam_extract.mesh import EdgeTopology, edge_topology

KINDS = ("orientation", "closed", "genus", "loops", "split", "fallback")


@dataclass
class Chart:
    """One connected piece of the cut mesh.

    face_ids : (m,) int64  faces of the input mesh in this chart
    faces    : (m, 3) int64 local vertex indices
    parent   : (n,) int64  input-mesh vertex of each local vertex
    """

    face_ids: np.ndarray
    faces: np.ndarray
    parent: np.ndarray
    is_disk: bool | None = None  # known from a batch check (`disk_flags`), None: not checked


@dataclass(frozen=True)
class ChartTopology:
    n_vertices: int
    n_edges: int
    n_faces: int
    n_loops: int

    @property
    def euler(self) -> int:
        return self.n_vertices - self.n_edges + self.n_faces

    @property
    def genus2(self) -> int:
        """2g (odd for a non-orientable chart)."""
        return 2 - self.euler - self.n_loops

    @property
    def is_disk(self) -> bool:
        return self.euler == 1 and self.n_loops == 1


def boundary_loops(topology: EdgeTopology, n_vertices: int) -> list[np.ndarray]:
    """Vertex sets (not ordered) of the boundary loops of a vertex-manifold mesh."""
    be = topology.edges[topology.boundary]
    if not len(be):
        return []
    g = coo_matrix((np.ones(len(be), np.int8), (be[:, 0], be[:, 1])), shape=(n_vertices, n_vertices))
    _, lab = connected_components(g, directed=False)
    verts = np.unique(be)
    lab_v = lab[verts]
    order = np.argsort(lab_v, kind="stable")
    verts, lab_v = verts[order], lab_v[order]
    cuts = np.flatnonzero(np.diff(lab_v)) + 1
    return np.split(verts, cuts)


def chart_topology(faces: np.ndarray, n_vertices: int, topology: EdgeTopology | None = None) -> ChartTopology:
    topology = topology or edge_topology(faces)
    return ChartTopology(
        n_vertices=int(len(np.unique(faces))) if n_vertices is None else n_vertices,
        n_edges=len(topology.edges),
        n_faces=len(faces),
        n_loops=len(boundary_loops(topology, n_vertices)),
    )


def charts_from_cut(
    vertices: np.ndarray, faces: np.ndarray, cut: np.ndarray, face_ids: np.ndarray | None = None,
    parent: np.ndarray | None = None, topology: EdgeTopology | None = None,
) -> list[Chart]:
    """Cut `faces` along `cut (E,) bool` (over edge_topology(faces)) and return the charts.

    face_ids / parent map these faces and vertices to the input mesh (identity by default).
    """
    faces = np.asarray(faces, np.int64)
    topology = topology or edge_topology(faces)
    face_ids = np.arange(len(faces)) if face_ids is None else face_ids
    parent = np.arange(int(faces.max()) + 1 if len(faces) else 0) if parent is None else parent
    new_faces, new_parent = cut_faces(faces, topology, cut)
    labels = chart_labels(faces, topology, cut)
    if not len(faces):
        return []
    disk = disk_flags(new_faces, labels)
    n_c = int(labels.max()) + 1
    # charts share no vertex after the cut: number each chart's vertices 0.. in id order (what a
    # per-chart np.unique gives), for all charts at once
    n_v = len(new_parent)
    v_chart = np.zeros(n_v, np.int64)
    v_chart[new_faces.reshape(-1)] = np.repeat(labels, 3)
    v_order = np.argsort(v_chart, kind="stable")  # ids ascending within a chart
    v_bounds = np.concatenate([[0], np.cumsum(np.bincount(v_chart, minlength=n_c))])
    local = np.empty(n_v, np.int64)
    local[v_order] = np.arange(n_v) - v_bounds[v_chart[v_order]]
    local_faces = local[new_faces]
    v_parent = parent[new_parent[v_order]]
    order = np.argsort(labels, kind="stable")
    f_bounds = np.concatenate([[0], np.cumsum(np.bincount(labels, minlength=n_c))])
    fid, lf = face_ids[order], local_faces[order]
    return [Chart(fid[f_bounds[c]:f_bounds[c + 1]], lf[f_bounds[c]:f_bounds[c + 1]],
                  v_parent[v_bounds[c]:v_bounds[c + 1]], bool(disk[c])) for c in range(n_c)]


def disk_flags(faces: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(C,) bool per chart label: is it a disk? All charts at once, without a per-chart loop.

    faces  : (F, 3) int64 of a cut mesh (charts share no vertex)
    labels : (F,) int64 chart id per face, 0..C-1
    """
    n_c = int(labels.max()) + 1 if len(labels) else 0
    topo = edge_topology(faces)
    n_v = int(faces.max()) + 1 if len(faces) else 0
    v_chart = np.full(n_v, -1, np.int64)
    v_chart[faces.reshape(-1)] = np.repeat(labels, 3)
    used = v_chart >= 0
    nv = np.bincount(v_chart[used], minlength=n_c)
    e_chart = labels[topo.edge_face_idx[topo.edge_face_ptr[:-1]]]
    ne = np.bincount(e_chart, minlength=n_c)
    nf = np.bincount(labels, minlength=n_c)
    be = topo.edges[topo.boundary]
    if len(be):
        g = coo_matrix((np.ones(len(be), np.int8), (be[:, 0], be[:, 1])), shape=(n_v, n_v))
        _, comp = connected_components(g, directed=False)
        bverts = np.unique(be)
        loop_ids = np.unique(comp[bverts])
        # a loop's chart: the chart of any of its vertices
        first = np.zeros(comp.max() + 1, np.int64)
        first[comp[bverts]] = bverts
        loops = np.bincount(v_chart[first[loop_ids]], minlength=n_c)
    else:
        loops = np.zeros(n_c, np.int64)
    # non-manifold leftovers (an edge with > 2 faces inside a chart) are never called disks
    bad = np.bincount(e_chart[topo.face_count > 2], minlength=n_c) > 0
    return (nv - ne + nf == 1) & (loops == 1) & ~bad


def _edge_graph(vertices: np.ndarray, edges: np.ndarray, n: int):
    w = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    # zero-length edges would vanish from a sparse graph; keep them reachable
    w = np.maximum(w, 1e-12)
    return coo_matrix((w, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()


def _path_edges(pred: np.ndarray, target: int) -> list[tuple[int, int]]:
    out = []
    v = target
    while pred[v] >= 0:
        out.append((int(pred[v]), int(v)))
        v = int(pred[v])
    return out


def _mark(topology: EdgeTopology, n: int, pairs: list[tuple[int, int]], cut: np.ndarray) -> int:
    if not pairs:
        return 0
    p = np.sort(np.asarray(pairs, np.int64), axis=1)
    key = topology.edges[:, 0] * n + topology.edges[:, 1]
    idx = np.searchsorted(key, p[:, 0] * n + p[:, 1])
    new = ~cut[idx]
    cut[idx] = True
    return int(new.sum())


def disk_cuts(vertices: np.ndarray, faces: np.ndarray, topology: EdgeTopology, info: ChartTopology) -> tuple[np.ndarray, str, int]:
    """Extra cut edges for one non-disk chart.

    vertices : (n, 3) float64 local positions; faces : (m, 3) int64 local
    returns (cut (E,) bool, kind, number of cut paths added)
    """
    n = len(vertices)
    cut = np.zeros(len(topology.edges), bool)
    interior = topology.edges[topology.face_count == 2]
    if info.genus2 == 0 and info.n_loops == 0:
        graph = _edge_graph(vertices, interior, n)
        d0 = dijkstra(graph, directed=False, indices=0)
        a = int(np.argmax(np.where(np.isfinite(d0), d0, -1)))
        da, pred = dijkstra(graph, directed=False, indices=a, return_predecessors=True)
        b = int(np.argmax(np.where(np.isfinite(da), da, -1)))
        path = _path_edges(pred, b)
        if len(path) < 2:
            # a one-edge slit cannot open (no vertex to split): go one edge further from b
            e = topology.edges
            nb = np.concatenate([e[e[:, 0] == b, 1], e[e[:, 1] == b, 0]])
            nb = nb[nb != a]
            if len(nb):
                path = [(a, b), (b, int(nb[0]))] if a != b else [(b, int(nb[0]))]
        if not _mark(topology, n, path, cut):
            cut[0] = True
        return cut, "closed", 1
    if info.genus2 != 0:
        import igl

        paths = igl.cut_to_disk(np.ascontiguousarray(faces, np.int64))
        pairs = [(p[i], p[i + 1]) for p in paths for i in range(len(p) - 1)]
        _mark(topology, n, pairs, cut)
        cut &= ~topology.boundary
        return cut, "genus", len(paths)
    loops = boundary_loops(topology, n)
    loops.sort(key=len, reverse=True)
    graph = _edge_graph(vertices, interior, n)
    dist, pred, _ = dijkstra(graph, directed=False, indices=loops[0], return_predecessors=True, min_only=True)
    added = 0
    for loop in loops[1:]:
        d = dist[loop]
        if not np.isfinite(d).any():
            continue
        target = int(loop[np.argmin(d)])
        if _mark(topology, n, _path_edges(pred, target), cut):
            added += 1
    return cut, "loops", added


def ensure_disks(charts: list[Chart], vertices: np.ndarray, max_rounds: int = 6) -> tuple[list[Chart], dict]:
    """Cut every chart until all are disks.

    vertices : (V, 3) float64 input-mesh positions
    returns (disk charts, extra cuts {kind: {"cuts": paths added, "edges": edges cut}})
    """
    extra = {k: {"cuts": 0, "edges": 0} for k in KINDS}
    done: list[Chart] = []
    work = list(charts)
    for round_ in range(max_rounds + 1):
        nxt: list[Chart] = []
        for ch in work:
            if ch.is_disk:
                done.append(ch)
                continue
            topo = edge_topology(ch.faces)
            info = chart_topology(ch.faces, len(ch.parent), topo)
            if info.is_disk:
                done.append(ch)
                continue
            if round_ == max_rounds:
                cut = topo.face_count == 2
                kind, n_paths = "fallback", 1
            else:
                cut, kind, n_paths = disk_cuts(vertices[ch.parent], ch.faces, topo, info)
            if not cut.any():
                cut = topo.face_count == 2
                kind, n_paths = "fallback", 1
            extra[kind]["cuts"] += n_paths
            extra[kind]["edges"] += int(cut.sum())
            nxt.extend(charts_from_cut(vertices, ch.faces, cut, ch.face_ids, ch.parent, topo))
        work = nxt
        if not work:
            break
    # the last round cut the stragglers into triangles: those are disks
    for ch in work:
        for i in range(len(ch.faces)):
            used, local = np.unique(ch.faces[i], return_inverse=True)
            done.append(Chart(ch.face_ids[i : i + 1], local.reshape(1, 3).astype(np.int64), ch.parent[used], True))
    return done, extra
