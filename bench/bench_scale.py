"""Paper scale on the data path: N synthetic samples in the real shard layout, then `data index`,
each README query, the split rules, `data stats` and the trainer's loader, timed.

    python bench/bench_scale.py --smoke                                     # 2K + 5K rows, about a minute
    python bench/bench_scale.py --rows 200000 --json bench/results/bench_scale_200k.json
    nohup nice -n 10 python bench/bench_scale.py --rows 2000000 --out /tmp/scale2m \\
        --json bench/results/bench_scale_2m.json > /tmp/scale2m.log 2>&1 &
    python bench/bench_scale.py --profile-from /tmp/shared_out              # refresh bench/shared_profile.json

The rows are not meshes: each is drawn from bench/shared_profile.json, the accepted samples of a
real build over ../shared/meshes (token count, face and vertex counts, R, islands, quality, filter
metrics), with its counts scaled by a random factor; the tokens are that many random coordinates
between BOS and EOS, and the geometry is one small placeholder mesh (an icosphere). Rejects follow
the profile's reject reasons. Every row is labelled synthetic in `assets` (source `synthetic`,
metadata {"synthetic": true}). The shards, rejects, done markers, manifest and spec.json have the
layout and schema of `seamgpt data build` (pipeline/shards.py), so `data index`, `data sql`,
`data stats` and the trainer read them as they read a real build.

Every step runs at 20K rows (the baseline) and at N; the loader runs in a fresh process per size,
so its peak RSS is its own. Writes --json (default bench/results/bench_scale.json).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import resource
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402

PROFILE = REPO / "bench" / "shared_profile.json"
SPEC = REPO / "manifests" / "objaverse-pretrain.toml"  # the paper's split rules and max_tokens
BASELINE_ROWS = 20_000
BOS, EOS = 1024, 1025


# ------------------------------------------------------------------------------- the profile


def profile_from_build(out: Path) -> dict:
    """Scalar columns of every accepted sample of a real build, its reject reasons and its disk use."""
    import duckdb

    from seamgpt.pipeline.shards import SAMPLE_SCHEMA

    list_cols = {"norm_center", "vertices", "faces", "tokens"}
    text_cols = {"asset_id", "source", "source_uid", "path", "file_type", "license", "metrics_json", "spec_hash"}
    cols = [f.name for f in SAMPLE_SCHEMA if f.name not in list_cols | text_cols]
    con = duckdb.connect()
    shards = str(out / "shards" / "*.parquet")
    rows = con.execute(f"SELECT {', '.join(cols)} FROM read_parquet('{shards}') ORDER BY n_tokens").fetchall()
    if not rows:
        raise SystemExit(f"{out}: no accepted samples to profile")
    rejects = con.execute(f"SELECT stage || ':' || reason, count(*) FROM read_parquet('{out / 'rejects' / '*.parquet'}') GROUP BY ALL ORDER BY 1").fetchall()
    shard_bytes = sum(p.stat().st_size for p in (out / "shards").glob("*.parquet"))
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else {}
    return {
        "from": "accepted samples of `seamgpt data build` over ../shared/meshes (bench_scale.py --profile-from)",
        "columns": cols,
        "samples": [[None if isinstance(v, float) and not np.isfinite(v) else v for v in r] for r in rows],
        "rejects": dict(rejects),
        "manifest_rows": summary.get("manifest_rows", len(rows) + sum(n for _, n in rejects)),
        "bytes_per_sample": shard_bytes / len(rows),
        "assets_per_cpu_s": summary.get("assets_per_cpu_s"),
    }


# ------------------------------------------------------------------------------- the rows


def _placeholder_mesh() -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1)
    return np.asarray(m.vertices, np.float32).ravel(), np.asarray(m.faces, np.int32).ravel()


def _list_array(lengths: np.ndarray, values: np.ndarray, typ: pa.DataType) -> pa.Array:
    offsets = np.zeros(len(lengths) + 1, np.int32)  # a shard stays far below 2^31 values
    np.cumsum(lengths, out=offsets[1:])
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(values, typ))


def synth_samples(ids: list[str], uids: list[str], prof: dict, rng: np.random.Generator, max_tokens: int,
                  spec_hash: str, mesh: tuple[np.ndarray, np.ndarray]) -> pa.Table:
    """One shard's samples (ids sorted) in SAMPLE_SCHEMA, each drawn from a profile sample."""
    from seamgpt.filters import METRIC_COLUMNS
    from seamgpt.pipeline.shards import SAMPLE_SCHEMA

    n = len(ids)
    cols = prof["columns"]
    P = np.array([[np.nan if v is None else float(v) for v in r] for r in prof["samples"]], np.float64)
    P = P[P[:, cols.index("n_tokens")] <= max_tokens] if max_tokens else P  # longer ones are rejects
    pick = P[rng.integers(0, len(P), n)]
    col = {c: pick[:, i] for i, c in enumerate(cols)}
    f = np.exp(rng.normal(0.0, 0.25, n))  # one size factor per row: counts stay consistent
    cap = (max_tokens - 2) // 6 if max_tokens else 1 << 30
    n_seg = np.clip(np.round(col["n_segments"] * f), 1, cap).astype(np.int64)
    n_tok = 2 + 6 * n_seg
    nv = np.maximum(4, np.round(col["n_vertices"] * f)).astype(np.int64)
    nf_orig = np.maximum(4, np.round(col["n_faces_orig"] * f)).astype(np.int64)
    remeshed = nf_orig > 20000
    nf = np.where(remeshed, 20000, nf_orig)
    tokens = rng.integers(0, 1024, int(n_tok.sum()), dtype=np.uint16)
    ends = np.cumsum(n_tok)
    tokens[ends - n_tok] = BOS
    tokens[ends - 1] = EOS
    mv, mf = mesh
    scale = np.repeat(rng.uniform(0.5, 1.0, n).astype(np.float32), len(mv))
    data = {
        "asset_id": pa.array(ids, pa.string()),
        "source": pa.array(["synthetic"] * n, pa.string()),
        "source_uid": pa.array(uids, pa.string()),
        "path": pa.array([f"/synthetic/{u}.glb" for u in uids], pa.string()),
        "file_type": pa.array(["glb"] * n, pa.string()),
        "license": pa.array(np.array(["CC-BY-4.0", "CC0-1.0", "CC-BY-NC-4.0", "MIT"])[rng.integers(0, 4, n)], pa.string()),
        "n_faces_orig": nf_orig.astype(np.int32), "n_vertices_orig": np.round(col["n_vertices_orig"] * f).astype(np.int32),
        "n_faces": nf.astype(np.int32), "n_vertices": nv.astype(np.int32), "remeshed": remeshed,
        "norm_center": pa.FixedSizeListArray.from_arrays(pa.array(rng.normal(0, 1, 3 * n)), 3),
        "norm_scale": rng.uniform(0.1, 10.0, n),
        "vertices": _list_array(np.full(n, len(mv)), np.tile(mv, n) * scale, pa.float32()),
        "faces": _list_array(np.full(n, len(mf)), np.tile(mf, n), pa.int32()),
        "tokens": _list_array(n_tok, tokens, pa.uint16()),
        "n_tokens": n_tok.astype(np.int32), "n_segments": n_seg.astype(np.int32),
        "n_degenerate": np.zeros(n, np.int32), "n_duplicate": np.zeros(n, np.int32),
        "islands": np.maximum(1, np.round(col["islands"] * f)).astype(np.int32),
        "islands_orig": np.maximum(1, np.round(col["islands_orig"] * f)).astype(np.int32),
        "seam_edges": np.round(col["seam_edges"] * f).astype(np.int32),
        "seam_length": col["seam_length"] * f,
        "R": n_seg / nv,
        "boundary_edges": np.round(col["boundary_edges"] * f).astype(np.int32),
        "quality": np.clip(col["quality"] + rng.normal(0.0, 0.05, n), 0.0, 1.0),
    }
    # a profile written before overlap was split into damage and stacked copies counts all of its
    # overlap as damage (the stricter reading); the finetune rule reads uv_damaged_overlap_frac
    proxy = {"uv_damaged_overlap_frac": "uv_overlap_frac"}
    for k in METRIC_COLUMNS:
        src = k if k in col else proxy.get(k)
        data[k] = col[src] if src in col else np.full(n, np.nan)
    data["metrics_json"] = pa.array(['{"synthetic": true}'] * n, pa.string())
    data["spec_hash"] = pa.array([spec_hash] * n, pa.string())
    arrays = [data[fl.name] if isinstance(data[fl.name], pa.Array) else pa.array(data[fl.name], fl.type) for fl in SAMPLE_SCHEMA]
    return pa.Table.from_arrays([a.cast(fl.type) if a.type != fl.type else a for a, fl in zip(arrays, SAMPLE_SCHEMA)], schema=SAMPLE_SCHEMA)


