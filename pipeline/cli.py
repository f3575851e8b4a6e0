"""`seamgpt data ...`: manifests, builds, the index, SQL and statistics.

    seamgpt data build manifests/demo.toml -o data_out && seamgpt data index data_out
    seamgpt data sql data_out "SELECT split, count(*) AS n FROM splits GROUP BY split"
    seamgpt data stats data_out
    seamgpt data manifest folder ../shared/meshes -o /tmp/shared_manifest.parquet   (+ .missing.parquet)
    seamgpt data review data_out --reason overlapping_uv -o /tmp/overlap.html
    seamgpt data demo-assets /tmp/demo_assets --n 50
    seamgpt data build manifests/demo.toml -o /tmp/smoke --no-ray --workers 1   (CPU smoke run)
    seamgpt data build SPEC -o OUT --remesh-backend pymeshlab   (MeshLab's decimator: the meshlab extra)
"""

from __future__ import annotations

import sys
from pathlib import Path


def _cli_error(msg: str):
    from seamgpt.seam_extract.errors import CLIError

    return CLIError(msg)


def _manifest(args) -> int:
    from seamgpt.seam_extract.tables import write_table_atomic
    from seamgpt.pipeline.manifest.schema import missing_path_for, missing_table
    from seamgpt.pipeline.manifest.sources import scan
    from seamgpt.pipeline.manifest.table import build_manifest, manifest_summary

    if args.annotations and args.kind != "objaverse-xl":
        raise _cli_error("--annotations is read for objaverse-xl only")
    cands, missing = scan(args.kind, args.root, annotations=args.annotations)
    table, counts = build_manifest(cands, threads=args.threads, missing=missing)
    if args.dedup == "geometry":
        from seamgpt.pipeline.dedup import deduplicate
        from seamgpt.pipeline.spec import BuildSpec, SourceSpec

        # the build's default per-asset limits (time, memory, file size) for the loads
        spec = BuildSpec(name="manifest", sources=(SourceSpec(kind="manifest", root=str(Path(args.output).resolve())),))
        table = deduplicate(table, counts, spec, workers=args.workers, log=print)
    write_table_atomic(table, Path(args.output))
    write_table_atomic(missing_table(missing), missing_path_for(args.output))
    print(manifest_summary(args.output, counts, missing) + f"; missing rows in {missing_path_for(args.output)}")
    return 0


def _corpus(args) -> int:
    import json

    from seamgpt.pipeline.corpus import annotate, annotation_summary, read_repositories
    from seamgpt.seam_extract.tables import write_table_atomic

    entries = read_repositories(args.repos)
    table, counts = annotate(args.root, entries)
    write_table_atomic(table, Path(args.output))
    summ = annotation_summary(table)
    print(f"{args.output}: {counts['files']} files from {counts['repositories']} repositories "
          f"({counts['excluded']} excluded by rule, {len(counts['absent_repositories'])} listed repositories not laid out); "
          f"license terms {json.dumps(summ['license_terms'])}")
    return 0


def _build(args) -> int:
    from seamgpt.pipeline.build import run_build
    from seamgpt.pipeline.plan import read_spec_arg
    from seamgpt.pipeline.summary import format_summary

    if Path(args.spec).is_dir():
        raise _cli_error(f"{args.spec}: is a folder, not a spec or manifest; make a manifest of it first: "
                         f"seamgpt data manifest folder {args.spec} -o manifest.parquet && "
                         f"seamgpt data build manifest.parquet -o {args.output}")
    if Path(args.output).exists() and not Path(args.output).is_dir():
        raise _cli_error(f"{args.output}: exists and is not a folder; -o names the build's output folder")
    spec = read_spec_arg(args.spec)
    if args.remesh_backend is not None:
        import dataclasses

        spec = dataclasses.replace(spec, remesh=dataclasses.replace(spec.remesh, backend=args.remesh_backend))
    if args.workers is not None and args.workers < 1:
        raise _cli_error("--workers must be >= 1")
    summary = run_build(
        spec,
        args.output,
        workers=args.workers,
        use_ray=not args.no_ray,
        address=args.address,
        progress=not args.quiet and sys.stderr.isatty() or args.progress,
    )
    print(format_summary(summary))
    if summary["this_run"]["failed_shards"] or not summary["accounted"]:
        return 1
    return 0


