"""Preference pairs (issue 25): the model's own samples of each training mesh, judged by the back end.

    seamgpt pairs BUILD -o PAIRS                                   # the shipped weights, finetune + val splits
    seamgpt pairs BUILD -o PAIRS --ckpt runs/ft --samples 6 --limit 300 --workers 2
    seamgpt data sql PAIRS "SELECT split, count(*), median(gap) FROM pairs GROUP BY split"

For each mesh of the chosen splits of an indexed build (`seamgpt data build` + `data index`),
the model draws `samples` seam sets (on-mesh constrained, sampled at `temperature` / `top_p`,
at the default length control R of `train.generate.default_r`); each is snapped, cut and
unwrapped with the distortion bound off (the charts are only made disks, so the score is the
seams' own), and scored by what a user wants:

    cost = w_distortion * mean distortion + w_charts * charts + w_seam * seam length / sqrt(area)

(`infer.judge.AtlasCost`; defaults 1, 0.01, 0.02: ten charts weigh as much as 0.1 of distortion;
a seam as long as the side of a square of the mesh's area, 0.02). A sample whose unwrap fails,
or folds a face, costs FAIL_COST more than any valid one. The lowest-cost sample is `chosen`, the highest
`rejected`; a mesh whose best and worst are closer than `min_gap` gives no pair (a reject row
says so). Rows are `train.preference.PAIR_SCHEMA`.

The work is Ray tasks of `shard_assets` meshes each (a local instance, or `--address` / RAY_ADDRESS, as `data build`), each
writing PAIRS/shards/pairs-NNNNN.parquet and then its marker PAIRS/_done/pairs-NNNNN.json
(rejects: PAIRS/rejects/); a rerun skips the shards that have their marker and redoes the
rest, so an interrupted run loses at most its unfinished shards. The selection and every
sample are functions of the spec and the seed: a rebuild from PAIRS/spec.json is the same
(up to the back end's floating point, which is deterministic on one machine). Then
PAIRS/index.duckdb: tables `pairs` (the summary columns), `samples` (every sample's score) and
`rejects`.
"""

from __future__ import annotations

import hashlib
import heapq
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from seamgpt.infer.backend.snap import MIN_CHART_AREA
from seamgpt.infer.judge import FAIL_COST, UNWRAP_ERRORS, AtlasCost  # noqa: F401  (FAIL_COST: part of this module's contract)
from seamgpt.seam_extract.cluster import ray_init
from seamgpt.seam_extract.files import atomic_path, file_sha256, remove_stale_temps, write_text_atomic
from seamgpt.seam_extract.options import from_mapping
from seamgpt.seam_extract.tables import sql_str, table_from_parquet, write_shard
from seamgpt.train.generate import TOP_P_DEFAULT
from seamgpt.train.preference import ARRAY_COLUMNS, PAIR_SCHEMA

ROW_GROUP_ROWS = 16  # rows per Parquet row group of a pairs shard
REJECT_SCHEMA = pa.schema([
    pa.field("asset_id", pa.string(), nullable=False),
    pa.field("split", pa.string(), nullable=False),
    pa.field("reason", pa.string(), nullable=False),  # too_big | no_valid_sample | small_gap | error
    pa.field("detail", pa.string()),
])


class PairsError(ValueError):
    """A pairs run that cannot start: the message names the path and the reason."""


