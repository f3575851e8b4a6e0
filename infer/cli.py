"""`seamgpt infer`, `seamgpt eval`, `seamgpt partseg`.

    seamgpt infer ../shared/meshes/fam/common3d/spot.obj --seams artist -o seamgpt_out/spot_uv.glb   # + .html viewer
    seamgpt infer MESH                                     # no UVs, no checkpoint: --seams auto -> seamgpt_out/MESH.auto.glb
    seamgpt infer FOLDER [-o OUT_FOLDER]                   # every mesh under FOLDER: a progress bar, a summary table
    seamgpt infer MESH --seams xatlas                      # the baseline: xatlas's charts, our flattener
    seamgpt infer MESH --seams seams.ply -o out.glb [--flattener slim|arap|lscm|blender] [--margin 0.004]
    seamgpt infer MESH --ckpt runs/demo -o out.glb --on-mesh --r 0.2     # model seams
    seamgpt eval ../shared/meshes/fam [--out seamgpt_out/eval_fam] [--ckpt runs/demo --on-mesh]   # + report.html
    seamgpt partseg MESH --labels partfield.npy --seams artist -o parts.ply
    # CPU smoke run: seamgpt eval ../shared/meshes/fam --out /tmp/ev --max-faces 6000
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

OUT_DIR = Path("seamgpt_out")  # where outputs go when no -o / --out is given (never the working folder itself)


def _shared_options(args):
    """The back-end and model flags that infer and eval share, as InferOptions (whose
    `unwrap_config()` and `model_options()` build the component configs); the rest default."""
    from dataclasses import fields

    from seamgpt.infer.inference import InferOptions

    own = ("compare", "previews", "html")
    return InferOptions(**{f.name: getattr(args, f.name) for f in fields(InferOptions) if f.name not in own and hasattr(args, f.name)})


def _add_unwrap_args(p) -> None:
    p.add_argument("--flattener", default="slim", choices=("slim", "arap", "lscm", "blender"),
                   help="per-chart flattener (blender needs the seamgpt[blender] extra)")
    p.add_argument("--iterations", type=int, default=5, help="SLIM / ARAP iterations per chart")
    p.add_argument("--init", default="lscm", choices=("lscm", "harmonic"), help="start of the SLIM / ARAP solve")
    p.add_argument("--packer", default="best", choices=("best", "skyline", "xatlas", "shelf"),
                   help="chart packer (best: skyline and xatlas's packer, the tighter atlas kept)")
    p.add_argument("--margin", type=float, default=0.004, help="gap around charts, fraction of the atlas side")
    p.add_argument("--resolution", type=int, default=512, help="xatlas packer: atlas resolution in texels")
    from seamgpt.infer.backend.bound import BoundConfig

    tau = BoundConfig().max_distortion
    p.add_argument("--max-distortion", type=float, default=tau, metavar="TAU",
                   help=f"split any chart whose mean per-face distortion is over TAU, merge neighbours that stay "
                        f"within it (given seams are kept); 0: off (default {tau})")
    p.add_argument("--no-sharp-proposals", dest="sharp_proposals", action="store_false",
                   help="with the bound on, start its own cuts from the given seams alone, not also from the "
                        "mesh's sharp edges (the default adds them as proposals, merged away where they can be)")


def _load(path):
    from seamgpt.seam_extract.errors import CLIError
    from seamgpt.seam_extract.io import load_mesh

    if Path(path).is_dir():
        raise CLIError(f"{path}: is a folder; give one mesh file (seamgpt eval takes a folder of meshes)")
    if not Path(path).is_file():
        raise CLIError(f"{path}: no such file")
    mesh = load_mesh(path)
    if mesh.n_faces == 0:
        raise CLIError(f"{path}: mesh has no faces")
    return mesh


def _add_model_args(p) -> None:
    p.add_argument("--ckpt", default=None, help="model checkpoint (run folder, checkpoint folder or model.safetensors); "
                                              "default for a model source: the weights shipped in the package")
    p.add_argument("--r", type=float, default=None, help="model: seam length control R (segments / vertices)")
    p.add_argument("--temperature", type=float, default=0.0, help="model: sampling temperature (0: greedy)")
    p.add_argument("--top-p", type=float, default=None,
                   help="model: nucleus sampling mass (default: the sampler's, train.generate.TOP_P_DEFAULT)")
    p.add_argument("--samples", type=int, default=4,
                   help="model: seam sets drawn (at --temperature 0: the greedy decode and N-1 sampled at temperature 1), "
                        "one kept by --select (default 4; 1: the greedy decode alone)")
    p.add_argument("--select", default="atlas", choices=("atlas", "r"),
                   help="model, with --samples N > 1: atlas (default), each set unwrapped as configured and the cheapest "
                        "atlas kept (distortion + 0.01 per chart + 0.02 per unit of seam, infer.judge); r, the set "
                        "whose length is closest to R")
    from seamgpt.infer.backend.snap import MIN_CHART_AREA

    p.add_argument("--min-chart-area", type=float, default=MIN_CHART_AREA, metavar="FRAC",
                   help="model: a chart its snapped seams enclose with under FRAC of its part's area (a sliver between "
                        f"two paths a face apart) joins a neighbour, one side kept as a slit; 0: keep every chart (default {MIN_CHART_AREA})")
    p.add_argument("--beam", type=int, default=None,
                   help="model: segment beam width of greedy decoding (default 2; 1: token-wise greedy; sampling: 1)")
    p.add_argument("--min-length", type=float, default=None,
                   help="model: no EOS before this fraction of the segments R asks for (0..1; default: the "
                        "sampler's, train.generate.MIN_LENGTH_DEFAULT)")
    p.add_argument("--seed", type=int, default=0, help="model: point sampling and sampling seed")
    p.add_argument("--on-mesh", action="store_true", help="model: every endpoint on a quantised mesh vertex")
    p.add_argument("--max-tokens", type=int, default=None, help="model: generation length limit")
    p.add_argument("--device", default=None, help="model: cpu | cuda (default: cuda when present)")


def _shipped_or_refuse(what: str) -> str:
    """The shipped weights for a model source given no --ckpt (train.shipped)."""
    from seamgpt.infer.sources import model_checkpoint
    from seamgpt.seam_extract.errors import CLIError

    try:
        return model_checkpoint(None)
    except ValueError:
        raise CLIError(f"{what} needs --ckpt CHECKPOINT: this install has no shipped weights") from None


def _infer(args) -> int:
    from seamgpt.seam_extract.errors import CLIError

    # the default source: the model with a checkpoint, else the mesh's own seams, else (no UVs:
    # decided once the mesh is loaded) auto
    if (args.seams == "model" or "model" in (args.compare or "").split(",")) and not args.ckpt:
        args.ckpt = _shipped_or_refuse("--seams model" if args.seams == "model" else "--compare model")
    from seamgpt.infer.sources import SOURCES

    if args.seams is not None and args.seams not in SOURCES and not Path(args.seams).is_file():
        raise CLIError(f"{args.seams}: seam file not found (use --seams artist, auto, xatlas, or a .ply/.obj seam file)")
    if Path(args.mesh).is_dir():
        from seamgpt.infer.batch import infer_folder

        return infer_folder(args)
    if args.output is not None:
        _refuse_existing(args.output, args.overwrite)
    from seamgpt.seam_extract.limits import resource_limits

    # CUDA maps far more address space than it uses: an RLIMIT_AS cap would break it, so on a GPU
    # the host-side cap watches the resident set instead
    mode = "rss" if args.ckpt and _model_on_gpu(args.device) else "as"
    with resource_limits(args.mesh, args.timeout, args.memory_mb, memory_mode=mode):  # main reports LimitExceeded
        if args.ckpt and (args.seams == "model" or (args.compare and "model" in args.compare)):
            from seamgpt.train.generate import preload_model

            preload_model(args.ckpt, args.device, args.memory_mb)  # refused from its header before it is built
        return _infer_body(args)


def source_tag(source: str) -> str:
    """A seam source as it appears in a default output name: artist, auto, xatlas, model, or a
    seam file's stem."""
    from seamgpt.infer.sources import SOURCES

    if source in SOURCES:
        return source
    tag = "".join(c if c.isalnum() or c in "-_" else "_" for c in Path(source).stem)
    return tag or "seams"