def _index(args) -> int:
    from seamgpt.pipeline.index import build_index

    build_index(args.out, partial=args.partial)
    return 0


def _sql(args) -> int:
    from seamgpt.pipeline.index import format_rows, query_rows

    cols, rows, more = query_rows(args.out, args.query, max_rows=args.max_rows, timeout_s=args.timeout,
                                  memory_mb=args.memory_mb, threads=args.threads)
    if cols:
        print(format_rows(cols, rows, args.format, args.max_rows, more=more))
    if more and args.format != "table":  # the table says it in its last line; CSV and JSON stay parseable
        print(f"seamgpt data sql: first {len(rows)} rows written; the query stopped there (--max-rows {args.max_rows})",
              file=sys.stderr)
    return 0


def _attribution(args) -> int:
    import csv

    from seamgpt.pipeline.index import attribution_rows
    from seamgpt.seam_extract.files import atomic_path

    cols, rows = attribution_rows(args.out, [s.strip() for s in args.splits.split(",") if s.strip()])
    with atomic_path(Path(args.output)) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows(rows)
    repos = {r[0] for r in rows}
    print(f"{args.output}: {len(rows)} assets of {len(repos)} repositories ({args.splits})")
    return 0


def _stats(args) -> int:
    from seamgpt.pipeline.index import stats_text

    print(stats_text(args.out))
    return 0


def _review(args) -> int:
    from seamgpt.pipeline.review import review_sheet

    n = review_sheet(args.out, args.reason, args.output, limit=args.limit, order=args.order, log=lambda *a: None)
    print(f"{args.output}: {n} asset(s) of {args.out} with reason {args.reason}")
    return 0


def _demo_assets(args) -> int:
    from seamgpt.pipeline.demo import make_demo_assets

    paths = make_demo_assets(args.dir, args.n, args.seed, args.assemblies)
    print(f"{args.dir}: {len(paths)} demo assets (+ INVENTORY.csv)")
    return 0


