"""The vectorised rounds: independent sets of collapses, chosen among the cheapest candidates,
that do the bulk of a decimation before the heap pass."""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from seam_extract.mesh import Mesh
from seam_extract.remesh.collapse import CHAIN, DEAD, FREE, LENGTH_WEIGHT, _admissible, _classify, _features, _monomials, _quadrics
from seam_extract.remesh.config import RemeshConfig
from seam_extract.seams import _half_edge_groups, uv_islands

ROUND_POOL = 1.0  # a round picks from the (ROUND_POOL x collapses still needed) cheapest candidates
ROUND_POOL_FLOOR = 0.2  # ... and at least this share of all candidates (late rounds would be tiny)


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