def default_output(mesh_path: str | Path, source: str, folder: Path = OUT_DIR) -> Path:
    """seamgpt_out/MESH_STEM.SOURCE.glb: each seam source of a mesh has its own files."""
    return folder / f"{Path(mesh_path).stem}.{source_tag(source)}.glb"


def _refuse_existing(out, overwrite: bool) -> None:
    """An explicit output that exists is replaced only with --overwrite."""
    from seamgpt.infer.inference import existing_outputs
    from seamgpt.seam_extract.errors import CLIError

    try:
        there = existing_outputs(out)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if there and not overwrite:
        more = f" (and {len(there) - 1} more of its files)" if len(there) > 1 else ""
        raise CLIError(f"{there[0]}: already there{more}; --overwrite replaces it, or give another -o")


def _report_at(out: Path) -> dict:
    """The report (OUT.json) of the files at `out`, {} when there is none to read."""
    from seamgpt.infer.inference import output_paths

    try:
        rep = json.loads(output_paths(out)["report"].read_text())
    except (OSError, ValueError):
        return {}
    return rep if isinstance(rep, dict) else {}


def _same_job(rep: dict, mesh_path, source: str) -> bool:
    """Whether a report was written for this mesh file and seam source: a rerun replaces its own
    result at a default name, never another mesh's."""
    def same_file(a, b) -> bool:
        try:
            return Path(a).resolve() == Path(b).resolve()
        except (OSError, TypeError):
            return False

    from seamgpt.infer.sources import SOURCES

    was = rep.get("seams")
    same_source = was == source if source in SOURCES else same_file(was, source)
    return same_source and same_file(rep.get("input"), mesh_path)


