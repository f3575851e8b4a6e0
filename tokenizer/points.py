"""The point condition: points sampled on a mesh's vertices and along its edges.

DESIGN.md "Point condition": 61,440 points, 30,720 on vertices (repeat-oversampled when the
mesh has fewer, a random subset when it has more) and 30,720 along edges (per-edge count
proportional to length), each with a normal and a vertex/edge flag. Seeded, deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from seamgpt.seam_extract.mesh import edge_topology
from seamgpt.seam_extract.mesh import vertex_normals as _vertex_normals
from seamgpt.tokenizer.tokens import bin_lookup, dequantize, quantize

N_VERTEX_POINTS = 30_720
N_EDGE_POINTS = 30_720


@dataclass(frozen=True)
class PointCondition:
    points: np.ndarray  # (N, 3) float32
    normals: np.ndarray  # (N, 3) float32
    is_vertex: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return len(self.points)

    def as_array(self) -> np.ndarray:
        """(N, 7) float32: xyz, normal, vertex flag (1 on vertices, 0 on edges)."""
        return np.concatenate(
            [self.points, self.normals, self.is_vertex[:, None].astype(np.float32)], axis=1
        ).astype(np.float32)


def sample_points(
    vertices: np.ndarray,
    faces: np.ndarray,
    n_vertex: int = N_VERTEX_POINTS,
    n_edge: int = N_EDGE_POINTS,
    seed: int | np.random.Generator = 0,
    *,
    edges: np.ndarray | None = None,
    vertex_normals: np.ndarray | None = None,
) -> PointCondition:
    """Sample the point condition.

    vertices : (V, 3) float   faces : (F, 3) int
    edges    : (E, 2) int, optional (unique edges; computed from faces when absent)
    returns PointCondition with n_vertex + n_edge points: vertex points first, then edge points.
    """
    if n_vertex < 0 or n_edge < 0:
        raise ValueError("point counts must be non-negative")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0:
        raise ValueError("cannot sample points on a mesh without faces")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    vn = _vertex_normals(v, f) if vertex_normals is None else np.asarray(vertex_normals, np.float64)
    e = edge_topology(f).edges if edges is None else np.asarray(edges, dtype=np.int64)

    # vertices: every vertex at least once when there is room, then repeats
    if n_vertex >= len(v):
        extra = rng.integers(0, len(v), n_vertex - len(v))
        vid = np.concatenate([np.arange(len(v)), extra])
    else:
        vid = rng.choice(len(v), n_vertex, replace=False)
    # edges: counts proportional to length (systematic sampling of the length CDF keeps the
    # allocation within one point of proportional), positions uniform along each edge
    length = np.linalg.norm(v[e[:, 1]] - v[e[:, 0]], axis=1)
    total = length.sum()
    if n_edge and total > 0:
        cdf = np.cumsum(length) / total
        u = (rng.random() + np.arange(n_edge)) / n_edge
        eid = np.minimum(np.searchsorted(cdf, u, side="right"), len(e) - 1)
    else:
        eid = rng.integers(0, len(e), n_edge)
    t = rng.random(n_edge)[:, None]
    a, b = e[eid, 0], e[eid, 1]
    ep = v[a] * (1 - t) + v[b] * t
    en = vn[a] * (1 - t) + vn[b] * t
    norm = np.linalg.norm(en, axis=1, keepdims=True)
    en = np.divide(en, norm, out=np.zeros_like(en), where=norm > 0)
    points = np.concatenate([v[vid], ep]).astype(np.float32)
    normals = np.concatenate([vn[vid], en]).astype(np.float32)
    is_vertex = np.concatenate([np.ones(len(vid), bool), np.zeros(n_edge, bool)])
    return PointCondition(points, normals, is_vertex)


def sample_point_condition(
    mesh,
    n_vertex: int = N_VERTEX_POINTS,
    n_edge: int = N_EDGE_POINTS,
    seed: int | np.random.Generator = 0,
    normalization=None,
) -> PointCondition:
    """Point condition of a seam_extract.Mesh, in the normalised frame if one is given."""
    v = mesh.vertices if normalization is None else normalization.apply(mesh.vertices)
    return sample_points(
        v, mesh.faces, n_vertex, n_edge, seed,
        edges=mesh.topology.edges, vertex_normals=mesh.vertex_normals,
    )


def vertex_anchors(vertices: np.ndarray, k: int, seed: int | np.random.Generator = 0) -> np.ndarray:
    """The vertices the decoder's anchor head may point at: (V, 3) in the normalised frame ->
    (min(k, U), 3) float32 bin centres of the U distinct quantised vertices, in a seeded random
    order (a random subset when U > k). Bin centres, so that the model's own quantisation of an
    anchor gives back exactly the bin a seam endpoint on that vertex is written with."""
    if k < 0:
        raise ValueError(f"anchor count must be >= 0, got {k}")
    q = np.unique(quantize(np.asarray(vertices, dtype=np.float64).reshape(-1, 3)), axis=0)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    order = rng.permutation(len(q))[:k]
    return dequantize(q[order]).astype(np.float32)


def anchor_neighbours(anchors: np.ndarray, vertices: np.ndarray, faces: np.ndarray, degree: int) -> np.ndarray:
    """Mesh adjacency among anchors: anchors (K, 3) bin centres (`vertex_anchors`), the mesh's
    vertices (V, 3) in the same normalised frame and its faces (F, 3) -> (K, degree) int64 indices
    of anchors joined to each by a mesh edge (their quantised vertices are), -1 padded; an anchor
    with more neighbours keeps the `degree` nearest. Every artist seam segment is a mesh edge, so
    a tail is one of its head's neighbours."""
    if degree < 1:
        raise ValueError(f"neighbour degree must be >= 1, got {degree}")
    a = np.asarray(anchors, dtype=np.float64).reshape(-1, 3)
    out = np.full((len(a), degree), -1, dtype=np.int64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(a) == 0 or len(f) == 0:
        return out
    v2a = bin_lookup(quantize(np.asarray(vertices, dtype=np.float64).reshape(-1, 3)), quantize(a))  # -1: no anchor
    e = v2a[np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])]
    e = e[(e >= 0).all(1) & (e[:, 0] != e[:, 1])]
    e = np.unique(np.concatenate([e, e[:, ::-1]]), axis=0)  # (src, dst), both directions, sorted by src
    if len(e) == 0:
        return out
    d = np.linalg.norm(a[e[:, 0]] - a[e[:, 1]], axis=1)
    e = e[np.lexsort((d, e[:, 0]))]  # by source, nearest first
    first = np.searchsorted(e[:, 0], e[:, 0], "left")
    rank = np.arange(len(e)) - first
    keep = rank < degree
    out[e[keep, 0], rank[keep]] = e[keep, 1]
    return out
