"""The greedy heap pass: exact half-edge collapses in quadric-cost order, one at a time, that
finish a decimation at the exact face count."""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.remesh.collapse import CHAIN, DEAD, FREE, LENGTH_WEIGHT, MAX_VALENCE, _classify, _features, _monomials, _quadrics
from seamgpt.seam_extract.remesh.config import RemeshConfig
from seamgpt.seam_extract.seams import _half_edge_groups, uv_islands

HEAP_FIRST_MIN = 4096  # entries the heap starts with: at least this many,
HEAP_FIRST_PER_FACE = 16  # and this many per face to remove (see _heap_pass)


def _heap_pass(mesh: Mesh, target_faces: int, cfg: RemeshConfig, state: dict | None = None) -> tuple[Mesh, np.ndarray]:
    """Greedy half-edge collapses by quadric cost (a heap); returns (mesh, kept face indices).
    `state` is what `_parallel_rounds` carried (quadrics, vertex classes, islands, feature
    edges); without it they are computed from `mesh`."""
    start = _start(mesh, cfg, state)
    work = _work(mesh, start, cfg)
    heap, rest = _first_heap(mesh, start, target_faces)
    _collapse_to(work, heap, rest, target_faces)
    return _result(mesh, work)


@dataclass
class _Start:
    """What the pass starts from: carried by the rounds, or computed from the mesh."""

    island: np.ndarray  # (F,) int island of each face
    q10: np.ndarray  # (V, 10) float64 quadrics (collapse._quadrics)
    vclass: np.ndarray  # (V,) int8 vertex classes (collapse._classify)
    feat: set  # feature edges as (lo, hi) vertex pairs
    edges: np.ndarray  # (E, 2) int64 unique edges
    feature: np.ndarray  # (E,) bool which of them are feature edges


def _start(mesh: Mesh, cfg: RemeshConfig, state: dict | None) -> _Start:
    v, f, n_v = mesh.vertices, mesh.faces, mesh.n_vertices
    if state is None:
        topo = mesh.topology
        groups = _half_edge_groups(mesh)
        feature = _features(mesh, groups)
        island = uv_islands(mesh, groups)
        q10 = _quadrics(v, f, topo, feature, cfg.feature_weight)
        vclass = _classify(mesh, feature)
        feat = {(int(a), int(b)) for a, b in topo.edges[feature]}
        return _Start(island, q10, vclass, feat, topo.edges, feature)
    fp = np.sort(state["feat_pairs"], axis=1)
    # the unique edges are all this pass needs of the topology
    hb, ha = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)
    ekeys = np.unique(np.minimum(hb, ha) * n_v + np.maximum(hb, ha))
    edges = np.stack([ekeys // n_v, ekeys % n_v], 1)
    feature = np.isin(ekeys, fp[:, 0] * n_v + fp[:, 1])
    return _Start(state["island"], state["q10"], state["vclass"], set(map(tuple, fp.tolist())), edges, feature)


class _Rows(dict):  # rows of an array as lists, converted on first use
    def __init__(self, arr):
        super().__init__()
        self.arr = arr

    def __missing__(self, t):
        r = self[t] = self.arr[t].tolist()
        return r


class _VertexFaces(dict):
    """vertex -> set of its faces, made on first use: the pass touches a small part of the mesh."""

    def __init__(self, f: np.ndarray, n_v: int):
        super().__init__()
        flat = f.reshape(-1)
        self.idx = np.argsort(flat, kind="stable") // 3
        self.ptr = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=n_v))])

    def __missing__(self, x):
        s = self[x] = set(self.idx[self.ptr[x]:self.ptr[x + 1]].tolist())
        return s


