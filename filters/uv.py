"""UV filters: missing UVs, palette UVs, random (fragmented) UVs, overlapping UVs.

    python -m pytest tests/test_filters.py -q

Seam edge, island and R as in the glossary of seamgpt/__init__.py.
"""

from __future__ import annotations

import numpy as np

from seamgpt.filters.base import OK, FilterConfig, FilterResult, MeshFacts, is_disabled
from seamgpt.seam_extract.geometry import signed_uv_areas
from seamgpt.seam_extract.mesh import Mesh


def no_uv(mesh: Mesh, cfg: FilterConfig, facts: MeshFacts | None = None) -> FilterResult:
    """Reject meshes without UVs, or with too many faces lacking them."""
    facts = facts or MeshFacts(mesh)
    missing = 1.0 - float(facts.uv_valid.mean()) if mesh.n_faces else 1.0
    m = {"has_uv": bool(mesh.has_uv), "uv_missing_frac": missing}
    bad = (not mesh.has_uv) or missing > cfg.max_missing_uv_frac
    if bad and not is_disabled(cfg, "no_uv", "uv"):
        return FilterResult(False, "no_uv", m)
    return FilterResult(True, OK, m)


def palette_uv(mesh: Mesh, cfg: FilterConfig, facts: MeshFacts | None = None) -> FilterResult:
    """Reject palette/colormap UVs: most UV triangles have zero area (each face samples one texel)."""
    facts = facts or MeshFacts(mesh)
    valid = facts.uv_valid
    # without UVs there is nothing to judge here (no_uv's domain)
    frac = float(facts.uv_zero_area[valid].mean()) if valid.any() else 0.0
    uv = mesh.corner_uv[valid] if mesh.has_uv else np.zeros((0, 3, 2), np.float32)
    outside = float((((uv < -1e-4) | (uv > 1 + 1e-4)).any(axis=(1, 2))).mean()) if len(uv) else 0.0
    m = {"uv_zero_area_frac": frac, "uv_outside_unit_frac": outside}
    if frac > cfg.max_zero_area_uv_frac and not is_disabled(cfg, "palette_uv", "uv"):
        return FilterResult(False, "palette_uv", m)
    return FilterResult(True, OK, m)


def seam_structure(mesh: Mesh, facts: MeshFacts) -> dict:
    """Seam metrics: seam edges, R, junction fraction, and how much seams follow creases.

    seam_junction_frac : seam vertices where 3+ seam edges meet / seam vertices. Artist seams
        are mostly chains (degree 2); a per-triangle atlas makes every vertex a junction.
    seam_dihedral_ratio : mean dihedral angle on seam edges / mean on all manifold edges.
        Artists cut along creases where they can (> 1); cuts that ignore the geometry sit near 1.
    """
    topo = mesh.topology
    mask = facts.seam_mask
    n_seam = int(mask.sum())
    deg = np.bincount(topo.edges[mask].reshape(-1), minlength=mesh.n_vertices) if n_seam else np.zeros(0)
    seam_v = int((deg > 0).sum()) if n_seam else 0
    junction = float((deg >= 3).sum() / seam_v) if seam_v else 0.0
    e, fa, fb = topo.manifold_pairs()
    ratio = 1.0
    if len(e) and n_seam:
        n = mesh.face_normals
        cos = np.clip(np.einsum("ij,ij->i", n[fa], n[fb]), -1.0, 1.0)
        ang = np.arccos(cos)
        on_seam = mask[e]
        mean_all = float(ang.mean())
        if on_seam.any() and mean_all > 1e-9:
            ratio = float(ang[on_seam].mean() / mean_all)
    return {
        "seam_edges": n_seam,
        "R": n_seam / mesh.n_vertices if mesh.n_vertices else 0.0,
        "seam_junction_frac": junction,
        "seam_dihedral_ratio": ratio,
    }


def random_uv(mesh: Mesh, cfg: FilterConfig, facts: MeshFacts | None = None) -> FilterResult:
    """Reject fragmented, random-looking atlases: many islands per face, single-triangle
    islands, R outside the configured band, seams made of junctions rather than chains."""
    facts = facts or MeshFacts(mesh)
    n_isl = facts.n_islands
    sizes = np.bincount(facts.islands) if n_isl else np.zeros(0, np.int64)
    m = {
        "islands": n_isl,
        "islands_per_face": n_isl / mesh.n_faces if mesh.n_faces else 0.0,
        "single_tri_island_frac": float((sizes == 1).mean()) if n_isl else 0.0,
        **seam_structure(mesh, facts),
    }
    lo, hi = cfg.r_band
    bad = (
        m["islands_per_face"] > cfg.max_islands_per_face
        or m["single_tri_island_frac"] > cfg.max_single_tri_island_frac
        or not lo <= m["R"] <= hi
        or m["seam_junction_frac"] > cfg.max_seam_junction_frac
    )
    if bad and not is_disabled(cfg, "random_uv", "uv"):
        return FilterResult(False, "random_uv", m)
    return FilterResult(True, OK, m)


