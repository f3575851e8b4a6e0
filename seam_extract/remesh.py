"""Seam-preserving decimation: reduce a mesh to a face budget while its UV seams survive.

    python -c "from seam_extract.remesh import decimate; from seam_extract.procedural import uv_sphere; m = uv_sphere(96, 48); print(m.n_faces, decimate(m, 2000).n_faces)"
    python -m pytest tests/test_remesh.py -q

Method: quadric-error half-edge collapses (a vertex b moves onto a neighbour a, so every
surviving corner keeps a position *and* a UV that already existed), under constraints that keep
the seam graph:

- *feature edges* are seam edges, open-boundary edges and non-manifold edges;
- a vertex with no feature edge ("free") may collapse onto any neighbour;
- a vertex with exactly two feature edges ("chain") may only slide along one of them, so a
  seam or boundary polyline is simplified but never crossed or broken;
- every other vertex (seam junctions and ends, non-manifold vertices) is locked;
- a collapse must pass the link condition (stays manifold), flip no 3D normal by more than
  90 degrees, flip or zero no UV triangle, and never delete the last face of an island.

The UV written at a moved corner is a's UV taken from a removed face in the same UV fan around
b (faces around b joined across non-seam edges), so faces on each side of a seam keep their own
island's UVs, and the seam edges of the result are exactly the images of the original seams.
Each output face inherits the island of the input face it came from (`stats["birth_face"]`).

Speed: the bulk runs as numpy rounds, each an independent set of collapses chosen among the
cheapest candidates (a parallel, multiple-choice form of the greedy order); a short greedy
heap pass in Python finishes at the exact face count (`decimate`).

Two other decimators, for other needs:

- `simplify_shape` (fast-simplification, a core dependency): for meshes with no seams to keep
  (the model source's copy of a big mesh, a scan). Fast, moves vertices, drops UVs; a mesh far
  over the target is vertex-clustered first (1M faces to 20K in about 1 s CPU).
- `decimate(..., RemeshConfig(backend="pymeshlab"))`: MeshLab's texture-aware quadric edge
  collapse (the optional `meshlab` extra, GPL-3.0). It keeps per-corner UVs but guarantees
  nothing about islands; `bench/bench_remesh.py` measures where it loses them.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from seam_extract.geometry import cross, signed_uv_areas, triangle_normals
from seam_extract.mesh import Mesh
from seam_extract.seams import _half_edge_groups, seam_edge_mask, uv_islands


# Flat regions have zero quadric error everywhere: a small edge-length term (same units as the
# quadric, length^4) makes short edges go first there, and a valence cap keeps fans bounded.
LENGTH_WEIGHT = 1e-2
MAX_VALENCE = 14
# Vectorised collapse rounds do the bulk; the exact greedy heap pass (pure Python, slower per
# collapse) removes the last HEAP_TAIL_SHARE x target faces (at least HEAP_TAIL_MIN).
HEAP_TAIL_SHARE = 0.02
HEAP_TAIL_MIN = 200
HEAP_FIRST_MIN = 4096  # entries the heap starts with: at least this many,
HEAP_FIRST_PER_FACE = 16  # and this many per face to remove (see _heap_pass)
ROUND_POOL = 1.0  # a round picks from the (ROUND_POOL x collapses still needed) cheapest candidates
ROUND_POOL_FLOOR = 0.2  # ... and at least this share of all candidates (late rounds would be tiny)
BACKENDS = ("ours", "pymeshlab")
SIMPLIFY_DIAGONAL = 100.0  # bbox diagonal the shape-only simplifier works at (see simplify_shape)
# simplify_shape vertex-clusters meshes over SIMPLIFY_CLUSTER_OVER x target to about
# SIMPLIFY_CLUSTER_FACES x target before the quadric collapse: 4-10x less CPU time to 20K faces
# than the collapse alone; the sampled Hausdorff distance at 8x was 1.4x the collapse's alone on
# the 1M-face torus, 1.2x on armadillo and 1.7x on lucy subdivided to 1.4M / 1.6M faces (0.0014 /
# 0.0019 of the diagonal; bench/bench_remesh.py --shape-only --subdivided)
SIMPLIFY_CLUSTER_FACES = 8
SIMPLIFY_CLUSTER_OVER = 16


@dataclass(frozen=True)
class RemeshConfig:
    """The `[remesh]` table of a build spec: meshes over `max_faces` are decimated to
    `target_faces` (the paper: anything over 20K faces)."""

    max_faces: int = 20_000
    target_faces: int = 20_000
    feature_weight: float = 10.0  # quadric weight of the planes that hold seams/boundaries in place
    max_normal_turn_deg: float = 90.0
    backend: str = "ours"  # "ours" (seams guaranteed) | "pymeshlab" (the `meshlab` extra)

    def __post_init__(self) -> None:
        for name in ("max_faces", "target_faces"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"remesh.{name} must be a positive integer, got {v!r}")
        if self.target_faces > self.max_faces:
            raise ValueError(f"remesh.target_faces ({self.target_faces}) > max_faces ({self.max_faces})")
        if not (math.isfinite(self.feature_weight) and self.feature_weight >= 0):
            raise ValueError(f"remesh.feature_weight must be >= 0, got {self.feature_weight!r}")
        if not 0 < self.max_normal_turn_deg <= 180:
            raise ValueError(f"remesh.max_normal_turn_deg must be in (0, 180], got {self.max_normal_turn_deg!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"remesh.backend must be one of {BACKENDS}, got {self.backend!r}")

    @classmethod
    def from_dict(cls, d: dict | None) -> "RemeshConfig":
        d = dict(d or {})
        known = {"max_faces", "target_faces", "feature_weight", "max_normal_turn_deg", "backend"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"[remesh]: unknown key(s) {unknown}; known: {sorted(known)}")
        return cls(**d)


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


def decimate(mesh: Mesh, target_faces: int, cfg: RemeshConfig | None = None) -> Mesh:
    """Decimate `mesh` to about `target_faces` faces keeping its UV seams.

    Returns a new Mesh (vertices a subset of the input's, corner UVs carried over) with
    stats: remesh_faces_before, remesh_faces_after, remesh_vertices_before,
    birth_face ((F',) int64 index of the input face each output face descends from).
    Stops early (above target) when no admissible collapse is left.

    Vectorised rounds of independent collapses (`_parallel_rounds`, free and chain vertices)
    do all but the last HEAP_TAIL_SHARE x target faces (at least HEAP_TAIL_MIN); the exact
    greedy heap pass (`_heap_pass`) removes those, with the same checks one collapse at a time.
    """
    cfg = cfg or RemeshConfig(max_faces=max(target_faces, 1), target_faces=max(target_faces, 1))
    if target_faces < 1:
        raise ValueError(f"{mesh.source or 'mesh'}: target_faces must be >= 1, got {target_faces}")
    n_f0 = mesh.n_faces
    stats = dict(mesh.stats)
    stats.update(remesh_faces_before=n_f0, remesh_vertices_before=mesh.n_vertices, remesh_backend=cfg.backend)
    if n_f0 <= target_faces:
        stats.update(remesh_faces_after=n_f0, birth_face=np.arange(n_f0, dtype=np.int64))
        return mesh.with_(stats=stats)
    if cfg.backend == "pymeshlab":
        out, birth = _decimate_pymeshlab(mesh, target_faces)
        stats.update(remesh_faces_after=out.n_faces, birth_face=birth)
        return out.with_(stats=stats)
    state = None
    birth = np.arange(n_f0, dtype=np.int64)
    work = mesh
    tail = max(HEAP_TAIL_MIN, int(HEAP_TAIL_SHARE * target_faces))
    if n_f0 - target_faces > tail:
        work, birth, state = _parallel_rounds(mesh, target_faces, cfg, tail)
    if work.n_faces > target_faces:
        out, keep = _heap_pass(work, target_faces, cfg, state)
    else:
        out, keep = work, np.arange(work.n_faces, dtype=np.int64)
    stats.update(remesh_faces_after=out.n_faces, birth_face=birth[keep])
    return out.with_(stats=stats)


def _heap_pass(mesh: Mesh, target_faces: int, cfg: RemeshConfig, state: dict | None = None) -> tuple[Mesh, np.ndarray]:
    """Greedy half-edge collapses by quadric cost (a heap); returns (mesh, kept face indices).
    `state` is what `_parallel_rounds` carried (quadrics, vertex classes, islands, feature
    edges); without it they are computed from `mesh`."""
    v = mesh.vertices
    f = mesh.faces
    n_f0 = mesh.n_faces
    n_v = len(v)
    has_uv = mesh.corner_uv is not None
    if state is None:
        topo = mesh.topology
        edges = topo.edges
        groups = _half_edge_groups(mesh)
        feature = _features(mesh, groups)
        island = uv_islands(mesh, groups)
        q10 = _quadrics(v, f, topo, feature, cfg.feature_weight)
        vclass_arr = _classify(mesh, feature)
        feat = {(int(a), int(b)) for a, b in topo.edges[feature]}
    else:
        island, q10, vclass_arr = state["island"], state["q10"], state["vclass"]
        fp = np.sort(state["feat_pairs"], axis=1)
        feat = set(map(tuple, fp.tolist()))
        # the unique edges are all this pass needs of the topology
        hb, ha = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)
        ekeys = np.unique(np.minimum(hb, ha) * n_v + np.maximum(hb, ha))
        edges = np.stack([ekeys // n_v, ekeys % n_v], 1)
        feature = np.isin(ekeys, fp[:, 0] * n_v + fp[:, 1])
    vclass = vclass_arr.tolist()


    class _Rows(dict):  # rows of an array as lists, converted on first use
        def __init__(self, arr):
            super().__init__()
            self.arr = arr

        def __missing__(self, t):
            r = self[t] = self.arr[t].tolist()
            return r

    P = _Rows(v)

    F = _Rows(f)
    UV = _Rows(mesh.corner_uv) if has_uv else None
    alive = [True] * n_f0
    # vertex -> faces as sets made on first use: the pass touches a small part of the mesh
    flat = f.reshape(-1)
    vf_idx = np.argsort(flat, kind="stable") // 3
    vf_ptr = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=n_v))])

    class _VF(dict):
        def __missing__(self, x):
            s = self[x] = set(vf_idx[vf_ptr[x]:vf_ptr[x + 1]].tolist())
            return s

    vf = _VF()
    isl_count = np.bincount(island, minlength=int(island.max()) + 1 if len(island) else 0).tolist()
    island = island.tolist()
    cos_limit = math.cos(math.radians(cfg.max_normal_turn_deg))

    def ekey(a, b):
        return (a, b) if a < b else (b, a)

    def neighbours(x):
        out = set()
        for t in vf[x]:
            out.update(F[t])
        out.discard(x)
        return out

    # quadrics as 10 upper-triangle coefficients per vertex: python floats beat tiny numpy calls
    Q = _Rows(q10)

    def cost(b, a):
        x, y, z = P[a]
        qa, qb = Q[a], Q[b]
        c = [qa[i] + qb[i] for i in range(10)]
        e = (c[0] * x * x + 2 * c[1] * x * y + 2 * c[2] * x * z + 2 * c[3] * x
             + c[4] * y * y + 2 * c[5] * y * z + 2 * c[6] * y + c[7] * z * z + 2 * c[8] * z + c[9])
        pb = P[b]
        d2 = (x - pb[0]) ** 2 + (y - pb[1]) ** 2 + (z - pb[2]) ** 2
        return e + LENGTH_WEIGHT * d2 * d2

    def candidate(b, a) -> bool:
        cb = vclass[b]
        if cb == FREE:
            return True
        return cb == CHAIN and ekey(a, b) in feat

    stamp = [0] * n_v
    # initial costs and the candidate test, vectorised over both directions of every edge
    e = edges
    cb = vclass_arr[np.concatenate([e[:, 0], e[:, 1]])]
    ok = (cb == FREE) | ((cb == CHAIN) & np.concatenate([feature, feature]))  # candidate(b, a) at the start
    b_idx, a_idx = np.concatenate([e[:, 0], e[:, 1]])[ok], np.concatenate([e[:, 1], e[:, 0]])[ok]
    d = v[a_idx] - v[b_idx]
    d2 = np.einsum("ij,ij->i", d, d)
    mono = _monomials(v)
    c0 = np.einsum("ij,ij->i", q10, mono)[a_idx] + np.einsum("ij,ij->i", q10[b_idx], mono[a_idx]) + LENGTH_WEIGHT * d2 * d2
    # only the cheapest entries go into the heap at first; the rest joins it before anything
    # at or above its cheapest cost is popped, so the pops come in exactly the full heap's order
    n_first = min(len(c0), max(HEAP_FIRST_MIN, HEAP_FIRST_PER_FACE * (n_f0 - target_faces)))
    part_idx = np.argpartition(c0, n_first - 1) if n_first < len(c0) else np.arange(len(c0))
    first, rest = part_idx[:n_first], part_idx[n_first:]
    heap = list(zip(c0[first].tolist(), b_idx[first].tolist(), a_idx[first].tolist(), [0] * len(first), [0] * len(first)))
    heapq.heapify(heap)
    rest_min = float(c0[rest].min()) if len(rest) else math.inf

    def merge_rest():
        heap.extend(zip(c0[rest].tolist(), b_idx[rest].tolist(), a_idx[rest].tolist(), [0] * len(rest), [0] * len(rest)))
        heapq.heapify(heap)

    def tri_normal(p0, p1, p2):
        ux, uy, uz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
        wx, wy, wz = p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]
        return (uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx)

    def uv_area(t0, t1, t2):
        return (t1[0] - t0[0]) * (t2[1] - t0[1]) - (t1[1] - t0[1]) * (t2[0] - t0[0])

    n_alive = n_f0
    while n_alive > target_faces:
        if not heap or heap[0][0] >= rest_min:
            if rest_min == math.inf:
                break
            merge_rest()
            rest_min = math.inf
        _, b, a, sb, sa = heapq.heappop(heap)
        if sb != stamp[b] or sa != stamp[a] or vclass[b] == -1 or vclass[a] == -1:
            continue
        if not candidate(b, a):
            continue
        shared = [t for t in vf[b] if a in F[t]]
        if not shared:
            continue
        if any(isl_count[island[t]] <= 1 for t in shared):
            continue
        nb, na = neighbours(b), neighbours(a)
        opp = set()
        for t in shared:
            opp.update(F[t])
        opp.discard(a)
        opp.discard(b)
        if (na & nb) != opp:
            continue  # link condition: collapsing would glue two sheets or pinch a handle
        if len(na | nb) - 2 > MAX_VALENCE:
            continue  # fans of flat regions would otherwise pile onto one vertex
        moved = [t for t in vf[b] if t not in shared]
        # UV fans around b: faces joined across non-feature edges (b, x)
        fan_uv: dict[int, list] = {}
        if UV is not None:
            parent = {t: t for t in vf[b]}

            def find(t):
                while parent[t] != t:
                    parent[t] = parent[parent[t]]
                    t = parent[t]
                return t

            by_edge: dict[int, list] = {}
            for t in vf[b]:
                for x in F[t]:
                    if x != b and ekey(b, x) not in feat:
                        by_edge.setdefault(x, []).append(t)
            for ts in by_edge.values():
                for t in ts[1:]:
                    parent[find(t)] = find(ts[0])
            root_uv = {}
            for t in shared:
                root_uv[find(t)] = UV[t][F[t].index(a)]
            ok = True
            for t in moved:
                r = find(t)
                if r not in root_uv:
                    ok = False
                    break
                fan_uv[t] = root_uv[r]
            if not ok:
                continue
        pa_pos = P[a]
        ok = True
        for t in moved:
            tri = F[t]
            k = tri.index(b)
            p_old = [P[x] for x in tri]
            n_old = tri_normal(*p_old)
            p_new = list(p_old)
            p_new[k] = pa_pos
            n_new = tri_normal(*p_new)
            lo = math.sqrt(n_old[0] ** 2 + n_old[1] ** 2 + n_old[2] ** 2)
            ln = math.sqrt(n_new[0] ** 2 + n_new[1] ** 2 + n_new[2] ** 2)
            if ln <= 1e-14 * max(lo, 1e-300) or lo == 0:
                ok = False
                break
            if (n_old[0] * n_new[0] + n_old[1] * n_new[1] + n_old[2] * n_new[2]) < cos_limit * lo * ln:
                ok = False
                break
            if UV is not None:
                uv_old = UV[t]
                uv_new = list(uv_old)
                uv_new[k] = fan_uv[t]
                ao, an = uv_area(*uv_old), uv_area(*uv_new)
                if ao * an <= 0 or abs(an) < 1e-14:
                    ok = False
                    break
        if not ok:
            continue
        # commit: remove shared faces, move b's other corners onto a
        for t in shared:
            alive[t] = False
            isl_count[island[t]] -= 1
            for x in F[t]:
                if x != b:
                    vf[x].discard(t)
        n_alive -= len(shared)
        for t in moved:
            k = F[t].index(b)
            F[t][k] = a
            if UV is not None:
                UV[t][k] = fan_uv[t]
            vf[a].add(t)
        for x in nb:
            kb = ekey(b, x)
            if kb in feat:
                feat.discard(kb)
                if x != a:
                    feat.add(ekey(a, x))
        vf[b] = set()
        vclass[b] = DEAD
        Q[a] = [qa + qb for qa, qb in zip(Q[a], Q[b])]
        stamp[a] += 1
        for x in neighbours(a):
            for bb, aa in ((x, a), (a, x)):
                if candidate(bb, aa):
                    heapq.heappush(heap, (cost(bb, aa), bb, aa, stamp[bb], stamp[aa]))

    keep = np.flatnonzero(np.asarray(alive))
    nf = f.copy()
    if F:
        touched = np.fromiter(F.keys(), np.int64, len(F))
        nf[touched] = np.asarray(list(F.values()), np.int64)
    nf = nf[keep]
    used, inv = np.unique(nf.reshape(-1), return_inverse=True)
    new_faces = inv.reshape(-1, 3).astype(np.int64)
    new_uv = None
    if UV is not None:
        new_uv = mesh.corner_uv.copy()
        if UV:
            touched = np.fromiter(UV.keys(), np.int64, len(UV))
            new_uv[touched] = np.asarray(list(UV.values()), np.float32)
        new_uv = new_uv[keep]
    # face_part separates islands that share continuous UVs (glTF primitives): dropping it merges them
    part = mesh.face_part[keep] if mesh.face_part is not None else None
    return Mesh(vertices=v[used], faces=new_faces, corner_uv=new_uv, source=mesh.source, stats=dict(mesh.stats),
                face_part=part), keep.astype(np.int64)


def _monomials(p: np.ndarray) -> np.ndarray:
    """p (N, 3) -> (N, 10) the terms of [p 1]^T Q [p 1] that multiply Q's upper triangle."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    return np.stack([x * x, 2 * x * y, 2 * x * z, 2 * x, y * y, 2 * y * z, 2 * y, z * z, 2 * z, np.ones_like(x)], 1)


def _parallel_rounds(mesh: Mesh, target_faces: int, cfg: RemeshConfig, tail_faces: int) -> tuple[Mesh, np.ndarray, dict]:
    """Vectorised rounds of half-edge collapses, each an independent set, until at most
    `tail_faces` faces are left to remove (or a round finds too little to do).

    A round takes the `ROUND_POOL x (collapses still needed)` cheapest candidates (at least a
    ROUND_POOL_FLOOR share of them all; free vertices onto any neighbour, chain vertices along
    their seam or boundary, as in the heap pass), thins them to an independent set by a random
    priority (Luby), and lets a selected b collapse onto its cheapest admissible neighbour a
    when a touches no other selected vertex and the collapse costs no more than the pool's
    dearest (a dearer second choice waits: taking it cost 8x in Hausdorff distance on boat).
    The collapses then touch disjoint faces, so each sees the mesh exactly as its checks did
    (link condition, valence, normal turn, UV orientation, UV fans, island survival: those of
    the heap pass). Returns (mesh, birth face per face, state for `_heap_pass`)."""
    v = mesh.vertices
    n_v = len(v)
    faces = mesh.faces.copy()
    uv = mesh.corner_uv.copy() if mesh.corner_uv is not None else None  # float32, as stored
    topo = mesh.topology
    groups = _half_edge_groups(mesh)  # seams and islands both come from it
    feature = _features(mesh, groups)
    vclass = _classify(mesh, feature)
    q10 = _quadrics(v, faces, topo, feature, cfg.feature_weight)  # (V, 10)
    island = uv_islands(mesh, groups)
    isl_count = np.bincount(island)
    birth = np.arange(len(faces), dtype=np.int64)
    part = mesh.face_part.copy() if mesh.face_part is not None else None
    # the two feature neighbours of each chain vertex; vertex classes never change under these
    # collapses (a chain keeps two feature edges, a free vertex gains none), only these pairs do
    fe = topo.edges[feature]
    ends, other = np.concatenate([fe[:, 0], fe[:, 1]]), np.concatenate([fe[:, 1], fe[:, 0]])
    o = np.argsort(ends, kind="stable")
    ends, other = ends[o], other[o]
    ch = vclass[ends] == CHAIN
    feat_nb = np.full((n_v, 2), -1, np.int64)
    feat_nb[ends[ch][0::2], 0] = other[ch][0::2]
    feat_nb[ends[ch][1::2], 1] = other[ch][1::2]
    fixed_feat = fe[(vclass[fe[:, 0]] != CHAIN) & (vclass[fe[:, 1]] != CHAIN)]  # never touched
    new_feat = []  # feature edges a chain collapse made between two non-chain vertices
    cos_limit = math.cos(math.radians(cfg.max_normal_turn_deg))
    rng = np.random.default_rng(0)  # fixed: the same mesh always decimates the same way
    mono = _monomials(v)  # (V, 10): positions never move
    best = np.full(n_v, np.inf)  # (V,) cheapest collapse cost of each vertex
    dirty = np.ones(n_v, bool)  # vertices whose collapse costs or neighbours changed
    while len(faces) - target_faces > tail_faces:
        n_f = len(faces)
        hb = faces.reshape(-1)
        ha = faces[:, [1, 2, 0]].reshape(-1)  # half-edge hb -> ha of each corner
        key = np.sort(np.minimum(hb, ha) * n_v + np.maximum(hb, ha))
        first = np.ones(len(key), bool)
        first[1:] = key[1:] != key[:-1]
        ukey = key[first]  # (E,) sorted undirected edges
        # candidates b -> a: each face's half-edges (a closed fan names every neighbour once),
        # plus the reverse of chain ones (boundary edges have one half-edge)
        cls = vclass[hb]
        fwd = cls == FREE
        rev = np.zeros(len(hb), bool)
        for mask, x, y in ((fwd, hb, ha), (rev, ha, hb)):  # chain: along a feature edge only
            c = np.flatnonzero((cls if x is hb else vclass[ha]) == CHAIN)
            mask[c] = (feat_nb[x[c], 0] == y[c]) | (feat_nb[x[c], 1] == y[c])
        cb = np.concatenate([hb[fwd], ha[rev]])
        ca = np.concatenate([ha[fwd], hb[rev]])
        if not len(cb):
            break
        self_cost = np.einsum("ij,ij->i", q10, mono)

        def cost_of(b, a):
            # Q_a(a) is per vertex; only Q_b(a) needs evaluating per candidate (10 coefficients)
            d = v[a] - v[b]
            d2 = np.einsum("ij,ij->i", d, d)
            return self_cost[a] + np.einsum("ij,ij->i", q10[b], mono[a]) + LENGTH_WEIGHT * d2 * d2

        # the cheapest collapse of each b changes only where the last round touched it
        dm = dirty[cb]
        best[dirty] = np.inf
        np.minimum.at(best, cb[dm], cost_of(cb[dm], ca[dm]))
        cand = np.flatnonzero(best < np.inf)
        if not len(cand):
            break
        pool = min(len(cand), max(1, int(ROUND_POOL * (n_f - target_faces) / 2), int(ROUND_POOL_FLOOR * len(cand))))
        thr = np.partition(best[cand], pool - 1)[pool - 1]
        el = cand[best[cand] <= thr]
        score = np.full(n_v, np.inf)
        score[el] = rng.permutation(len(el))
        e0 = ukey // n_v
        e1 = ukey - e0 * n_v
        deg = np.bincount(e0, minlength=n_v) + np.bincount(e1, minlength=n_v)
        s0, s1 = score[e0], score[e1]
        lower = np.bincount(e0, weights=s1 < s0, minlength=n_v) + np.bincount(e1, weights=s0 < s1, minlength=n_v)
        sel = (score < np.inf) & (lower == 0)  # no two selected are adjacent
        # a target next to a second selected vertex would see its neighbourhood change under
        # the checks' feet: such collapses wait for a later round
        n_sel = np.bincount(e0, weights=sel[e1], minlength=n_v) + np.bincount(e1, weights=sel[e0], minlength=n_v)
        jm = sel[cb] & (n_sel[ca] == 1)
        _, ju = np.unique(cb[jm] * n_v + ca[jm], return_index=True)
        jv, ja = cb[jm][ju], ca[jm][ju]  # (J,) candidate collapses jv -> ja
        jcost = cost_of(jv, ja)
        sel_b = np.flatnonzero(sel)
        k_n, n_j = len(sel_b), len(jv)
        if not n_j:
            break
        slot = np.full(n_v, -1, np.int64)
        slot[sel_b] = np.arange(k_n)
        jb = slot[jv]
        # nodes: (selected b, one of its faces), grouped by b
        fs = slot[faces]
        fi, corner = np.nonzero(fs >= 0)
        fk = fs[fi, corner]
        o = np.argsort(fk, kind="stable")
        fi, corner, fk = fi[o], corner[o], fk[o]
        ptr = np.zeros(k_n + 1, np.int64)
        np.cumsum(np.bincount(fk, minlength=k_n), out=ptr[1:])
        nxt = faces[fi, (corner + 1) % 3]
        prv = faces[fi, (corner + 2) % 3]
        # N(b) per selected b, each neighbour once
        nbk = np.unique(np.concatenate([fk * n_v + nxt, fk * n_v + prv]))
        nb_k, nb_x = nbk // n_v, nbk % n_v
        nb_ptr = np.zeros(k_n + 1, np.int64)
        np.cumsum(np.bincount(nb_k, minlength=k_n), out=nb_ptr[1:])
        n_nb = np.diff(nb_ptr)
        # (candidate, neighbour x of b) pairs: link condition counts the x that are also next to a
        rep = n_nb[jb]
        L = np.repeat(np.arange(n_j), rep)
        x = nb_x[nb_ptr[jb[L]] + np.arange(len(L)) - np.repeat(np.cumsum(rep) - rep, rep)]
        xa = ja[L]
        k2 = np.minimum(x, xa) * n_v + np.maximum(x, xa)
        pos = np.minimum(np.searchsorted(ukey, k2), len(ukey) - 1)
        common = np.bincount(L[(ukey[pos] == k2) & (x != xa)], minlength=n_j)
        # (candidate, face of its b) rows
        rep = np.diff(ptr)[jb]
        J = np.repeat(np.arange(n_j), rep)
        node = ptr[jb[J]] + np.arange(len(J)) - np.repeat(np.cumsum(rep) - rep, rep)
        T, C = fi[node], corner[node]
        has_a = (nxt[node] == ja[J]) | (prv[node] == ja[J])
        sJ, sN = J[has_a], node[has_a]
        n_rem = np.bincount(sJ, minlength=n_j)
        at = np.searchsorted(sJ, np.arange(n_j))
        r0 = sN[np.minimum(at, len(sN) - 1)]
        r1 = np.where(n_rem >= 2, sN[np.minimum(at + 1, len(sN) - 1)], -1)
        opp0 = np.where(nxt[r0] == ja, prv[r0], nxt[r0])
        opp1 = np.where(nxt[r1] == ja, prv[r1], nxt[r1])
        chain_j = vclass[jv] == CHAIN
        ok = np.where(chain_j, (n_rem == 1) | (n_rem == 2), n_rem == 2) & ((n_rem == 1) | (opp0 != opp1))
        mJ, mN = J[~has_a], node[~has_a]
        mT, mC = T[~has_a], C[~has_a]
        p_old = v[faces[mT]]
        p_new = p_old.copy()
        p_new[np.arange(len(mT)), mC] = v[ja[mJ]]
        t_old = t_new = None
        if uv is not None:
            # UV fans around b: its faces joined across non-feature edges (b, x); a free vertex
            # has one, a chain vertex two (one per side of its seam), or one on a boundary
            comp = fk.copy()
            cn = np.flatnonzero(vclass[sel_b[fk]] == CHAIN)
            if len(cn):
                xs, ns = np.concatenate([nxt[cn], prv[cn]]), np.concatenate([cn, cn])
                bb = sel_b[fk[ns]]
                keep_e = (feat_nb[bb, 0] != xs) & (feat_nb[bb, 1] != xs)
                ks, ns = fk[ns][keep_e] * n_v + xs[keep_e], ns[keep_e]
                o = np.argsort(ks, kind="stable")
                ks, ns = ks[o], ns[o]
                same = ks[1:] == ks[:-1]
                g = coo_matrix((np.ones(int(same.sum()), np.int8), (ns[1:][same], ns[:-1][same])), shape=(len(fi), len(fi)))
                lab = connected_components(g, directed=False)[1]
                comp[cn] = k_n + lab[cn]
            c_m = comp[mN]
            use0 = c_m == comp[r0[mJ]]
            use1 = ~use0 & (r1[mJ] >= 0) & (c_m == comp[np.maximum(r1[mJ], 0)])
            ok &= np.bincount(mJ[~(use0 | use1)], minlength=n_j) == 0  # a fan without a removed face
            src = fi[np.where(use0, r0[mJ], np.maximum(r1[mJ], 0))]  # the removed face that gives a's UV
            ca_corner = np.argmax(faces[src] == ja[mJ][:, None], axis=1)
            uv_a = uv[src, ca_corner]  # (M, 2) the UV each moved corner takes
            t_old = uv[mT].astype(np.float64)
            t_new = t_old.copy()
            t_new[np.arange(len(mT)), mC] = uv_a
        sT = fi[sN]
        ok &= _admissible(common, n_rem, deg[ja] + n_nb[jb] - common, sJ, isl_count[island[sT]], 2,
                          mJ, p_old, p_new, t_old, t_new, cos_limit)
        # per selected b the cheapest admissible target
        vj = np.flatnonzero(ok & (jcost <= thr))  # a dearer target than the pool allows waits
        vj = vj[np.lexsort((ja[vj], jcost[vj], jb[vj]))]
        firstj = np.ones(len(vj), bool)
        firstj[1:] = jb[vj][1:] != jb[vj][:-1]
        chosen = vj[firstj]
        chosen = chosen[np.argsort(jcost[chosen], kind="stable")]
        chosen = chosen[np.cumsum(n_rem[chosen]) <= n_f - target_faces]
        # every island keeps a face: within an island, collapses in cost order until one is left
        is_ch = np.zeros(n_j, bool)
        is_ch[chosen] = True
        rr = np.flatnonzero(is_ch[sJ])
        r_isl, r_j = island[sT[rr]], sJ[rr]
        rank = np.empty(n_j, np.int64)
        rank[chosen] = np.arange(len(chosen))
        o = np.lexsort((rank[r_j], r_isl))
        r_isl, r_j = r_isl[o], r_j[o]
        start = np.searchsorted(r_isl, r_isl)  # first row of the same island
        over = (np.arange(len(r_isl)) - start) >= isl_count[r_isl] - 1
        is_ch[r_j[over]] = False
        chosen = np.flatnonzero(is_ch)
        if len(chosen) < max(1, 0.002 * n_f):
            break  # stalled: leave the rest to the heap pass
        keep = np.ones(n_f, bool)
        gone = sT[is_ch[sJ]]
        keep[gone] = False
        np.subtract.at(isl_count, island[gone], 1)
        mv = is_ch[mJ]
        faces[mT[mv], mC[mv]] = ja[mJ[mv]]
        if uv is not None:
            uv[mT[mv], mC[mv]] = uv_a[mv]
        b_c, a_c = jv[chosen], ja[chosen]
        q10[a_c] += q10[b_c]  # targets are distinct: each touches one selected vertex
        cc = vclass[b_c] == CHAIN
        if cc.any():
            b2, a2 = b_c[cc], a_c[cc]
            x2 = np.where(feat_nb[b2, 0] == a2, feat_nb[b2, 1], feat_nb[b2, 0])  # b's other feature neighbour
            for u, old, new in ((a2, b2, x2), (x2, b2, a2)):
                uc = vclass[u] == CHAIN
                s = (feat_nb[u[uc], 1] == old[uc]).astype(np.int64)
                feat_nb[u[uc], s] = new[uc]
            both = (vclass[a2] != CHAIN) & (vclass[x2] != CHAIN)
            if both.any():
                new_feat.append(np.stack([a2[both], x2[both]], 1))
            feat_nb[b2] = -1
        vclass[b_c] = DEAD
        best[b_c] = np.inf
        faces, birth, island = faces[keep], birth[keep], island[keep]
        # dirty: the targets (new quadric) and everything now next to one (new costs, new
        # neighbours in place of the removed vertex, moved feature edges)
        hit = np.zeros(n_v, bool)
        hit[a_c] = True
        dirty = np.zeros(n_v, bool)
        dirty[faces[hit[faces].any(1)]] = True
        if part is not None:
            part = part[keep]
        if uv is not None:
            uv = uv[keep]
    used, inv = np.unique(faces.reshape(-1), return_inverse=True)
    remap = np.full(n_v, -1, np.int64)
    remap[used] = np.arange(len(used))
    chain_v = np.flatnonzero(vclass == CHAIN)
    feat_pairs = np.concatenate([fixed_feat, *new_feat,
                                 np.stack([np.repeat(chain_v, 2), feat_nb[chain_v].reshape(-1)], 1)]).reshape(-1, 2)
    feat_pairs = remap[feat_pairs]
    out = Mesh(
        vertices=v[used],
        faces=inv.reshape(-1, 3).astype(np.int64),
        corner_uv=uv.astype(np.float32) if uv is not None else None,
        source=mesh.source,
        stats=dict(mesh.stats),
        face_part=part,
    )
    state = {"q10": q10[used], "vclass": vclass[used], "island": island, "feat_pairs": feat_pairs}
    return out, birth, state


def _decimate_pymeshlab(mesh: Mesh, target_faces: int) -> tuple[Mesh, np.ndarray]:
    """MeshLab's quadric edge collapse, texture-aware when the mesh has UVs; returns (mesh,
    birth face per output face (F',) int64). Boundaries and normals are preserved (as ours
    does); islands are not guaranteed. Parts (`face_part`) are kept apart by moving each part's
    UVs to its own unit-spaced range, so MeshLab sees a UV seam between them."""
    try:
        import pymeshlab
    except ImportError:
        raise ImportError("remesh backend 'pymeshlab' needs the optional meshlab extra (GPL-3.0): "
                          "pip install 'seamgpt[meshlab]'") from None
    n_f = mesh.n_faces
    faces32 = mesh.faces.astype(np.int32)
    birth_in = np.arange(n_f, dtype=np.float64)  # face quality survives a collapse: it names the birth face
    ms = pymeshlab.MeshSet()
    shift = None
    if mesh.corner_uv is None:
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=mesh.vertices, face_matrix=faces32, f_scalar_array=birth_in))
        ms.apply_filter("meshing_decimation_quadric_edge_collapse", targetfacenum=int(target_faces),
                        preserveboundary=True, preservenormal=True, autoclean=False)
    else:
        uv = mesh.corner_uv.astype(np.float64)  # (F, 3, 2)
        missing = np.isnan(uv).any(2)  # (F, 3) corners of parts without UVs
        finite = uv[~missing]
        lo = finite.min(0) if len(finite) else np.zeros(2)
        span = float(np.ptp(finite, axis=0).max()) + 1.0 if len(finite) else 1.0
        part = mesh.face_part if mesh.face_part is not None else np.zeros(n_f, np.int32)
        # per part: UVs moved to [part * 2 * span, ...); corners without UVs to a point beside them
        shift = (np.asarray(part, np.float64) * 2.0 * span)[:, None]  # (F, 1)
        uv = uv - lo
        uv[missing] = -0.5 * span
        uv[..., 0] += shift
        # MeshLab's texture-aware collapse needs per-wedge texture coordinates with a texture
        # index, which it sets when it moves vertex texture coordinates onto wedges: unweld by
        # (vertex, uv), transfer, then weld the positions back
        corner_v = mesh.faces.reshape(-1)
        flat = uv.reshape(-1, 2) + 0.0  # -0.0 -> 0.0
        bits = flat.view(np.int64)  # (3F, 2): exact keys, and a lexsort is far faster than unique(axis=0)
        order = np.lexsort((bits[:, 1], bits[:, 0], corner_v))
        k = np.stack([corner_v[order], bits[order, 0], bits[order, 1]], 1)
        first = np.ones(len(k), bool)
        first[1:] = (k[1:] != k[:-1]).any(1)
        inv = np.empty(len(k), np.int64)
        inv[order] = np.cumsum(first) - 1
        rep = order[first]  # one corner per (vertex, uv)
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=mesh.vertices[corner_v[rep]],
                                   face_matrix=inv.reshape(-1, 3).astype(np.int32),
                                   v_tex_coords_matrix=flat[rep], f_scalar_array=birth_in))
        ms.apply_filter("compute_texcoord_transfer_vertex_to_wedge")
        ms.apply_filter("meshing_remove_duplicate_vertices")
        ms.apply_filter("meshing_decimation_quadric_edge_collapse_with_texture", targetfacenum=int(target_faces),
                        preserveboundary=True, preservenormal=True)
    cm = ms.current_mesh()
    f = cm.face_matrix().astype(np.int64)
    birth = np.rint(cm.face_scalar_array()).astype(np.int64)
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    f, birth = f[ok], birth[ok]
    used, inv = np.unique(f.reshape(-1), return_inverse=True)
    new_uv = None
    if mesh.corner_uv is not None:
        w = cm.wedge_tex_coord_matrix().reshape(-1, 3, 2)[ok]
        w[..., 0] -= shift[birth]
        w = w + lo
        w[(w < lo - 0.25 * span).any(2)] = np.nan  # the corners that had no UVs
        new_uv = w.astype(np.float32)
    part = mesh.face_part[birth] if mesh.face_part is not None else None
    out = Mesh(vertices=cm.vertex_matrix()[used], faces=inv.reshape(-1, 3).astype(np.int64), corner_uv=new_uv,
               source=mesh.source, stats=dict(mesh.stats), face_part=part)
    return out, birth


