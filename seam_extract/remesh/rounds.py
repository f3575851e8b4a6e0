"""The vectorised rounds: independent sets of collapses, chosen among the cheapest candidates,
that do the bulk of a decimation before the heap pass."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.remesh.collapse import CHAIN, DEAD, FREE, LENGTH_WEIGHT, _admissible, _classify, _features, _monomials, _quadrics
from seamgpt.seam_extract.remesh.config import RemeshConfig
from seamgpt.seam_extract.seams import _half_edge_groups, uv_islands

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
    s = _start(mesh, cfg)
    rng = np.random.default_rng(0)  # fixed: the same mesh always decimates the same way
    while len(s.faces) - target_faces > tail_faces:
        if not _round(s, target_faces, rng):
            break
    return _finish(mesh, s)


@dataclass
class _State:
    """What the rounds carry from one to the next (positions never move: a collapse b -> a
    only renames corners)."""

    v: np.ndarray  # (V, 3) float64 the input's vertices
    mono: np.ndarray  # (V, 10) float64 their monomials (collapse._monomials)
    faces: np.ndarray  # (F, 3) int64
    uv: np.ndarray | None  # (F, 3, 2) float32 corner UVs, as stored
    part: np.ndarray | None  # (F,) face_part
    birth: np.ndarray  # (F,) int64 input face of each face
    island: np.ndarray  # (F,) int island of each face
    isl_count: np.ndarray  # (I,) int faces alive per island
    q10: np.ndarray  # (V, 10) float64 quadrics
    vclass: np.ndarray  # (V,) int8 vertex classes; DEAD once collapsed
    feat_nb: np.ndarray  # (V, 2) int64 the two feature neighbours of a chain vertex, else -1
    fixed_feat: np.ndarray  # (E', 2) feature edges between two non-chain vertices: never touched
    new_feat: list  # (n, 2) arrays: feature edges a chain collapse made between two non-chain vertices
    best: np.ndarray  # (V,) float64 cheapest collapse cost of each vertex
    dirty: np.ndarray  # (V,) bool vertices whose collapse costs or neighbours changed
    cos_limit: float  # cos of the largest normal turn allowed


def _start(mesh: Mesh, cfg: RemeshConfig) -> _State:
    v = mesh.vertices
    n_v = len(v)
    faces = mesh.faces.copy()
    topo = mesh.topology
    groups = _half_edge_groups(mesh)  # seams and islands both come from it
    feature = _features(mesh, groups)
    vclass = _classify(mesh, feature)
    island = uv_islands(mesh, groups)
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
    return _State(
        v=v, mono=_monomials(v), faces=faces,
        uv=mesh.corner_uv.copy() if mesh.corner_uv is not None else None,
        part=mesh.face_part.copy() if mesh.face_part is not None else None,
        birth=np.arange(len(faces), dtype=np.int64), island=island, isl_count=np.bincount(island),
        q10=_quadrics(v, faces, topo, feature, cfg.feature_weight), vclass=vclass, feat_nb=feat_nb,
        fixed_feat=fe[(vclass[fe[:, 0]] != CHAIN) & (vclass[fe[:, 1]] != CHAIN)], new_feat=[],
        best=np.full(n_v, np.inf), dirty=np.ones(n_v, bool), cos_limit=math.cos(math.radians(cfg.max_normal_turn_deg)))


def _round(s: _State, target_faces: int, rng: np.random.Generator) -> bool:
    """One round: candidates, the pool of the cheapest, an independent set of it, the checks,
    the collapses chosen, made. False when it found too little to do."""
    n_f = len(s.faces)
    ukey, cb, ca = _candidates(s)
    if not len(cb):
        return False
    self_cost = np.einsum("ij,ij->i", s.q10, s.mono)
    pool = _pool(s, cb, ca, self_cost, n_f - target_faces)
    if pool is None:
        return False
    thr, el = pool
    pick = _pick(s, ukey, el, cb, ca, rng)
    if pick is None:
        return False
    jcost = _cost_of(s, self_cost, pick.jv, pick.ja)
    cr = _corners(s, pick)
    fc = _faces_of(pick, cr)
    ok, uv_a = _checks(s, ukey, pick, cr, fc)
    is_ch = _choose(s, pick, fc, ok & (jcost <= thr), jcost, n_f - target_faces)  # a dearer target than the pool allows waits
    if np.count_nonzero(is_ch) < max(1, 0.002 * n_f):
        return False  # stalled: leave the rest to the heap pass
    _apply(s, pick, fc, is_ch, uv_a)
    return True


def _candidates(s: _State) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ukey (E,) the sorted undirected edges as lo * V + hi, cb, ca (C,) the candidate collapses
    cb -> ca): free vertices onto any neighbour, chain vertices along a feature edge."""
    faces, vclass, feat_nb, n_v = s.faces, s.vclass, s.feat_nb, len(s.v)
    hb = faces.reshape(-1)
    ha = faces[:, [1, 2, 0]].reshape(-1)  # half-edge hb -> ha of each corner
    key = np.sort(np.minimum(hb, ha) * n_v + np.maximum(hb, ha))
    first = np.ones(len(key), bool)
    first[1:] = key[1:] != key[:-1]
    # candidates b -> a: each face's half-edges (a closed fan names every neighbour once),
    # plus the reverse of chain ones (boundary edges have one half-edge)
    cls = vclass[hb]
    fwd = cls == FREE
    rev = np.zeros(len(hb), bool)
    for mask, x, y in ((fwd, hb, ha), (rev, ha, hb)):  # chain: along a feature edge only
        c = np.flatnonzero((cls if x is hb else vclass[ha]) == CHAIN)
        mask[c] = (feat_nb[x[c], 0] == y[c]) | (feat_nb[x[c], 1] == y[c])
    return key[first], np.concatenate([hb[fwd], ha[rev]]), np.concatenate([ha[fwd], hb[rev]])