@dataclass(frozen=True, kw_only=True)
class PairSpec:
    data: str  # an indexed build folder
    splits: tuple = ("finetune", "val")
    ckpt: str | None = None  # None: the shipped weights
    samples: int = 4
    temperature: float = 1.0
    top_p: float = TOP_P_DEFAULT
    seed: int = 0
    limit: int = 0  # meshes per split, chosen by a hash of (seed, asset id); 0: all
    max_faces: int = 20_000  # larger meshes are skipped (too_big): the build remeshes over 20K
    w_distortion: float = 1.0
    w_charts: float = 0.01
    w_seam: float = 0.02
    min_gap: float = 0.02
    # the specks a sample's snapped seams enclose join a neighbour, as infer's model source does
    # (infer.backend.snap.absorb_specks); a spec written before this field read it as 0
    min_chart_area: float = MIN_CHART_AREA
    shard_assets: int = 16
    timeout_s: float = 300.0  # per mesh: its samples and their unwraps
    ckpt_sha256: str = field(default="", compare=False)  # recorded, so a rebuild knows which weights

    def __post_init__(self) -> None:
        if self.samples < 2:
            raise ValueError(f"samples must be >= 2 (a pair is two of them), got {self.samples}")
        if not (self.temperature > 0 and 0 < self.top_p <= 1):
            raise ValueError(f"temperature must be > 0 and top_p in (0, 1], got {self.temperature}, {self.top_p}")
        if self.limit < 0 or self.max_faces < 1 or self.shard_assets < 1 or self.timeout_s <= 0:
            raise ValueError("limit >= 0, max_faces >= 1, shard_assets >= 1 and timeout_s > 0")
        if min(self.w_distortion, self.w_charts, self.w_seam, self.min_gap) < 0:
            raise ValueError("the cost weights and min_gap must be >= 0")
        if not (0 <= self.min_chart_area < 1):
            raise ValueError(f"min_chart_area must be in [0, 1), got {self.min_chart_area}")
        if not self.splits or not all(isinstance(s, str) and s for s in self.splits):
            raise ValueError(f"splits must be split names, got {self.splits!r}")

    def to_dict(self) -> dict:
        return {**asdict(self), "splits": list(self.splits)}

    @classmethod
    def from_dict(cls, d: dict) -> "PairSpec":
        # a stored spec from before min_chart_area scored its samples with every speck kept
        return from_mapping(cls, {"min_chart_area": 0.0, **d, "splits": tuple(d.get("splits", cls.splits))}, "pair spec")


# ------------------------------------------------------------------------------------ scoring


def score_seams(mesh, segments: np.ndarray, spec: PairSpec, name: str = "sample") -> dict:
    """Snap, cut and unwrap `segments` on `mesh` with the bound off; returns the sample's
    distortion, charts, seam length / sqrt(area), whether it is valid, and its cost
    (`infer.judge.AtlasCost` with the spec's weights)."""
    from seamgpt.infer.backend.bound import BoundConfig
    from seamgpt.infer.backend.snap import SnapConfig, snap_model_segments
    from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap

    cost = AtlasCost(spec.w_distortion, spec.w_charts, spec.w_seam)
    cfg = UnwrapConfig(bound=BoundConfig(max_distortion=0.0))
    try:
        cut = snap_model_segments(mesh, segments, SnapConfig(), name=name, min_chart_area=spec.min_chart_area).cut
        r, error = unwrap(mesh, cut, cfg), None
    except UNWRAP_ERRORS as exc:
        r, error = None, f"{type(exc).__name__}: {exc}"
    return {**cost.score(float(mesh.face_areas.sum()), r), "error": error}