@dataclass
class _Work:
    """The mesh as the pass edits it, on Python lists and floats (they beat tiny numpy calls)."""

    P: _Rows  # vertex -> [x, y, z]
    F: _Rows  # face -> [v0, v1, v2], edited in place
    UV: _Rows | None  # face -> its 3 corner UVs, edited in place; None without UVs
    Q: _Rows  # vertex -> its 10 upper-triangle quadric coefficients
    vf: _VertexFaces
    vclass: list  # FREE, CHAIN, LOCKED or DEAD per vertex
    feat: set  # feature edges (lo, hi), moved along with the collapses
    island: list  # island per face
    isl_count: list  # faces alive per island
    alive: list  # per face
    stamp: list  # per vertex, bumped when its costs change: older heap entries are stale
    cos_limit: float  # cos of the largest normal turn allowed


def _work(mesh: Mesh, start: _Start, cfg: RemeshConfig) -> _Work:
    island = start.island
    isl_count = np.bincount(island, minlength=int(island.max()) + 1 if len(island) else 0).tolist()
    return _Work(P=_Rows(mesh.vertices), F=_Rows(mesh.faces), UV=_Rows(mesh.corner_uv) if mesh.corner_uv is not None else None,
                 Q=_Rows(start.q10), vf=_VertexFaces(mesh.faces, mesh.n_vertices), vclass=start.vclass.tolist(),
                 feat=start.feat, island=island.tolist(), isl_count=isl_count, alive=[True] * mesh.n_faces,
                 stamp=[0] * mesh.n_vertices, cos_limit=math.cos(math.radians(cfg.max_normal_turn_deg)))


def _ekey(a, b):
    return (a, b) if a < b else (b, a)


def _neighbours(w: _Work, x) -> set:
    out = set()
    for t in w.vf[x]:
        out.update(w.F[t])
    out.discard(x)
    return out


def _cost(w: _Work, b, a) -> float:
    x, y, z = w.P[a]
    qa, qb = w.Q[a], w.Q[b]
    c = [qa[i] + qb[i] for i in range(10)]
    e = (c[0] * x * x + 2 * c[1] * x * y + 2 * c[2] * x * z + 2 * c[3] * x
         + c[4] * y * y + 2 * c[5] * y * z + 2 * c[6] * y + c[7] * z * z + 2 * c[8] * z + c[9])
    pb = w.P[b]
    d2 = (x - pb[0]) ** 2 + (y - pb[1]) ** 2 + (z - pb[2]) ** 2
    return e + LENGTH_WEIGHT * d2 * d2


def _candidate(w: _Work, b, a) -> bool:
    cb = w.vclass[b]
    if cb == FREE:
        return True
    return cb == CHAIN and _ekey(a, b) in w.feat


@dataclass
class _Rest:
    """The heap entries held back at the start (`_first_heap`)."""

    cost: np.ndarray  # (R,) float64
    b: np.ndarray  # (R,) int64
    a: np.ndarray  # (R,) int64

    def min(self) -> float:
        return float(self.cost.min()) if len(self.cost) else math.inf


def _first_heap(mesh: Mesh, start: _Start, target_faces: int) -> tuple[list, _Rest]:
    """The initial heap entries (cost, b, a, stamp b, stamp a), costs and the candidate test
    vectorised over both directions of every edge.

    Only the cheapest entries go into the heap at first; the rest joins it before anything at
    or above its cheapest cost is popped, so the pops come in exactly the full heap's order."""
    v, q10, vclass, e, feature = mesh.vertices, start.q10, start.vclass, start.edges, start.feature
    cb = vclass[np.concatenate([e[:, 0], e[:, 1]])]
    ok = (cb == FREE) | ((cb == CHAIN) & np.concatenate([feature, feature]))  # _candidate(b, a) at the start
    b_idx, a_idx = np.concatenate([e[:, 0], e[:, 1]])[ok], np.concatenate([e[:, 1], e[:, 0]])[ok]
    d = v[a_idx] - v[b_idx]
    d2 = np.einsum("ij,ij->i", d, d)
    mono = _monomials(v)
    c0 = np.einsum("ij,ij->i", q10, mono)[a_idx] + np.einsum("ij,ij->i", q10[b_idx], mono[a_idx]) + LENGTH_WEIGHT * d2 * d2
    n_first = min(len(c0), max(HEAP_FIRST_MIN, HEAP_FIRST_PER_FACE * (mesh.n_faces - target_faces)))
    part_idx = np.argpartition(c0, n_first - 1) if n_first < len(c0) else np.arange(len(c0))
    first, rest = part_idx[:n_first], part_idx[n_first:]
    heap = list(zip(c0[first].tolist(), b_idx[first].tolist(), a_idx[first].tolist(), [0] * len(first), [0] * len(first)))
    heapq.heapify(heap)
    return heap, _Rest(c0[rest], b_idx[rest], a_idx[rest])