def _cost_of(s: _State, self_cost: np.ndarray, b: np.ndarray, a: np.ndarray) -> np.ndarray:
    # Q_a(a) is per vertex (self_cost); only Q_b(a) needs evaluating per candidate (10 coefficients)
    d = s.v[a] - s.v[b]
    d2 = np.einsum("ij,ij->i", d, d)
    return self_cost[a] + np.einsum("ij,ij->i", s.q10[b], s.mono[a]) + LENGTH_WEIGHT * d2 * d2


def _pool(s: _State, cb: np.ndarray, ca: np.ndarray, self_cost: np.ndarray, to_remove: int) -> tuple[float, np.ndarray] | None:
    """(thr, the pool's dearest cost; el (P,) the vertices whose cheapest collapse is in the pool),
    or None when no vertex has a candidate left. Updates the cheapest cost per vertex."""
    # the cheapest collapse of each b changes only where the last round touched it
    dm = s.dirty[cb]
    s.best[s.dirty] = np.inf
    np.minimum.at(s.best, cb[dm], _cost_of(s, self_cost, cb[dm], ca[dm]))
    cand = np.flatnonzero(s.best < np.inf)
    if not len(cand):
        return None
    pool = min(len(cand), max(1, int(ROUND_POOL * to_remove / 2), int(ROUND_POOL_FLOOR * len(cand))))
    thr = np.partition(s.best[cand], pool - 1)[pool - 1]
    return thr, cand[s.best[cand] <= thr]


@dataclass
class _Pick:
    """A round's candidate collapses jv -> ja: b in an independent set of the pool, a any of its
    candidate targets that touches no other selected vertex."""

    sel_b: np.ndarray  # (K,) int64 the selected vertices
    slot: np.ndarray  # (V,) int64 index in sel_b, or -1
    jv: np.ndarray  # (J,) int64
    ja: np.ndarray  # (J,) int64
    jb: np.ndarray  # (J,) int64 slot of jv
    deg: np.ndarray  # (V,) vertex degrees


def _pick(s: _State, ukey: np.ndarray, el: np.ndarray, cb: np.ndarray, ca: np.ndarray, rng: np.random.Generator) -> _Pick | None:
    """Thin the pool to an independent set by a random priority (Luby); None if no candidate is left."""
    n_v = len(s.v)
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
    if not len(jv):
        return None
    sel_b = np.flatnonzero(sel)
    slot = np.full(n_v, -1, np.int64)
    slot[sel_b] = np.arange(len(sel_b))
    return _Pick(sel_b=sel_b, slot=slot, jv=jv, ja=ja, jb=slot[jv], deg=deg)