def synth_rejects(ids: list[str], uids: list[str], prof: dict, rng: np.random.Generator) -> pa.Table:
    from seamgpt.pipeline.shards import REJECT_SCHEMA

    n = len(ids)
    keys = sorted(prof["rejects"])
    w = np.array([prof["rejects"][k] for k in keys], np.float64)
    pick = [keys[i].split(":", 1) for i in rng.choice(len(keys), n, p=w / w.sum())] if n else []
    data = {
        "asset_id": ids, "source": ["synthetic"] * n, "source_uid": uids, "path": [f"/synthetic/{u}.glb" for u in uids],
        "file_type": ["glb"] * n, "license": ["CC-BY-4.0"] * n,
        "stage": [s for s, _ in pick], "reason": [r for _, r in pick], "detail": ["synthetic reject"] * n,
        "n_faces": rng.integers(20, 200000, n).astype(np.int32), "metrics_json": ['{"synthetic": true}'] * n,
    }
    return pa.Table.from_arrays([pa.array(data[f.name], f.type) for f in REJECT_SCHEMA], schema=REJECT_SCHEMA)


_STATE: dict = {}  # what forked writer processes share (set before the fork, never pickled)


def _write_shard(k: int) -> int:
    """Write synthetic shard k (samples, rejects, done marker); returns its sample bytes."""
    from seamgpt.pipeline.plan import shard_done
    from seamgpt.seam_extract.files import file_sha256
    from seamgpt.seam_extract.files import write_text_atomic
    from seamgpt.seam_extract.tables import write_table_atomic

    st = _STATE
    t = st["tasks"][k]
    out, b = st["out"], st["build"]
    if shard_done(out, t.name):  # written by an earlier, interrupted run
        return (out / "shards" / f"{t.name}.parquet").stat().st_size
    sl = slice(t.offset, t.offset + t.length)
    sel, sid, suid = st["is_sample"][sl], st["ids"][sl], st["uids"][sl]
    srng = np.random.default_rng([st["seed"], 2, t.shard])
    samples = synth_samples([a for a, s in zip(sid, sel) if s], [u for u, s in zip(suid, sel) if s], st["prof"], srng, b.max_tokens, st["spec_hash"], st["mesh"])
    rejects = synth_rejects([a for a, s in zip(sid, sel) if not s], [u for u, s in zip(suid, sel) if not s], st["prof"], srng)
    sp, rp = out / "shards" / f"{t.name}.parquet", out / "rejects" / f"{t.name.replace('shard', 'rejects', 1)}.parquet"
    for table, path in ((samples, sp), (rejects, rp)):  # as seam_extract.tables.write_shard writes
        write_table_atomic(table, path, row_group_size=max(1, b.row_group_rows), write_statistics=True)
    marker = {"shard": t.name, "rows": t.length, "samples": samples.num_rows, "rejects": rejects.num_rows,
              "reasons": dict(Counter(rejects.column("reason").to_pylist())), "shard_bytes": sp.stat().st_size,
              "reject_bytes": rp.stat().st_size, "shard_sha256": file_sha256(sp), "reject_sha256": file_sha256(rp),
              "timing_s": {}, "synthetic": True}
    write_text_atomic(out / "_done" / f"{t.name}.json", json.dumps(marker, indent=1, sort_keys=True))
    return marker["shard_bytes"]


