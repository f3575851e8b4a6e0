"""The mesh model: welded positions, faces, per-corner UVs, and edge topology.

This is the one mesh type of the project; every other package takes it.

    vertices  : (V, 3) float64   welded positions
    faces     : (F, 3) int64     indices into vertices, no degenerate faces
    corner_uv : (F, 3, 2) float32 | None   UV of each face corner (NaN where a part had none)
    face_part : (F,) int32 | None   which input geometry (glTF primitive, OBJ object) each face
                came from: UV islands never cross parts, since each has its own material/texture
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from seamgpt.seam_extract.geometry import triangle_areas, triangle_normals, unit_normals


@dataclass(frozen=True)
class EdgeTopology:
    """Unique undirected edges of a triangle mesh and their incident faces.

    edges       : (E, 2) int64   vertex pairs, edges[:, 0] < edges[:, 1]
    face_edges  : (F, 3) int64   edge index of corner edge (c, c+1 mod 3) of each face
    edge_face_ptr, edge_face_idx : CSR, faces of edge e are
                  edge_face_idx[edge_face_ptr[e]:edge_face_ptr[e+1]]
    face_count  : (E,) int64     number of faces on each edge
    """

    edges: np.ndarray
    face_edges: np.ndarray
    edge_face_ptr: np.ndarray
    edge_face_idx: np.ndarray
    face_count: np.ndarray

    @property
    def boundary(self) -> np.ndarray:
        """(E,) bool: edges with exactly one face (open boundary)."""
        return self.face_count == 1

    @property
    def interior(self) -> np.ndarray:
        """(E,) bool: edges with two or more faces."""
        return self.face_count >= 2

    @property
    def nonmanifold(self) -> np.ndarray:
        """(E,) bool: edges with more than two faces."""
        return self.face_count > 2

    def faces_of(self, e: int) -> np.ndarray:
        return self.edge_face_idx[self.edge_face_ptr[e] : self.edge_face_ptr[e + 1]]

    def manifold_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Interior edges with exactly two faces: (edge ids (M,), face a (M,), face b (M,))."""
        e = np.flatnonzero(self.face_count == 2)
        start = self.edge_face_ptr[e]
        return e, self.edge_face_idx[start], self.edge_face_idx[start + 1]


def edge_topology(faces: np.ndarray) -> EdgeTopology:
    """Edge topology of `faces (F, 3) int64`."""
    faces = np.asarray(faces, dtype=np.int64)
    f = len(faces)
    # corner edge c of face i joins faces[i, c] and faces[i, (c+1) % 3]
    half = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)  # (3F, 2)
    half.sort(axis=1)
    if len(half):
        vmax = int(half.max()) + 1
        key = half[:, 0] * vmax + half[:, 1]
        uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
        edges = np.stack([uniq // vmax, uniq % vmax], axis=1).astype(np.int64)
    else:
        inverse = np.zeros(0, np.int64)
        counts = np.zeros(0, np.int64)
        edges = np.zeros((0, 2), np.int64)
    inverse = inverse.reshape(-1).astype(np.int64)
    face_edges = inverse.reshape(f, 3)
    order = np.argsort(inverse, kind="stable")
    edge_face_idx = (order // 3).astype(np.int64)
    edge_face_ptr = np.zeros(len(edges) + 1, np.int64)
    np.cumsum(counts, out=edge_face_ptr[1:])
    return EdgeTopology(
        edges=edges,
        face_edges=face_edges,
        edge_face_ptr=edge_face_ptr,
        edge_face_idx=edge_face_idx,
        face_count=counts.astype(np.int64),
    )


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) float64 area-weighted unit vertex normals of `vertices (V, 3)`, `faces (F, 3)`."""
    n = triangle_normals(vertices[faces])  # length = 2 * area
    acc = np.zeros_like(vertices, dtype=np.float64)
    for c in range(3):
        np.add.at(acc, faces[:, c], n)
    norm = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, norm, out=np.zeros_like(acc), where=norm > 0)


@dataclass(frozen=True, eq=False)
class Mesh:
    """A welded triangle mesh with optional per-corner UVs.

    vertices  : (V, 3) float64
    faces     : (F, 3) int64
    corner_uv : (F, 3, 2) float32 | None
    source    : where it came from (a path, or a procedural name)
    stats     : load-time counters (degenerate faces dropped, raw vertex count, geometries, ...)
    """

    vertices: np.ndarray
    faces: np.ndarray
    corner_uv: np.ndarray | None = None
    source: str = ""
    stats: dict = field(default_factory=dict)
    face_part: np.ndarray | None = None

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        f = np.ascontiguousarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"{self.source or 'mesh'}: vertices must be (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"{self.source or 'mesh'}: faces must be (F, 3), got {f.shape}")
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"{self.source or 'mesh'}: face indices out of range [0, {len(v)})")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        if self.corner_uv is not None:
            uv = np.ascontiguousarray(self.corner_uv, dtype=np.float32)
            if uv.shape != (len(f), 3, 2):
                raise ValueError(
                    f"{self.source or 'mesh'}: corner_uv must be {(len(f), 3, 2)}, got {uv.shape}"
                )
            object.__setattr__(self, "corner_uv", uv)
        if self.face_part is not None:
            part = np.ascontiguousarray(self.face_part, dtype=np.int32).reshape(-1)
            if part.shape != (len(f),):
                raise ValueError(f"{self.source or 'mesh'}: face_part must be ({len(f)},), got {part.shape}")
            object.__setattr__(self, "face_part", part)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def has_uv(self) -> bool:
        return self.corner_uv is not None

    @cached_property
    def topology(self) -> EdgeTopology:
        return edge_topology(self.faces)

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float64 unit normals (zero for zero-area faces)."""
        return unit_normals(self.vertices[self.faces])

    @cached_property
    def face_areas(self) -> np.ndarray:
        """(F,) float64."""
        return triangle_areas(self.vertices[self.faces])

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """(V, 3) float64 area-weighted unit normals."""
        return vertex_normals(self.vertices, self.faces)

    @property
    def bbox_diagonal(self) -> float:
        if not len(self.vertices):
            return 0.0
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0)))

    def with_(self, **changes) -> "Mesh":
        """A copy with some fields replaced (cached topology is not carried over)."""
        fields = dict(
            vertices=self.vertices,
            faces=self.faces,
            corner_uv=self.corner_uv,
            source=self.source,
            stats=dict(self.stats),
            face_part=self.face_part,
        )
        fields.update(changes)
        return Mesh(**fields)
