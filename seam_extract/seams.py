"""Ground-truth seams from per-corner UVs: seam edges, UV islands, chains and statistics.

Seam edge and island are defined in the glossary of `seamgpt/__init__.py`; this module is
their implementation (`seam_edge_mask`, `uv_islands`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from seamgpt.seam_extract.mesh import Mesh


def _half_edge_groups(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Group the 3F half-edges by (edge, UV at lower vertex, UV at higher vertex, part).

    returns (edge id per half-edge (3F,) int64, group id per half-edge (3F,) int64); two faces
    on an edge agree on its UVs exactly when their half-edges share a group.
    """
    topo = mesh.topology
    f = mesh.faces
    edge = topo.face_edges.reshape(-1)
    if mesh.corner_uv is None:
        return edge, edge.copy()
    uv = mesh.corner_uv  # (F, 3, 2)
    uv_a = uv.reshape(-1, 2)  # corner c
    uv_b = np.roll(uv, -1, axis=1).reshape(-1, 2)  # corner c+1
    va = f.reshape(-1)
    vb = np.roll(f, -1, axis=1).reshape(-1)
    lo_first = (va < vb)[:, None]
    uv_lo = np.where(lo_first, uv_a, uv_b)
    uv_hi = np.where(lo_first, uv_b, uv_a)
    four = np.concatenate([uv_lo, uv_hi], axis=1) + np.float32(0.0)  # -0.0 -> 0.0
    four[np.isnan(four)] = np.nan  # one NaN bit pattern: parts without UVs agree with each other
    bits = np.ascontiguousarray(four).view(np.int64)  # (3F, 2): the four float32 patterns, two per key (fewer sort keys)
    if mesh.face_part is not None:
        bits = np.concatenate([bits, np.repeat(mesh.face_part.astype(np.int64), 3)[:, None]], axis=1)
    order = np.lexsort((*bits.T[::-1], edge))
    key = np.concatenate([edge[:, None], bits], axis=1)[order]
    new = np.ones(len(key), dtype=bool)
    new[1:] = np.any(key[1:] != key[:-1], axis=1)
    group = np.empty(len(key), np.int64)
    group[order] = np.cumsum(new) - 1
    return edge, group


def seam_edge_mask(mesh: Mesh, groups: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(E,) bool over mesh.topology.edges: interior edges whose faces disagree on UVs.
    `groups`: `_half_edge_groups(mesh)` when the caller already has it (it is most of the cost)."""
    topo = mesh.topology
    if mesh.corner_uv is None or not len(topo.edges):
        return np.zeros(len(topo.edges), dtype=bool)
    edge, group = groups if groups is not None else _half_edge_groups(mesh)
    # number of distinct UV groups per edge
    n_groups = np.zeros(len(topo.edges), np.int64)
    first_of_group = np.unique(group, return_index=True)[1]
    np.add.at(n_groups, edge[first_of_group], 1)
    return topo.interior & (n_groups > 1)


def uv_islands(mesh: Mesh, groups: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(F,) int64 island label per face, labels 0..n-1 in order of first face (`groups`: as
    for `seam_edge_mask`)."""
    n_faces = mesh.n_faces
    if n_faces == 0:
        return np.zeros(0, np.int64)
    edge, group = groups if groups is not None else _half_edge_groups(mesh)
    face = np.repeat(np.arange(n_faces, dtype=np.int64), 3)
    order = np.argsort(group, kind="stable")
    g, fo = group[order], face[order]
    same = g[1:] == g[:-1]
    rows, cols = fo[1:][same], fo[:-1][same]
    adj = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_faces, n_faces))
    _, labels = connected_components(adj, directed=False)
    # relabel by first occurrence so labels are stable across equivalent inputs
    _, first, inv = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[inv.reshape(-1)]


def seam_segments(mesh: Mesh, mask: np.ndarray | None = None) -> np.ndarray:
    """(S, 2, 3) float64: the seam edges as 3D line segments."""
    mask = seam_edge_mask(mesh) if mask is None else mask
    return mesh.vertices[mesh.topology.edges[mask]]


def seam_chains(edges: np.ndarray) -> list[np.ndarray]:
    """Split a set of edges (S, 2) int64 into polylines of vertex indices.

    Chains break at vertices whose degree is not 2; closed loops come back with their first
    vertex repeated at the end.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if not len(edges):
        return []
    adj: dict[int, list[int]] = {}
    for i, (a, b) in enumerate(edges.tolist()):
        adj.setdefault(a, []).append(i)
        adj.setdefault(b, []).append(i)
    used = np.zeros(len(edges), dtype=bool)
    chains: list[np.ndarray] = []

    def walk(start: int, first_edge: int) -> list[int]:
        path = [start]
        v, e = start, first_edge
        while True:
            used[e] = True
            a, b = edges[e]
            v = int(b if a == v else a)
            path.append(v)
            nxt = [x for x in adj[v] if not used[x]] if len(adj[v]) == 2 else []
            if not nxt:
                return path
            e = nxt[0]

    for v, inc in adj.items():  # open chains start at vertices of degree != 2
        if len(inc) != 2:
            for e in inc:
                if not used[e]:
                    chains.append(np.asarray(walk(v, e), np.int64))
    for e in np.flatnonzero(~used):  # what is left are closed loops
        if not used[e]:
            chains.append(np.asarray(walk(int(edges[e, 0]), int(e)), np.int64))
    return chains


@dataclass
class SeamStats:
    vertices: int
    faces: int
    seam_edges: int
    seam_length: float
    islands: int
    R: float
    boundary_edges: int
    nonmanifold_edges: int
    chains: list[np.ndarray] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict:
        return {
            "vertices": self.vertices,
            "faces": self.faces,
            "islands": self.islands,
            "seam_edges": self.seam_edges,
            "seam_length": self.seam_length,
            "R": self.R,
            "boundary_edges": self.boundary_edges,
            "nonmanifold_edges": self.nonmanifold_edges,
            "chains": len(self.chains),
        }


def seam_stats(mesh: Mesh, *, chains: bool = True) -> SeamStats:
    """Seam statistics of one mesh (R = seam segments / vertices)."""
    topo = mesh.topology
    mask = seam_edge_mask(mesh)
    seam_e = topo.edges[mask]
    seg = mesh.vertices[seam_e]
    length = float(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).sum()) if len(seg) else 0.0
    labels = uv_islands(mesh)
    if mesh.corner_uv is not None:
        # faces of parts without UVs belong to no island
        labels = labels[~np.isnan(mesh.corner_uv[:, :, 0]).any(axis=1)]
    return SeamStats(
        vertices=mesh.n_vertices,
        faces=mesh.n_faces,
        seam_edges=int(mask.sum()),
        seam_length=length,
        islands=int(len(np.unique(labels))),
        R=float(mask.sum()) / mesh.n_vertices if mesh.n_vertices else 0.0,
        boundary_edges=int(topo.boundary.sum()),
        nonmanifold_edges=int(topo.nonmanifold.sum()),
        chains=seam_chains(seam_e) if chains else [],
    )