@dataclass
class _Corners:
    """The corners of the selected vertices: nodes (selected b, one of its faces), grouped by b."""

    fi: np.ndarray  # (N,) int64 face
    corner: np.ndarray  # (N,) int64 b's corner in it
    fk: np.ndarray  # (N,) int64 b's slot
    ptr: np.ndarray  # (K + 1,) int64 the nodes of each b
    nxt: np.ndarray  # (N,) int64 the vertex after b in the face
    prv: np.ndarray  # (N,) int64 the vertex before b


def _corners(s: _State, pick: _Pick) -> _Corners:
    k_n = len(pick.sel_b)
    fs = pick.slot[s.faces]
    fi, corner = np.nonzero(fs >= 0)
    fk = fs[fi, corner]
    o = np.argsort(fk, kind="stable")
    fi, corner, fk = fi[o], corner[o], fk[o]
    ptr = np.zeros(k_n + 1, np.int64)
    np.cumsum(np.bincount(fk, minlength=k_n), out=ptr[1:])
    return _Corners(fi=fi, corner=corner, fk=fk, ptr=ptr, nxt=s.faces[fi, (corner + 1) % 3], prv=s.faces[fi, (corner + 2) % 3])


@dataclass
class _Faces:
    """Each candidate's faces around b: removed (on edge (b, a)) and moved (b's corner goes to a)."""

    sJ: np.ndarray  # (S,) int64 candidate of each removed face
    sN: np.ndarray  # (S,) int64 its node
    sT: np.ndarray  # (S,) int64 the face
    n_rem: np.ndarray  # (J,) int64 faces each candidate removes
    r0: np.ndarray  # (J,) int64 node of its first removed face
    r1: np.ndarray  # (J,) int64 node of its second removed face, or -1
    mJ: np.ndarray  # (M,) int64 candidate of each moved face
    mN: np.ndarray  # (M,) int64 its node
    mT: np.ndarray  # (M,) int64 the face
    mC: np.ndarray  # (M,) int64 b's corner in it


def _faces_of(pick: _Pick, cr: _Corners) -> _Faces:
    n_j, jb, ja = len(pick.jv), pick.jb, pick.ja
    # (candidate, face of its b) rows
    rep = np.diff(cr.ptr)[jb]
    J = np.repeat(np.arange(n_j), rep)
    node = cr.ptr[jb[J]] + np.arange(len(J)) - np.repeat(np.cumsum(rep) - rep, rep)
    T, C = cr.fi[node], cr.corner[node]
    has_a = (cr.nxt[node] == ja[J]) | (cr.prv[node] == ja[J])
    sJ, sN = J[has_a], node[has_a]
    n_rem = np.bincount(sJ, minlength=n_j)
    at = np.searchsorted(sJ, np.arange(n_j))
    r0 = sN[np.minimum(at, len(sN) - 1)]
    r1 = np.where(n_rem >= 2, sN[np.minimum(at + 1, len(sN) - 1)], -1)
    return _Faces(sJ=sJ, sN=sN, sT=cr.fi[sN], n_rem=n_rem, r0=r0, r1=r1,
                  mJ=J[~has_a], mN=node[~has_a], mT=T[~has_a], mC=C[~has_a])


def _common_neighbours(s: _State, ukey: np.ndarray, pick: _Pick, cr: _Corners) -> tuple[np.ndarray, np.ndarray]:
    """(common (J,): |N(a) & N(b)| of each candidate, n_nb (K,): |N(b)| of each selected b)."""
    n_v, n_j, k_n, jb, ja = len(s.v), len(pick.jv), len(pick.sel_b), pick.jb, pick.ja
    # N(b) per selected b, each neighbour once
    nbk = np.unique(np.concatenate([cr.fk * n_v + cr.nxt, cr.fk * n_v + cr.prv]))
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
    return np.bincount(L[(ukey[pos] == k2) & (x != xa)], minlength=n_j), n_nb


