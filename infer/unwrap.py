"""The unwrap back end: cut set -> cut -> disk charts -> flatten -> pack.

    python -m infer.unwrap                       # CPU smoke run on the procedural meshes
    python -c "from infer.unwrap import unwrap; from seam_extract.procedural import uv_torus; \
print(unwrap(uv_torus()).summary())"

`unwrap(mesh, cut)` keeps the input's faces, in order, and splits vertices only where the
atlas needs it; no flipped or NaN UV leaves it (checked at the end, an UnwrapError
otherwise, also under `python -O`: that would be a bug, not bad input).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order

from infer.cut import orientation_cuts, seam_mask_from_split
from infer.disk import KINDS, Chart, charts_from_cut, ensure_disks
from infer.flatten import FlattenConfig, flatten_chart, flatten_charts, is_valid
from infer.metrics import DistortionStats, distortion
from infer.pack import PackConfig, pack_charts
from seam_extract.geometry import signed_uv_areas
from seam_extract.mesh import Mesh, edge_topology


class UnwrapError(RuntimeError):
    """A product invariant broken (a face lost, a flipped or NaN UV): raised, never an `assert`
    that `python -O` would remove."""


@dataclass(frozen=True)
class UnwrapConfig:
    flatten: FlattenConfig = field(default_factory=FlattenConfig)
    pack: PackConfig = field(default_factory=PackConfig)
    cut_orientation: bool = True  # cut where neighbouring faces disagree on winding
    max_splits: int = 8  # halving rounds for a chart that no flattener gets flip-free

    def __post_init__(self) -> None:
        if not isinstance(self.flatten, FlattenConfig) or not isinstance(self.pack, PackConfig):
            raise ValueError("flatten and pack must be FlattenConfig and PackConfig")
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
    _distortion: DistortionStats | None = field(default=None, repr=False)

    @property
    def distortion(self) -> DistortionStats:
        """The metric of infer.metrics, measured on first use: the unwrap itself never needs it,
        so its time is not part of the unwrap's (bench_unwrap times both back ends without metrics)."""
        if self._distortion is None:
            self._distortion = distortion(self.vertices, self.faces, self.uv[self.faces])
        return self._distortion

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
        from infer.blender import blender_flatten_charts

        uvs = blender_flatten_charts(vertices, charts)
        bad = [i for i, (c, u) in enumerate(zip(charts, uvs)) if not is_valid(u, c.faces)]
        # charts Blender flips fall back to our own chain
        fallback = FlattenConfig()
        for i in bad:
            uvs[i] = flatten_chart(vertices[charts[i].parent], charts[i].faces, fallback)
        extra["blender_fallback"] = len(bad)
    else:
        uvs = flatten_charts([(vertices[c.parent], c.faces) for c in charts], config.flatten)
    good_c, good_u = [], []
    failed = []
    for c, u in zip(charts, uvs):
        (good_c if u is not None else failed).append(c)
        if u is not None:
            good_u.append(u)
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
    if failed:
        # last resort, single triangles always flatten (loader dropped the degenerate ones)
        for c in failed:
            for i in range(len(c.faces)):
                f = c.faces[i]
                used, local = np.unique(f, return_inverse=True)
                one = Chart(c.face_ids[i : i + 1], local.reshape(1, 3), c.parent[used])
                u = flatten_chart(vertices[one.parent], one.faces)
                if u is None:  # a zero-area triangle: give it a tiny right triangle
                    u = np.array([[0.0, 0.0], [1e-6, 0.0], [0.0, 1e-6]])[np.argsort(local)]
                    if signed_uv_areas(u[one.faces])[0] <= 0:
                        u = u[:, ::-1].copy()
                good_c.append(one)
                good_u.append(u)
            extra["fallback"]["cuts"] += 1
    return good_c, good_u


