"""The greedy heap pass: exact half-edge collapses in quadric-cost order, one at a time, that
finish a decimation at the exact face count."""

from __future__ import annotations

import heapq
import math

import numpy as np

from seam_extract.mesh import Mesh
from seam_extract.remesh.collapse import CHAIN, DEAD, FREE, LENGTH_WEIGHT, MAX_VALENCE, _classify, _features, _monomials, _quadrics
from seam_extract.remesh.config import RemeshConfig
from seam_extract.seams import _half_edge_groups, uv_islands

HEAP_FIRST_MIN = 4096  # entries the heap starts with: at least this many,
HEAP_FIRST_PER_FACE = 16  # and this many per face to remove (see _heap_pass)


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