def _checks(s: _State, ukey: np.ndarray, pick: _Pick, cr: _Corners, fc: _Faces) -> tuple[np.ndarray, np.ndarray | None]:
    """(ok (J,) bool the admissible candidates, uv_a (M, 2) float32 the UV each moved corner
    takes, None without UVs): the heap pass's checks (collapse._admissible)."""
    jv, ja, jb, mJ, mT, mC, n_rem = pick.jv, pick.ja, pick.jb, fc.mJ, fc.mT, fc.mC, fc.n_rem
    common, n_nb = _common_neighbours(s, ukey, pick, cr)
    opp0 = np.where(cr.nxt[fc.r0] == ja, cr.prv[fc.r0], cr.nxt[fc.r0])
    opp1 = np.where(cr.nxt[fc.r1] == ja, cr.prv[fc.r1], cr.nxt[fc.r1])
    chain_j = s.vclass[jv] == CHAIN
    ok = np.where(chain_j, (n_rem == 1) | (n_rem == 2), n_rem == 2) & ((n_rem == 1) | (opp0 != opp1))
    p_old = s.v[s.faces[mT]]
    p_new = p_old.copy()
    p_new[np.arange(len(mT)), mC] = s.v[ja[mJ]]
    t_old = t_new = uv_a = None
    if s.uv is not None:
        fans_ok, uv_a = _fan_uvs(s, pick, cr, fc)
        ok &= fans_ok
        t_old = s.uv[mT].astype(np.float64)
        t_new = t_old.copy()
        t_new[np.arange(len(mT)), mC] = uv_a
    ok &= _admissible(common, n_rem, pick.deg[ja] + n_nb[jb] - common, fc.sJ, s.isl_count[s.island[fc.sT]], 2,
                      mJ, p_old, p_new, t_old, t_new, s.cos_limit)
    return ok, uv_a


def _fan_uvs(s: _State, pick: _Pick, cr: _Corners, fc: _Faces) -> tuple[np.ndarray, np.ndarray]:
    """(fans_ok (J,) bool, uv_a (M, 2) float32): each moved corner takes a's UV from a removed
    face in the same UV fan around b, and a candidate with a fan that has none fails."""
    n_v, k_n, n_j, mJ = len(s.v), len(pick.sel_b), len(pick.jv), fc.mJ
    # UV fans around b: its faces joined across non-feature edges (b, x); a free vertex
    # has one, a chain vertex two (one per side of its seam), or one on a boundary
    comp = cr.fk.copy()
    cn = np.flatnonzero(s.vclass[pick.sel_b[cr.fk]] == CHAIN)
    if len(cn):
        xs, ns = np.concatenate([cr.nxt[cn], cr.prv[cn]]), np.concatenate([cn, cn])
        bb = pick.sel_b[cr.fk[ns]]
        keep_e = (s.feat_nb[bb, 0] != xs) & (s.feat_nb[bb, 1] != xs)
        ks, ns = cr.fk[ns][keep_e] * n_v + xs[keep_e], ns[keep_e]
        o = np.argsort(ks, kind="stable")
        ks, ns = ks[o], ns[o]
        same = ks[1:] == ks[:-1]
        g = coo_matrix((np.ones(int(same.sum()), np.int8), (ns[1:][same], ns[:-1][same])), shape=(len(cr.fi), len(cr.fi)))
        lab = connected_components(g, directed=False)[1]
        comp[cn] = k_n + lab[cn]
    c_m = comp[fc.mN]
    use0 = c_m == comp[fc.r0[mJ]]
    use1 = ~use0 & (fc.r1[mJ] >= 0) & (c_m == comp[np.maximum(fc.r1[mJ], 0)])
    fans_ok = np.bincount(mJ[~(use0 | use1)], minlength=n_j) == 0  # a fan without a removed face
    src = cr.fi[np.where(use0, fc.r0[mJ], np.maximum(fc.r1[mJ], 0))]  # the removed face that gives a's UV
    ca_corner = np.argmax(s.faces[src] == pick.ja[mJ][:, None], axis=1)
    return fans_ok, s.uv[src, ca_corner]


def _choose(s: _State, pick: _Pick, fc: _Faces, ok: np.ndarray, jcost: np.ndarray, to_remove: int) -> np.ndarray:
    """(J,) bool the collapses this round makes: per selected b its cheapest admissible target,
    in cost order while faces are left to remove, and no island loses its last face."""
    jb, ja, n_j = pick.jb, pick.ja, len(pick.jv)
    vj = np.flatnonzero(ok)
    vj = vj[np.lexsort((ja[vj], jcost[vj], jb[vj]))]
    firstj = np.ones(len(vj), bool)
    firstj[1:] = jb[vj][1:] != jb[vj][:-1]
    chosen = vj[firstj]
    chosen = chosen[np.argsort(jcost[chosen], kind="stable")]
    chosen = chosen[np.cumsum(fc.n_rem[chosen]) <= to_remove]
    # every island keeps a face: within an island, collapses in cost order until one is left
    is_ch = np.zeros(n_j, bool)
    is_ch[chosen] = True
    rr = np.flatnonzero(is_ch[fc.sJ])
    r_isl, r_j = s.island[fc.sT[rr]], fc.sJ[rr]
    rank = np.empty(n_j, np.int64)
    rank[chosen] = np.arange(len(chosen))
    o = np.lexsort((rank[r_j], r_isl))
    r_isl, r_j = r_isl[o], r_j[o]
    start = np.searchsorted(r_isl, r_isl)  # first row of the same island
    over = (np.arange(len(r_isl)) - start) >= s.isl_count[r_isl] - 1
    is_ch[r_j[over]] = False
    return is_ch