def register(sub) -> None:
    data = sub.add_parser("data", help="data engine: manifest, build, index, sql, stats", description=__doc__.splitlines()[0])
    dsub = data.add_subparsers(dest="data_command", metavar="DATA_COMMAND")
    data.set_defaults(func=lambda args: (data.print_help(), 2)[1])

    p = dsub.add_parser("manifest", help="walk an offline dataset layout into a manifest Parquet")
    p.add_argument("kind", choices=["objaverse", "objaverse-xl", "3d-future", "folder"])
    p.add_argument("root", help="root folder of the layout")
    p.add_argument("-o", "--output", required=True, help="manifest .parquet to write")
    p.add_argument("--threads", type=int, default=4, help="hashing threads")
    p.add_argument("--annotations", default=None, help="objaverse-xl: an annotation Parquet to read instead of ROOT's own "
                                                       "(e.g. manifests/corpus/github.parquet)")
    p.add_argument("--dedup", choices=("geometry", "sha256"), default="geometry",
                   help="collapse the same model in other files (format, Draco, vertex order, pose, scale; one isolated "
                        "load per file) or byte-identical files only (default: geometry)")
    p.add_argument("--workers", type=int, default=2, help="isolated loaders for --dedup geometry (default 2)")
    p.set_defaults(func=_manifest)

    p = dsub.add_parser("corpus", help="annotate laid-out public repositories as Objaverse-XL GitHub annotations",
                        description="Maintainers' step: ROOT/github/repos/<org>/<repo>/ (the objaverse package's 'files' layout) "
                                    "and the curated repositories file -> an annotation Parquet (pipeline.corpus).")
    p.add_argument("root", help="download dir holding github/repos/<org>/<repo>/")
    p.add_argument("--repos", required=True, help="repositories TOML (e.g. manifests/corpus/repositories.toml)")
    p.add_argument("-o", "--output", required=True, help="annotation .parquet to write")
    p.set_defaults(func=_corpus)

    p = dsub.add_parser("build", help="build shards from a spec (manifests/*.toml) or a manifest .parquet")
    p.add_argument("spec", help="TOML build spec, or a manifest .parquet (default spec)")
    p.add_argument("-o", "--output", required=True, help="output folder (rerun to resume)")
    p.add_argument("--workers", type=int, default=None, help="parallel workers (default: spec build.workers, 0 = all CPUs)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: $RAY_ADDRESS, else a local Ray)")
    p.add_argument("--no-ray", action="store_true", help="run in this process (still with the isolated child)")
    p.add_argument("--remesh-backend", choices=("ours", "pymeshlab"), default=None,
                   help="decimator for meshes over the face budget (default: the spec's [remesh] backend, 'ours'); "
                        "pymeshlab needs the seamgpt[meshlab] extra and keeps no island guarantee")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--progress", action="store_true", help="progress bar even when stderr is not a terminal")
    p.set_defaults(func=_build)

    p = dsub.add_parser("index", help="write OUT/index.duckdb (tables samples, assets, missing, rejects, splits, build; view samples_full)")
    p.add_argument("out")
    p.add_argument("--partial", action="store_true", help="index an unfinished build (recorded in the build table)")
    p.set_defaults(func=_index)

    p = dsub.add_parser("sql", help="run a read-only SQL query on OUT/index.duckdb")
    p.add_argument("out")
    p.add_argument("query")
    p.add_argument("--format", choices=["table", "csv", "json"], default="table")
    p.add_argument("--max-rows", type=int, default=200, help="rows fetched and shown (every format); the query stops there")
    p.add_argument("--timeout", type=float, default=60.0, metavar="S", help="stop the query after S seconds (0: none)")
    p.add_argument("--memory-mb", type=int, default=2048, metavar="MB", help="DuckDB's memory limit for the query")
    p.add_argument("--threads", type=int, default=None, help="DuckDB threads (default: the CPUs this process may use, at most 8)")
    p.set_defaults(func=_sql)

    p = dsub.add_parser("attribution", help="what attribution needs for every asset of some splits (a model card's credits), as CSV")
    p.add_argument("out")
    p.add_argument("--splits", default="pretrain", help="comma list of splits (default: pretrain, what a model trains on)")
    p.add_argument("-o", "--output", required=True, help="the .csv to write")
    p.set_defaults(func=_attribution)

    p = dsub.add_parser("stats", help="counts per split and source, reject reasons, histograms")
    p.add_argument("out")
    p.set_defaults(func=_stats)

    p = dsub.add_parser("review", help="contact sheet (HTML) of a build's assets for one reject reason, or 'accepted'")
    p.add_argument("out", help="build output folder")
    p.add_argument("--reason", required=True, help="a reject reason (overlapping_uv, random_uv, ...) or 'accepted'")
    p.add_argument("-o", "--output", required=True, help="sheet .html to write")
    p.add_argument("--limit", type=int, default=60, help="assets shown (default 60)")
    p.add_argument("--order", default="", help="show the largest values of this metric first (e.g. uv_damaged_overlap_frac)")
    p.set_defaults(func=_review)

    p = dsub.add_parser("demo-assets", help="write the procedural demo meshes (OBJ/GLB) into DIR")
    p.add_argument("dir")
    p.add_argument("--n", type=int, default=400)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--assemblies", type=float, default=0.0, help="fraction of assets with smaller parts stuck on (0-1)")
    p.set_defaults(func=_demo_assets)
