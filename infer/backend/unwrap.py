"""The unwrap back end: cut set -> cut -> disk charts -> flatten -> pack.

    python -m seamgpt.infer.backend.unwrap                       # CPU smoke run on the procedural meshes
    python -c "from seamgpt.infer.backend.unwrap import unwrap; from seamgpt.seam_extract.procedural import uv_torus; \
print(unwrap(uv_torus()).summary())"

`unwrap(mesh, cut)` keeps the input's faces, in order, and splits vertices only where the
atlas needs it; no flipped or NaN UV leaves it (checked at the end, an UnwrapError
otherwise, also under `python -O`: that would be a bug, not bad input).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order

from seamgpt.infer.backend.bound import BoundConfig, bound_charts
from seamgpt.infer.backend.cut import orientation_cuts, seam_mask_from_split, sharp_edges
from seamgpt.infer.backend.disk import KINDS, Chart, charts_from_cut, ensure_disks
from seamgpt.infer.backend.flatten import FlattenConfig, flatten_chart, flatten_charts, is_valid
from seamgpt.infer.backend.metrics import DistortionStats, chart_distortion, distortion
from seamgpt.infer.backend.pack import PackConfig, pack_charts
from seamgpt.seam_extract.geometry import signed_uv_areas, triangle_areas
from seamgpt.seam_extract.mesh import EdgeTopology, Mesh, edge_topology


class UnwrapError(RuntimeError):
    """A product invariant broken (a face lost, a flipped or NaN UV): raised, never an `assert`
    that `python -O` would remove."""


@dataclass(frozen=True)
class UnwrapConfig:
    flatten: FlattenConfig = field(default_factory=FlattenConfig)
    pack: PackConfig = field(default_factory=PackConfig)
    bound: BoundConfig = field(default_factory=BoundConfig)
    cut_orientation: bool = True  # cut where neighbouring faces disagree on winding
    max_splits: int = 8  # halving rounds for a chart that no flattener gets flip-free

    def __post_init__(self) -> None:
        if not isinstance(self.flatten, FlattenConfig) or not isinstance(self.pack, PackConfig) \
                or not isinstance(self.bound, BoundConfig):
            raise ValueError("flatten, pack and bound must be FlattenConfig, PackConfig and BoundConfig")
        if not (0 <= self.max_splits <= 64):
            raise ValueError(f"max_splits must be in [0, 64], got {self.max_splits}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class UnwrapResult:
    """The unwrapped mesh.

    vertices  : (V', 3) float64  input vertices, split along the cut
    faces     : (F, 3) int64     the input's faces in order, into vertices
    uv        : (V', 2) float64  packed into [0, 1]^2
    parent    : (V',) int64      input vertex of each output vertex
    chart     : (F,) int64       chart id per face
    seams     : (E,) bool        over the input's edges: where the atlas is cut
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    parent: np.ndarray
    chart: np.ndarray
    seams: np.ndarray
    n_charts: int
    seam_length: float
    extra_cuts: dict
    timings: dict
    packer: str
    bound: dict = field(default_factory=dict)  # max_distortion, split cuts, merges
    _distortion: DistortionStats | None = field(default=None, repr=False)
    _charts: np.ndarray | None = field(default=None, repr=False)

    @property
    def distortion(self) -> DistortionStats:
        """The metric of infer.backend.metrics, measured on first use: the unwrap itself never needs it,
        so its time is not part of the unwrap's (bench_unwrap times both back ends without metrics)."""
        if self._distortion is None:
            self._distortion = distortion(self.vertices, self.faces, self.uv[self.faces])
        return self._distortion

    @property
    def chart_distortion(self) -> np.ndarray:
        """(C,) the bound's metric per chart (`infer.backend.metrics.chart_distortion`), on first use."""
        if self._charts is None:
            self._charts = chart_distortion(self.vertices, self.faces, self.uv[self.faces], self.chart, self.n_charts)[0]
        return self._charts

    @property
    def worst_chart(self) -> float:
        """The largest per-chart figure: within max_distortion when the bound is on."""
        c = self.chart_distortion
        return float(np.nanmax(c)) if np.isfinite(c).any() else 0.0

    @property
    def metrics(self) -> dict:
        """`infer.backend.metrics.atlas_metrics` of the UVs as written (float32)."""
        from seamgpt.infer.backend.metrics import atlas_metrics

        return atlas_metrics(self.vertices, self.faces, self.corner_uv, self.chart)

    @property
    def corner_uv(self) -> np.ndarray:
        """(F, 3, 2) float32."""
        return self.uv[self.faces].astype(np.float32)

    def summary(self) -> dict:
        return {
            "charts": self.n_charts,
            "seam_length": self.seam_length,
            "extra_cuts": self.extra_cuts,
            "distortion": self.distortion.to_dict(),
            "worst_chart": self.worst_chart,
            "bound": self.bound,
            "timings": self.timings,
            "packer": self.packer,
        }


def _halve(ch: Chart) -> np.ndarray:
    """(E,) bool over the chart's edges: a cut between the first and second half of its faces
    in breadth-first order (both halves stay mostly connected)."""
    topo = edge_topology(ch.faces)
    e, fa, fb = topo.manifold_pairs()
    m = len(ch.faces)
    g = coo_matrix((np.ones(len(e), np.int8), (fa, fb)), shape=(m, m))
    order = breadth_first_order(g, 0, directed=False, return_predecessors=False)
    side = np.ones(m, bool)
    side[order[: max(1, len(order) // 2)]] = False
    cut = np.zeros(len(topo.edges), bool)
    cut[e] = side[fa] != side[fb]
    if not cut.any():
        cut = topo.face_count == 2
    return cut


def _flatten_all(charts: list[Chart], vertices: np.ndarray, config: UnwrapConfig, extra: dict) -> tuple[list[Chart], list[np.ndarray]]:
    if config.flatten.method == "blender":
        from seamgpt.infer.backend.blender import blender_flatten_charts

        uvs = blender_flatten_charts(vertices, charts)
        bad = [i for i, (c, u) in enumerate(zip(charts, uvs)) if not is_valid(u, c.faces)]
        # charts Blender flips fall back to our own chain
        fallback = FlattenConfig()
        for i in bad:
            uvs[i] = flatten_chart(vertices[charts[i].parent], charts[i].faces, fallback)
        extra["blender_fallback"] = len(bad)
    else:
        uvs = flatten_charts([(vertices[c.parent], c.faces) for c in charts], config.flatten)
    good_c = [c for c, u in zip(charts, uvs) if u is not None]
    good_u = [u for u in uvs if u is not None]
    more_c, more_u = _fallback_pieces([c for c, u in zip(charts, uvs) if u is None], vertices, config, extra)
    return good_c + more_c, good_u + more_u


def _fallback_pieces(failed: list[Chart], vertices: np.ndarray, config: UnwrapConfig, extra: dict) -> tuple[list[Chart], list[np.ndarray]]:
    """Charts that no flattener got flip-free: halved up to `max_splits` times, then single triangles."""
    good_c, good_u = [], []
    for _ in range(config.max_splits):
        if not failed:
            break
        pieces = []
        for c in failed:
            cut = _halve(c)
            extra["split"]["cuts"] += 1
            extra["split"]["edges"] += int(cut.sum())
            pieces.extend(charts_from_cut(vertices, c.faces, cut, c.face_ids, c.parent))
        disks, more = ensure_disks(pieces, vertices)
        for k, v in more.items():
            extra[k]["cuts"] += v["cuts"]
            extra[k]["edges"] += v["edges"]
        failed = []
        cfg = config.flatten if config.flatten.method != "blender" else FlattenConfig()
        for c, u in zip(disks, flatten_charts([(vertices[c.parent], c.faces) for c in disks], cfg)):
            if u is None:
                failed.append(c)
            else:
                good_c.append(c)
                good_u.append(u)
    for c in failed:
        for i in range(len(c.faces)):
            one, u = _single(c, i, vertices)
            good_c.append(one)
            good_u.append(u)
        extra["fallback"]["cuts"] += 1
    return good_c, good_u


def _single(c: Chart, i: int, vertices: np.ndarray, min_leg: float = 0.0) -> tuple[Chart, np.ndarray]:
    """Face i of chart c as a chart of its own, flattened (a right triangle of its area, legs at
    least `min_leg`, where its own shape does not flatten or is too thin)."""
    f = c.faces[i]
    used, local = np.unique(f, return_inverse=True)
    one = Chart(c.face_ids[i : i + 1], local.reshape(1, 3), c.parent[used], True)
    u = flatten_chart(vertices[one.parent], one.faces) if min_leg == 0 else None
    if u is None:
        area = float(triangle_areas(vertices[one.parent][one.faces])[0])
        leg = max(np.sqrt(2 * area), min_leg, 1e-6)
        u = np.zeros((3, 2))
        u[one.faces[0]] = [[0.0, 0.0], [leg, 0.0], [0.0, leg]]
    return one, u


def _assemble(mesh: Mesh, charts: list[Chart], packed: list[np.ndarray]):
    """(faces (F, 3) into the output vertices, chart (F,), parent (V',), uv (V', 2)), faces in input order."""
    covered = np.concatenate([c.face_ids for c in charts])
    if len(covered) != mesh.n_faces or len(np.unique(covered)) != mesh.n_faces:
        raise UnwrapError(f"{mesh.source or 'mesh'}: unwrap lost or duplicated a face ({len(np.unique(covered))} of {mesh.n_faces} faces in {len(covered)} chart faces)")
    nf = np.array([len(c.face_ids) for c in charts])
    offs = np.cumsum([0] + [len(c.parent) for c in charts])
    faces = np.zeros_like(mesh.faces)
    chart = np.zeros(mesh.n_faces, np.int64)
    faces[covered] = np.concatenate([c.faces for c in charts]) + np.repeat(offs[:-1], nf)[:, None]
    chart[covered] = np.repeat(np.arange(len(charts)), nf)
    return faces, chart, np.concatenate([c.parent for c in charts]), np.concatenate(packed)


DETACH_ROUNDS = 6
SQUEEZED_AREA = 1e-12  # a face's UV area over the atlas's below which float32 may write it flat


def written_areas(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) signed UV areas of the faces as written (float32 UVs, as in the GLB and OBJ)."""
    return signed_uv_areas(uv.astype(np.float32).astype(np.float64)[faces])


def _detach_thin(charts: list[Chart], uvs: list[np.ndarray], bad_faces: set, vertices: np.ndarray,
                 min_leg: float) -> tuple[list[Chart], list[np.ndarray], int]:
    """Faces that pack to a non-positive float32 area (slivers, or faces a flattener squeezed to
    nothing) leave their charts as single-face charts of at least `min_leg` (chart units); the
    rest of each chart keeps its flip-free UVs."""
    out_c, out_u, n = [], [], 0
    for c, u in zip(charts, uvs):
        hit = np.isin(c.face_ids, list(bad_faces))
        if not hit.any():
            out_c.append(c)
            out_u.append(u)
            continue
        for i in np.flatnonzero(hit):
            one, uu = _single(c, int(i), vertices, min_leg)
            out_c.append(one)
            out_u.append(uu)
            n += 1
        keep = ~hit
        if keep.any():
            used, local = np.unique(c.faces[keep], return_inverse=True)
            out_c.append(Chart(c.face_ids[keep], local.reshape(-1, 3), c.parent[used]))
            out_u.append(u[used])
    return out_c, out_u, n


def _face_neighbours(topo: EdgeTopology, n_faces: int) -> np.ndarray:
    """(F, 3) int64 the face across each corner edge (manifold edges), -1 where none."""
    nb = np.full((n_faces, 3), -1, np.int64)
    e, fa, fb = topo.manifold_pairs()
    ca = np.argmax(topo.face_edges[fa] == e[:, None], axis=1)
    cb = np.argmax(topo.face_edges[fb] == e[:, None], axis=1)
    nb[fa, ca] = fb
    nb[fb, cb] = fa
    return nb


def coarse_charts(mesh: Mesh, cut: np.ndarray, config: UnwrapConfig) -> tuple[np.ndarray, int]:
    """The charts of a big mesh decided on a copy decimated to `bound.coarse_faces` faces: the
    copy is unwrapped with the bound (auto's sharp edges as proposals), each face of the mesh
    takes the chart of the copy's face nearest its centroid, the labels are smoothed over face
    neighbours (3 majority rounds), and pieces under 0.1% of the faces join a neighbour.
    returns (cut (E,) bool: the label boundaries and `cut`'s edges inside no chart...; the copy's faces)
    """
    from scipy.spatial import cKDTree

    from seamgpt.seam_extract.remesh.shape import simplify_shape

    bound = config.bound
    small = simplify_shape(mesh, bound.coarse_faces)
    # no partial merges on the copy: a slit (a seam inside one chart) does not survive the labels' transfer
    r = unwrap(small, sharp_edges(small), replace(config, bound=replace(bound, coarse_above=0, partial_merge=False)),
               given=np.zeros(len(small.topology.edges), bool))
    cen_small = small.vertices[small.faces].mean(1)
    cen = mesh.vertices[mesh.faces].mean(1)
    _, near = cKDTree(cen_small).query(cen, workers=1)
    label = r.chart[near]
    topo = mesh.topology
    nb = _face_neighbours(topo, mesh.n_faces)
    for _ in range(3):
        lab_nb = np.where(nb >= 0, label[np.maximum(nb, 0)], -1)
        a, b, c = lab_nb[:, 0], lab_nb[:, 1], lab_nb[:, 2]
        vote = np.where((a >= 0) & ((a == b) | (a == c)), a, np.where((b >= 0) & (b == c), b, label))
        label = vote
    # pieces: same label across a manifold edge; small pieces join their most common neighbour
    from scipy.sparse.csgraph import connected_components

    e, fa, fb = topo.manifold_pairs()
    for _ in range(8):
        same = label[fa] == label[fb]
        g = coo_matrix((np.ones(int(same.sum()), np.int8), (fa[same], fb[same])), shape=(mesh.n_faces,) * 2)
        _, comp = connected_components(g, directed=False)
        size = np.bincount(comp)
        tiny = size[comp] < max(8, mesh.n_faces // 1000)
        if not tiny.any():
            break
        # a face of a tiny piece takes the label of its neighbour in the largest other piece,
        # if that piece is larger than its own (so two tiny neighbours never swap labels)
        nb_ok = nb >= 0
        nb_comp = comp[np.maximum(nb, 0)]
        nb_size = np.where(nb_ok & (nb_comp != comp[:, None]), size[nb_comp], 0)
        k = np.argmax(nb_size, axis=1)
        best = nb_size[np.arange(mesh.n_faces), k]
        change = tiny & (best > size[comp])
        if not change.any():
            break
        label = np.where(change, label[np.maximum(nb[np.arange(mesh.n_faces), k], 0)], label)
    same = label[fa] == label[fb]
    g = coo_matrix((np.ones(int(same.sum()), np.int8), (fa[same], fb[same])), shape=(mesh.n_faces,) * 2)
    _, comp = connected_components(g, directed=False)
    out = np.zeros(len(topo.edges), bool)
    out[e] = comp[fa] != comp[fb]
    return out, small.n_faces


def unwrap(mesh: Mesh, cut: np.ndarray | None = None, config: UnwrapConfig = UnwrapConfig(),
           given: np.ndarray | None = None) -> UnwrapResult:
    """Cut `mesh` along `cut (E,) bool` (over mesh.topology.edges), make disks, flatten, bound the
    distortion, pack.

    given : (E,) bool, the seams the bound must keep (never merged away); None: all of `cut`
    (the user's or the model's seams); all False for `--seams auto`, whose cuts are proposals.
    """
    name = mesh.source or "mesh"
    if mesh.n_faces == 0:
        raise ValueError(f"{name}: mesh has no faces")
    topo = mesh.topology
    cut = np.zeros(len(topo.edges), bool) if cut is None else np.asarray(cut, bool).copy()
    if cut.shape != (len(topo.edges),):
        raise ValueError(f"cut must be ({len(topo.edges)},) bool over the mesh's edges, got {cut.shape}")
    given = cut.copy() if given is None else np.asarray(given, bool) & cut
    if given.shape != cut.shape:
        raise ValueError(f"given must be ({len(topo.edges)},) bool over the mesh's edges, got {given.shape}")
    timings = {}
    extra = {k: {"cuts": 0, "edges": 0} for k in KINDS}
    bound = config.bound if config.flatten.method != "blender" else BoundConfig(max_distortion=0.0)
    info = {"max_distortion": bound.max_distortion, "merges": 0}
    if bound.on and bound.coarse_above and mesh.n_faces > bound.coarse_above and not given.any():
        # nothing to keep and a big mesh: decide the charts on a decimated copy, carry them over
        # (`coarse_charts`), and only check and flatten at full resolution (no merge rounds there)
        t = time.perf_counter()
        cut, info["coarse_faces"] = coarse_charts(mesh, cut, config)
        bound = replace(bound, merge=False)
        timings["coarse"] = time.perf_counter() - t
    elif bound.on and bound.sharp_proposals:
        cut |= sharp_edges(mesh)  # proposals: `given` stays as it is

    t = time.perf_counter()
    if config.cut_orientation:
        bad = orientation_cuts(mesh.faces, topo) & ~cut
        extra["orientation"]["edges"] = int(bad.sum())
        extra["orientation"]["cuts"] = int(bad.sum())
        cut |= bad
        given = given | bad  # a union across them cannot be oriented
    charts = charts_from_cut(mesh.vertices, mesh.faces, cut, topology=topo)
    n_input_charts = len(charts)
    timings["cut"] = time.perf_counter() - t

    t = time.perf_counter()
    # with the bound off nothing splits a chart after this: a closed one is opened along a tree
    # through its cones, not slit along one path (a box: a net, not a bag)
    charts, more = ensure_disks(charts, mesh.vertices, closed_cut="sweep" if bound.on else "cones")
    for k, v in more.items():
        extra[k]["cuts"] += v["cuts"]
        extra[k]["edges"] += v["edges"]
    timings["disk"] = time.perf_counter() - t

    t = time.perf_counter()
    if bound.on:
        keep = given | (topo.face_count != 2)
        charts, uvs, more_info = bound_charts(mesh.vertices, mesh.faces, topo, keep, charts, bound, config.flatten, extra)
        info.update(more_info)
        failed = [c for c, u in zip(charts, uvs) if u is None]
        charts, uvs = [c for c, u in zip(charts, uvs) if u is not None], [u for u in uvs if u is not None]
        more_c, more_u = _fallback_pieces(failed, mesh.vertices, config, extra)
        charts, uvs = charts + more_c, uvs + more_u
        timings["flatten"] = time.perf_counter() - t
    else:
        charts, uvs = _flatten_all(charts, mesh.vertices, config, extra)
        timings["flatten"] = time.perf_counter() - t

    t = time.perf_counter()
    # positions: only the packers' common signature (none of them reads them)
    packed, packer = pack_charts(None, uvs, [c.faces for c in charts], config.pack)
    faces, chart, parent, uv = _assemble(mesh, charts, packed)
    # what leaves is float32: a face whose written UV area is not positive (a sliver, or a face
    # squeezed to nothing), or within a factor 1e12 of the atlas's area of it (a repack moves such
    # faces across zero), leaves its chart as a face of its own, of a size float32 keeps, and the
    # atlas is packed again
    detached = 0
    for _ in range(DETACH_ROUNDS):
        a64 = np.abs(signed_uv_areas(uv[faces]))
        bad = (~(written_areas(uv, faces) > 0) | ~np.isfinite(uv[faces]).all(axis=(1, 2))
               | (a64 <= SQUEEZED_AREA * max(float(np.nansum(a64)), 1e-300)))
        if not bad.any():
            break
        side = max(float(np.sqrt(sum(float(np.abs(signed_uv_areas(u[c.faces])).sum()) for c, u in zip(charts, uvs)))), 1e-300)
        charts, uvs, n = _detach_thin(charts, uvs, set(np.flatnonzero(bad).tolist()), mesh.vertices, 2e-4 * side)
        detached += n
        packed, packer = pack_charts(None, uvs, [c.faces for c in charts], config.pack)
        faces, chart, parent, uv = _assemble(mesh, charts, packed)
    timings["pack"] = time.perf_counter() - t
    extra["detached"] = detached
    vertices = mesh.vertices[parent]
    area = written_areas(uv, faces)
    if not np.isfinite(uv).all() or not (area > 0).all():
        raise UnwrapError(f"{name}: {int((~np.isfinite(uv)).any(1).sum())} NaN UVs and {int((area <= 0).sum())} "
                          "flipped or degenerate faces (float32, as written) after the unwrap; nothing written")
    seams = seam_mask_from_split(topo, faces)
    e = topo.edges[seams]
    seam_length = float(np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1).sum())
    extra["input_charts"] = n_input_charts
    return UnwrapResult(
        vertices=vertices, faces=faces, uv=uv, parent=parent, chart=chart, seams=seams,
        n_charts=len(charts), seam_length=seam_length, extra_cuts=extra,
        timings={k: round(v, 4) for k, v in timings.items()}, packer=packer, bound=info,
    )


if __name__ == "__main__":
    from seamgpt.seam_extract.procedural import PROCEDURAL
    from seamgpt.seam_extract.seams import seam_edge_mask

    for name, make in PROCEDURAL.items():
        m = make()
        r = unwrap(m, seam_edge_mask(m))
        print(name, r.summary())