def pair_row(rec, split: str, model, spec: PairSpec) -> dict:
    """One mesh (a train.data.Record) -> its PAIR_SCHEMA row, or a reject row {"reason", "detail"}."""
    from seamgpt.seam_extract.mesh import Mesh
    from seamgpt.tokenizer import decode, detokenize
    from seamgpt.train.generate import GenerateConfig, generate_tokens, mesh_condition

    mesh = Mesh(rec.vertices.astype(np.float64), rec.faces)
    base = {"asset_id": rec.asset_id, "split": split}
    if mesh.n_faces > spec.max_faces:
        return {**base, "reason": "too_big", "detail": f"{mesh.n_faces} faces > max_faces {spec.max_faces}"}
    seed = _mesh_seed(spec.seed, rec.asset_id)
    c = mesh_condition(mesh, model, seed=seed)
    cfg = GenerateConfig(temperature=spec.temperature, top_p=spec.top_p, n_samples=spec.samples, seed=seed,
                         max_tokens=c.max_tokens, on_mesh=True, threads=1)
    seqs, _ = generate_tokens(model, c.points, c.r, cfg, keys=c.keys, anchors=c.anchors)
    scores = []
    for i, s in enumerate(seqs):
        segments = detokenize(s, c.norm)
        sc = score_seams(mesh, segments, spec, name=f"{rec.asset_id}: sample {i}")
        scores.append({**sc, "sample": i, "segments": int(len(decode(s))), "tokens": int(len(s))})
    costs = np.array([s["cost"] for s in scores])
    best, worst = int(np.argmin(costs)), int(np.argmax(costs))
    n_valid = sum(s["valid"] for s in scores)
    if n_valid == 0:
        return {**base, "reason": "no_valid_sample", "detail": "; ".join(str(s["error"] or "folded faces") for s in scores)[:2000]}
    if costs[worst] - costs[best] < spec.min_gap:
        return {**base, "reason": "small_gap", "detail": f"costs {costs.min():.4f}..{costs.max():.4f} < min_gap {spec.min_gap}"}
    cb, cw = scores[best], scores[worst]
    anchors = np.zeros((0, 3), np.float32) if c.anchors is None else np.asarray(c.anchors, np.float32)
    return {**base, "n_faces": mesh.n_faces, "n_vertices": mesh.n_vertices, "r": c.r, "seed": seed,
            "points": np.asarray(c.points, np.float32).ravel(), "anchors": anchors.ravel(),
            "anchor_width": int(anchors.shape[1]) if c.anchors is not None else 0,
            "chosen": np.asarray(seqs[best], np.uint16), "rejected": np.asarray(seqs[worst], np.uint16),
            "chosen_cost": cb["cost"], "rejected_cost": cw["cost"], "gap": cw["cost"] - cb["cost"],
            "chosen_distortion": cb["distortion"], "rejected_distortion": cw["distortion"],
            "chosen_charts": cb["charts"], "rejected_charts": cw["charts"],
            "chosen_seam": cb["seam"], "rejected_seam": cw["seam"],
            "chosen_segments": cb["segments"], "rejected_segments": cw["segments"],
            "n_samples": len(scores), "n_valid": int(n_valid),
            "samples_json": json.dumps([{k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                                         for k, v in s.items()} for s in scores])}


def _mesh_seed(seed: int, asset_id: str) -> int:
    return int(hashlib.sha256(f"pairs:{seed}:{asset_id}".encode()).hexdigest()[:12], 16)


def _rank(seed: int, asset_id: str) -> float:
    return int(hashlib.sha256(f"pairs-select:{seed}:{asset_id}".encode()).hexdigest()[:16], 16) / 2.0**64


# ------------------------------------------------------------------------------------ shards

def _model(ckpt: str):
    """The sampling model, loaded once per worker process (train.generate's cache)."""
    import torch

    from seamgpt.train.generate import preload_model

    torch.set_num_threads(1)  # one-token decoding steps are latency-bound (GenerateConfig.threads)
    return preload_model(ckpt, "cpu")[0]


def run_shard(spec_dict: dict, ckpt: str, out: str, name: str, items: list[tuple]) -> dict:
    """One shard's pairs (a Ray task, or in-process): items are (split, asset id), read here from
    the build's shards; writes the shard, its rejects and then its marker; returns the marker's
    summary."""
    from seamgpt.seam_extract.limits import LimitExceeded, resource_limits
    from seamgpt.train.data import read_records

    spec = PairSpec.from_dict(spec_dict)
    model = _model(ckpt)
    out = Path(out)
    t0 = time.perf_counter()
    pairs, rejects = [], []
    records = read_records(Path(spec.data), [a for _, a in items])
    for (split, _), rec in zip(items, records):
        try:
            with resource_limits(f"{rec.asset_id}: pairs", spec.timeout_s, 0):
                row = pair_row(rec, split, model, spec)
        except (Exception, LimitExceeded) as exc:  # noqa: BLE001 - one mesh failing must not stop the shard
            row = {"asset_id": rec.asset_id, "split": split, "reason": "error", "detail": f"{type(exc).__name__}: {exc}"[:2000]}
        (rejects if "reason" in row else pairs).append(row)
    write_shard(pairs, out / "shards" / f"{name}.parquet", PAIR_SCHEMA, ROW_GROUP_ROWS)
    write_shard(rejects, out / "rejects" / f"{name}.parquet", REJECT_SCHEMA, ROW_GROUP_ROWS)
    summary = {"shard": name, "meshes": len(items), "pairs": len(pairs), "rejects": len(rejects),
               "seconds": round(time.perf_counter() - t0, 3), "pid": os.getpid()}
    write_text_atomic(out / "_done" / f"{name}.json", json.dumps(summary))
    return summary


