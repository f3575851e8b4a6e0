"""`seamgpt eval`: the distortion metric on a benchmark folder, our back end beside baselines.

    seamgpt eval ../shared/meshes/fam --out eval_fam          # the 13 FAM meshes (FAM_MAPPING.csv)
    seamgpt eval ../shared/meshes/artist --out eval_artist     # every mesh file under the folder
    seamgpt eval DIR --out OUT --seams-dir SEAMS/              # add a seam source: SEAMS/<stem>.ply
    # CPU smoke run (seconds): seamgpt eval ../shared/meshes/fam --out /tmp/ev --max-faces 6000

Methods (rows of the table):
    xatlas        xatlas alone (its UVs rescaled by its atlas width and height before measuring)
    smartuv       Blender Smart UV Project (only with the `seamgpt[blender]` extra installed)
    artist        the mesh's own artist seams, cut and re-flattened by our back end (meshes with UVs)
    xatlas-seams  xatlas's chart boundaries as the seam source for our back end
    disk-only     no seams at all: only the cuts our disk guarantee adds
    seams         the seam files given with --seams-dir

Writes OUT/results.csv (mesh, method, faces, mean, median, p95, flipped_frac, charts,
seam_length, seconds), OUT/table.md (paper Table 1 layout: one column per mesh, an
average) and OUT/errors.csv for meshes a method could not handle.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from infer.cut import chart_labels, seam_mask_from_split
from infer.metrics import distortion, folded_fraction
from infer.snap import SnapConfig, snap_segments
from infer.unwrap import UnwrapConfig, unwrap
from seam_extract.mesh import Mesh

MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply", ".off", ".stl")
METHODS = ("xatlas", "smartuv", "artist", "xatlas-seams", "disk-only", "seams")
DEFAULT_METHODS = ("xatlas", "smartuv", "artist", "xatlas-seams")
# folded_frac (beyond the columns): faces flipped against their own chart's majority;
# flipped_frac also counts charts mirrored as a whole, which xatlas produces
COLUMNS = ("mesh", "method", "faces", "mean", "median", "p95", "flipped_frac", "charts", "seam_length", "seconds", "folded_frac")


@dataclass(frozen=True)
class EvalConfig:
    methods: tuple[str, ...] = DEFAULT_METHODS
    max_faces: int = 0  # skip meshes above this many faces (0: no limit)
    limit: int = 0  # evaluate at most this many meshes (0: all)
    seams_dir: str | None = None
    unwrap: UnwrapConfig = UnwrapConfig()

    def __post_init__(self) -> None:
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise ValueError(f"unknown eval method(s) {bad}; choose from {METHODS}")
        if self.max_faces < 0 or self.limit < 0:
            raise ValueError("max_faces and limit must be >= 0")


def benchmark_meshes(bench_dir: str | Path) -> list[tuple[str, Path]]:
    """(name, path) per mesh: FAM_MAPPING.csv's primary files if present, else every mesh file."""
    bench_dir = Path(bench_dir)
    if not bench_dir.is_dir():
        raise FileNotFoundError(f"{bench_dir}: benchmark folder not found")
    mapping = bench_dir / "FAM_MAPPING.csv"
    if not mapping.is_file() and (bench_dir.parent / "FAM_MAPPING.csv").is_file() and bench_dir.name == "fam":
        mapping = bench_dir.parent / "FAM_MAPPING.csv"
    if mapping.is_file():
        out = []
        with mapping.open(newline="") as fh:
            for row in csv.DictReader(fh):
                rel = Path(row["primary_file"])
                # the mapping names files relative to the folder that holds it
                p = (mapping.parent / rel).resolve()
                if not p.is_relative_to(mapping.parent.resolve()):
                    raise ValueError(f"{mapping}: {rel} escapes the benchmark folder")
                out.append((row["benchmark_name"], p))
        return out
    files = sorted(p for p in bench_dir.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    return [(str(p.relative_to(bench_dir)), p) for p in files]


def _seam_length(mesh: Mesh, mask: np.ndarray) -> float:
    e = mesh.topology.edges[mask]
    return float(np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1).sum())


def run_xatlas(mesh: Mesh) -> tuple[dict, np.ndarray]:
    """xatlas alone; returns (row fields, its seam mask over mesh.topology.edges)."""
    import xatlas

    t = time.perf_counter()
    atlas = xatlas.Atlas()
    atlas.add_mesh(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32))
    atlas.generate()
    vmap, idx, uv = atlas[0]
    seconds = time.perf_counter() - t
    idx = idx.astype(np.int64)
    uv = uv.astype(np.float64) * np.array([atlas.width, atlas.height])
    seams = seam_mask_from_split(mesh.topology, idx)
    v = mesh.vertices[vmap.astype(np.int64)]
    st = distortion(v, idx, uv[idx])
    folded = folded_fraction(v, idx, uv[idx], chart_labels(mesh.faces, mesh.topology, seams))
    row = dict(stats=st, charts=int(atlas.chart_count), seam_length=_seam_length(mesh, seams), seconds=seconds, folded=folded)
    return row, seams