def write_synthetic_build(out: Path, n_samples: int, *, seed: int = 0, shard_rows: int | None = None,
                          reject_ratio: float = 0.25, jobs: int = 1, log=print) -> dict:
    """N synthetic samples (+ rejects) into OUT in the layout of `seamgpt data build`. Shard k
    depends only on (seed, k): `jobs` processes write disjoint shards, and a rerun after an
    interruption skips the shards whose done marker is there."""
    import multiprocessing as mp

    from seamgpt.pipeline.plan import plan_shards
    from seamgpt.pipeline.manifest.parquet import read_manifest
    from seamgpt.seam_extract.tables import write_table_atomic
    from seamgpt.pipeline.manifest.schema import MANIFEST_SCHEMA
    from seamgpt.pipeline.spec import load_spec

    t0 = time.perf_counter()
    prof = json.loads(PROFILE.read_text())
    spec = load_spec(SPEC)
    b = spec.build
    shard_rows = shard_rows or b.shard_rows
    too_long = sum(r[prof["columns"].index("n_tokens")] > b.max_tokens for r in prof["samples"]) if b.max_tokens else 0
    if too_long:  # profile samples over the spec's max_tokens would be rejects of the real build
        prof["rejects"]["tokenize:too_many_tokens"] = prof["rejects"].get("tokenize:too_many_tokens", 0) + too_long
    out.mkdir(parents=True, exist_ok=True)
    (out / "_done").mkdir(exist_ok=True)
    d = spec.to_dict()
    d["name"] = "synthetic-scale"
    d["build"]["shard_rows"] = shard_rows
    (out / "spec.json").write_text(json.dumps({"content_hash": spec.content_hash, "spec": d, "spec_path": str(SPEC), "synthetic": True}, indent=1))
    n_rej = int(round(n_samples * reject_ratio))
    total = n_samples + n_rej
    rng = np.random.default_rng([seed, 1])
    is_sample = np.zeros(total, bool)
    is_sample[rng.choice(total, n_samples, replace=False)] = True
    uids = [f"synthetic/{i:09d}" for i in range(total)]
    mpath = out / "manifest.parquet"
    manifest = read_manifest(mpath) if mpath.is_file() else None
    if manifest is None or manifest.num_rows != total:
        ids = sorted(hashlib.sha256(f"synthetic:{seed}:{i}".encode()).hexdigest() for i in range(total))
        cols = {
            "asset_id": ids, "source": ["synthetic"] * total, "source_uid": uids, "path": [f"/synthetic/{u}.glb" for u in uids],
            "file_type": ["glb"] * total, "license": ["CC-BY-4.0"] * total, "companions": [[] for _ in range(total)],
            "metadata": ['{"synthetic": true}'] * total, "size_bytes": np.full(total, 1 << 20, np.int64),
            "duplicates": [[] for _ in range(total)],
        }
        # the typed metadata columns a real source fills stay NULL for synthetic rows
        manifest = pa.table({f.name: cols[f.name] if f.name in cols else pa.nulls(total, f.type) for f in MANIFEST_SCHEMA}, schema=MANIFEST_SCHEMA)
        write_table_atomic(manifest, mpath)
    else:
        ids = manifest.column("asset_id").to_pylist()
    tasks = plan_shards(manifest, shard_rows)
    _STATE.update(tasks=tasks, out=out, build=b, is_sample=is_sample, ids=ids, uids=uids, seed=seed, prof=prof,
                  spec_hash=spec.content_hash, mesh=_placeholder_mesh())
    log(f"  {out}: manifest of {total} rows ready ({time.perf_counter() - t0:.0f} s); writing {len(tasks)} shards with {jobs} process(es)")
    shard_bytes = 0
    try:
        if jobs > 1:
            with mp.get_context("fork").Pool(jobs) as pool:
                for i, nb in enumerate(pool.imap_unordered(_write_shard, range(len(tasks)), chunksize=4)):
                    shard_bytes += nb
                    if i % 500 == 0:
                        log(f"  {out}: {i} of {len(tasks)} shards ({time.perf_counter() - t0:.0f} s)")
        else:
            for k in range(len(tasks)):
                shard_bytes += _write_shard(k)
                if k % 500 == 0:
                    log(f"  {out}: {k} of {len(tasks)} shards ({time.perf_counter() - t0:.0f} s)")
    finally:
        _STATE.clear()
    return {"rows": n_samples, "rejects": n_rej, "shards": len(tasks), "write_seconds": round(time.perf_counter() - t0, 2),
            "shard_bytes": shard_bytes, "bytes_per_sample": round(shard_bytes / max(1, n_samples), 1)}