def select(spec: PairSpec) -> list[tuple[str, str]]:
    """(split, asset id) of the meshes the spec picks: per split, the `limit` lowest hashes of
    (seed, asset id) (all when 0), in that order. Only the ids are read (from the build's index);
    each task reads its own meshes from the shards (`train.data.read_records`)."""
    import duckdb

    from seamgpt.tokenizer.splits import SPLITS
    from seamgpt.train.data import finished_shards

    root = Path(spec.data)
    index = root / "index.duckdb"
    if not index.is_file():
        raise PairsError(f"{root}: not an indexed build (no index.duckdb); run seamgpt data build and seamgpt data index")
    try:
        finished_shards(root)  # the tasks read the meshes from them: none is refused here, by name
    except ValueError as exc:
        raise PairsError(str(exc)) from None
    for split in spec.splits:
        if split not in SPLITS:
            raise PairsError(f"unknown split {split!r} (one of {', '.join(SPLITS)})")
    try:
        con = duckdb.connect(str(index), read_only=True)
        try:
            ids_of = [(split, [a for (a,) in con.execute("SELECT asset_id FROM splits WHERE split = ?", [split]).fetchall()])
                      for split in spec.splits]
        finally:
            con.close()
    except duckdb.Error as exc:
        raise PairsError(f"{index}: cannot read its splits ({exc})".replace("\n", " ")) from None
    key = lambda a: _rank(spec.seed, a)  # noqa: E731
    chosen = []
    for split, ids in ids_of:
        ids = heapq.nsmallest(spec.limit, ids, key=key) if spec.limit else sorted(ids, key=key)
        if not ids:
            raise PairsError(f"{root}: split {split!r} has no assets")
        chosen += [(split, a) for a in ids]
    return chosen


def _check_out(out: Path, spec: PairSpec) -> None:
    """A folder with another spec is refused; the same spec resumes."""
    sj = out / "spec.json"
    if sj.is_file():
        try:
            old = {"min_chart_area": 0.0, **json.loads(sj.read_text())}  # as from_dict reads it
        except (OSError, ValueError) as exc:
            raise PairsError(f"{sj}: unreadable ({exc}); remove the folder or pass another -o") from None
        mine = spec.to_dict()
        diff = sorted(k for k in mine if k != "ckpt_sha256" and old.get(k) != mine[k])
        if diff or old.get("ckpt_sha256") != spec.ckpt_sha256:
            what = ", ".join(f"{k}: {old.get(k)!r} -> {mine[k]!r}" for k in diff) or "the weights' checksum"
            raise PairsError(f"{out}: holds pairs of another spec ({what}); pass another -o")
    elif out.exists() and any(out.iterdir()):
        raise PairsError(f"{out}: not empty and not a pairs folder (no spec.json); pass another -o")


def make_pairs(spec: PairSpec, out: str | Path, *, workers: int = 2, use_ray: bool = True,
               address: str | None = None, log=print) -> dict:
    """Write the pairs of `spec` under `out` (resuming a run of the same spec), then the index."""
    from seamgpt.infer.sources import model_checkpoint
    from seamgpt.train.checkpoint import weights_file

    out = Path(out)
    ckpt = str(model_checkpoint(spec.ckpt))
    spec = PairSpec.from_dict({**spec.to_dict(), "ckpt_sha256": file_sha256(weights_file(ckpt))})
    _check_out(out, spec)
    items = select(spec)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "spec.json", json.dumps(spec.to_dict(), indent=1))
    shards = [(f"pairs-{k:05d}", items[i : i + spec.shard_assets]) for k, i in enumerate(range(0, len(items), spec.shard_assets))]
    for sub in ("shards", "rejects"):
        for p in (out / sub).glob("*.parquet") if (out / sub).is_dir() else []:
            remove_stale_temps(p)
    todo = [(n, it) for n, it in shards if not (out / "_done" / f"{n}.json").is_file()]
    log(f"pairs: {len(items)} meshes of {', '.join(spec.splits)} in {len(shards)} shards, {len(shards) - len(todo)} already done; "
        f"{spec.samples} samples each from {ckpt}")
    t0 = time.perf_counter()
    done = 0
    if todo and use_ray:
        import ray

        ray_init(address, workers, len(todo), log, job="pairs run")
        try:
            remote = ray.remote(num_cpus=1, max_retries=2)(run_shard)
            sd = spec.to_dict()
            refs = [remote.remote(sd, ckpt, str(out), n, it) for n, it in todo]
            while refs:
                ready, refs = ray.wait(refs, num_returns=1)
                s = ray.get(ready[0])
                done += 1
                log(f"  {s['shard']}: {s['pairs']} pairs, {s['rejects']} rejects in {s['seconds']:.0f} s ({done}/{len(todo)})")
        finally:
            ray.shutdown()
    else:
        for n, it in todo:
            s = run_shard(spec.to_dict(), ckpt, str(out), n, it)
            done += 1
            log(f"  {s['shard']}: {s['pairs']} pairs, {s['rejects']} rejects in {s['seconds']:.0f} s ({done}/{len(todo)})")
    index = index_pairs(out)
    summary = {**pair_summary(out), "seconds": round(time.perf_counter() - t0, 1), "index": str(index)}
    log(f"pairs: {summary['pairs']} pairs, {summary['rejects']} rejects; index {index}")
    return summary