def run_ours(mesh: Mesh, cut: np.ndarray, config: UnwrapConfig, seconds_before: float = 0.0) -> dict:
    t = time.perf_counter()
    r = unwrap(mesh, cut, config)
    return dict(
        stats=r.distortion, charts=r.n_charts, seam_length=r.seam_length,
        seconds=seconds_before + time.perf_counter() - t, folded=folded_fraction(r.vertices, r.faces, r.corner_uv, r.chart),
    )


def run_smartuv(mesh: Mesh) -> dict:
    from infer.blender import smart_uv_project

    t = time.perf_counter()
    corner_uv = smart_uv_project(mesh.vertices, mesh.faces)
    seconds = time.perf_counter() - t
    m2 = mesh.with_(corner_uv=corner_uv)
    from seam_extract.seams import seam_edge_mask

    seams = seam_edge_mask(m2)
    labels = chart_labels(mesh.faces, mesh.topology, seams)
    return dict(
        stats=distortion(mesh.vertices, mesh.faces, corner_uv), charts=int(labels.max()) + 1,
        seam_length=_seam_length(mesh, seams), seconds=seconds,
        folded=folded_fraction(mesh.vertices, mesh.faces, corner_uv, labels),
    )


def _row(name: str, method: str, mesh: Mesh, r: dict) -> dict:
    st = r["stats"]
    return {
        "mesh": name, "method": method, "faces": mesh.n_faces,
        "mean": round(st.mean, 6), "median": round(st.median, 6), "p95": round(st.p95, 6),
        "flipped_frac": round(st.flipped_frac, 6), "charts": r["charts"],
        "seam_length": round(r["seam_length"], 6), "seconds": round(r["seconds"], 4),
        "folded_frac": round(r["folded"], 6),
    }


def evaluate_mesh(name: str, mesh: Mesh, config: EvalConfig, blender_ok: bool) -> tuple[list[dict], list[dict]]:
    rows, errors = [], []

    def attempt(method, fn):
        try:
            rows.append(_row(name, method, mesh, fn()))
        except Exception as exc:  # one method failing on one mesh must not stop the benchmark
            errors.append({"mesh": name, "method": method, "error": f"{type(exc).__name__}: {exc}"})

    xatlas_seams = None
    if "xatlas" in config.methods or "xatlas-seams" in config.methods:
        try:
            xa, xatlas_seams = run_xatlas(mesh)
            if "xatlas" in config.methods:
                rows.append(_row(name, "xatlas", mesh, xa))
        except Exception as exc:
            errors.append({"mesh": name, "method": "xatlas", "error": f"{type(exc).__name__}: {exc}"})
    if "smartuv" in config.methods and blender_ok:
        attempt("smartuv", lambda: run_smartuv(mesh))
    if "artist" in config.methods and mesh.has_uv:
        from seam_extract.seams import seam_segments

        def artist():
            t = time.perf_counter()
            cut = snap_segments(mesh, seam_segments(mesh), SnapConfig(), name=f"{name}: artist seams").cut
            return run_ours(mesh, cut, config.unwrap, time.perf_counter() - t)

        attempt("artist", artist)
    if "xatlas-seams" in config.methods and xatlas_seams is not None:
        attempt("xatlas-seams", lambda: run_ours(mesh, xatlas_seams, config.unwrap))
    if "disk-only" in config.methods:
        attempt("disk-only", lambda: run_ours(mesh, None, config.unwrap))
    if "seams" in config.methods or config.seams_dir:
        from infer.sources import file_segments

        stem = Path(mesh.source).stem
        path = Path(config.seams_dir or ".") / f"{stem}.ply"
        if path.is_file():
            def from_file():
                t = time.perf_counter()
                cut = snap_segments(mesh, file_segments(path), SnapConfig(), name=str(path)).cut
                return run_ours(mesh, cut, config.unwrap, time.perf_counter() - t)

            attempt("seams", from_file)
    return rows, errors


