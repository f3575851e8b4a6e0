"""Seams onto the mesh: 3D segments -> a cut set over the mesh's edges.

Each segment end snaps to its nearest mesh vertex; the two snapped ends are joined by the
shortest path along mesh edges (weighted by length); the cut set is the union. The same
routine carries seams found on a remeshed copy back to the user's original mesh.

    python -c "from seamgpt.infer.backend.snap import *; from seamgpt.seam_extract.procedural import uv_cube; \
from seamgpt.seam_extract.seams import seam_segments; m = uv_cube(); print(snap_segments(m, seam_segments(m)).to_dict())"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from seamgpt.seam_extract.mesh import Mesh


@dataclass(frozen=True)
class SnapConfig:
    # a seam point farther than this (fraction of the mesh's bbox diagonal, or one mean edge
    # length on coarse meshes, whichever is larger) from every vertex does not belong to this mesh
    max_snap_dist: float = 0.02
    # more than this fraction of far points means the seam file does not fit the mesh
    max_far_frac: float = 0.05
    # a path longer than stretch * the segment's length (+ 2 mean edge lengths) is not followed
    path_stretch: float = 4.0
    chunk: int = 64  # Dijkstra sources per batch: bounds memory at chunk * V floats

    def __post_init__(self) -> None:
        if not (0 < self.max_snap_dist <= 1):
            raise ValueError(f"max_snap_dist must be in (0, 1], got {self.max_snap_dist}")
        if not (0 <= self.max_far_frac <= 1):
            raise ValueError(f"max_far_frac must be in [0, 1], got {self.max_far_frac}")
        if self.path_stretch < 1:
            raise ValueError(f"path_stretch must be >= 1, got {self.path_stretch}")
        if self.chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {self.chunk}")


@dataclass
class SnapResult:
    cut: np.ndarray  # (E,) bool over mesh.topology.edges
    n_segments: int
    n_direct: int  # segments whose snapped ends are one mesh edge
    n_paths: int  # segments joined by a path of several edges
    n_collapsed: int  # both ends snapped to one vertex
    n_unreached: int  # no path within the stretch bound (or different components)
    n_far: int  # segment ends farther than max_snap_dist
    max_dist: float  # largest snap distance, as a fraction of the bbox diagonal
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["cut_edges"] = int(self.cut.sum())
        del d["cut"]
        return d


def edge_lookup(edges: np.ndarray, n_vertices: int, pairs: np.ndarray) -> np.ndarray:
    """(K,) int64 edge id of each vertex pair (K, 2), -1 where the pair is not an edge.

    `edges (E, 2)` must be sorted pairs in lexicographic order (EdgeTopology.edges is).
    """
    p = np.sort(np.asarray(pairs, np.int64).reshape(-1, 2), axis=1)
    key = edges[:, 0] * n_vertices + edges[:, 1]
    q = p[:, 0] * n_vertices + p[:, 1]
    idx = np.searchsorted(key, q)
    idx = np.minimum(idx, max(len(key) - 1, 0))
    found = (len(key) > 0) & (key[idx] == q) if len(key) else np.zeros(len(q), bool)
    return np.where(found, idx, -1)


def snap_segments(mesh: Mesh, segments: np.ndarray, config: SnapConfig = SnapConfig(), name: str = "seams") -> SnapResult:
    """The cut set of `segments (S, 2, 3) float64` on `mesh`.

    Raises ValueError naming `name` when the segments hold NaNs or do not fit the mesh.
    """
    seg = np.asarray(segments, np.float64).reshape(-1, 2, 3)
    topo = mesh.topology
    n_v = mesh.n_vertices
    cut = np.zeros(len(topo.edges), bool)
    if not np.isfinite(seg).all():
        raise ValueError(f"{name}: seam segments contain NaN or infinite coordinates")
    if not len(seg):
        return SnapResult(cut, 0, 0, 0, 0, 0, 0, 0.0)
    if mesh.n_faces == 0:
        raise ValueError(f"{mesh.source or 'mesh'}: mesh has no faces to put seams on")
    diag = mesh.bbox_diagonal or 1.0
    e = topo.edges
    mean_edge = float(np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1).mean()) if len(e) else 0.0
    tol = max(config.max_snap_dist, mean_edge / diag)
    from scipy.spatial import cKDTree  # here: `--seams auto` and `xatlas` never snap

    tree = cKDTree(mesh.vertices)
    dist, nearest = tree.query(seg.reshape(-1, 3))
    dist = dist / diag
    far = dist > tol
    n_far = int(far.sum())
    if n_far > config.max_far_frac * len(dist):
        raise ValueError(
            f"{name}: {n_far} of {len(dist)} seam points lie farther than "
            f"{tol:.3g} x the bbox diagonal from every vertex of "
            f"{mesh.source or 'the mesh'} (largest {dist.max():.3g}): the seams do not fit this mesh"
        )
    ends = nearest.reshape(-1, 2).astype(np.int64)
    # a segment with a far end is dropped: it would pull a path across the surface
    keep = ~far.reshape(-1, 2).any(axis=1)
    ends = ends[keep]
    collapsed = ends[:, 0] == ends[:, 1]
    ends = ends[~collapsed]
    ends = np.unique(np.sort(ends, axis=1), axis=0)
    eid = edge_lookup(topo.edges, n_v, ends)
    cut[eid[eid >= 0]] = True
    todo = ends[eid < 0]
    n_paths = n_unreached = 0
    if len(todo):
        w = np.maximum(np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1), 1e-12)
        graph = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n_v, n_v)).tocsr()
        euclid = np.linalg.norm(mesh.vertices[todo[:, 0]] - mesh.vertices[todo[:, 1]], axis=1)
        bound = config.path_stretch * euclid + 2 * mean_edge
        order = np.argsort(todo[:, 0], kind="stable")
        todo, bound = todo[order], bound[order]
        sources, inverse = np.unique(todo[:, 0], return_inverse=True)
        for start in range(0, len(sources), config.chunk):
            src = sources[start : start + config.chunk]
            rows = np.flatnonzero((inverse >= start) & (inverse < start + len(src)))
            limit = float(bound[rows].max())
            _, pred = dijkstra(graph, directed=False, indices=src, limit=limit, return_predecessors=True)
            pairs = []
            for r in rows:
                i = inverse[r] - start
                a, b = todo[r]
                p = pred[i]
                if p[b] < 0:
                    n_unreached += 1
                    continue
                v = b
                length = 0.0
                path = []
                while v != a:
                    u = int(p[v])
                    path.append((u, v))
                    v = u
                path_arr = np.asarray(path, np.int64)
                length = float(np.linalg.norm(mesh.vertices[path_arr[:, 0]] - mesh.vertices[path_arr[:, 1]], axis=1).sum())
                if length > bound[r]:
                    n_unreached += 1
                    continue
                pairs.append(path_arr)
                n_paths += 1
            if pairs:
                ids = edge_lookup(topo.edges, n_v, np.concatenate(pairs))
                cut[ids[ids >= 0]] = True
    # open boundaries are already open: a seam along one cuts nothing
    cut &= topo.interior
    return SnapResult(
        cut=cut,
        n_segments=len(seg),
        n_direct=int((eid >= 0).sum()),
        n_paths=n_paths,
        n_collapsed=int(collapsed.sum()),
        n_unreached=n_unreached,
        n_far=n_far,
        max_dist=float(dist.max()),
    )


def snap_model_segments(mesh: Mesh, segments: np.ndarray, config: SnapConfig = SnapConfig(), name: str = "model seams",
                        min_chart_area: float = 0.0) -> SnapResult:
    """`snap_segments`, then the specks its paths enclose joined to a neighbour (`absorb_specks`,
    `min_chart_area` 0: none): the model's seams. `extra["specks"]` says how many, and how many
    cut edges that took."""
    res = snap_segments(mesh, segments, config, name=name)
    res.cut, res.extra["specks"] = absorb_specks(mesh, res.cut, min_chart_area)
    return res


# a chart the model's snapped seams enclose with less than this fraction of the area of its part
# of the surface (its connected component) is a speck (`absorb_specks`)
MIN_CHART_AREA = 0.005


def absorb_specks(mesh: Mesh, cut: np.ndarray, min_area: float = MIN_CHART_AREA, max_rounds: int = 16) -> tuple[np.ndarray, dict]:
    """The cut with its specks joined to a neighbour: (cut (E,) bool, {"specks", "edges"}).

    Snapped one by one, a model's segments that run side by side, or back and forth, become two
    mesh paths a face or two apart: the strip between them is a chart of its own, a sliver of one
    to a few faces that no artist cuts and that costs the atlas a chart (a held-out cylinder: 37
    of its 38 charts). A speck is a chart with less than `min_area` of the area of its connected
    component (a whole small part of the mesh is never one). It joins the neighbour it shares the
    longest seam with: the seam between them is uncut. Where that neighbour is its only one (the
    strip lies inside one chart), one side of the strip stays cut, as a slit: the shortest path,
    along the strip's boundary, between its two boundary vertices farthest apart; so the seam the
    model drew there is kept, once. Rounds repeat until no speck has a neighbour (specks that
    joined each other may still be one). `min_area` 0 returns the cut as it is.
    """
    from seamgpt.infer.backend.cut import chart_labels

    cut = np.asarray(cut, bool).copy()
    info = {"specks": 0, "edges": 0}
    if min_area <= 0 or not cut.any():
        return cut, info
    topo = mesh.topology
    e_id, fa, fb = topo.manifold_pairs()
    area = mesh.face_areas
    comp = chart_labels(mesh.faces, topo, np.zeros_like(cut))  # the mesh's connected parts
    comp_area = np.bincount(comp, area)
    elen = np.linalg.norm(mesh.vertices[topo.edges[:, 0]] - mesh.vertices[topo.edges[:, 1]], axis=1)
    for _ in range(max_rounds):
        label = chart_labels(mesh.faces, topo, cut)
        n_c = int(label.max()) + 1
        c_area = np.bincount(label, area, minlength=n_c)
        c_comp = np.zeros(n_c, np.int64)
        c_comp[label] = comp
        speck = c_area < min_area * comp_area[c_comp]
        la, lb = label[fa], label[fb]
        border = cut[e_id] & (la != lb)
        if not speck.any() or not border.any():
            break
        # per (speck, neighbour) pair the seam length they share
        bs, bn, be = [], [], []
        for x, y in ((la, lb), (lb, la)):
            s = border & speck[x]
            bs.append(x[s]), bn.append(y[s]), be.append(e_id[s])
        bs, bn, be = np.concatenate(bs), np.concatenate(bn), np.concatenate(be)
        if not len(bs):
            break
        key = bs * n_c + bn
        uk, inv = np.unique(key, return_inverse=True)
        shared = np.bincount(inv, elen[be])
        ps, pn = uk // n_c, uk % n_c
        # each speck's neighbour with the longest shared seam (ties: the lower id)
        order = np.lexsort((pn, -shared, ps))
        first = order[np.r_[True, ps[order][1:] != ps[order][:-1]]]  # pair index per speck
        n_nbr = np.bincount(ps, minlength=n_c)
        bubble = n_nbr[ps[first]] == 1  # the strip lies inside one chart: one side of it stays, a slit
        # every (speck, chosen neighbour) edge is uncut, but those of a bubble's slit
        chosen = np.zeros(len(uk), bool)
        chosen[first] = True
        drop = np.zeros(len(cut), bool)
        drop[be[chosen[inv]]] = True
        if bubble.any():
            by_pair = np.argsort(inv, kind="stable")
            bounds = np.searchsorted(inv[by_pair], np.arange(len(uk) + 1))
            for k in first[bubble].tolist():
                edges = np.unique(be[by_pair[bounds[k]:bounds[k + 1]]])
                drop[_slit(mesh, topo.edges[edges], edges, elen)] = False
        drop &= cut
        info["specks"] += len(first)
        if not drop.any():
            break
        cut[drop] = False
        info["edges"] += int(drop.sum())
    return cut, info


def _slit(mesh: Mesh, ev: np.ndarray, eid: np.ndarray, elen: np.ndarray) -> np.ndarray:
    """Of a strip's boundary edges (vertex pairs ev (k, 2), mesh edge ids eid (k,)) the shortest
    path between the two of its vertices farthest apart: the edge ids to keep cut."""
    from scipy.sparse.csgraph import dijkstra

    from seamgpt.infer.backend.disk import _path_edges

    verts, local = np.unique(ev, return_inverse=True)
    local = local.reshape(-1, 2)
    if len(verts) < 3:
        return eid
    p = mesh.vertices[verts]
    a = int(np.argmax(np.linalg.norm(p - p.mean(0), axis=1)))
    b = int(np.argmax(np.linalg.norm(p - p[a], axis=1)))
    n = len(verts)
    graph = coo_matrix((np.maximum(elen[eid], 1e-12), (local[:, 0], local[:, 1])), shape=(n, n)).tocsr()
    _, pred = dijkstra(graph, directed=False, indices=a, return_predecessors=True)
    if pred[b] < 0:
        return eid
    return edge_lookup(mesh.topology.edges, mesh.n_vertices, verts[np.asarray(_path_edges(pred, b), np.int64)])