def _raster_cells(tri: np.ndarray, res: int, max_samples: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Cells of a square grid over the UVs whose centres fall strictly inside each triangle.

    tri : (T, 3, 2) float64 UV triangles (non-degenerate)
    returns (triangle index (K,) int64, cell index (K,) int64, cells along the longer side).
    The grid is coarsened until the candidate (triangle, cell) pairs fit in max_samples.
    """
    lo = tri.reshape(-1, 2).min(0)
    span = float(np.max(tri.reshape(-1, 2).max(0) - lo))
    span = span if span > 0 else 1.0
    while True:
        p = (tri - lo) / span * res  # cell units
        # sample positions = cell centre + a tiny irrational offset, so that a sample never lies
        # exactly on an edge two neighbouring triangles share (it would count for both or neither)
        off = 0.5 + 1e-6 * np.pi
        x0 = np.ceil(p[..., 0].min(1) - off).astype(np.int64)
        x1 = np.floor(p[..., 0].max(1) - off).astype(np.int64)
        y0 = np.ceil(p[..., 1].min(1) - off).astype(np.int64)
        y1 = np.floor(p[..., 1].max(1) - off).astype(np.int64)
        w = np.maximum(x1 - x0 + 1, 0)
        h = np.maximum(y1 - y0 + 1, 0)
        n = w * h
        total = int(n.sum())
        if total <= max_samples or res <= 8:
            break
        res = max(8, int(res * np.sqrt(max_samples / total) * 0.9))
    t = np.repeat(np.arange(len(tri)), n)
    k = np.arange(total) - np.repeat(np.cumsum(n) - n, n)
    cx = x0[t] + k % np.maximum(w[t], 1)
    cy = y0[t] + k // np.maximum(w[t], 1)
    sx, sy = cx + off, cy + off
    pt = p[t]  # (K, 3, 2)
    inside = np.ones(total, dtype=bool)
    sign = np.sign(signed_uv_areas(pt))
    for i in range(3):
        a, b = pt[:, i], pt[:, (i + 1) % 3]
        edge = (b[:, 0] - a[:, 0]) * (sy - a[:, 1]) - (b[:, 1] - a[:, 1]) * (sx - a[:, 0])
        inside &= edge * sign > 0
    width = res + 2
    return t[inside], (cy[inside] + 1) * width + (cx[inside] + 1), res


# Two pieces (same-orientation parts of islands) are copies stacked on purpose when their
# rasterised footprints nearly coincide and their UV areas agree: measured on the shared
# artist meshes (the Duck's mirrored halves: IoU 0.89-0.99, area ratio 0.91-0.99), while a fold
# or an unrelated island lying partly over another stays far below.
COPY_MIN_IOU = 0.8
COPY_MIN_AREA_RATIO = 0.85


def texture_groups(mesh: Mesh) -> np.ndarray:
    """(F,) int64: the texture each face samples, for measuring UV overlap within one texture.

    Faces of parts (glTF primitives, OBJ material groups) that share a material share a
    texture; parts with different materials never overlap each other. Without material
    information every face is taken to sample one texture."""
    part = mesh.face_part
    mats = (mesh.stats or {}).get("part_material") if hasattr(mesh, "stats") else None
    if part is None or not mats:
        return np.zeros(mesh.n_faces, np.int64)
    mats = np.asarray(mats, np.int64)
    if part.max(initial=-1) >= len(mats):
        return np.zeros(mesh.n_faces, np.int64)
    return mats[part] + 1  # -1 (no material) -> 0


def uv_overlap_metrics(
    corner_uv: np.ndarray,
    islands: np.ndarray,
    res: int = 128,
    max_samples: int = 250_000,
    groups: np.ndarray | None = None,
    per_triangle: bool = False,
):
    """Coverage of the UV plane by the UV triangles, by rasterisation, within each texture.

    corner_uv : (T, 3, 2) float UVs of non-degenerate triangles
    islands   : (T,) int64 island label of each triangle
    groups    : (T,) int64 texture of each triangle (texture_groups); None: one texture

    Each island is split by UV orientation into pieces; pieces whose footprints coincide
    (raster IoU >= COPY_MIN_IOU, UV areas within COPY_MIN_AREA_RATIO) are copies stacked on
    purpose: identical parts sharing texels, mirrored halves (an island mirrored onto itself
    is two such pieces). What copies share is not damage; everything else covered twice is.

    uv_overlap_frac         : cells covered more than once / cells covered (any cause)
    uv_damaged_overlap_frac : cells covered twice other than by copies / cells covered
    uv_cross_overlap_frac   :   ... of which by two different islands (partly overlapping islands)
    uv_self_overlap_frac    :   ... of which by one island (a chart folding over itself)
    uv_stacked_frac         : cells shared only by copies / cells covered
    stacked_islands         : pieces lying on a copy of another piece (copies beyond the first)
    mirrored_islands        : of those, the ones mirrored (opposite UV orientation to the first)

    With per_triangle, returns (metrics, (T,) int8 code): 0 no overlap, 1 shared only with
    copies (stacked), 2 damaged overlap (the review sheet tints them).
    """
    codes = np.zeros(len(corner_uv), np.int8)
    out = _overlap(corner_uv, islands, res, max_samples, groups, codes)
    return (out, codes) if per_triangle else out


def _overlap(corner_uv, islands, res, max_samples, groups, codes) -> dict:
    out = {
        "uv_overlap_frac": 0.0,
        "uv_damaged_overlap_frac": 0.0,
        "uv_cross_overlap_frac": 0.0,
        "uv_self_overlap_frac": 0.0,
        "uv_stacked_frac": 0.0,
        "stacked_islands": 0,
        "mirrored_islands": 0,
        "overlap_resolution": 0,
    }
    if not len(corner_uv):
        return out
    tri = np.asarray(corner_uv, dtype=np.float64)
    islands = np.asarray(islands, np.int64)
    groups = np.zeros(len(tri), np.int64) if groups is None else np.asarray(groups, np.int64)
    t, cell, res_used = _raster_cells(tri, res, max_samples)
    out["overlap_resolution"] = int(res_used)
    if not len(cell):
        return out
    signed = signed_uv_areas(tri)
    # pieces: (island, orientation); the texture of a piece is its island's
    _, piece = np.unique(islands * 2 + (signed < 0), return_inverse=True)
    piece = piece.reshape(-1)
    n_piece = int(piece.max()) + 1
    piece_island = np.zeros(n_piece, np.int64)
    piece_island[piece] = islands
    piece_sign = np.zeros(n_piece, np.int64)
    piece_sign[piece] = signed < 0
    piece_area = np.bincount(piece, weights=np.abs(signed), minlength=n_piece)
    width2 = (res_used + 2) ** 2
    gcell = groups[t] * width2 + cell  # cells of different textures never meet
    ucell, gidx = np.unique(gcell, return_inverse=True)
    gidx = gidx.reshape(-1)
    cover = np.bincount(gidx)
    n_cov = len(ucell)
    out["uv_overlap_frac"] = float((cover > 1).sum() / n_cov)
    if not (cover > 1).any():
        return out
    # a triangle repeated exactly (same texture, same UV corners) is a copy stacked on purpose,
    # even inside one piece (an island holding several layers of one part)
    dup, first = _duplicate_triangles(tri, groups)
    # (cell, piece) pairs of every sample: the footprints copies are recognised by
    ukey = np.unique(gidx * n_piece + piece[t])
    pc, pp = ukey // n_piece, ukey % n_piece
    size = np.bincount(pp, minlength=n_piece)  # cells per piece
    pieces_per_cell = np.bincount(pc, minlength=n_cov)
    # copies: pairs of pieces that share cells, by footprint IoU and area ratio
    parent = np.arange(n_piece)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    shared = pieces_per_cell[pc] > 1
    if shared.any():
        from scipy.sparse import csr_matrix

        m = csr_matrix((np.ones(int(shared.sum())), (pc[shared], pp[shared])), shape=(n_cov, n_piece))
        co = (m.T @ m).tocoo()
        sel = co.row < co.col
        for i, j, inter in zip(co.row[sel], co.col[sel], co.data[sel]):
            iou = inter / (size[i] + size[j] - inter)
            ratio = min(piece_area[i], piece_area[j]) / max(piece_area[i], piece_area[j], 1e-300)
            if iou >= COPY_MIN_IOU and ratio >= COPY_MIN_AREA_RATIO:
                ri, rj = find(i), find(j)
                if ri != rj:
                    parent[max(ri, rj)] = min(ri, rj)
    cls = np.array([find(i) for i in range(n_piece)], np.int64)
    members = cls != np.arange(n_piece)
    # an exact repeat is benign only within one copy class (layers of a part, its copies);
    # a slid copy realigned on a regular grid repeats other parts' triangles: that is damage
    dup &= cls[piece[first]] == cls[piece]
    # pieces mostly made of exact repeats count as stacked too; mirrored: opposite orientation
    n_tri = np.bincount(piece, minlength=n_piece)
    dup_frac = np.bincount(piece[dup], minlength=n_piece) / np.maximum(n_tri, 1)
    flipped = dup & ((signed < 0) != (signed[first] < 0))
    flip_frac = np.bincount(piece[flipped], minlength=n_piece) / np.maximum(np.bincount(piece[dup], minlength=n_piece), 1)
    by_repeat = ~members & (dup_frac >= 0.5)
    out["stacked_islands"] = int((members | by_repeat).sum())
    out["mirrored_islands"] = int((members & (piece_sign != piece_sign[cls])).sum() + (by_repeat & (flip_frac >= 0.5)).sum())
    # damage, from the samples of triangles that are not exact repeats: a piece covering a cell
    # twice (a fold), or pieces of two different copy classes
    keep = ~dup[t]
    ukey, mult = np.unique(gidx[keep] * n_piece + piece[t[keep]], return_counts=True)
    pc, pp = ukey // n_piece, ukey % n_piece
    fold = np.zeros(n_cov, bool)
    np.logical_or.at(fold, pc, mult > 1)
    ck = np.unique(pc * n_piece + cls[pp])
    classes_per_cell = np.bincount(ck // n_piece, minlength=n_cov)
    n_isl = int(piece_island.max()) + 1
    ik = np.unique(pc * n_isl + piece_island[pp])
    islands_per_cell = np.bincount(ik // n_isl, minlength=n_cov)
    multi_class = classes_per_cell > 1
    damaged = fold | multi_class
    cross = multi_class & (islands_per_cell > 1)
    out["uv_damaged_overlap_frac"] = float(damaged.sum() / n_cov)
    out["uv_cross_overlap_frac"] = float(cross.sum() / n_cov)
    out["uv_self_overlap_frac"] = float((damaged & ~cross).sum() / n_cov)
    out["uv_stacked_frac"] = float(((cover > 1) & ~damaged).sum() / n_cov)
    sample_code = np.where(damaged[gidx], 2, np.where(cover[gidx] > 1, 1, 0)).astype(np.int8)
    np.maximum.at(codes, t, sample_code)
    return out


def _duplicate_triangles(tri: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """tri (T, 3, 2) float64, groups (T,) -> (dup (T,) bool: a repeat of an earlier triangle of
    the same texture with the same UV corners in any order, first (T,) int64: index of the
    first occurrence). Corners are compared at 2^-20 of the UV extent."""
    lo = tri.reshape(-1, 2).min(0)
    span = float(np.max(tri.reshape(-1, 2).max(0) - lo)) or 1.0
    q = np.round((tri - lo) / span * (1 << 20)).astype(np.int64)
    corner = np.sort(q[..., 0] * ((1 << 21) + 1) + q[..., 1], axis=1)  # (T, 3), order-free
    _, first_idx, inv = np.unique(np.column_stack([groups, corner]), axis=0, return_index=True, return_inverse=True)
    first = first_idx[inv.reshape(-1)]
    return first != np.arange(len(tri)), first


def overlapping_uv(mesh: Mesh, cfg: FilterConfig, facts: MeshFacts | None = None) -> FilterResult:
    """Reject atlases where too much UV area is covered twice by damage: a chart folding over
    itself, or unrelated islands partly overlapping, within one texture. Copies stacked on
    purpose (identical parts, mirrored halves) are kept and counted (stacked_islands,
    mirrored_islands, uv_stacked_frac); `max_stacked_frac` < 1 rejects them too."""
    facts = facts or MeshFacts(mesh)
    use = facts.uv_valid & ~facts.uv_zero_area
    if mesh.has_uv and use.any():
        m = uv_overlap_metrics(
            mesh.corner_uv[use], facts.islands[use], cfg.overlap_resolution, cfg.overlap_max_samples,
            texture_groups(mesh)[use],
        )
    else:
        m = uv_overlap_metrics(np.zeros((0, 3, 2)), np.zeros(0, np.int64))
    bad = m["uv_damaged_overlap_frac"] > cfg.max_overlap_frac or m["uv_stacked_frac"] > cfg.max_stacked_frac
    if bad and not is_disabled(cfg, "overlapping_uv", "uv"):
        return FilterResult(False, "overlapping_uv", m)
    return FilterResult(True, OK, m)
