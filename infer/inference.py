"""`seamgpt infer`: one mesh in, a mesh with a packed UV atlas out, with seams, report, previews.

    seamgpt infer ../shared/meshes/fam/common3d/spot.obj --seams artist -o spot_uv.glb
    seamgpt infer mesh.glb --seams seams.ply -o out.glb --flattener lscm --margin 0.01
    seamgpt infer mesh.glb --seams model --ckpt runs/ckpt -o out.glb --r 0.2 --samples 4
    # CPU smoke run (a second): python -m seamgpt.infer.inference

In Python: `unwrap_mesh(mesh, InferOptions(...).config(seams))` -> `Atlas` (nothing written),
`Atlas.save(OUT)` writes the files below; `seamgpt.unwrap` (seamgpt/api.py) wraps both.

Writes OUT.glb and OUT.obj (mesh with UVs), OUT_seams.ply (the atlas seams as line
geometry), OUT.json (charts, seam length, extra cuts, distortion, timings per stage),
OUT_uv.png (the layout), OUT_views.png (the mesh with its seams from four views) and OUT.html
(the web viewer, `infer.outputs.viewer`: checker, distortion colouring, seams, UV layout; one button
per seam source: this one, each --compare source and the input's own UVs when it has them).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seamgpt.infer.backend.snap import MIN_CHART_AREA, SnapConfig
from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap
from seamgpt.infer.outputs.export import write_json, write_uv_mesh
from seamgpt.infer.sources import SOURCES, ModelOptions, seams_for
from seamgpt.seam_extract.mesh import Mesh


@dataclass(frozen=True)
class InferConfig:
    seams: str = "artist"  # artist | auto | xatlas | model | path to a seam file (.ply / .obj)
    ckpt: str | None = None
    unwrap: UnwrapConfig = field(default_factory=UnwrapConfig)
    snap: SnapConfig = field(default_factory=SnapConfig)
    previews: bool = True
    html: bool = True  # OUT.html, the self-contained web viewer
    compare: tuple[str, ...] = ()  # more seam sources unwrapped for the viewer's toggle (and the report)
    weld_tol: float = 1e-7
    remesh_faces: int = 20000  # the model source runs on a decimated copy above this
    generate: ModelOptions = field(default_factory=ModelOptions)  # how the model source samples

    def __post_init__(self) -> None:
        if not self.seams:
            raise ValueError("seams must be 'artist', 'auto', 'xatlas', 'model' or a seam file path")
        if self.seams == "model" and not self.ckpt:
            raise ValueError("--seams model needs --ckpt CHECKPOINT")
        if not (0 <= self.weld_tol < 0.1):
            raise ValueError(f"weld_tol must be in [0, 0.1), got {self.weld_tol}")
        for c in self.compare:
            if c == "model" and not self.ckpt:
                raise ValueError("--compare model needs --ckpt CHECKPOINT")
        if self.remesh_faces < 100:
            raise ValueError(f"remesh_faces must be >= 100, got {self.remesh_faces}")


@dataclass(frozen=True, kw_only=True)
class InferOptions:
    """The options of `seamgpt infer`, typed: the same names and defaults as its flags
    (`--max-distortion` is `max_distortion`, `--no-html` is `html=False`). `config(seams)` makes
    the InferConfig of one run; `seamgpt.unwrap(mesh, seams, **options)` takes these keywords."""

    # the back end (infer.backend.unwrap.UnwrapConfig)
    max_distortion: float = 0.175  # split any chart over it, merge neighbours within it; 0: off
    sharp_proposals: bool = True  # the bound's cuts start from the sharp edges too (--no-sharp-proposals)
    flattener: str = "slim"  # slim | arap | lscm | blender
    iterations: int = 5
    init: str = "lscm"  # lscm | harmonic
    packer: str = "best"  # best | skyline | xatlas | shelf
    margin: float = 0.004
    resolution: int = 512
    # the model source (train.generate.generate_seams)
    ckpt: str | None = None  # None: the package's shipped weights, for a model source
    r: float | None = None
    temperature: float = 0.0
    top_p: float | None = None  # None: the sampler's default (train.generate.TOP_P_DEFAULT)
    # seam sets drawn (the greedy decode and 3 sampled), the cheapest atlas kept: on the corpus's
    # test repositories, with the bound on, 19 -> 11 charts at the same distortion (bench/RESULTS.md)
    samples: int = 4
    select: str = "atlas"  # with samples > 1: atlas (the cheapest atlas of the sets, infer.judge) | r (nearest R)
    # a chart the model's snapped seams enclose with under this fraction of its part's area (a
    # sliver between two paths a face apart) joins a neighbour; 0: kept (infer.backend.snap.absorb_specks)
    min_chart_area: float = MIN_CHART_AREA
    beam: int | None = None
    min_length: float | None = None  # None: the sampler's default (train.generate.MIN_LENGTH_DEFAULT)
    seed: int = 0
    on_mesh: bool = False
    max_tokens: int | None = None
    device: str | None = None
    memory_mb: int = 8192  # a checkpoint whose header needs more is refused before it is built
    # what is made besides the atlas
    compare: tuple[str, ...] = ()  # more seam sources, unwrapped the same way (the viewer's toggle)
    previews: bool = True
    html: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.compare, str):
            object.__setattr__(self, "compare", tuple(c.strip() for c in self.compare.split(",") if c.strip()))
        object.__setattr__(self, "compare", tuple(str(c) for c in self.compare))
        if self.ckpt is not None:
            object.__setattr__(self, "ckpt", str(self.ckpt))
        self.unwrap_config()  # the component configs check their own fields

    @classmethod
    def from_keywords(cls, **kw) -> "InferOptions":
        """InferOptions(**kw), an unknown keyword refused by name with the known ones listed."""
        from seamgpt.seam_extract.options import from_mapping

        return from_mapping(cls, kw, "seamgpt options", error=TypeError, noun="option")

    def unwrap_config(self) -> UnwrapConfig:
        from seamgpt.infer.backend.bound import BoundConfig
        from seamgpt.infer.backend.flatten import FlattenConfig
        from seamgpt.infer.backend.pack import PackConfig

        return UnwrapConfig(flatten=FlattenConfig(method=self.flattener, iterations=self.iterations, init=self.init),
                            pack=PackConfig(packer=self.packer, margin=self.margin, resolution=self.resolution),
                            bound=BoundConfig(max_distortion=self.max_distortion, sharp_proposals=self.sharp_proposals))

    def model_options(self) -> ModelOptions:
        return ModelOptions(r=self.r, temperature=self.temperature, top_p=self.top_p, n_samples=self.samples,
                            select=self.select, seed=self.seed, on_mesh=self.on_mesh, max_tokens=self.max_tokens, device=self.device,
                            beam=self.beam, min_length=self.min_length, memory_mb=self.memory_mb,
                            min_chart_area=self.min_chart_area)

    def config(self, seams: str) -> InferConfig:
        return InferConfig(seams=seams, ckpt=self.ckpt, unwrap=self.unwrap_config(), previews=self.previews,
                           html=self.html, compare=self.compare, generate=self.model_options())


def output_paths(out: str | Path) -> dict[str, Path]:
    out = Path(out)
    if out.suffix.lower() not in (".glb", ".obj"):
        raise ValueError(f"{out}: output must end in .glb or .obj")
    other = ".obj" if out.suffix.lower() == ".glb" else ".glb"
    stem = out.name[: -len(out.suffix)]  # all of the name before .glb: spot.artist.glb -> spot.artist

    def beside(tail: str) -> Path:
        return out.parent / (stem + tail)

    return {
        "mesh": out,
        "mesh_other": beside(other),
        "seams": beside("_seams.ply"),
        "report": beside(".json"),
        "uv_png": beside("_uv.png"),
        "views_png": beside("_views.png"),
        "html": beside(".html"),
    }


def existing_outputs(out: str | Path) -> list[Path]:
    """The files of `output_paths(out)` that exist already (what a run into `out` would replace)."""
    return [p for p in output_paths(out).values() if p.exists()]


@dataclass
class Atlas:
    """One mesh unwrapped by one seam source, in memory: what `seamgpt infer` writes.

    mesh        the input (`seam_extract.mesh.Mesh`, welded); its faces are the atlas's, in order
    source      the seam source: artist | auto | xatlas | model | a seam file path
    result      the back end's `infer.backend.unwrap.UnwrapResult`; `compare`: (name, UnwrapResult) of
                each --compare source; `seam_input`: the source's segments and their snapping

    vertices  : (V', 3) float64  the input's vertices, split along the seams
    faces     : (F, 3) int64     the input's faces in order, into `vertices`
    uv        : (V', 2) float64  packed into [0, 1]^2
    corner_uv : (F, 3, 2) float32 UVs per face corner, as written
    chart     : (F,) int64       chart id per face (`n_charts` charts)
    seams     : (E,) bool        over `mesh.topology.edges`: where the atlas is cut
    seam_segments : (S, 2, 3) float64 those edges as 3D segments
    metrics   : dict             `infer.backend.metrics.atlas_metrics`: mean (the paper's distortion),
                                 worst_chart, angular, area, flipped_frac, folded_frac, packing
    """

    mesh: Mesh
    config: InferConfig
    seam_input: object  # infer.sources.SeamInput
    result: object  # infer.backend.unwrap.UnwrapResult
    compare: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)

    @property
    def source(self) -> str:
        return self.config.seams

    @property
    def vertices(self) -> np.ndarray:
        return self.result.vertices

    @property
    def faces(self) -> np.ndarray:
        return self.result.faces

    @property
    def uv(self) -> np.ndarray:
        return self.result.uv

    @property
    def corner_uv(self) -> np.ndarray:
        return self.result.corner_uv

    @property
    def chart(self) -> np.ndarray:
        return self.result.chart

    @property
    def n_charts(self) -> int:
        return self.result.n_charts

    @property
    def seams(self) -> np.ndarray:
        return self.result.seams

    @property
    def seam_segments(self) -> np.ndarray:
        return self.mesh.vertices[self.mesh.topology.edges[self.result.seams]]

    @property
    def seam_length(self) -> float:
        return self.result.seam_length

    @property
    def distortion(self) -> float:
        """The paper's figure: mean per-face |log s1| + |log s2| of the atlas (0: isometric)."""
        return float(self.result.distortion.mean)

    @property
    def worst_chart(self) -> float:
        return self.result.worst_chart

    @property
    def metrics(self) -> dict:
        return self.result.metrics

    def __repr__(self) -> str:
        name = Path(self.mesh.source).name if self.mesh.source else "mesh"
        return (f"Atlas({name}: {source_name(self.source)} seams, {self.n_charts} charts, "
                f"distortion {self.distortion:.4f}, worst chart {self.worst_chart:.3f})")

    def to_trimesh(self):
        """A `trimesh.Trimesh` of the atlas: vertices split along the seams, `visual.uv` per
        vertex, the input's faces in order (process=False: nothing merged back)."""
        import trimesh
        from trimesh.visual import TextureVisuals

        return trimesh.Trimesh(vertices=self.vertices, faces=self.faces, visual=TextureVisuals(uv=self.uv), process=False)

    def save(self, out: str | Path, *, overwrite: bool = False) -> dict:
        """Write what `seamgpt infer -o OUT` writes (OUT.glb and OUT.obj, OUT_seams.ply, OUT.json,
        the PNG previews and OUT.html as the config asks); returns the report (OUT.json).

        `out` ends in .glb or .obj. A file of that set that exists is refused (FileExistsError)
        unless `overwrite`, which also removes the set's files this run does not write (an
        OUT.html of an earlier run with html on), so a folder never mixes two runs. Only the
        mesh, in any format trimesh writes: `atlas.to_trimesh().export("out.ply")`."""
        paths = output_paths(out)
        there = existing_outputs(out)
        if there and not overwrite:
            more = f" and {len(there) - 1} more of its files" if len(there) > 1 else ""
            raise FileExistsError(f"{there[0]}{more}: already there (overwrite=True replaces them)")
        return _write(self, paths)


def unwrap_mesh(mesh: Mesh, config: InferConfig = InferConfig()) -> Atlas:
    """Seams from `config.seams`, the back end, and each --compare source: an Atlas, nothing written."""
    if mesh.n_faces == 0:
        raise ValueError(f"{mesh.source or 'mesh'}: mesh has no faces")
    t0 = time.perf_counter()
    seam_in, result = seams_and_atlas(mesh, config.seams, config)
    timings = {
        "source": seam_in.info.get("seconds_source", 0.0),
        "snap_and_paths": seam_in.info.get("seconds_snap", 0.0),
        **result.timings,
    }
    if "seconds_select" in seam_in.info:
        timings["select"] = seam_in.info["seconds_select"]  # every set's unwrap, the kept one's included
    t = time.perf_counter()
    others = _compare_unwraps(mesh, config)
    if others:
        timings["compare"] = time.perf_counter() - t
    timings["unwrap_total"] = time.perf_counter() - t0
    return Atlas(mesh, config, seam_in, result, others, timings)


def infer_mesh(mesh: Mesh, out: str | Path, config: InferConfig = InferConfig()) -> dict:
    """Unwrap an already loaded mesh and write every output (replacing them); returns the report dict."""
    output_paths(out)  # a bad suffix is refused before any work
    return unwrap_mesh(mesh, config).save(out, overwrite=True)


def _write(atlas: Atlas, paths: dict[str, Path]) -> dict:
    from seamgpt.seam_extract.segments import write_segments_ply

    mesh, config, result, seam_in, others = atlas.mesh, atlas.config, atlas.result, atlas.seam_input, atlas.compare
    paths["mesh"].parent.mkdir(parents=True, exist_ok=True)
    timings = {k: v for k, v in atlas.timings.items() if k != "unwrap_total"}
    t0 = time.perf_counter()
    t = time.perf_counter()
    write_uv_mesh(paths["mesh"], result.vertices, result.faces, result.uv)
    write_uv_mesh(paths["mesh_other"], result.vertices, result.faces, result.uv)
    seam_seg = atlas.seam_segments
    write_segments_ply(paths["seams"], seam_seg)
    timings["write"] = time.perf_counter() - t
    if config.previews:
        from seamgpt.infer.backend.metrics import face_distortion
        from seamgpt.infer.outputs.preview import mesh_views_png, uv_layout_png

        t = time.perf_counter()
        energy, _, _ = face_distortion(result.vertices, result.faces, result.corner_uv)  # (F,), the report's metric
        d = result.distortion
        legend = (f"{source_name(config.seams)} seams: mean {d.mean:.4f}, median {d.median:.3f}, p95 {d.p95:.3f}, "
                  f"flipped {100 * d.flipped_frac:.2f}%, {result.n_charts} charts")
        uv_layout_png(result.uv, result.faces, result.chart, paths["uv_png"], energy=energy, legend=legend)
        mesh_views_png(mesh.vertices, mesh.faces, seam_seg, paths["views_png"], energy=energy, legend=legend + ", seams in blue")
        timings["previews"] = time.perf_counter() - t
    compare = {name: {"charts": r.n_charts, "seam_length": r.seam_length, "distortion": r.distortion.to_dict()}
               for name, r in others}
    if config.html:
        t = time.perf_counter()
        _write_viewer(paths["html"], mesh, config, result, others)
        timings["html"] = time.perf_counter() - t
    timings["total"] = atlas.timings.get("unwrap_total", 0.0) + time.perf_counter() - t0
    metrics = result.metrics
    written = {k: v for k, v in paths.items()
               if (config.previews or not k.endswith("png")) and (config.html or k != "html")}
    report = {
        "input": mesh.source,
        "faces": mesh.n_faces,
        "vertices_in": mesh.n_vertices,
        "vertices_out": len(result.vertices),
        "seams": config.seams,
        "seam_source": {k: v for k, v in seam_in.info.items() if not k.startswith("seconds")},
        "snap": seam_in.snap.to_dict(),
        "charts": result.n_charts,
        "seam_edges": int(result.seams.sum()),
        "seam_length": result.seam_length,
        "extra_cuts": result.extra_cuts,
        "distortion": result.distortion.to_dict(),
        "worst_chart": metrics["worst_chart"],
        "metrics": metrics,
        "bound": result.bound,
        "warnings": distortion_warnings(metrics, mesh.source or "mesh"),
        **({"compare": compare} if compare else {}),
        "packer": result.packer,
        "timings": {k: round(float(v), 4) for k, v in timings.items()},
        "config": {
            "flatten": config.unwrap.flatten.to_dict(),
            "pack": config.unwrap.pack.to_dict(),
            "bound": config.unwrap.bound.to_dict(),
            "snap": config.snap.__dict__,
        },
        "outputs": {k: str(v) for k, v in written.items()},
    }
    write_json(paths["report"], report)
    for k, p in paths.items():  # an earlier run's file this one does not write (its OUT.html, its PNGs)
        if k not in written and p.exists():
            p.unlink()
    return report


def distortion_warnings(metrics: dict, name: str) -> list[str]:
    """What `infer` and `eval` warn about: an atlas a user could not texture with
    (`infer.backend.metrics.TEXTURABLE`)."""
    from seamgpt.infer.backend.metrics import TEXTURABLE

    out = []
    if metrics["mean"] > TEXTURABLE:
        out.append(f"{name}: mean distortion {metrics['mean']:.3f} is over {TEXTURABLE} (texels stretched by more than "
                   f"e^{TEXTURABLE} = {np.exp(TEXTURABLE):.2f}x in area or aspect: not an atlas to texture with; "
                   "try --seams auto or a lower --max-distortion)")
    if metrics["folded_frac"] > 0 or metrics["flipped_frac"] > 0:
        out.append(f"{name}: {100 * metrics['folded_frac']:.2f}% of faces folded, {100 * metrics['flipped_frac']:.2f}% flipped")
    return out


def source_name(source: str) -> str:
    """The viewer's button for a seam source: its name, or a seam file's name."""
    return source if source in SOURCES else Path(source).name


def _compare_unwraps(mesh: Mesh, config: InferConfig) -> list[tuple[str, object]]:
    """(name, UnwrapResult) of each --compare source, unwrapped the same way as the main one."""
    out = []
    for src in config.compare:
        if src == config.seams:
            continue
        out.append((source_name(src), seams_and_atlas(mesh, src, config)[1]))
    return out


def seams_and_atlas(mesh: Mesh, source: str, config: InferConfig):
    """(SeamInput, UnwrapResult) of one seam source under `config` (its seams, checkpoint, back
    end and decoding; `config.seams` is not read). The model's several sets (`--samples N`,
    `infer.judge.model_candidates`) are each unwrapped and the cheapest atlas kept (`--select
    atlas`), or the one nearest R is (`--select r`)."""
    if source == "model" and config.generate.n_samples > 1:
        from seamgpt.infer.judge import keep_cheapest, keep_nearest_r, model_candidates

        cands = model_candidates(mesh, config.ckpt, config.generate, snap=config.snap, remesh_faces=config.remesh_faces)
        if config.generate.select == "atlas":
            return keep_cheapest(mesh, cands, config.unwrap, snap=config.snap)
        s = keep_nearest_r(mesh, cands, snap=config.snap)
        return s, unwrap(mesh, s.cut, config.unwrap, given=s.given)
    gen = dict(config.generate.kwargs(), remesh_faces=config.remesh_faces,
               min_chart_area=config.generate.min_chart_area) if source == "model" else {}
    s = seams_for(mesh, source, ckpt=config.ckpt, snap=config.snap, **gen)
    return s, unwrap(mesh, s.cut, config.unwrap, given=s.given)


def _write_viewer(path: Path, mesh: Mesh, config: InferConfig, result, others) -> None:
    """OUT.html: this source, each --compare source and the input's own UVs (when it has them)."""
    from seamgpt.infer.outputs.viewer import variant_from_mask, variant_from_unwrap, write_viewer

    variants = [variant_from_unwrap(source_name(config.seams), mesh, result, note="this run's seams")]
    variants += [variant_from_unwrap(name, mesh, r, note=f"--compare {name}") for name, r in others]
    if mesh.has_uv and np.isfinite(mesh.corner_uv).all():
        from seamgpt.seam_extract.seams import seam_edge_mask

        variants.append(variant_from_mask("input UVs", mesh, mesh.corner_uv, seam_edge_mask(mesh),
                                          note="the input's own UVs, as they are (not re-flattened)"))
    write_viewer(path, mesh.vertices, mesh.faces, variants, title=Path(mesh.source).name if mesh.source else "mesh")


if __name__ == "__main__":
    import tempfile

    from seamgpt.seam_extract.procedural import uv_torus

    with tempfile.TemporaryDirectory() as d:
        rep = infer_mesh(uv_torus(), Path(d) / "torus_uv.glb")
        print({k: rep[k] for k in ("charts", "seam_length", "extra_cuts", "distortion", "timings")})
