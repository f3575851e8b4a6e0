"""Where seams come from: `artist` (the mesh's own UV islands), `xatlas` (a baseline: xatlas's
chart boundaries), `auto` (none: the back end's distortion bound cuts the mesh by itself), a
seam file, or the model.

Every source ends as 3D segments (S, 2, 3) float64 in the mesh's frame, snapped onto the
user's mesh by `infer.backend.snap`. The `model` source runs on a decimated copy when the input is
over `remesh_faces` faces (the model was trained on <= 20K faces) and its seams are carried
back onto the original mesh by the same snapping, so the output keeps the user's topology.
The copy has no seams to keep (the model reads geometry only, and the seams do not exist
yet), so it is made by the fast shape-only simplifier
(`seam_extract.remesh.shape.simplify_shape`), not by the seam-preserving remesh that the data
engine needs.

    python -c "from seamgpt.infer.sources import seams_for; from seamgpt.seam_extract.procedural import uv_cube; \
print(seams_for(uv_cube(), 'artist').info)"
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seamgpt.infer.backend.cut import AUTO_SHARP_DEGREES, sharp_edges
from seamgpt.infer.backend.snap import MIN_CHART_AREA, SnapConfig, SnapResult, snap_model_segments, snap_segments
from seamgpt.seam_extract.mesh import Mesh

SOURCES = ("artist", "xatlas", "auto", "model")  # anything else is a seam file path
SELECT_RULES = ("atlas", "r")
# the sampling temperature of the seam sets drawn beside the greedy decode (`--samples N` at
# temperature 0): the preference pairs' (infer.pairs.PairSpec)
SELECT_TEMPERATURE = 1.0


@dataclass(frozen=True, kw_only=True)
class ModelOptions:
    """How the `model` source samples: the options of `train.generate.generate_seams` a user
    sets (`seamgpt infer/eval` flags, the API's keywords). `top_p`, `beam` and `min_length` None:
    the sampler's own defaults (`TOP_P_DEFAULT`, `BEAM_DEFAULT` when greedy, `MIN_LENGTH_DEFAULT`)."""

    r: float | None = None
    temperature: float = 0.0
    top_p: float | None = None
    n_samples: int = 1
    seed: int = 0
    on_mesh: bool = False
    max_tokens: int | None = None
    beam: int | None = None
    min_length: float | None = None
    device: str | None = None
    memory_mb: int = 0
    # with n_samples > 1, how one set is kept: "atlas", each is unwrapped by the back end as the
    # run is configured and the cheapest atlas kept (`infer.judge`); "r", the set whose length is
    # closest to R (no unwrap). With temperature 0 the first set is the greedy decode and the
    # others are sampled at SELECT_TEMPERATURE
    select: str = "atlas"
    # a chart the snapped seams enclose with less than this fraction of its part's area joins a
    # neighbour (`infer.backend.snap.absorb_specks`); 0: every chart kept as the seams make it
    min_chart_area: float = MIN_CHART_AREA

    def __post_init__(self) -> None:
        if not (0 <= self.min_chart_area < 1):
            raise ValueError(f"min_chart_area must be in [0, 1), got {self.min_chart_area}")
        if self.select not in SELECT_RULES:
            raise ValueError(f"select must be one of {SELECT_RULES}, got {self.select!r}")
        if self.n_samples < 1:
            raise ValueError(f"n_samples (--samples) must be >= 1, got {self.n_samples}")

    @property
    def by_atlas(self) -> bool:
        """Several seam sets, one kept by its atlas (`infer.judge.best_model_seams`)."""
        return self.n_samples > 1 and self.select == "atlas"

    @classmethod
    def from_mapping(cls, d: dict | None) -> "ModelOptions":
        from seamgpt.seam_extract.options import from_mapping

        return from_mapping(cls, d, "model options")

    def kwargs(self) -> dict:
        """The keyword arguments of generate_seams (the defaults it owns left out)."""
        kw = {f: getattr(self, f) for f in ("r", "temperature", "n_samples", "seed", "on_mesh", "max_tokens", "beam",
                                            "device", "memory_mb")}  # `select` is the caller's (infer.judge)
        own = {k: v for k, v in (("top_p", self.top_p), ("min_length", self.min_length)) if v is not None}
        return {**kw, **own}


@dataclass
class SeamInput:
    segments: np.ndarray  # (S, 2, 3) float64
    snap: SnapResult
    info: dict = field(default_factory=dict)
    given: np.ndarray | None = None  # (E,) bool the seams the bound keeps; None: all of the cut

    @property
    def cut(self) -> np.ndarray:
        return self.snap.cut


def artist_segments(mesh: Mesh) -> np.ndarray:
    from seamgpt.seam_extract.seams import seam_segments

    if not mesh.has_uv:
        raise ValueError(f"{mesh.source or 'mesh'}: has no UVs, so it has no artist seams "
                         "(use --seams auto to let the back end cut it, --seams xatlas for a baseline atlas, "
                         "--ckpt CHECKPOINT for the model's seams, or --seams FILE.ply)")
    return seam_segments(mesh)


def xatlas_atlas(mesh: Mesh) -> dict:
    """xatlas's own atlas of `mesh` (faces in input order).

    returns vmap (V',) int64 input vertex per atlas vertex, faces (F, 3) int64 into the atlas
    vertices, uv (V', 2) float64 in atlas texels (width x height), charts, and seams (E,) bool
    over mesh.topology.edges: where xatlas cut (its chart boundaries).
    """
    import xatlas

    from seamgpt.infer.backend.cut import seam_mask_from_split

    atlas = xatlas.Atlas()
    atlas.add_mesh(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32))
    atlas.generate()
    vmap, idx, uv = atlas[0]
    idx = idx.astype(np.int64)
    if idx.shape != mesh.faces.shape:
        raise ValueError(f"{mesh.source or 'mesh'}: xatlas returned {len(idx)} faces for {mesh.n_faces}")
    return {
        "vmap": vmap.astype(np.int64), "faces": idx, "uv": uv.astype(np.float64) * np.array([atlas.width, atlas.height]),
        "charts": int(atlas.chart_count), "seams": seam_mask_from_split(mesh.topology, idx),
    }