def _apply(s: _State, pick: _Pick, fc: _Faces, is_ch: np.ndarray, uv_a: np.ndarray | None) -> None:
    """Make the chosen collapses (they touch disjoint faces) and mark what they touched dirty."""
    keep = np.ones(len(s.faces), bool)
    gone = fc.sT[is_ch[fc.sJ]]
    keep[gone] = False
    np.subtract.at(s.isl_count, s.island[gone], 1)
    mv = is_ch[fc.mJ]
    s.faces[fc.mT[mv], fc.mC[mv]] = pick.ja[fc.mJ[mv]]
    if s.uv is not None:
        s.uv[fc.mT[mv], fc.mC[mv]] = uv_a[mv]
    chosen = np.flatnonzero(is_ch)
    b_c, a_c = pick.jv[chosen], pick.ja[chosen]
    s.q10[a_c] += s.q10[b_c]  # targets are distinct: each touches one selected vertex
    _move_feature_edges(s, b_c, a_c)
    s.vclass[b_c] = DEAD
    s.best[b_c] = np.inf
    s.faces, s.birth, s.island = s.faces[keep], s.birth[keep], s.island[keep]
    # dirty: the targets (new quadric) and everything now next to one (new costs, new
    # neighbours in place of the removed vertex, moved feature edges)
    hit = np.zeros(len(s.v), bool)
    hit[a_c] = True
    s.dirty = np.zeros(len(s.v), bool)
    s.dirty[s.faces[hit[s.faces].any(1)]] = True
    if s.part is not None:
        s.part = s.part[keep]
    if s.uv is not None:
        s.uv = s.uv[keep]


def _move_feature_edges(s: _State, b_c: np.ndarray, a_c: np.ndarray) -> None:
    """A chain vertex b collapsed onto a: its feature edge (b, x) becomes (a, x)."""
    cc = s.vclass[b_c] == CHAIN
    if not cc.any():
        return
    b2, a2 = b_c[cc], a_c[cc]
    x2 = np.where(s.feat_nb[b2, 0] == a2, s.feat_nb[b2, 1], s.feat_nb[b2, 0])  # b's other feature neighbour
    for u, old, new in ((a2, b2, x2), (x2, b2, a2)):
        uc = s.vclass[u] == CHAIN
        side = (s.feat_nb[u[uc], 1] == old[uc]).astype(np.int64)
        s.feat_nb[u[uc], side] = new[uc]
    both = (s.vclass[a2] != CHAIN) & (s.vclass[x2] != CHAIN)
    if both.any():
        s.new_feat.append(np.stack([a2[both], x2[both]], 1))
    s.feat_nb[b2] = -1


def _finish(mesh: Mesh, s: _State) -> tuple[Mesh, np.ndarray, dict]:
    """The mesh on the vertices still used, the birth face per face, and the state `_heap_pass` takes."""
    used, inv = np.unique(s.faces.reshape(-1), return_inverse=True)
    remap = np.full(len(s.v), -1, np.int64)
    remap[used] = np.arange(len(used))
    chain_v = np.flatnonzero(s.vclass == CHAIN)
    feat_pairs = np.concatenate([s.fixed_feat, *s.new_feat,
                                 np.stack([np.repeat(chain_v, 2), s.feat_nb[chain_v].reshape(-1)], 1)]).reshape(-1, 2)
    feat_pairs = remap[feat_pairs]
    out = Mesh(
        vertices=s.v[used],
        faces=inv.reshape(-1, 3).astype(np.int64),
        corner_uv=s.uv.astype(np.float32) if s.uv is not None else None,
        source=mesh.source,
        stats=dict(mesh.stats),
        face_part=s.part,
    )
    state = {"q10": s.q10[used], "vclass": s.vclass[used], "island": s.island, "feat_pairs": feat_pairs}
    return out, s.birth, state
