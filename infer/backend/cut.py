"""Cutting a mesh open along an edge set, and the charts that result.

A cut duplicates every vertex once per fan of faces that stays connected around it across
uncut edges. It is done on face corners: two corners of the same vertex are merged when
their faces share an uncut manifold edge through that vertex. Edges with more than two
faces never join faces, so the output is always vertex- and edge-manifold.

    python -c "from seamgpt.infer.backend.cut import *; from seamgpt.seam_extract.procedural import uv_cube; \
m = uv_cube(); print(chart_labels(m.faces, m.topology, np.zeros(len(m.topology.edges), bool)))"
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from seamgpt.seam_extract.mesh import EdgeTopology, Mesh

# `auto` proposes cuts along edges sharper than this dihedral angle (degrees): a box comes apart
# into its flat sides, which the bound merges back where they still flatten within it
AUTO_SHARP_DEGREES = 60.0


def _corner_of(faces: np.ndarray, f: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(K,) corner ids 3*f + c where faces[f, c] == v."""
    c = np.argmax(faces[f] == v[:, None], axis=1)
    return 3 * f + c


def cut_faces(
    faces: np.ndarray, topology: EdgeTopology, cut: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Split vertices along the cut.

    faces    : (F, 3) int64
    topology : EdgeTopology of faces
    cut      : (E,) bool, True where the surface is cut
    returns (faces_cut (F, 3) int64 into new vertices, parent (V',) int64 original vertex of each)
    """
    faces = np.asarray(faces, np.int64)
    n_corner = 3 * len(faces)
    e, fa, fb = topology.manifold_pairs()
    keep = ~np.asarray(cut, bool)[e]
    e, fa, fb = e[keep], fa[keep], fb[keep]
    a = topology.edges[e, 0]
    b = topology.edges[e, 1]
    rows = np.concatenate([_corner_of(faces, fa, a), _corner_of(faces, fa, b)])
    cols = np.concatenate([_corner_of(faces, fb, a), _corner_of(faces, fb, b)])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_corner, n_corner))
    _, label = connected_components(graph, directed=False)
    # renumber in order of first appearance so that an uncut mesh keeps its vertex order
    _, first, inverse = np.unique(label, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_id = rank[inverse.reshape(-1)]
    parent = faces.reshape(-1)[first[order]]
    return new_id.reshape(-1, 3).astype(np.int64), parent.astype(np.int64)


def chart_labels(faces: np.ndarray, topology: EdgeTopology, cut: np.ndarray) -> np.ndarray:
    """(F,) int64 chart id per face: faces joined across uncut manifold edges, ids 0..n-1."""
    n = len(faces)
    e, fa, fb = topology.manifold_pairs()
    keep = ~np.asarray(cut, bool)[e]
    graph = coo_matrix((np.ones(int(keep.sum()), np.int8), (fa[keep], fb[keep])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    return label.astype(np.int64)


def orientation_cuts(faces: np.ndarray, topology: EdgeTopology) -> np.ndarray:
    """(E,) bool: manifold edges whose two faces disagree on winding (both walk it a->b).

    A chart has to be consistently oriented to flatten without flips, so these edges are cut.
    """
    faces = np.asarray(faces, np.int64)
    fwd = faces < np.roll(faces, -1, axis=1)  # corner edge (c, c+1) walks low -> high
    e, fa, fb = topology.manifold_pairs()
    ca = np.argmax(topology.face_edges[fa] == e[:, None], axis=1)
    cb = np.argmax(topology.face_edges[fb] == e[:, None], axis=1)
    bad = np.zeros(len(topology.edges), bool)
    bad[e] = fwd[fa, ca] == fwd[fb, cb]
    return bad


def seam_mask_from_split(topology: EdgeTopology, faces_split: np.ndarray) -> np.ndarray:
    """(E,) bool over the original edges: interior edges across which the split faces
    (same face order, indices into a split vertex array) use different vertex copies."""
    e, fa, fb = topology.manifold_pairs()
    out = np.zeros(len(topology.edges), bool)
    if not len(e):
        return out
    faces_split = np.asarray(faces_split, np.int64)
    # the corner of edge e in fa is c with face_edges[fa, c] == e: its endpoints are corners c, c+1
    ca = np.argmax(topology.face_edges[fa] == e[:, None], axis=1)
    cb = np.argmax(topology.face_edges[fb] == e[:, None], axis=1)
    a0 = faces_split[fa, ca]
    a1 = faces_split[fa, (ca + 1) % 3]
    b0 = faces_split[fb, cb]
    b1 = faces_split[fb, (cb + 1) % 3]
    same = ((a0 == b0) & (a1 == b1)) | ((a0 == b1) & (a1 == b0))
    out[e] = ~same
    return out


def sharp_edges(mesh: Mesh, degrees: float = AUTO_SHARP_DEGREES) -> np.ndarray:
    """(E,) bool: manifold edges whose two faces' normals differ by more than `degrees`."""
    topo = mesh.topology
    e, fa, fb = topo.manifold_pairs()
    n = mesh.face_normals
    out = np.zeros(len(topo.edges), bool)
    out[e] = np.einsum("ij,ij->i", n[fa], n[fb]) < np.cos(np.radians(degrees))
    return out
