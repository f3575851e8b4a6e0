"""The disk guarantee: every chart handed to a flattener is a topological disk.

A chart is a disk when its Euler characteristic V - E + F is 1 and it has exactly one
boundary loop. Otherwise it gets extra cuts, each counted by kind:

    closed   a chart without boundary and genus 0: cut along a long shortest path (its
             approximate diameter), which opens it into a disk
    genus    a chart of genus g > 0: a cut graph from libigl's `cut_to_disk`
    loops    a chart of genus 0 with several boundary loops: shortest paths through the
             interior join every loop to the largest one
    fallback a chart still not a disk after a few rounds: cut into its single triangles

    python -c "from seamgpt.infer.backend.disk import *; from seamgpt.seam_extract.procedural import uv_torus; \
m = uv_torus(); ch = charts_from_cut(m.vertices, m.faces, np.zeros(len(m.topology.edges), bool)); \
print(ensure_disks(ch, m.vertices)[1])"
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from seamgpt.infer.backend.cut import chart_labels, cut_faces
from seamgpt.seam_extract.mesh import EdgeTopology, edge_topology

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
    return _charts(new_faces, new_parent, labels, disk_flags(new_faces, labels), face_ids, parent)


def _charts(new_faces: np.ndarray, new_parent: np.ndarray, labels: np.ndarray, disk: np.ndarray,
            face_ids: np.ndarray, parent: np.ndarray) -> list[Chart]:
    """The Chart list of a cut mesh: `new_faces`, `new_parent` from `cut_faces`, `labels` from
    `chart_labels`, `disk (C,)` flags; face_ids / parent map to the input mesh."""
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


@dataclass
class _CutStats:
    """Per-chart counts of a cut mesh, for all charts at once (see `chart_stats`)."""

    topo: EdgeTopology  # of the cut mesh's faces
    v_chart: np.ndarray  # (V',) chart of each vertex, -1 unused
    e_chart: np.ndarray  # (E',) chart of each edge
    euler: np.ndarray  # (C,) V - E + F
    loops: np.ndarray  # (C,) boundary loops
    bad: np.ndarray  # (C,) bool, an edge with > 2 faces inside the chart
    bverts: np.ndarray  # (B,) boundary vertices, ascending
    loop_of: np.ndarray  # (B,) boundary loop id of each

    @property
    def is_disk(self) -> np.ndarray:
        # non-manifold leftovers are never called disks
        return (self.euler == 1) & (self.loops == 1) & ~self.bad


def chart_stats(faces: np.ndarray, labels: np.ndarray) -> _CutStats:
    """Euler characteristic, boundary loops and non-manifold edges of every chart of a cut mesh.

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
        _, loop_of = np.unique(comp[bverts], return_inverse=True)
        loop_of = loop_of.reshape(-1)
        # a loop's chart: the chart of any of its vertices
        first = np.zeros(int(loop_of.max()) + 1, np.int64)
        first[loop_of] = bverts
        loops = np.bincount(v_chart[first], minlength=n_c)
    else:
        bverts = loop_of = np.zeros(0, np.int64)
        loops = np.zeros(n_c, np.int64)
    bad = np.bincount(e_chart[topo.face_count > 2], minlength=n_c) > 0
    return _CutStats(topo, v_chart, e_chart, nv - ne + nf, loops, bad, bverts, loop_of)