def _refuse_default_clash(out: Path, mesh_path, source: str, overwrite: bool) -> None:
    """A default output name that holds another mesh's or source's files is refused without --overwrite."""
    from seamgpt.infer.inference import existing_outputs
    from seamgpt.seam_extract.errors import CLIError

    if overwrite or not existing_outputs(out):
        return
    rep = _report_at(out)
    if not _same_job(rep, mesh_path, source):
        was = f" (written for {rep.get('input')}, {rep.get('seams')} seams)" if rep else ""
        raise CLIError(f"{out}: already there{was}; give -o, or --overwrite to replace it")


def _model_on_gpu(device: str | None) -> bool:
    if device is not None:
        return not device.startswith("cpu")
    import torch

    return torch.cuda.is_available()


def infer_options(args):
    """`seamgpt infer`'s flags as the typed options the Python API takes (infer.inference.InferOptions)."""
    from dataclasses import replace

    return replace(_shared_options(args), compare=args.compare or (), previews=not args.no_previews, html=not args.no_html)


def infer_config(args, seams: str):
    """The InferConfig of `seamgpt infer`'s options for one mesh whose seam source is `seams`."""
    from seamgpt.seam_extract.errors import CLIError

    from seamgpt.infer.sources import SOURCES

    options = infer_options(args)
    for c in options.compare:
        if c not in SOURCES and not Path(c).is_file():
            raise CLIError(f"--compare {c}: seam file not found (use artist, auto, xatlas, model or a .ply/.obj seam file)")
    return options.config(seams)


def default_source(args, mesh) -> str:
    return args.seams or ("model" if args.ckpt else ("artist" if mesh.has_uv else "auto"))