def unwrap(mesh: Mesh, cut: np.ndarray | None = None, config: UnwrapConfig = UnwrapConfig()) -> UnwrapResult:
    """Cut `mesh` along `cut (E,) bool` (over mesh.topology.edges), make disks, flatten, pack."""
    if mesh.n_faces == 0:
        raise ValueError(f"{mesh.source or 'mesh'}: mesh has no faces")
    topo = mesh.topology
    cut = np.zeros(len(topo.edges), bool) if cut is None else np.asarray(cut, bool).copy()
    if cut.shape != (len(topo.edges),):
        raise ValueError(f"cut must be ({len(topo.edges)},) bool over the mesh's edges, got {cut.shape}")
    timings = {}
    extra = {k: {"cuts": 0, "edges": 0} for k in KINDS}

    t = time.perf_counter()
    if config.cut_orientation:
        bad = orientation_cuts(mesh.faces, topo) & ~cut
        extra["orientation"]["edges"] = int(bad.sum())
        extra["orientation"]["cuts"] = int(bad.sum())
        cut |= bad
    charts = charts_from_cut(mesh.vertices, mesh.faces, cut, topology=topo)
    n_input_charts = len(charts)
    timings["cut"] = time.perf_counter() - t

    t = time.perf_counter()
    charts, more = ensure_disks(charts, mesh.vertices)
    for k, v in more.items():
        extra[k]["cuts"] += v["cuts"]
        extra[k]["edges"] += v["edges"]
    timings["disk"] = time.perf_counter() - t

    t = time.perf_counter()
    charts, uvs = _flatten_all(charts, mesh.vertices, config, extra)
    timings["flatten"] = time.perf_counter() - t

    t = time.perf_counter()
    # positions: only the packers' common signature (none of them reads them)
    packed, packer = pack_charts(None, uvs, [c.faces for c in charts], config.pack)
    timings["pack"] = time.perf_counter() - t

    # assemble: faces keep their input order, each chart's vertices become output vertices
    covered = np.concatenate([c.face_ids for c in charts])
    if len(covered) != mesh.n_faces or len(np.unique(covered)) != mesh.n_faces:
        raise UnwrapError(f"{mesh.source or 'mesh'}: unwrap lost or duplicated a face ({len(np.unique(covered))} of {mesh.n_faces} faces in {len(covered)} chart faces)")
    nf = np.array([len(c.face_ids) for c in charts])
    offs = np.cumsum([0] + [len(c.parent) for c in charts])
    faces = np.zeros_like(mesh.faces)
    chart = np.zeros(mesh.n_faces, np.int64)
    faces[covered] = np.concatenate([c.faces for c in charts]) + np.repeat(offs[:-1], nf)[:, None]
    chart[covered] = np.repeat(np.arange(len(charts)), nf)
    parent = np.concatenate([c.parent for c in charts])
    uv = np.concatenate(packed)
    vertices = mesh.vertices[parent]
    if not np.isfinite(uv).all() or not (signed_uv_areas(uv[faces]) > 0).all():
        raise UnwrapError(f"{mesh.source or 'mesh'}: unwrap produced {int((~np.isfinite(uv)).any(1).sum())} NaN UVs and "
                          f"{int((signed_uv_areas(uv[faces]) <= 0).sum())} flipped or degenerate faces; nothing written")
    seams = seam_mask_from_split(topo, faces)
    e = topo.edges[seams]
    seam_length = float(np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1).sum())
    extra["input_charts"] = n_input_charts
    return UnwrapResult(
        vertices=vertices, faces=faces, uv=uv, parent=parent, chart=chart, seams=seams,
        n_charts=len(charts), seam_length=seam_length, extra_cuts=extra,
        timings={k: round(v, 4) for k, v in timings.items()}, packer=packer,
    )


if __name__ == "__main__":
    from seam_extract.procedural import PROCEDURAL
    from seam_extract.seams import seam_edge_mask

    for name, make in PROCEDURAL.items():
        m = make()
        r = unwrap(m, seam_edge_mask(m))
        print(name, r.summary())