def _morton_codes(q: np.ndarray) -> np.ndarray:
    """(N,) uint64 Z-order codes of `q (N, 3) int64` cell coordinates in [0, 2^21)."""
    out = np.zeros(len(q), np.uint64)
    for axis in range(3):
        x = q[:, axis].astype(np.uint64) & np.uint64(0x1FFFFF)
        for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                            (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
            x = (x | (x << np.uint64(shift))) & np.uint64(mask)
        out |= x << np.uint64(axis)
    return out


def _cluster_vertices(v: np.ndarray, f: np.ndarray, n_cells: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering on a grid sized so that about `n_cells` cells hold surface: every vertex
    moves to the mean of its cell, faces that lose a corner are dropped.
    Cells are numbered in Z order, so faces that are near in space are near in memory.

    v : (V, 3) float64, f : (F, 3) int64 -> (C, 3) float64, (F', 3) int64
    """
    # the surface area from every k-th face: the full sum costs as much as the clustering (1 s on
    # 1.6M faces whose vertices are scattered in memory), and the cell size only needs its scale
    step = max(1, len(f) // 65536)
    fs = f[::step]
    area = 0.5 * np.linalg.norm(cross(v[fs[:, 1]] - v[fs[:, 0]], v[fs[:, 2]] - v[fs[:, 0]]), axis=1).sum() * len(f) / len(fs)
    lo = v.min(0)
    cell = max(math.sqrt(area / n_cells), float((v.max(0) - lo).max()) / (2**21 - 1), 1e-300)
    code = _morton_codes(((v - lo) / cell).astype(np.int64))
    _, inv, count = np.unique(code, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    mean = np.stack([np.bincount(inv, v[:, k], len(count)) for k in range(3)], 1) / count[:, None]
    g = inv[f]
    # faces repeated on the same three cells stay: dropping one of a pair leaves open borders,
    # which the collapse may not cross (lucy at 1.6M faces then stalls at 22.8K for 20K)
    return mean, g[(g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 2] != g[:, 0])]


def simplify_shape(mesh: Mesh, target_faces: int) -> Mesh:
    """Decimate a mesh that has no seams to keep (fast-simplification's quadric collapse).

    For the model source's copy of a big mesh, or a scan: vertices move to their quadric
    optimum, UVs and parts are dropped, nothing about islands or boundaries is promised.
    Meshes over SIMPLIFY_CLUSTER_OVER x target_faces are first vertex-clustered to about
    SIMPLIFY_CLUSTER_FACES x target_faces (a numpy pass, a fraction of the quadric collapse's
    time per face), and faces go to the collapse in spatial order (see below).
    Returns a new Mesh with stats remesh_faces_before / remesh_faces_after / remesh_backend
    (and remesh_clustered_faces where the clustering ran).
    """
    import fast_simplification

    if target_faces < 1:
        raise ValueError(f"{mesh.source or 'mesh'}: target_faces must be >= 1, got {target_faces}")
    stats = dict(mesh.stats)
    stats.update(remesh_faces_before=mesh.n_faces, remesh_vertices_before=mesh.n_vertices,
                 remesh_backend="fast-simplification")
    if mesh.n_faces <= target_faces:
        stats["remesh_faces_after"] = mesh.n_faces
        return mesh.with_(corner_uv=None, face_part=None, stats=stats)
    # its collapse thresholds are absolute (1e-9 (i+3)^agg on unweighted squared plane distances):
    # on a small model every edge passes the first threshold, collapses go in index order and
    # stall above the target (1M-face torus of diagonal 1.4: 25K faces left for a 20K target).
    # A fixed size makes the schedule pick low-error edges first on every mesh.
    center = 0.5 * (mesh.vertices.min(0) + mesh.vertices.max(0))
    scale = SIMPLIFY_DIAGONAL / max(mesh.bbox_diagonal, 1e-300)
    v, f = (mesh.vertices - center) * scale, mesh.faces
    if mesh.n_faces > SIMPLIFY_CLUSTER_OVER * target_faces:
        v, f = _cluster_vertices(v, f, 0.5 * SIMPLIFY_CLUSTER_FACES * target_faces)  # ~2 faces per vertex
        stats["remesh_clustered_faces"] = len(f)
    if len(f) > target_faces:
        # the collapse walks faces in index order and reads their vertices: in a scan's own order
        # (or a subdivided mesh's) that is a cache miss per face, 2.5x the time on a 1.4M-face
        # armadillo; sorted by their first vertex (Z order after clustering) it stays local
        f = f[np.argsort(f.min(1), kind="stable")]
        p, f = fast_simplification.simplify(v, f.astype(np.int32), target_count=target_faces)
        p, f = np.asarray(p, np.float64), np.asarray(f, np.int64)
    else:
        p = v
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    used, inv = np.unique(f.reshape(-1), return_inverse=True)
    stats["remesh_faces_after"] = len(f)
    return Mesh(vertices=p[used] / scale + center, faces=inv.reshape(-1, 3), source=mesh.source, stats=stats)


def sample_surface(mesh: Mesh, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) float64 points uniform by area on `mesh` (fixed seed: the same points every run)."""
    rng = np.random.default_rng(seed)
    area = mesh.face_areas
    if not len(area) or area.sum() <= 0:
        raise ValueError(f"{mesh.source or 'mesh'}: no surface to sample")
    face = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)  # (n, 3) barycentric
    return np.einsum("nk,nkd->nd", w, mesh.vertices[mesh.faces[face]])


def surface_distance(a: Mesh, b: Mesh, n_samples: int = 20_000, seed: int = 0) -> dict:
    """Two-sided sampled Hausdorff distance between two surfaces, as fractions of a's bbox
    diagonal: a_to_b is the largest distance from points sampled on a to b's surface (exact
    closest point on b's triangles, libigl's AABB tree), b_to_a the reverse; means beside them."""
    import igl

    diag = a.bbox_diagonal or 1.0
    out = {}
    for name, src, dst in (("a_to_b", a, b), ("b_to_a", b, a)):
        p = sample_surface(src, n_samples, seed)
        d2 = igl.point_mesh_squared_distance(p, dst.vertices, dst.faces)[0]
        d = np.sqrt(np.maximum(d2, 0.0)) / diag
        out[name] = float(d.max())
        out[name + "_mean"] = float(d.mean())
    out["hausdorff"] = max(out["a_to_b"], out["b_to_a"])
    return out


def remesh_if_needed(mesh: Mesh, cfg: RemeshConfig) -> tuple[Mesh, dict]:
    """Decimate meshes over cfg.max_faces to cfg.target_faces; returns (mesh, info) with the
    original and new face/vertex counts and whether the seams survived (same island count)."""
    info = {
        "n_faces_orig": mesh.n_faces,
        "n_vertices_orig": mesh.n_vertices,
        "remeshed": False,
    }
    if mesh.n_faces > cfg.max_faces:
        out = decimate(mesh, cfg.target_faces, cfg)
        info["remeshed"] = True
        mesh = out
    info["n_faces"] = mesh.n_faces
    info["n_vertices"] = mesh.n_vertices
    return mesh, info