# ------------------------------------------------------------------------------- the timings


def readme_queries() -> dict[str, str]:
    """The numbered queries of the README's data-engine section, as documented."""
    text = (REPO / "README.md").read_text()
    m = re.search(r"useful queries.*?```sql\n(.*?)```", text, re.S)
    if not m:
        raise SystemExit(f"{REPO / 'README.md'}: no ```sql block after 'useful queries'")
    out, name, buf = {}, None, []
    for line in m.group(1).splitlines():
        h = re.match(r"--\s*(\d+)\.\s*(.*)", line)
        if h:
            if name:
                out[name] = " ".join(buf)
            name, buf = f"q{h.group(1)}", []
        elif line.strip():
            buf.append(line.strip())
    if name:
        out[name] = " ".join(buf)
    return out


def cpu_s() -> float:
    """CPU seconds of this process, all threads: the work, beside the wall time a shared box stretches."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def time_queries(out: Path, cpu: dict | None = None) -> tuple[dict, dict]:
    from seamgpt.pipeline.index import connect_ro

    first, second = {}, {}
    cpu = {} if cpu is None else cpu
    for name, sql in readme_queries().items():
        for store in (first, second):
            con = connect_ro(out)
            t, c = time.perf_counter(), cpu_s()
            con.execute(sql).fetchall()
            store[name] = round(time.perf_counter() - t, 3)
            cpu.setdefault(name, round(cpu_s() - c, 3))
            con.close()
    return first, second


def open_loader(out: Path, split: str, seed: int = 0):
    """The trainer's loader over one split: an iterator of training samples, as `seamgpt train`
    reads them (train.data.ShardSource streams row groups; only the split's membership is held)."""
    from seamgpt.train.config import named_run_config
    from seamgpt.train.data import BatchStream, SampleConfig, ShardSource

    run = named_run_config("small")
    e = run.model.encoder
    cfg = SampleConfig(n_vertex_points=e.n_vertex_points, n_edge_points=e.n_points - e.n_vertex_points,
                       max_window=run.train.max_window, augment=True, seed=seed)
    stream = BatchStream(ShardSource(out, split), cfg, batch_size=1, grad_accum=1)
    step = 0
    while True:
        for batch in stream[step]:
            yield batch
        step += 1


def _peak_rss_kb() -> int:
    """This process's own peak RSS. Not ru_maxrss: Linux carries that across fork and exec, so a
    child started by the bench would report the bench's own peak (its DuckDB index build)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _loader_child(out: str, split: str, seconds: float) -> None:
    rss0 = _peak_rss_kb()
    t_open = time.perf_counter()
    it = open_loader(Path(out), split)
    first = next(it)
    opened = time.perf_counter() - t_open
    n, tokens, t0 = 0, 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds or n < 3:
        b = next(it) if n else first
        n += b["tokens"].shape[0]
        tokens += int((b["tokens"] >= 0).sum())
    dt = time.perf_counter() - t0
    print(json.dumps({"samples_per_s": n / dt, "tokens_per_s": tokens / dt, "samples": n, "open_s": round(opened, 2),
                      "peak_rss_mb": _peak_rss_kb() / 1024, "rss_after_import_mb": rss0 / 1024}))


def time_loader(out: Path, split: str, seconds: float) -> dict:
    # in a child of its own, so that its peak RSS is the loader's alone
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    code = f"import sys; sys.path.insert(0, {str(REPO / 'bench')!r}); import bench_scale; bench_scale._loader_child({str(out)!r}, {split!r}, {seconds!r})"
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if r.returncode != 0:
        return {"error": r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}"}
    return json.loads(r.stdout.strip().splitlines()[-1])


def time_train_step(length: int) -> dict:
    sys.path.insert(0, str(REPO / "bench"))
    from bench_train import run_one

    return run_one({"config": "small", "length": length, "steps": 1, "threads": 1, "device": "cpu"})


def run_size(out: Path, rows: int, args, log=print) -> dict:
    from seamgpt.pipeline.index import build_index, connect_ro, stats_text

    res = {"rows": rows, "out": str(out)}
    if not args.reuse or not (out / "_done").is_dir():
        res["write"] = write_synthetic_build(out, rows, seed=args.seed, shard_rows=args.shard_rows, jobs=args.jobs, log=log)
        log(f"{rows} rows written: {res['write']}")
    else:  # reused: its disk use from the files
        nb = sum(p.stat().st_size for p in (out / "shards").glob("*.parquet"))
        res["write"] = {"reused": True, "shard_bytes": nb, "bytes_per_sample": round(nb / max(1, rows), 1)}
    steps = {}
    t, c = time.perf_counter(), cpu_s()
    build_index(out, log=log, timings=steps)
    res["index_seconds"] = round(time.perf_counter() - t, 2)
    res["index_cpu_seconds"] = round(cpu_s() - c, 2)
    res["index_step_seconds"] = steps
    res["split_seconds"] = steps.get("splits")
    res["index_bytes"] = (out / "index.duckdb").stat().st_size
    con = connect_ro(out)
    res["split_counts"] = dict(con.execute("SELECT split, count(*) FROM splits GROUP BY split ORDER BY split").fetchall())
    con.close()
    res["query_cpu_seconds"] = {}
    res["query_seconds"], res["query_seconds_again"] = time_queries(out, res["query_cpu_seconds"])
    t, c = time.perf_counter(), cpu_s()
    stats_text(out)
    res["stats_seconds"] = round(time.perf_counter() - t, 2)
    res["stats_cpu_seconds"] = round(cpu_s() - c, 2)
    log(f"{rows} rows: index {res['index_seconds']} s {steps}, queries {res['query_seconds']}, stats {res['stats_seconds']} s, splits {res['split_counts']}")
    if not args.no_loader:
        res["loader"] = time_loader(out, "pretrain", args.loader_seconds)
        log(f"{rows} rows: loader {res['loader']}")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=200_000, help="synthetic samples of the large run (baseline: 20K)")
    ap.add_argument("--json", default=str(REPO / "bench" / "results" / "bench_scale.json"))
    ap.add_argument("--out", default="/tmp/bench_scale", help="folder for the synthetic builds (ROWS/ below it)")
    ap.add_argument("--shard-rows", type=int, default=None, help="rows per shard (default: the paper spec's 512)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1, help="processes writing the synthetic shards")
    ap.add_argument("--reuse", action="store_true", help="keep an already written synthetic build of that size")
    ap.add_argument("--keep", action="store_true", help="leave the synthetic shards on disk afterwards")
    ap.add_argument("--write-only", action="store_true", help="write the synthetic build of --rows into OUT/ROWS and stop (time the rest later with --reuse)")
    ap.add_argument("--no-loader", action="store_true")
    ap.add_argument("--loader-seconds", type=float, default=20.0)
    ap.add_argument("--train-length", type=int, default=2048, help="tokens of the `small` training step timed beside the loader")
    ap.add_argument("--smoke", action="store_true", help="2K and 5K rows, short loader runs, no training step")
    ap.add_argument("--profile-from", default=None, help="write bench/shared_profile.json from a real build OUT and exit")
    args = ap.parse_args(argv)
    if args.profile_from:
        prof = profile_from_build(Path(args.profile_from))
        PROFILE.write_text(json.dumps(prof, indent=1))
        print(f"{PROFILE}: {len(prof['samples'])} samples, {sum(prof['rejects'].values())} rejects, {prof['bytes_per_sample']:.0f} bytes/sample")
        return 0
    if not PROFILE.is_file():
        raise SystemExit(f"{PROFILE}: missing; make it with --profile-from OUT (a build over ../shared/meshes)")
    if args.write_only:
        print(json.dumps(write_synthetic_build(Path(args.out) / str(args.rows), args.rows, seed=args.seed, shard_rows=args.shard_rows, jobs=args.jobs)))
        return 0
    sizes = [2000, 5000] if args.smoke else sorted({BASELINE_ROWS, args.rows})
    if args.smoke:
        args.loader_seconds, args.shard_rows = 3.0, args.shard_rows or 256
    prof = json.loads(PROFILE.read_text())
    result = {"rows": sizes[-1], "baseline_rows": sizes[0], "machine": {"cpus": os.cpu_count(), "load_avg_start": os.getloadavg()},
              "profile": {"samples": len(prof["samples"]), "real_bytes_per_sample": prof["bytes_per_sample"], "assets_per_cpu_s": prof["assets_per_cpu_s"]},
              "sizes": {}}
    for n in sizes:
        out = Path(args.out) / str(n)
        result["sizes"][str(n)] = run_size(out, n, args)
        if not args.keep and n != sizes[0]:
            import shutil

            for sub in ("shards", "rejects", "_done"):
                shutil.rmtree(out / sub, ignore_errors=True)
    big = result["sizes"][str(sizes[-1])]
    result.update(
        index_seconds=big["index_seconds"],
        index_cpu_seconds=big["index_cpu_seconds"],
        query_cpu_seconds=big["query_cpu_seconds"],
        query_seconds=big["query_seconds"],
        split_counts=big["split_counts"],
        split_seconds=big["split_seconds"],
        stats_seconds=big["stats_seconds"],
        index_bytes=big["index_bytes"],
        bytes_per_sample=big.get("write", {}).get("bytes_per_sample"),
        loader_rss_mb={k: v.get("loader", {}).get("peak_rss_mb") for k, v in result["sizes"].items()},
        loader_samples_per_s={k: v.get("loader", {}).get("samples_per_s") for k, v in result["sizes"].items()},
        loader_tokens_per_s={k: v.get("loader", {}).get("tokens_per_s") for k, v in result["sizes"].items()},
    )
    if not args.smoke and not args.no_loader:
        step = time_train_step(args.train_length)
        result["train_step_small"] = step
        result["train_tokens_per_s"] = step.get("tokens_per_s")
    # the targets at N = 2M on 2 cores, judged on this run's figures (None: not measured)
    small_n, big_n = str(sizes[0]), str(sizes[-1])
    rss, ltok = result["loader_rss_mb"], result["loader_tokens_per_s"]
    train_tok = result.get("train_tokens_per_s")
    result["loader_vs_train_tokens"] = {k: (v / train_tok if v and train_tok else None) for k, v in ltok.items()}
    result["targets"] = {
        "index_le_600_s": big["index_seconds"] <= 600,
        "each_query_le_2_s": max(big["query_seconds"].values()) <= 2.0,
        "loader_ge_train_step_tokens": (min(v for v in ltok.values() if v) >= train_tok) if train_tok and any(ltok.values()) else None,
        "loader_rss_big_le_small_plus_300_mb": (rss[big_n] <= rss[small_n] + 300) if rss.get(big_n) and rss.get(small_n) else None,
    }
    result["machine"]["load_avg_end"] = os.getloadavg()
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(result, indent=1, default=str))
    print(json.dumps({k: v for k, v in result.items() if k != "sizes"}, indent=1, default=str))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