def _infer_body(args) -> int:
    from seamgpt.infer.inference import infer_mesh
    from seamgpt.seam_extract.errors import CLIError

    mesh = _load(args.mesh)
    args.seams = default_source(args, mesh)
    if args.output is None:
        args.output = str(default_output(args.mesh, args.seams))
        _refuse_default_clash(Path(args.output), args.mesh, args.seams, args.overwrite)
    cfg = infer_config(args, args.seams)
    from seamgpt.infer.backend.unwrap import UnwrapError

    try:
        report = infer_mesh(mesh, args.output, cfg)
    except UnwrapError as exc:  # a broken invariant: one line naming the mesh and what failed
        raise CLIError(f"{args.mesh}: {exc}") from exc
    brief = {k: report[k] for k in ("seams", "charts", "seam_length", "extra_cuts", "distortion", "worst_chart", "timings", "outputs")}
    print(json.dumps(brief, indent=2) if args.json else
          f"{args.output}: {args.seams} seams, {report['charts']} charts, seam length {report['seam_length']:.4g}, "
          f"distortion {report['distortion']['mean']:.4f} (worst chart {report['worst_chart']:.3f}), "
          f"flipped {report['distortion']['flipped_frac']:.4f}, {report['timings']['total']:.2f} s (report {report['outputs']['report']})")
    for w in report.get("warnings", []):
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _eval(args) -> int:
    from seamgpt.infer.evaluate import DEFAULT_METHODS, EvalConfig, run_eval

    from seamgpt.seam_extract.errors import CLIError

    if Path(args.bench_dir).is_file() and Path(args.bench_dir).suffix.lower() != ".csv":
        raise CLIError(f"{args.bench_dir}: is a file; eval takes a benchmark folder of meshes or a mesh list .csv "
                       "(seamgpt infer takes one mesh)")
    if Path(args.bench_dir).suffix.lower() == ".csv" and Path(args.bench_dir).is_file():
        from seamgpt.infer.evaluate import mesh_list

        try:
            mesh_list(Path(args.bench_dir))
        except (OSError, ValueError) as exc:
            raise CLIError(str(exc)) from None
    elif not Path(args.bench_dir).is_dir():
        raise CLIError(f"{args.bench_dir}: benchmark folder not found")
    if args.out is None:
        name = Path(args.bench_dir).resolve()
        args.out = str(OUT_DIR / ("eval_" + ((name.stem if name.suffix.lower() == ".csv" else name.name) or "bench")))
    methods = tuple(m.strip() for m in args.methods.split(",")) if args.methods else DEFAULT_METHODS
    if "seams" in methods and not args.seams_dir:
        raise CLIError("--methods seams needs --seams-dir SEAMS/ (seam files named <mesh stem>.ply)")
    if args.seams_dir and not Path(args.seams_dir).is_dir():
        raise CLIError(f"{args.seams_dir}: seams folder not found")
    if args.seams_dir and "seams" not in methods:
        methods = methods + ("seams",)
    if args.ckpt and "model" not in methods:
        methods = methods + ("model",)
    if "model" in methods and not args.ckpt:
        args.ckpt = _shipped_or_refuse("--methods model")
    options = _shared_options(args)
    cfg = EvalConfig(methods=methods, max_faces=args.max_faces, limit=args.limit, seams_dir=args.seams_dir,
                     unwrap=options.unwrap_config(), ckpt=args.ckpt, generate=options.model_options(), html=not args.no_html,
                     timeout_s=args.timeout, memory_mb=args.memory_mb)
    from seamgpt.seam_extract.limits import resource_limits

    # the whole sweep under the memory cap (the resident set with a model on CUDA), each method
    # and mesh under the time limit (an error row past it)
    mode = "rss" if args.ckpt and _model_on_gpu(args.device) else "as"
    with resource_limits(args.bench_dir, 0, args.memory_mb, memory_mode=mode):
        rows = run_eval(args.bench_dir, args.out, cfg)
    print(f"{args.out}/results.csv: {len(rows)} rows; table in {args.out}/table.md"
          + (f"; open {args.out}/report.html in a browser" if cfg.html else ""))
    return 0


def _pairs(args) -> int:
    from seamgpt.infer.pairs import PairsError, PairSpec, make_pairs
    from seamgpt.seam_extract.errors import CLIError

    try:
        spec = PairSpec(data=args.data, splits=tuple(x.strip() for x in args.splits.split(",") if x.strip()),
                        ckpt=args.ckpt, samples=args.samples, temperature=args.temperature,
                        seed=args.seed, limit=args.limit, max_faces=args.max_faces, w_distortion=args.w_distortion,
                        w_charts=args.w_charts, w_seam=args.w_seam, min_gap=args.min_gap, min_chart_area=args.min_chart_area,
                        shard_assets=args.shard_assets, timeout_s=args.timeout,
                        **({} if args.top_p is None else {"top_p": args.top_p}))
        summary = make_pairs(spec, args.out, workers=args.workers, use_ray=not args.no_ray, address=args.address)
    except (PairsError, ValueError) as exc:
        raise CLIError(str(exc)) from None
    print(json.dumps(summary))
    return 0


def _partseg(args) -> int:
    import numpy as np

    from seamgpt.infer.partseg import load_labels, patch_majority, seam_patches, write_coloured
    from seamgpt.infer.sources import seams_for

    explicit = args.output is not None
    if args.output is None:
        args.output = str(OUT_DIR / (Path(args.mesh).stem + "_parts.ply"))
    out = Path(args.output)
    if out.suffix.lower() not in (".ply", ".glb"):
        raise ValueError(f"{out}: output must end in .ply or .glb")
    mesh = _load(args.mesh)
    labels = load_labels(args.labels, mesh.n_faces)
    written = [out, out.with_name(out.name + ".labels.npy"), out.with_name(out.name + ".labels.txt")]
    there = [p for p in written if p.exists()]
    if explicit and there and not args.overwrite:  # after the inputs are checked: their errors come first
        from seamgpt.seam_extract.errors import CLIError

        raise CLIError(f"{there[0]}: already there; --overwrite replaces it, or give another -o")
    seam_in = seams_for(mesh, args.seams)
    patch = seam_patches(mesh, seam_in.cut)
    out_labels = patch_majority(patch, labels)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_coloured(out, mesh, out_labels)
    # named after the whole output name: parts.ply and parts.glb each keep their own labels
    labels_path = out.with_name(out.name + ".labels.npy")
    from seamgpt.seam_extract.files import atomic_path

    with atomic_path(labels_path) as tmp, open(tmp, "wb") as fh:  # a file object: np.save adds no suffix
        np.save(fh, out_labels)
    with atomic_path(out.with_name(out.name + ".labels.txt")) as tmp, open(tmp, "wb") as fh:
        np.savetxt(fh, out_labels, fmt="%d")
    print(f"{out}: {int(patch.max()) + 1} patches, {len(np.unique(out_labels))} parts "
          f"(input {len(np.unique(labels))} labels); per-face labels in {labels_path}")
    return 0