def file_segments(path: str | Path) -> np.ndarray:
    from seamgpt.seam_extract.segments import read_segments

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: seam file not found")
    seg = np.asarray(read_segments(path), np.float64)
    if seg.ndim != 3 or seg.shape[1:] != (2, 3):
        raise ValueError(f"{path}: expected (S, 2, 3) segments, got {seg.shape}")
    return seg


def model_checkpoint(ckpt: str | Path | None) -> str:
    """`ckpt`, or the package's shipped weights when none is given (train.shipped)."""
    if ckpt:
        return str(ckpt)
    from seamgpt.train.shipped import shipped_weights

    shipped = shipped_weights()
    if shipped is None:
        raise ValueError("the model's seams need --ckpt CHECKPOINT (this install has no shipped weights)")
    return str(shipped)


def model_mesh(mesh: Mesh, remesh_faces: int) -> tuple[Mesh, dict]:
    """The mesh the model reads: `mesh`, or a decimated copy when it is over `remesh_faces`."""
    info: dict = {"remeshed": False}
    if mesh.n_faces <= remesh_faces:
        return mesh, info
    from seamgpt.seam_extract.remesh.shape import simplify_shape

    t = time.perf_counter()
    work = simplify_shape(mesh, remesh_faces)
    info.update(remeshed=True, remesh_faces=work.n_faces, remesh_seconds=time.perf_counter() - t,
                remesh_backend=work.stats["remesh_backend"], remesh_clustered_faces=work.stats.get("remesh_clustered_faces"))
    return work, info


def model_segments(mesh: Mesh, ckpt: str | Path | None, remesh_faces: int = 20000, **generate_kwargs) -> tuple[np.ndarray, dict]:
    """Seams generated by the model (train.generate), on a decimated copy when the mesh is big;
    `ckpt` None: the shipped weights (unless a preloaded `model` is passed)."""
    if generate_kwargs.get("model") is None:
        ckpt = model_checkpoint(ckpt)
    from seamgpt.train.generate import generate_seams

    work, info = model_mesh(mesh, remesh_faces)
    segments, gen_info = generate_seams(work, ckpt, **generate_kwargs)
    info.update(gen_info)
    return np.asarray(segments, np.float64).reshape(-1, 2, 3), info