def index_pairs(out: str | Path) -> Path:
    """PAIRS/index.duckdb from the shards that have their marker: tables pairs (no arrays),
    samples (one row per sample) and rejects; written under a temporary name and renamed."""
    import duckdb

    out = Path(out)
    names = sorted(p.stem for p in (out / "_done").glob("*.json")) if (out / "_done").is_dir() else []
    final = out / "index.duckdb"
    remove_stale_temps(final)
    summary_cols = ", ".join(f.name for f in PAIR_SCHEMA if f.name not in ARRAY_COLUMNS + ("samples_json",))

    def files(sub):
        return [str(out / sub / f"{n}.parquet") for n in names]

    with atomic_path(final) as tmp:
        con = duckdb.connect(str(tmp))
        try:
            for name, sub, schema, cols in (("pairs", "shards", PAIR_SCHEMA, summary_cols), ("rejects", "rejects", REJECT_SCHEMA, "*")):
                table_from_parquet(con, name, files(sub), schema, order=" ORDER BY asset_id", columns=cols)
            rows = []
            if names:
                lst = ", ".join(sql_str(f) for f in files("shards"))
                for aid, split, sj in con.execute(f"SELECT asset_id, split, samples_json FROM read_parquet([{lst}])").fetchall():
                    for s in json.loads(sj):
                        rows.append({"asset_id": aid, "split": split, **{k: s.get(k) for k in
                                     ("sample", "cost", "distortion", "charts", "seam", "valid", "segments", "tokens", "error")}})
            samples = pa.Table.from_pylist(rows, schema=pa.schema([
                ("asset_id", pa.string()), ("split", pa.string()), ("sample", pa.int32()), ("cost", pa.float64()),
                ("distortion", pa.float64()), ("charts", pa.int32()), ("seam", pa.float64()), ("valid", pa.bool_()),
                ("segments", pa.int32()), ("tokens", pa.int32()), ("error", pa.string())]))
            con.register("samples_in", samples)
            con.execute("CREATE TABLE samples AS SELECT * FROM samples_in ORDER BY asset_id, sample")
            con.unregister("samples_in")
        finally:
            con.close()
        Path(str(tmp) + ".wal").unlink(missing_ok=True)
    return final


def pair_summary(out: str | Path) -> dict:
    """Counts and medians from PAIRS/index.duckdb."""
    import duckdb

    con = duckdb.connect(str(Path(out) / "index.duckdb"), read_only=True)
    try:
        n, gap, cc, rc = con.execute("SELECT count(*), median(gap), median(chosen_cost), median(rejected_cost) FROM pairs").fetchone()
        by_split = dict(con.execute("SELECT split, count(*) FROM pairs GROUP BY split ORDER BY split").fetchall())
        rej = dict(con.execute("SELECT reason, count(*) FROM rejects GROUP BY reason ORDER BY 2 DESC").fetchall())
    finally:
        con.close()
    return {"pairs": int(n), "by_split": by_split, "rejects": int(sum(rej.values())), "reject_reasons": rej,
            "median_gap": gap, "median_chosen_cost": cc, "median_rejected_cost": rc}