_INFER_EPILOG = """examples:
  seamgpt infer ../shared/meshes/fam/common3d/spot.obj                      # its own UV seams -> seamgpt_out/spot.artist.glb
  seamgpt infer ../shared/meshes/fam/common3d                               # every mesh -> seamgpt_out/common3d/, a summary table
  seamgpt infer MESH -o seamgpt_out/m.glb                                   # no UVs, no checkpoint: --seams auto
  seamgpt infer MESH --seams xatlas --max-distortion 0                      # the baseline: xatlas's charts, no bound
  seamgpt infer MESH --ckpt runs/demo --on-mesh --compare xatlas,artist     # model seams; the viewer toggles all three
open OUT.html in a browser (no server needed); OUT.glb in Blender (File > Import > glTF 2.0)."""
_EVAL_EPILOG = """examples:
  seamgpt eval ../shared/meshes/fam --max-faces 6000      # CPU smoke run: seamgpt_out/eval_fam/report.html
  seamgpt eval ../shared/meshes/fam --out seamgpt_out/eval_model --ckpt runs/demo --on-mesh"""
_PARTSEG_EPILOG = """example:
  seamgpt partseg MESH --labels partfield.npy --seams artist -o seamgpt_out/parts.glb"""


_PAIRS_EPILOG = """cost of a sample = w_distortion * mean distortion + w_charts * charts + w_seam * seam length /
sqrt(area), the distortion bound off; chosen = lowest cost, rejected = highest. Train on them with
  seamgpt train --objective dpo --data PAIRS --init-from CKPT --config CKPT_CONFIG --out RUN
"""


