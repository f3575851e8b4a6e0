"""`seamgpt infer FOLDER`: every mesh file under a folder, one after the other, a progress bar,
one line per failed mesh as it happens, and a summary table at the end (also OUT/summary.csv).

    seamgpt infer ../shared/meshes/fam/common3d                 # -> seamgpt_out/common3d/<stem>.<source>.glb
    seamgpt infer MESHES/ -o seamgpt_out/run1 --seams auto --no-html

Each mesh runs as `seamgpt infer MESH` would (its default seam source, the same options) under
the per-mesh limits (`--timeout`, `--memory-mb`); a mesh that fails is a row of the table with its
error on one line, and the run goes on. Outputs mirror the folder's layout: `a/b.obj` ->
OUT/a/b.SOURCE.glb (two files of one stem in one folder, b.obj and b.glb, keep their suffix:
b_obj.SOURCE.glb). Exit status 0 when every mesh was unwrapped, 1 when some failed.
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

COLUMNS = ("mesh", "seams", "faces", "charts", "distortion", "worst_chart", "seconds", "output", "error")


def folder_meshes(folder: Path) -> list[Path]:
    """Every mesh file under `folder` (seam_extract.io.MESH_SUFFIXES), sorted."""
    from seamgpt.seam_extract.io import MESH_SUFFIXES

    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file())


def output_bases(folder: Path, meshes: list[Path]) -> dict[Path, Path]:
    """{mesh: its output path without the `.SOURCE.glb` ending}, relative to the output folder."""
    rel = {m: m.relative_to(folder) for m in meshes}
    stems: dict[Path, int] = {}
    for r in rel.values():
        stems[r.with_suffix("")] = stems.get(r.with_suffix(""), 0) + 1
    return {m: (r.with_suffix("") if stems[r.with_suffix("")] == 1 else r.parent / f"{r.stem}_{r.suffix[1:].lower()}")
            for m, r in rel.items()}


def infer_folder(args) -> int:
    """The folder form of `seamgpt infer` (args: its parsed options, args.mesh a folder)."""
    from tqdm import tqdm

    from seamgpt.infer.backend.unwrap import UnwrapError
    from seamgpt.infer.cli import OUT_DIR, _load, _model_on_gpu, _refuse_default_clash, default_source, infer_config, source_tag
    from seamgpt.infer.inference import existing_outputs, infer_mesh
    from seamgpt.seam_extract.errors import CLIError
    from seamgpt.seam_extract.limits import LimitExceeded, resource_limits

    folder = Path(args.mesh)
    explicit = args.output is not None
    out_dir = Path(args.output) if explicit else OUT_DIR / (folder.resolve().name or "meshes")
    if out_dir.suffix.lower() in (".glb", ".obj"):
        raise CLIError(f"{folder}: is a folder, so -o is an output folder (got {out_dir})")
    if out_dir.exists() and not out_dir.is_dir():
        raise CLIError(f"{out_dir}: exists and is not a folder")
    meshes = folder_meshes(folder)
    if not meshes:
        from seamgpt.seam_extract.io import MESH_SUFFIXES

        raise CLIError(f"{folder}: no mesh files under it ({', '.join(MESH_SUFFIXES)})")
    bases = output_bases(folder, meshes)
    if args.ckpt and (args.seams in (None, "model") or (args.compare and "model" in args.compare)):
        from seamgpt.train.generate import preload_model

        preload_model(args.ckpt, args.device, args.memory_mb)  # built once for every mesh
    mode = "rss" if args.ckpt and _model_on_gpu(args.device) else "as"  # as for one mesh (infer.cli._infer)
    rows = []
    bar = tqdm(total=len(meshes), unit="mesh", file=sys.stderr, dynamic_ncols=True)
    for path in meshes:
        name = str(path.relative_to(folder))
        bar.set_postfix_str(name, refresh=True)
        row = {"mesh": name, "seams": args.seams or "", "faces": "", "charts": "", "distortion": "", "worst_chart": "",
               "seconds": "", "output": "", "error": ""}
        t = time.perf_counter()
        try:
            with resource_limits(str(path), args.timeout, args.memory_mb, memory_mode=mode):
                mesh = _load(path)
                source = default_source(args, mesh)
                out = out_dir / f"{bases[path]}.{source_tag(source)}.glb"
                row.update(seams=source, faces=mesh.n_faces, output=str(out))
                if existing_outputs(out) and not args.overwrite:
                    if explicit:
                        raise CLIError(f"{out}: already there; --overwrite replaces it, or give another -o")
                    _refuse_default_clash(out, path, source, False)
                try:
                    report = infer_mesh(mesh, out, infer_config(args, source))
                except UnwrapError as exc:
                    raise CLIError(str(exc)) from exc
            row.update(charts=report["charts"], distortion=round(report["distortion"]["mean"], 4),
                       worst_chart=round(report["worst_chart"], 3))
            for w in report.get("warnings", []):
                bar.write(f"warning: {w}", file=sys.stderr)
        except KeyboardInterrupt:
            raise
        except (Exception, LimitExceeded) as exc:  # one mesh's failure is its row; the run goes on
            msg = " ".join(str(exc).split()) or type(exc).__name__
            if not isinstance(exc, (CLIError, OSError, ValueError, LimitExceeded)):
                msg = f"{type(exc).__name__}: {msg}"  # not an input error: name its kind
            row["error"] = msg
            bar.write(f"{name}: error: {msg}", file=sys.stderr)
        row["seconds"] = round(time.perf_counter() - t, 2)
        rows.append(row)
        bar.update(1)
    bar.close()
    out_dir.mkdir(parents=True, exist_ok=True)
    from seamgpt.seam_extract.files import atomic_path

    with atomic_path(out_dir / "summary.csv") as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, COLUMNS)
        w.writeheader()
        w.writerows(rows)
    failed = sum(1 for r in rows if r["error"])
    if args.json:
        import json

        print(json.dumps(rows, indent=1))
    else:
        print(summary_table(rows))
    print(f"{len(rows) - failed} of {len(rows)} meshes unwrapped into {out_dir}/ ({failed} failed); "
          f"table in {out_dir / 'summary.csv'}", file=sys.stderr)
    return 1 if failed else 0


def summary_table(rows: list[dict]) -> str:
    """One line per mesh: seams, faces, charts, distortion, worst chart, seconds; a failed mesh's
    error in place of its figures."""
    head = ("mesh", "seams", "faces", "charts", "distortion", "worst chart", "seconds")
    cells = [[str(r["mesh"]), str(r["seams"]), str(r["faces"]),
              *((str(r["charts"]), f"{r['distortion']:.4f}", f"{r['worst_chart']:.3f}") if not r["error"] else ("-", "-", "-")),
              f"{r['seconds']:.1f}"] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "  ".join("-" * w for w in widths)]
    for r, c in zip(rows, cells):
        line = "  ".join(x.ljust(w) for x, w in zip(c, widths)).rstrip()
        lines.append(line + (f"  error: {r['error']}" if r["error"] else ""))
    return "\n".join(lines)