def disk_flags(faces: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(C,) bool per chart label: is it a disk? All charts at once, without a per-chart loop.

    faces  : (F, 3) int64 of a cut mesh (charts share no vertex)
    labels : (F,) int64 chart id per face, 0..C-1
    """
    return chart_stats(faces, labels).is_disk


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


def _first_per_group(group: np.ndarray, key: np.ndarray, largest: bool) -> tuple[np.ndarray, np.ndarray]:
    """(groups, index of the element with the smallest (or largest) key in each group)."""
    order = np.lexsort((-key if largest else key, group))
    g = group[order]
    head = np.r_[True, g[1:] != g[:-1]]
    return g[head], order[head]


# a vertex whose angle defect (2 pi minus its corner angles) is over this is a cone: the bound's
# partial merges keep it off a join (infer.backend.bound), a closed chart's cut runs through the
# largest, at most CLOSED_CONES of them (`cone_tree`); a cube's corners: pi / 2
CONE_DEFECT = 0.25
CLOSED_CONES = 24


def angle_defects(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V,) |2 pi - the sum of each vertex's corner angles|: its angle defect (a curvature only at interior vertices)."""
    p = vertices[faces]
    a = p[:, [1, 2, 0]] - p
    b = p[:, [2, 0, 1]] - p
    cos = (a * b).sum(-1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-300)
    angle = np.bincount(faces.reshape(-1), np.arccos(np.clip(cos, -1.0, 1.0)).reshape(-1), minlength=len(vertices))
    return np.abs(2 * np.pi - angle)


def cone_tree(defect: np.ndarray, verts: np.ndarray, graph) -> list[tuple[int, int]] | None:
    """The cut of a closed chart through its cones: (vertex pairs of a tree of shortest paths),
    or None where the chart has fewer than two cones (the caller's double sweep then).

    defect (V',) `angle_defects` of a cut mesh's vertices, verts the chart's vertices, graph the
    cut mesh's edge graph (csr, lengths). A closed chart cut along one path flattens with all of its curvature
    left inside it (a box slit along one edge); cut along a tree through the vertices where the
    curvature sits (angle defect over CONE_DEFECT, at most CLOSED_CONES of the largest), it
    opens as a net (a box along seven of its edges: flat). The tree grows from the largest cone,
    each step the shortest path from the tree to the nearest cone not yet on it (Prim's, one
    Dijkstra a cone), so it is a tree: a sphere cut along a tree is a disk.
    """
    d = defect[verts]
    order = np.argsort(-d, kind="stable")
    cones = order[d[order] > CONE_DEFECT][:CLOSED_CONES]  # local ids
    if len(cones) < 2:
        return None
    sub = graph[verts][:, verts]
    on_tree = [int(cones[0])]
    todo = set(int(c) for c in cones[1:])
    pairs: list[tuple[int, int]] = []
    while todo:
        dist, pred, _ = dijkstra(sub, directed=False, indices=on_tree, min_only=True, return_predecessors=True)
        rest = np.fromiter(todo, np.int64)
        d = dist[rest]
        if not np.isfinite(d).any():
            break
        t = int(rest[np.argmin(d)])
        path = _path_edges(pred, t)
        pairs += [(int(verts[u]), int(verts[v])) for u, v in path]
        on_tree += [v for _, v in path]
        todo -= set(on_tree)
    return pairs if len(pairs) >= 2 else None


def _round_cuts(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, st: _CutStats, todo: np.ndarray,
                last: bool, closed_cut: str = "sweep") -> list[tuple[int, str, np.ndarray]]:
    """Extra cut paths for every non-disk chart of a cut mesh, all charts in one pass.

    vertices : (V', 3) positions of the cut mesh's vertices; faces : (F, 3) its faces;
    labels : (F,) chart per face; todo : (C,) bool charts to open
    last     : the final round: cut every todo chart into its triangles
    closed_cut : "sweep", a closed chart is slit along one path between two vertices far apart;
             "cones", along a tree through its cones (`cone_tree`; the sweep where it has none)
    returns [(chart, kind, (K, 2) vertex pairs of one path)]
    """
    topo = st.topo
    genus2 = 2 - st.euler - st.loops
    interior = topo.face_count == 2
    kinds = np.full(len(todo), "", dtype=object)
    if last:
        kinds[todo] = "fallback"
    else:
        kinds[todo & (genus2 == 0) & (st.loops == 0)] = "closed"
        kinds[todo & (genus2 == 0) & (st.loops >= 2)] = "loops"
        kinds[todo & (genus2 != 0)] = "genus"
    out: list[tuple[int, str, np.ndarray]] = []
    n_v = len(st.v_chart)
    graph = None
    if (kinds == "closed").any() or (kinds == "loops").any():
        graph = _edge_graph(vertices, topo.edges[interior], n_v)

    closed = np.flatnonzero(kinds == "closed")
    if len(closed) and closed_cut == "cones":
        swept = []
        defect = angle_defects(vertices, faces)
        by_chart = np.argsort(st.v_chart, kind="stable")  # each chart's vertices, ascending
        bounds = np.searchsorted(st.v_chart[by_chart], np.r_[closed, closed + 1])
        for k, c in enumerate(closed.tolist()):
            verts = by_chart[bounds[k]:bounds[len(closed) + k]]
            tree = cone_tree(defect, verts, graph)
            if tree is None:
                swept.append(c)
            else:
                out.append((c, "closed", np.asarray(tree, np.int64).reshape(-1, 2)))
        closed = np.asarray(swept, np.int64)
    if len(closed):
        # double sweep: the farthest vertex from any start, then the farthest from that one
        vs = np.flatnonzero(np.isin(st.v_chart, closed))
        vch = st.v_chart[vs]
        _, first = _first_per_group(vch, vs, largest=False)
        d0 = dijkstra(graph, directed=False, indices=vs[first], min_only=True)
        _, ia = _first_per_group(vch, np.where(np.isfinite(d0[vs]), d0[vs], -1.0), largest=True)
        a_v = vs[ia]
        da, pred, _ = dijkstra(graph, directed=False, indices=a_v, min_only=True, return_predecessors=True)
        ch_b, ib = _first_per_group(vch, np.where(np.isfinite(da[vs]), da[vs], -1.0), largest=True)
        e = topo.edges
        for c, a, b in zip(ch_b.tolist(), a_v.tolist(), vs[ib].tolist()):
            path = _path_edges(pred, b)
            if len(path) < 2:
                # a one-edge slit cannot open (no vertex to split): go one edge further from b
                nb = np.concatenate([e[e[:, 0] == b, 1], e[e[:, 1] == b, 0]])
                nb = nb[nb != a]
                if len(nb):
                    path = [(a, b), (b, int(nb[0]))] if a != b else [(b, int(nb[0]))]
            out.append((c, "closed", np.asarray(path, np.int64).reshape(-1, 2)))

    loopy = np.flatnonzero(kinds == "loops")
    if len(loopy):
        # shortest paths through the interior join every other loop to the chart's largest
        on = np.isin(st.v_chart[st.bverts], loopy)
        bv, lp = st.bverts[on], st.loop_of[on]
        size = np.bincount(lp)
        loop_chart = np.zeros(len(size), np.int64)
        loop_chart[lp] = st.v_chart[bv]
        loop_ids = np.unique(lp)
        _, imain = _first_per_group(loop_chart[loop_ids], size[loop_ids], largest=True)
        main = np.zeros(len(size), bool)
        main[loop_ids[imain]] = True
        dist, pred, _ = dijkstra(graph, directed=False, indices=bv[main[lp]], min_only=True, return_predecessors=True)
        rest = ~main[lp]
        d = dist[bv[rest]]
        _, it = _first_per_group(lp[rest], np.where(np.isfinite(d), d, np.inf), largest=False)
        for t in bv[rest][it].tolist():
            if np.isfinite(dist[t]):
                out.append((int(st.v_chart[t]), "loops", np.asarray(_path_edges(pred, t), np.int64).reshape(-1, 2)))

    for c in np.flatnonzero(kinds == "genus").tolist():
        import igl

        used, local = np.unique(faces[labels == c], return_inverse=True)
        for p in igl.cut_to_disk(np.ascontiguousarray(local.reshape(-1, 3), np.int64)):
            p = np.asarray(p, np.int64)
            out.append((c, "genus", np.stack([used[p[:-1]], used[p[1:]]], 1)))

    for c in np.flatnonzero(kinds == "fallback").tolist():
        out.append((c, "fallback", topo.edges[interior & (st.e_chart == c)]))
    return out


def ensure_disks(charts: list[Chart], vertices: np.ndarray, max_rounds: int = 6,
                 closed_cut: str = "sweep") -> tuple[list[Chart], dict]:
    """Cut every chart until all are disks.

    vertices : (V, 3) float64 input-mesh positions
    closed_cut : how a closed chart is opened (`_round_cuts`): "sweep" or "cones"
    returns (disk charts, extra cuts {kind: {"cuts": paths added, "edges": edges cut}})

    Charts already known to be disks pass through; the others are cut as one mesh (they share
    no vertex), each round one pass over all of them: one cut, one count of Euler
    characteristics and loops, one multi-source Dijkstra per kind (the charts are disconnected,
    so each vertex's nearest source lies in its own chart). Only libigl's cut graph for a chart
    of higher genus is per chart. A chart that no path opens is cut into its triangles.
    """
    extra = {k: {"cuts": 0, "edges": 0} for k in KINDS}
    done = [c for c in charts if c.is_disk]
    work = [c for c in charts if not c.is_disk]
    if not work:
        return done, extra
    nv = np.array([len(c.parent) for c in work])
    offs = np.concatenate([[0], np.cumsum(nv)])
    faces = np.concatenate([c.faces + o for c, o in zip(work, offs[:-1])]).astype(np.int64)
    parent = np.concatenate([c.parent for c in work])
    face_ids = np.concatenate([c.face_ids for c in work])
    pos = vertices[parent]
    topo = edge_topology(faces)
    n_u = len(parent)
    key = topo.edges[:, 0] * n_u + topo.edges[:, 1]  # ascending: edges are sorted pairs
    cut = np.zeros(len(topo.edges), bool)
    e_face = topo.edge_face_idx[topo.edge_face_ptr[:-1]]

    def mark(pairs: np.ndarray) -> int:
        """Cut the union edges under cut-mesh vertex pairs; returns how many were not cut yet."""
        if not len(pairs):
            return 0
        q = np.sort(new_parent[pairs], axis=1)
        k = q[:, 0] * n_u + q[:, 1]
        idx = np.minimum(np.searchsorted(key, k), len(key) - 1)
        idx = idx[(key[idx] == k) & (topo.face_count[idx] == 2)]  # never an open boundary
        new = int((~cut[idx]).sum())
        cut[idx] = True
        return new

    for round_ in range(max_rounds + 1):
        new_faces, new_parent = cut_faces(faces, topo, cut)
        labels = chart_labels(faces, topo, cut)
        st = chart_stats(new_faces, labels)
        # Euler characteristic 1 and one loop with a non-manifold edge inside passes, as it
        # always has: the flattener's chain, then the split, deal with it
        todo = ~st.is_disk & ~((st.euler == 1) & (st.loops == 1))
        if not todo.any():
            # this round's cut is the last: its split and counts give the charts
            return done + _charts(new_faces, new_parent, labels, st.is_disk, face_ids, parent), extra
        opened = np.zeros(len(todo), bool)
        for c, kind, pairs in _round_cuts(pos[new_parent], new_faces, labels, st, todo, last=round_ == max_rounds,
                                          closed_cut=closed_cut):
            new = mark(pairs)
            if new:
                opened[c] = True
                extra[kind]["cuts"] += 1
                extra[kind]["edges"] += new
        for c in np.flatnonzero(todo & ~opened).tolist():
            # nothing this round opened it: its triangles (every interior union edge of the chart)
            e = (labels[e_face] == c) & (topo.face_count == 2) & ~cut
            if e.any():
                cut[e] = True
                extra["fallback"]["cuts"] += 1
                extra["fallback"]["edges"] += int(e.sum())
    pieces = charts_from_cut(vertices, faces, cut, face_ids=face_ids, parent=parent, topology=topo)
    return done + pieces, extra