def model_seam_sets(mesh: Mesh, ckpt: str | Path | None, **generate_kwargs) -> tuple[list[np.ndarray], dict]:
    """`n_samples` seam sets of the model for `mesh` as it is (the caller decimates a big one,
    `model_mesh`): at temperature 0 the greedy decode first, then n_samples - 1 sets sampled at
    SELECT_TEMPERATURE (beam 1); at a temperature above 0, all sampled at it. returns (the sets,
    info; info["samples"] one entry per set, in order)."""
    if generate_kwargs.get("model") is None:
        ckpt = model_checkpoint(ckpt)
    from seamgpt.train.generate import generate_seam_sets

    gen = dict(generate_kwargs)
    n = int(gen.pop("n_samples", 1))
    if gen.get("temperature", 0.0) == 0 and n > 1:
        first, info = generate_seam_sets(mesh, ckpt, **gen, n_samples=1)
        rest, info1 = generate_seam_sets(mesh, ckpt, **{**gen, "temperature": SELECT_TEMPERATURE, "beam": 1}, n_samples=n - 1)
        sets = first + rest
        info.update(samples=info["samples"] + info1["samples"], sampled_temperature=SELECT_TEMPERATURE,
                    generation_seconds=info["generation_seconds"] + info1["generation_seconds"])
    else:
        sets, info = generate_seam_sets(mesh, ckpt, **gen, n_samples=n)
    return [np.asarray(x, np.float64).reshape(-1, 2, 3) for x in sets], info


def seams_for(mesh: Mesh, source: str, *, ckpt: str | Path | None = None, snap: SnapConfig = SnapConfig(),
              min_chart_area: float = MIN_CHART_AREA, **generate_kwargs) -> SeamInput:
    """Segments from `source` ('artist', 'xatlas', 'auto', 'model' or a file path) and their cut set on `mesh`.

    The model's seams have their specks joined to a neighbour (`min_chart_area`,
    `infer.backend.snap.absorb_specks`); the artist's and a file's are snapped as they are.

    `auto` is the mesh's sharp edges as proposals only (`given` all False): the bound cuts and
    merges the rest.
    `xatlas` is already a cut set over mesh.topology.edges (the `xatlas-seams` row of `seamgpt
    eval`): its segments are those edges and nothing is snapped."""
    if mesh.n_faces == 0:
        raise ValueError(f"{mesh.source or 'mesh'}: mesh has no faces")
    t = time.perf_counter()
    info: dict = {"source": source}
    if source == "xatlas":
        atlas = xatlas_atlas(mesh)
        cut = atlas["seams"]
        seg = mesh.vertices[mesh.topology.edges[cut]]
        info.update(xatlas_charts=atlas["charts"], seconds_source=time.perf_counter() - t, seconds_snap=0.0)
        n = int(cut.sum())
        return SeamInput(seg, SnapResult(cut, n, n, 0, 0, 0, 0, 0.0), info)
    if source == "auto":
        cut = sharp_edges(mesh)
        n = int(cut.sum())
        info.update(sharp_edges=n, sharp_degrees=AUTO_SHARP_DEGREES, seconds_source=time.perf_counter() - t, seconds_snap=0.0)
        seg = mesh.vertices[mesh.topology.edges[cut]]
        return SeamInput(seg, SnapResult(cut, n, n, 0, 0, 0, 0, 0.0), info, given=np.zeros_like(cut))
    if source == "artist":
        seg, name = artist_segments(mesh), f"{mesh.source}: artist seams"
    elif source == "model":
        seg, gen = model_segments(mesh, ckpt, **generate_kwargs)
        info.update(gen)
        name = "model seams"
    else:
        seg, name = file_segments(source), str(source)
    info["seconds_source"] = time.perf_counter() - t
    t = time.perf_counter()
    if source == "model":
        res = snap_model_segments(mesh, seg, snap, name=name, min_chart_area=min_chart_area)
    else:
        res = snap_segments(mesh, seg, snap, name=name)
    info["seconds_snap"] = time.perf_counter() - t
    return SeamInput(seg, res, info)