def _collapse_to(w: _Work, heap: list, rest: _Rest, target_faces: int) -> None:
    """Pop the cheapest collapse, skip it if stale or inadmissible, else make it, until
    `target_faces` faces are left or the heap is empty."""
    rest_min = rest.min()
    n_alive = len(w.alive)
    vclass, stamp = w.vclass, w.stamp
    while n_alive > target_faces:
        if not heap or heap[0][0] >= rest_min:
            if rest_min == math.inf:
                break
            n = len(rest.cost)
            heap.extend(zip(rest.cost.tolist(), rest.b.tolist(), rest.a.tolist(), [0] * n, [0] * n))
            heapq.heapify(heap)
            rest_min = math.inf
        _, b, a, sb, sa = heapq.heappop(heap)
        if sb != stamp[b] or sa != stamp[a] or vclass[b] == -1 or vclass[a] == -1:
            continue
        if not _candidate(w, b, a):
            continue
        faces = _collapse_faces(w, b, a)
        if faces is None:
            continue
        shared, moved, nb = faces
        fan_uv = _fan_uvs(w, b, a, shared, moved) if w.UV is not None else {}
        if fan_uv is None or not _moved_faces_ok(w, b, a, moved, fan_uv):
            continue
        n_alive -= _commit(w, b, a, shared, moved, nb, fan_uv)
        for x in _neighbours(w, a):
            for bb, aa in ((x, a), (a, x)):
                if _candidate(w, bb, aa):
                    heapq.heappush(heap, (_cost(w, bb, aa), bb, aa, stamp[bb], stamp[aa]))


def _collapse_faces(w: _Work, b, a) -> tuple[list, list, set] | None:
    """(faces removed, faces moved, N(b)) of collapse b -> a, or None where it would delete an
    island's last face, break the link condition or exceed the valence cap."""
    F, vf = w.F, w.vf
    shared = [t for t in vf[b] if a in F[t]]
    if not shared:
        return None
    if any(w.isl_count[w.island[t]] <= 1 for t in shared):
        return None
    nb, na = _neighbours(w, b), _neighbours(w, a)
    opp = set()
    for t in shared:
        opp.update(F[t])
    opp.discard(a)
    opp.discard(b)
    if (na & nb) != opp:
        return None  # link condition: collapsing would glue two sheets or pinch a handle
    if len(na | nb) - 2 > MAX_VALENCE:
        return None  # fans of flat regions would otherwise pile onto one vertex
    return shared, [t for t in vf[b] if t not in shared], nb


def _fan_uvs(w: _Work, b, a, shared: list, moved: list) -> dict | None:
    """The UV each moved face's corner takes: a's UV from a removed face in the same UV fan
    around b (faces joined across non-feature edges (b, x)); None if a fan has no removed face."""
    F, UV = w.F, w.UV
    parent = {t: t for t in w.vf[b]}

    def find(t):
        while parent[t] != t:
            parent[t] = parent[parent[t]]
            t = parent[t]
        return t

    by_edge: dict[int, list] = {}
    for t in w.vf[b]:
        for x in F[t]:
            if x != b and _ekey(b, x) not in w.feat:
                by_edge.setdefault(x, []).append(t)
    for ts in by_edge.values():
        for t in ts[1:]:
            parent[find(t)] = find(ts[0])
    root_uv = {}
    for t in shared:
        root_uv[find(t)] = UV[t][F[t].index(a)]
    fan_uv: dict[int, list] = {}
    for t in moved:
        r = find(t)
        if r not in root_uv:
            return None
        fan_uv[t] = root_uv[r]
    return fan_uv