def register(sub) -> None:
    p = sub.add_parser("infer", help="unwrap a mesh (or every mesh of a folder): seams -> cut -> disk charts -> flatten -> pack",
                       epilog=_INFER_EPILOG)
    p.add_argument("mesh", help="input mesh: GLB, glTF (+ .bin), OBJ (+ .mtl), PLY, OFF or STL; or a folder: every mesh "
                                "file under it, a progress bar and a summary table")
    p.add_argument("-o", "--output", default=None,
                   help="OUT.glb or OUT.obj (both are written, with OUT.json, OUT_seams.ply, OUT_uv.png, OUT_views.png, "
                        "OUT.html); default: seamgpt_out/MESH_STEM.SOURCE.glb (SOURCE: the seam source). For a folder: "
                        "the output folder, default seamgpt_out/FOLDER_NAME")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing outputs at -o (without it they are refused; a default name is replaced only "
                        "by a rerun on the same mesh file and seam source)")
    p.add_argument("--seams", default=None,
                   help="artist (the mesh's own UV islands) | auto (no seams: the distortion bound cuts the mesh) | "
                        "xatlas (baseline: xatlas's chart boundaries) | model | a seam file (.ply/.obj); "
                        "default: model with --ckpt, else artist, else (no UVs) auto")
    _add_model_args(p)
    p.add_argument("--compare", default=None, metavar="SOURCES",
                   help="comma list of more seam sources (artist, xatlas, model, seam files) unwrapped the same way, "
                        "for the viewer's toggle and the report's 'compare'")
    p.add_argument("--no-previews", action="store_true", help="skip OUT_uv.png and OUT_views.png")
    p.add_argument("--no-html", action="store_true", help="skip OUT.html, the self-contained web viewer")
    p.add_argument("--json", action="store_true", help="print the report summary as JSON")
    _add_unwrap_args(p)
    from seamgpt.seam_extract.limits import add_limit_args

    add_limit_args(p)
    p.set_defaults(func=_infer)

    p = sub.add_parser("eval", help="distortion benchmark: our back end beside xatlas / Blender", epilog=_EVAL_EPILOG)
    p.add_argument("bench_dir")
    p.add_argument("--out", default=None, help="output folder for results.csv, table.md, report.html and viewers/; "
                                               "default: seamgpt_out/eval_BENCH_DIR_NAME")
    p.add_argument("--methods", default=None, help="comma list of xatlas,smartuv,artist,auto,xatlas-seams,disk-only,seams,model; "
                                                   "default: xatlas,smartuv,artist,xatlas-seams")
    p.add_argument("--seams-dir", default=None, help="seam files <mesh stem>.ply to evaluate as a seam source")
    p.add_argument("--max-faces", type=int, default=0, help="skip meshes with more faces (0: none skipped)")
    p.add_argument("--limit", type=int, default=0, help="at most this many meshes")
    p.add_argument("--no-html", action="store_true", help="skip OUT/report.html and the per-mesh viewers OUT/viewers/")
    _add_model_args(p)  # --ckpt adds the model's row
    _add_unwrap_args(p)
    p.add_argument("--timeout", type=float, default=300.0, metavar="S",
                   help="per method and mesh: an error row past S seconds (0: none)")
    p.add_argument("--memory-mb", type=int, default=8192, metavar="MB",
                   help="memory beyond what the program holds at start, for the whole sweep; a checkpoint over it is "
                        "refused from its header (0: none)")
    p.set_defaults(func=_eval)

    p = sub.add_parser("pairs", help="preference pairs for DPO: the model's samples of each build mesh, scored by the back end",
                       epilog=_PAIRS_EPILOG)
    p.add_argument("data", help="an indexed build (seamgpt data build + data index)")
    p.add_argument("-o", "--out", required=True, help="the pairs folder (a rerun of the same spec resumes it)")
    p.add_argument("--splits", default="finetune,val", help="build splits to make pairs of (default finetune,val)")
    p.add_argument("--ckpt", default=None, help="the model that samples (default: the shipped weights)")
    p.add_argument("--samples", type=int, default=4, help="seam sets sampled per mesh (default 4)")
    p.add_argument("--temperature", type=float, default=1.0)
    p.add_argument("--top-p", type=float, default=None, help="default: the sampler's (train.generate.TOP_P_DEFAULT)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=int, default=0, help="meshes per split, picked by a seeded hash (0: all)")
    p.add_argument("--max-faces", type=int, default=20000, help="skip larger meshes (default 20000)")
    p.add_argument("--w-distortion", type=float, default=1.0, help="cost weight of the mean distortion (default 1)")
    p.add_argument("--w-charts", type=float, default=0.01, help="cost weight per chart (default 0.01)")
    p.add_argument("--w-seam", type=float, default=0.02, help="cost weight of seam length / sqrt(area) (default 0.02)")
    p.add_argument("--min-gap", type=float, default=0.02, help="no pair where best and worst cost differ less")
    from seamgpt.infer.backend.snap import MIN_CHART_AREA

    p.add_argument("--min-chart-area", type=float, default=MIN_CHART_AREA, metavar="FRAC",
                   help=f"the specks a sample's snapped seams enclose join a neighbour, as in infer (default {MIN_CHART_AREA}; 0: kept)")
    p.add_argument("--shard-assets", type=int, default=16, help="meshes per shard / Ray task (default 16)")
    p.add_argument("--timeout", type=float, default=300.0, metavar="S", help="per mesh (its samples and unwraps)")
    p.add_argument("--workers", type=int, default=2, help="local Ray workers (default 2)")
    p.add_argument("--no-ray", action="store_true", help="in this process, one shard after another")
    p.add_argument("--address", default=None, help="join a Ray cluster (the pairs folder on storage every node sees)")
    p.set_defaults(func=_pairs)

    p = sub.add_parser("partseg", help="seam-guided part segmentation (patch majority vote)", epilog=_PARTSEG_EPILOG)
    p.add_argument("mesh")
    p.add_argument("--labels", required=True, help="per-face labels: .npy (F,) or (F,1), or text, one per face")
    p.add_argument("--seams", default="artist", help="artist | xatlas | path to a seam file")
    p.add_argument("-o", "--output", default=None, help="face-coloured OUT.ply or OUT.glb, labels beside it in "
                                                        "OUT.ply.labels.npy / .txt; default: seamgpt_out/MESH_STEM_parts.ply")
    p.add_argument("--overwrite", action="store_true", help="replace an existing -o output (refused without it)")
    p.set_defaults(func=_partseg)