def markdown_table(rows: list[dict], value: str = "mean", fmt: str = "{:.3f}", average: bool = True) -> str:
    meshes = list(dict.fromkeys(r["mesh"] for r in rows))
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    cell = {(r["mesh"], r["method"]): r[value] for r in rows}
    head = "| method | " + " | ".join(meshes) + (" | Average |" if average else " |")
    sep = "|---" * (len(meshes) + 1 + int(average)) + "|"
    lines = [head, sep]
    for m in methods:
        vals = [cell.get((mesh, m)) for mesh in meshes]
        cells = [fmt.format(float(v)) if v is not None else "-" for v in vals]
        if average:
            got = [float(v) for v in vals if v is not None]
            cells.append(fmt.format(np.mean(got)) if got else "-")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def common_average(rows: list[dict], value: str = "mean") -> tuple[dict[str, float], int]:
    """Average per method over the meshes that every method in `rows` has (a fair comparison)."""
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    by_mesh: dict[str, dict[str, float]] = {}
    for r in rows:
        by_mesh.setdefault(r["mesh"], {})[r["method"]] = float(r[value])
    common = [m for m, d in by_mesh.items() if all(k in d for k in methods)]
    return {k: float(np.mean([by_mesh[m][k] for m in common])) for k in methods} if common else {}, len(common)


def rows_table(rows: list[dict]) -> str:
    """One row per mesh, one column per method: 'mean distortion (charts)'."""
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    meshes = list(dict.fromkeys(r["mesh"] for r in rows))
    cell = {(r["mesh"], r["method"]): r for r in rows}
    faces = {r["mesh"]: r["faces"] for r in rows}
    lines = ["| mesh | faces | " + " | ".join(methods) + " |", "|---" * (len(methods) + 2) + "|"]
    for mesh in meshes:
        cells = []
        for m in methods:
            r = cell.get((mesh, m))
            cells.append(f"{float(r['mean']):.3f} ({r['charts']})" if r else "-")
        lines.append(f"| {mesh} | {faces[mesh]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_tables(out_dir: Path, rows: list[dict], bench: str) -> None:
    avg, n_common = common_average(rows)
    avg_charts, _ = common_average(rows, "charts")
    summary = [
        f"Average over the {n_common} meshes every method has (mean distortion / charts): "
        + ", ".join(f"{k} {v:.3f} / {avg_charts[k]:.0f}" for k, v in avg.items())
    ] if avg else []
    text = [
        f"# Distortion on {bench}",
        "",
        "Mean per-face distortion |log s1| + |log s2| after rescaling UV area to 3D area (lower is better).",
        "A method's Average is over the meshes it has; " + (summary[0] if summary else ""),
        "",
        markdown_table(rows, "mean"),
        "",
        "## Per mesh: mean distortion (charts)",
        "",
        rows_table(rows),
        "",
        "## Flipped faces (fraction)",
        "",
        markdown_table(rows, "flipped_frac", "{:.4f}"),
        "",
        "## Folded faces (fraction flipped against their own chart; a chart mirrored as a whole is not folded)",
        "",
        markdown_table(rows, "folded_frac", "{:.4f}"),
        "",
        "## Charts",
        "",
        markdown_table(rows, "charts", "{:.0f}"),
        "",
        "## Seconds",
        "",
        markdown_table(rows, "seconds", "{:.2f}"),
        "",
    ]
    (out_dir / "table.md").write_text("\n".join(text))


def run_eval(bench_dir: str | Path, out_dir: str | Path, config: EvalConfig = EvalConfig(), log=print) -> list[dict]:
    from seam_extract.io import load_mesh

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    blender_ok = _has_bpy()
    if "smartuv" in config.methods and not blender_ok:
        log("smartuv: Blender extra not installed (pip install 'seamgpt[blender]'), skipped")
    rows: list[dict] = []
    errors: list[dict] = []
    meshes = benchmark_meshes(bench_dir)
    if config.limit:
        meshes = meshes[: config.limit]
    for name, path in meshes:
        try:
            mesh = load_mesh(path)
        except (ValueError, OSError) as exc:
            errors.append({"mesh": name, "method": "load", "error": str(exc)})
            log(f"{name}: {exc}")
            continue
        if mesh.n_faces == 0 or (config.max_faces and mesh.n_faces > config.max_faces):
            log(f"{name}: {mesh.n_faces} faces, skipped")
            continue
        r, e = evaluate_mesh(name, mesh, config, blender_ok)
        rows += r
        errors += e
        for x in r:
            log(f"{name:28s} {x['method']:13s} faces={x['faces']:7d} mean={x['mean']:.4f} flipped={x['flipped_frac']:.4f} folded={x['folded_frac']:.4f} charts={x['charts']:5d} s={x['seconds']:.2f}")
        for x in e:
            log(f"{name}: {x['method']} failed: {x['error']}")
        _write_csv(out_dir / "results.csv", COLUMNS, rows)  # after every mesh: a killed run keeps its rows
        _write_csv(out_dir / "errors.csv", ("mesh", "method", "error"), errors)
    write_tables(out_dir, rows, str(bench_dir))
    return rows


def _write_csv(path: Path, columns, rows) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def _has_bpy() -> bool:
    import importlib.util

    return importlib.util.find_spec("bpy") is not None
