"""One half-edge collapse b -> a, as both passes (`rounds`, `heap`) see it: the feature edges
it must keep, the vertex classes that say where b may go, the quadrics it costs, and the
checks it must pass."""

from __future__ import annotations

import numpy as np

from seamgpt.seam_extract.geometry import cross, signed_uv_areas, triangle_normals
from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.seams import seam_edge_mask

# Flat regions have zero quadric error everywhere: a small edge-length term (same units as the
# quadric, length^4) makes short edges go first there, and a valence cap keeps fans bounded.
LENGTH_WEIGHT = 1e-2
MAX_VALENCE = 14


_SYM_I = np.array([0, 0, 0, 0, 1, 1, 1, 2, 2, 3])
_SYM_J = np.array([0, 1, 2, 3, 1, 2, 3, 2, 3, 3])


def _quadrics(v: np.ndarray, f: np.ndarray, topo, feature: np.ndarray, weight: float) -> np.ndarray:
    """(V, 10) float64: area-weighted face-plane quadrics plus constraint planes along feature
    edges (through the edge, perpendicular to its face), summed per vertex, as the upper
    triangle of each 4x4 quadric (`_SYM_I`, `_SYM_J`)."""
    tri = v[f]
    n = triangle_normals(tri)
    dbl_area = np.linalg.norm(n, axis=1)
    unit = np.divide(n, dbl_area[:, None], out=np.zeros_like(n), where=dbl_area[:, None] > 0)
    plane = np.concatenate([unit, -np.einsum("ij,ij->i", unit, tri[:, 0])[:, None]], 1)  # (F, 4)
    kf = 0.5 * dbl_area[:, None] * plane[:, _SYM_I] * plane[:, _SYM_J]  # (F, 10)
    at, w = [f.reshape(-1)], [np.repeat(kf, 3, axis=0)]
    if weight > 0 and feature.any():
        # one constraint plane per (feature edge, incident face)
        fe = topo.face_edges  # (F, 3)
        rows, cols = np.nonzero(feature[fe])
        a = f[rows, cols]
        b = f[rows, (cols + 1) % 3]
        d = v[b] - v[a]
        length2 = np.einsum("ij,ij->i", d, d)
        m = cross(d, unit[rows])
        mn = np.linalg.norm(m, axis=1)
        ok = mn > 0
        m = np.divide(m, mn[:, None], out=np.zeros_like(m), where=mn[:, None] > 0)
        p = np.concatenate([m, -np.einsum("ij,ij->i", m, v[a])[:, None]], 1)
        kc = (weight * length2 * ok)[:, None] * p[:, _SYM_I] * p[:, _SYM_J]
        at += [a, b]
        w += [kc, kc]
    at, w = np.concatenate(at), np.concatenate(w)
    # bincount per coefficient: far cheaper than np.add.at on (V, 4, 4)
    return np.stack([np.bincount(at, weights=w[:, k], minlength=len(v)) for k in range(10)], 1)


def _features(mesh: Mesh, groups: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(E,) bool feature edges: seams, open boundaries, non-manifold edges."""
    topo = mesh.topology
    seam = seam_edge_mask(mesh, groups) if mesh.corner_uv is not None else np.zeros(len(topo.edges), bool)
    return seam | (topo.face_count != 2)


FREE, CHAIN, LOCKED, DEAD = 0, 1, 2, -1


def _classify(mesh: Mesh, feature: np.ndarray) -> np.ndarray:
    """(V,) int8 vertex class: FREE (no feature edge), CHAIN (two, slides along them), LOCKED."""
    topo, f, n_v = mesh.topology, mesh.faces, mesh.n_vertices
    fdeg = np.bincount(topo.edges[feature].reshape(-1), minlength=n_v)
    nm_vertex = np.zeros(n_v, bool)
    nm_vertex[topo.edges[topo.face_count > 2].reshape(-1)] = True
    # fan sanity: faces around a vertex form one fan (closed: faces == neighbours; open: one less)
    vf_count = np.bincount(f.reshape(-1), minlength=n_v)
    und = np.concatenate([topo.edges[:, 0], topo.edges[:, 1]])
    nb_count = np.bincount(und, minlength=n_v)
    on_boundary = np.zeros(n_v, bool)
    on_boundary[topo.edges[topo.boundary].reshape(-1)] = True
    fan_ok = np.where(on_boundary, vf_count == nb_count - 1, vf_count == nb_count)
    vclass = np.full(n_v, LOCKED, np.int8)
    vclass[(fdeg == 0) & fan_ok & ~nm_vertex] = FREE
    vclass[(fdeg == 2) & fan_ok & ~nm_vertex] = CHAIN
    return vclass


def _admissible(common: np.ndarray, link: np.ndarray, union: np.ndarray, removed: np.ndarray, removed_left: np.ndarray,
                min_island: int, moved: np.ndarray, p_old: np.ndarray, p_new: np.ndarray, uv_old: np.ndarray | None,
                uv_new: np.ndarray | None, cos_limit: float) -> np.ndarray:
    """(K,) bool: which of K candidate collapses b -> a pass the admissibility checks.

    The parallel rounds call it over thousands of candidates. The heap pass makes the same
    checks on Python floats: calling this per popped candidate left its output identical but
    took 2-2.6x its CPU time (numpy's per-call cost on 5-face inputs), see issue 14's note.

    common, link, union : (K,) int  |N(a) & N(b)|; the number of vertices opposite edge (a, b)
        in its faces (link condition: these are all the common neighbours, else the collapse
        glues two sheets or pinches a handle); |N(a) | N(b)| (valence cap after the collapse)
    removed : (S,) int64  candidate of each face on edge (a, b); removed_left : (S,) int faces
        of that face's island, which must be at least `min_island`
    moved : (M,) int64  candidate of each other face of b; p_old, p_new : (M, 3, 3) float64 its
        corners before and after b moves onto a; uv_old, uv_new : (M, 3, 2) float64, or None
        without UVs. A moved face must keep a nonzero area, turn its normal by less than
        `cos_limit`, and keep its UV triangle's orientation and a nonzero UV area.
    """
    ok = (common == link) & (union - 2 <= MAX_VALENCE)
    ok[removed[removed_left < min_island]] = False
    n_old, n_new = triangle_normals(p_old), triangle_normals(p_new)
    lo, ln = np.linalg.norm(n_old, axis=1), np.linalg.norm(n_new, axis=1)
    bad = (lo == 0) | (ln <= 1e-14 * lo) | (np.einsum("ij,ij->i", n_old, n_new) < cos_limit * lo * ln)
    if uv_old is not None:
        ao, an = signed_uv_areas(uv_old), signed_uv_areas(uv_new)
        bad |= (ao * an <= 0) | (np.abs(an) < 5e-15)
    ok[moved[bad]] = False
    return ok


def _monomials(p: np.ndarray) -> np.ndarray:
    """p (N, 3) -> (N, 10) the terms of [p 1]^T Q [p 1] that multiply Q's upper triangle."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    return np.stack([x * x, 2 * x * y, 2 * x * z, 2 * x, y * y, 2 * y * z, 2 * y, z * z, 2 * z, np.ones_like(x)], 1)