def _tri_normal(p0, p1, p2):
    ux, uy, uz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    wx, wy, wz = p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]
    return (uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx)


def _uv_area(t0, t1, t2):
    return (t1[0] - t0[0]) * (t2[1] - t0[1]) - (t1[1] - t0[1]) * (t2[0] - t0[0])


def _moved_faces_ok(w: _Work, b, a, moved: list, fan_uv: dict) -> bool:
    """Every moved face keeps a nonzero area, turns its normal by less than the limit, and
    keeps its UV triangle's orientation and a nonzero UV area (collapse._admissible's checks)."""
    P, F, UV = w.P, w.F, w.UV
    pa_pos = P[a]
    for t in moved:
        tri = F[t]
        k = tri.index(b)
        p_old = [P[x] for x in tri]
        n_old = _tri_normal(*p_old)
        p_new = list(p_old)
        p_new[k] = pa_pos
        n_new = _tri_normal(*p_new)
        lo = math.sqrt(n_old[0] ** 2 + n_old[1] ** 2 + n_old[2] ** 2)
        ln = math.sqrt(n_new[0] ** 2 + n_new[1] ** 2 + n_new[2] ** 2)
        if ln <= 1e-14 * max(lo, 1e-300) or lo == 0:
            return False
        if (n_old[0] * n_new[0] + n_old[1] * n_new[1] + n_old[2] * n_new[2]) < w.cos_limit * lo * ln:
            return False
        if UV is not None:
            uv_old = UV[t]
            uv_new = list(uv_old)
            uv_new[k] = fan_uv[t]
            ao, an = _uv_area(*uv_old), _uv_area(*uv_new)
            if ao * an <= 0 or abs(an) < 1e-14:
                return False
    return True


def _commit(w: _Work, b, a, shared: list, moved: list, nb: set, fan_uv: dict) -> int:
    """Make collapse b -> a: remove the shared faces, move b's other corners onto a, move b's
    feature edges onto a, add b's quadric to a's. Returns the number of faces removed."""
    F, vf = w.F, w.vf
    for t in shared:
        w.alive[t] = False
        w.isl_count[w.island[t]] -= 1
        for x in F[t]:
            if x != b:
                vf[x].discard(t)
    for t in moved:
        k = F[t].index(b)
        F[t][k] = a
        if w.UV is not None:
            w.UV[t][k] = fan_uv[t]
        vf[a].add(t)
    for x in nb:
        kb = _ekey(b, x)
        if kb in w.feat:
            w.feat.discard(kb)
            if x != a:
                w.feat.add(_ekey(a, x))
    vf[b] = set()
    w.vclass[b] = DEAD
    w.Q[a] = [qa + qb for qa, qb in zip(w.Q[a], w.Q[b])]
    w.stamp[a] += 1
    return len(shared)


def _result(mesh: Mesh, w: _Work) -> tuple[Mesh, np.ndarray]:
    """The edited rows written back into the arrays; faces and vertices left unused dropped."""
    keep = np.flatnonzero(np.asarray(w.alive))
    nf = mesh.faces.copy()
    if w.F:
        touched = np.fromiter(w.F.keys(), np.int64, len(w.F))
        nf[touched] = np.asarray(list(w.F.values()), np.int64)
    nf = nf[keep]
    used, inv = np.unique(nf.reshape(-1), return_inverse=True)
    new_faces = inv.reshape(-1, 3).astype(np.int64)
    new_uv = None
    if w.UV is not None:
        new_uv = mesh.corner_uv.copy()
        if w.UV:
            touched = np.fromiter(w.UV.keys(), np.int64, len(w.UV))
            new_uv[touched] = np.asarray(list(w.UV.values()), np.float32)
        new_uv = new_uv[keep]
    # face_part separates islands that share continuous UVs (glTF primitives): dropping it merges them
    part = mesh.face_part[keep] if mesh.face_part is not None else None
    return Mesh(vertices=mesh.vertices[used], faces=new_faces, corner_uv=new_uv, source=mesh.source, stats=dict(mesh.stats),
                face_part=part), keep.astype(np.int64)
