"""Training data: one split of the data engine's shards, streamed, or in-memory procedural meshes.

    seamgpt train --config tiny --data procedural --out runs/tiny      # in-memory, no data engine
    seamgpt train --config small --data OUT --out runs/small           # OUT/index.duckdb + OUT/shards

Shard layout read here (written by `seamgpt data build` / `seamgpt data index`):
    OUT/shards/*.parquet   asset_id string, tokens list<uint16>, n_tokens int, vertices list<float32>
                           (V*3, normalised frame), faces list<int32> (F*3), R float64
    OUT/_done/*.json       completion markers: only marked shards count
    OUT/index.duckdb       table splits(asset_id, split), split in pretrain / finetune / val / test

Streaming: `ShardSource` holds the split's membership only (which rows of which Parquet row
groups; ~8 bytes per member) and reads samples a row group at a time. `BatchStream` splits the
row groups disjointly over ranks and loader workers ("lanes"), shuffles within a bounded buffer,
and makes every position a pure function of (seed, epoch), so a resumed run restarts at the
checkpoint's saved data position exactly. Memory does not grow with the split.

Every sample is rebuilt per (epoch, member): augmentation (scale, rotation about y) applied to
the mesh and its seam segments together, re-normalised and re-tokenized; fresh points sampled
every epoch; a random training window of at most `max_window` tokens starting on a segment
boundary.

Iterating a split's samples given a data folder (benchmarks, notebooks):

    from seamgpt.train.data import SampleConfig, ShardSource, iter_samples
    src = ShardSource("data_out", "pretrain")         # membership only: len(src) samples
    for rec in src.iter_records(): ...                # Records in storage order, one row group held
    cfg = SampleConfig(n_vertex_points=256, n_edge_points=256, max_window=384, augment=True)
    for s in iter_samples(src, cfg):                  # training order: s["tokens"] (L,) int64 window,
        ...                                           # s["points"] (N, 7) float32, s["asset_id"]
"""

from __future__ import annotations

import glob
import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from seamgpt.tokenizer import (
    PAD,
    anchor_neighbours,
    bin_lookup,
    decode,
    dequantize,
    fit_normalization,
    quantize,
    sample_points,
    segment_windows,
    tokenize_mesh,
    tokenize_segments,
    vertex_anchors,
)
from seamgpt.tokenizer.splits import SPLITS
from seamgpt.train.config import TrainConfig



@dataclass(frozen=True)
class Record:
    """One asset as stored in a shard row."""

    asset_id: str
    tokens: np.ndarray  # (N,) int64  [BOS, coords..., EOS]
    vertices: np.ndarray  # (V, 3) float32, normalised frame
    faces: np.ndarray  # (F, 3) int64
    r: float  # seam segments / vertices


# ----------------------------------------------------------------------------------- sources


def procedural_split(i: int) -> tuple[str, ...]:
    """Splits of the i-th procedural asset (finetune is a subset of pretrain, as in the paper)."""
    if i % 8 == 7:
        return ("val",)
    if i % 8 == 6:
        return ("test",)
    return ("pretrain", "finetune") if i % 2 == 0 else ("pretrain",)


def procedural_records(n_assets: int, seed: int = 0) -> list[tuple[Record, tuple[str, ...]]]:
    """`n_assets` variants of the procedural UV meshes (random resolution and anisotropic scale)."""
    from seamgpt.seam_extract.procedural import uv_cube, uv_cylinder, uv_sphere, uv_torus

    out = []
    for i in range(n_assets):
        rng = np.random.default_rng([seed, i, 7])
        kind = i % 4
        if kind == 0:
            mesh = uv_cube(n=int(rng.integers(1, 4)))
        elif kind == 1:
            mesh = uv_cylinder(n_around=int(rng.integers(8, 21)), n_height=int(rng.integers(2, 6)))
        elif kind == 2:
            mesh = uv_sphere(n_lon=int(rng.integers(8, 21)), n_lat=int(rng.integers(4, 11)))
        else:
            mesh = uv_torus(n_major=int(rng.integers(8, 21)), n_minor=int(rng.integers(4, 11)))
        mesh = mesh.with_(vertices=mesh.vertices * rng.uniform(0.6, 1.4, 3))
        norm = fit_normalization(mesh.vertices)
        tok = tokenize_mesh(mesh, norm)
        rec = Record(
            asset_id=f"procedural-{i:05d}-{mesh.source or kind}",
            tokens=tok.tokens,
            vertices=norm.apply(mesh.vertices).astype(np.float32),
            faces=mesh.faces,
            r=tok.n_segments / max(1, mesh.n_vertices),
        )
        out.append((rec, procedural_split(i)))
    return out


class ProceduralSource:
    """In-memory records of one split of the procedural data set."""

    def __init__(self, split: str, n_assets: int = 64, seed: int = 0) -> None:
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r} (one of {', '.join(SPLITS)})")
        self.records = [r for r, splits in procedural_records(n_assets, seed) if split in splits]
        self.name = f"procedural[{split}]"

        self.n_tokens = np.array([len(r.tokens) for r in self.records], np.int32)
        self.fingerprint = hashlib.sha1(repr((n_assets, seed, split)).encode()).hexdigest()[:16]

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> Record:
        return self.records[i]

    @property
    def unit_sizes(self) -> np.ndarray:
        return np.ones(len(self.records), np.int64)  # every record its own unit

    def read_unit(self, u: int) -> list[Record]:
        return [self.records[u]]


class ShardSource:
    """The members of one split, streamed from the shards by Parquet row group.

    Only the membership is held: for every row group of the shards that has a member of the
    split, its file and index and the members' row numbers in it, plus each member's stored
    token count (for token-budget batching). That is about 8 bytes per member (16 MB at 2M
    rows); samples are read a row group at a time. `read_unit(u)` returns row group u's members
    as Records; `src[i]` is member i in storage order (file, row), through a one-row-group cache,
    so a sequential pass reads every row group once.

    Shards that count: those with a completion marker OUT/_done/shard-*.json when OUT/_done
    exists (as `seamgpt data index` decides), else every OUT/shards/*.parquet."""

    COLUMNS = ("asset_id", "tokens", "vertices", "faces", "R")

    def __init__(self, root: Path, split: str) -> None:
        import duckdb
        import pyarrow as pa
        import pyarrow.parquet as pq

        root = Path(root)
        index = root / "index.duckdb"
        if not index.is_file():
            raise ValueError(f"{root}: no index.duckdb here (run `seamgpt data index`, or use --data procedural)")
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r} (one of {', '.join(SPLITS)})")
        self.root, self.split, self.name = root, split, f"{root}[{split}]"
        self.files = finished_shards(root)
        files_sql = ", ".join("'" + s.replace("'", "''") + "'" for s in self.files)
        try:
            con = duckdb.connect(str(index), read_only=True)
        except duckdb.Error as exc:
            raise ValueError(f"{index}: cannot open ({exc})".replace("\n", " ")) from None
        try:
            # one pass over the asset_id and n_tokens columns; a bounded hash join (it spills
            # rather than grow past the limit), results as numpy arrays, never Python rows
            con.execute("SET memory_limit = '192MB'")
            # a spill goes to the system temp folder: OUT may be read-only shared storage
            con.execute(f"SET temp_directory = '{tempfile.gettempdir()}/seamgpt-duckdb-{os.getpid()}'")
            con.execute("SET threads = 1")
            con.execute("SET preserve_insertion_order = false")
            con.register("_seamgpt_files", pa.table({"fidx": pa.array(range(len(self.files)), pa.int32()),
                                                     "fname": pa.array(self.files, pa.string())}))
            res = con.execute(
                f"SELECT f.fidx, s.file_row_number::BIGINT AS row, s.n_tokens::INTEGER AS n_tokens "
                f"FROM read_parquet([{files_sql}], filename = true, file_row_number = true) AS s "
                f"JOIN _seamgpt_files AS f ON s.filename = f.fname "
                f"SEMI JOIN (SELECT asset_id FROM splits WHERE split = ?) AS p ON s.asset_id = p.asset_id "
                f"ORDER BY f.fidx, row", [split]).fetchnumpy()
        except duckdb.Error as exc:
            raise ValueError(f"{index}: cannot read split {split!r} ({exc})".replace("\n", " ")) from None
        finally:
            con.close()
        fidx = np.asarray(res["fidx"], np.int32)
        row = np.asarray(res["row"], np.int64)
        self.n_tokens = np.asarray(res["n_tokens"], np.int32)  # (M,) stored token count per member
        del res
        # file row number -> (row group, row within it), from each file's footer, vectorised over
        # the members: rows are numbered globally (file offset + row) against every group's start
        group_rows, file_first = [], np.zeros(len(self.files) + 1, np.int64)  # first global group per file
        for f, path in enumerate(self.files):
            try:
                meta = pq.read_metadata(path)
            except (OSError, pa.ArrowException) as exc:
                raise ValueError(f"{path}: unreadable shard ({exc})") from None
            group_rows += [meta.row_group(g).num_rows for g in range(meta.num_row_groups)]
            file_first[f + 1] = len(group_rows)
        group_start = np.concatenate([[0], np.cumsum(group_rows, dtype=np.int64)])  # (NG+1,) global rows
        file_row0 = group_start[file_first]  # (F+1,) global row of each file's first row
        if len(row):
            n_rows = np.diff(file_row0)[fidx]
            bad = np.flatnonzero(row >= n_rows)
            if len(bad):
                path = self.files[fidx[bad[0]]]
                raise ValueError(f"{path}: shard has {n_rows[bad[0]]} rows but names row {row[bad[0]]} "
                                 f"(shard replaced while reading? re-run `seamgpt data index`)")
        grow = file_row0[fidx] + row  # (M,) global row of each member, ascending
        del row
        group = np.searchsorted(group_start, grow, side="right") - 1  # (M,) global group of each member
        units, counts = np.unique(group, return_counts=True)
        group_file = np.repeat(np.arange(len(self.files), dtype=np.int32), np.diff(file_first))
        self.unit_file = group_file[units].astype(np.int32)  # (G,) file index of row group u
        self.unit_rg = (units - file_first[self.unit_file]).astype(np.int32)  # (G,) row group within that file
        self.unit_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)  # (G+1,) member prefix
        self.members = (grow - group_start[group]).astype(np.int32)  # (M,) row within its group
        del grow, group, fidx
        h = hashlib.sha1()
        for a in (self.unit_file, self.unit_rg, self.unit_start, self.members):
            h.update(a.tobytes())
        h.update("\n".join(Path(f).name for f in self.files).encode())
        self.fingerprint = h.hexdigest()[:16]
        self._cache: tuple[int, list] | None = None

    def __len__(self) -> int:
        return int(self.unit_start[-1])

    @property
    def unit_sizes(self) -> np.ndarray:
        return np.diff(self.unit_start)

    def read_unit(self, u: int) -> list[Record]:
        """Records of row group u's members, in row order. Never holds more than this group."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = self.files[int(self.unit_file[u])]
        rows = self.members[self.unit_start[u] : self.unit_start[u + 1]]
        try:
            table = pq.ParquetFile(path).read_row_group(int(self.unit_rg[u]), columns=list(self.COLUMNS))
            table = table.take(pa.array(rows))
        except (OSError, pa.ArrowException) as exc:
            raise ValueError(f"{path}: cannot read row group {int(self.unit_rg[u])} ({exc})") from None
        return _table_records(table, Path(path).name)

    def __getitem__(self, i: int) -> Record:
        if not 0 <= i < len(self):
            raise IndexError(i)
        u = int(np.searchsorted(self.unit_start, i, side="right") - 1)
        if self._cache is None or self._cache[0] != u:
            self._cache = (u, self.read_unit(u))
        return self._cache[1][i - int(self.unit_start[u])]

    def iter_records(self):
        """Every member once, in storage order, one row group in memory at a time."""
        for u in range(len(self.unit_start) - 1):
            yield from self.read_unit(u)


def finished_shards(root: Path) -> list[str]:
    """The shards of a build OUT that count, resolved: those with a completion marker
    OUT/_done/shard-*.json when OUT/_done exists (as `seamgpt data index` decides), else every
    OUT/shards/*.parquet; refused when there are none."""
    root = Path(root)
    shards = sorted(glob.glob(str(root / "shards" / "*.parquet")))
    if (root / "_done").is_dir():
        from seamgpt.seam_extract.tables import done_markers

        done = set(done_markers(root))
        shards = [s for s in shards if Path(s).stem in done]
    if not shards:
        raise ValueError(f"{root / 'shards'}: no finished *.parquet shards")
    return [str(Path(s).resolve()) for s in shards]


def read_records(root: Path, asset_ids: list[str]) -> list[Record]:
    """The Records of `asset_ids` from a build's finished shards, in the order given. Shards are
    sorted by asset_id with row-group statistics, so only the row groups that can hold them are
    read; an id no shard holds is refused by name."""
    import pyarrow as pa
    import pyarrow.dataset as ds

    files = finished_shards(root)
    want = list(dict.fromkeys(asset_ids))
    try:
        table = ds.dataset(files, format="parquet").to_table(columns=list(ShardSource.COLUMNS),
                                                              filter=ds.field("asset_id").isin(want))
    except (OSError, pa.ArrowException) as exc:
        raise ValueError(f"{Path(root) / 'shards'}: cannot read ({exc})") from None
    by_id = {r.asset_id: r for r in _table_records(table, Path(root).name)}
    missing = [a for a in want if a not in by_id]
    if missing:
        raise ValueError(f"{Path(root) / 'shards'}: no finished shard holds asset {missing[0]}"
                         + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    return [by_id[a] for a in asset_ids]


def _table_records(table, where: str) -> list[Record]:
    """Records of a table of ShardSource.COLUMNS, in row order (`where` names the file in errors)."""
    cols = {}
    for c in ("tokens", "vertices", "faces"):
        arr = table.column(c).combine_chunks()
        cols[c] = (arr.values.to_numpy(zero_copy_only=False), arr.offsets.to_numpy().astype(np.int64))
    ids = table.column("asset_id").to_pylist()
    rs = table.column("R").to_numpy()
    out = []
    for i, aid in enumerate(ids):
        def col(c):
            values, off = cols[c]
            return values[off[i] : off[i + 1]]
        out.append(_checked_record(f"{where} asset {aid}", aid, col("tokens"), col("vertices"), col("faces"), float(rs[i])))
    return out


def _checked_record(where: str, aid: str, tokens, v, f, r: float) -> Record:
    tokens, v, f = tokens.astype(np.int64), v.astype(np.float32), f.astype(np.int64)
    if len(v) % 3 or len(f) % 3 or len(f) == 0:
        raise ValueError(f"{where}: vertices/faces are not flattened (V*3)/(F*3) arrays")
    v, f = v.reshape(-1, 3), f.reshape(-1, 3)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{where}: non-finite vertices")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"{where}: face index out of range")
    if len(tokens) < 2:
        raise ValueError(f"{where}: token sequence shorter than BOS, EOS")
    return Record(aid, tokens, v, f, r)


def open_source(data: str, split: str, *, procedural_assets: int = 64, seed: int = 0):
    """`procedural` (or `procedural:N`) -> ProceduralSource; a folder -> ShardSource."""
    if data == "procedural" or data.startswith("procedural:"):
        n = int(data.split(":", 1)[1]) if ":" in data else procedural_assets
        return ProceduralSource(split, n, seed)
    p = Path(data)
    if not p.is_dir():
        raise ValueError(f"{data}: data folder not found (or use --data procedural)")
    return ShardSource(p, split)


# ------------------------------------------------------------------------------------ samples


@dataclass(kw_only=True)
class SampleConfig:
    """How a record becomes a sample: the point condition's size, the window, the augmentation
    and the anchors; `SampleConfig.for_run` derives it from a run config (the one place its
    anchor fields are read off the decoder)."""

    n_vertex_points: int
    n_edge_points: int
    max_window: int
    augment: bool
    # the augmentation's defaults are the run config's (`for_run` passes a run's own values)
    scale_range: tuple = TrainConfig.scale_range
    rotate: str = TrainConfig.rotate
    jitter: float = TrainConfig.jitter
    mask_prob: float = TrainConfig.mask_prob
    mask_max: float = TrainConfig.mask_max
    seed: int = 0
    # > 0: each sample also carries up to this many of its mesh's distinct vertices, clean (no
    # jitter, no masking) at their bin centres, for the decoder's anchor head (`vertex_anchors`)
    n_anchors: int = 0
    # > 0 (with n_anchors): each anchor also carries up to this many neighbours (the anchors a
    # mesh edge joins it to, `anchor_neighbours`), for the decoder's anchor_adjacent bias
    anchor_degree: int = 0

    @classmethod
    def for_run(cls, cfg, *, augment: bool) -> "SampleConfig":
        """The samples a run of `cfg` (a train.config.RunConfig) trains (augment) or validates on."""
        t, e, d = cfg.train, cfg.model.encoder, cfg.model.decoder
        n_anchors = d.anchor_max if d.anchor_pointer else 0
        return cls(n_vertex_points=e.n_vertex_points, n_edge_points=e.n_edge_points, max_window=t.max_window,
                   augment=augment, scale_range=t.scale_range, rotate=t.rotate, jitter=t.jitter,
                   mask_prob=t.mask_prob, mask_max=t.mask_max, seed=t.seed, n_anchors=n_anchors,
                   anchor_degree=d.anchor_adjacent if n_anchors else 0)

    def __post_init__(self) -> None:
        if self.n_vertex_points < 0 or self.n_edge_points < 0 or self.max_window < 7 or self.n_anchors < 0 \
                or self.anchor_degree < 0:
            raise ValueError("SampleConfig: point and anchor counts >= 0 and max_window >= 7")


def _augment(rec: Record, cfg: SampleConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Scale and rotate the mesh and its seams together, then re-normalise and re-tokenize.
    Returns (vertices (V, 3) float64, tokens (N,) int64).

    The tokens hold bin centres, not the vertices: each endpoint is carried as the mesh vertex
    it quantises from (its bin centre where none does), so that the new tokens and the new
    vertex anchors quantise one and the same transformed point (a bin centre moved by the
    transform lands up to a bin away from its vertex's new bin)."""
    q = decode(rec.tokens)  # (S, 2, 3) bins, normalised frame
    vertices = rec.vertices.astype(np.float64)
    src = bin_lookup(q.reshape(-1, 3), quantize(vertices))  # (2S,) vertex index or -1
    scale = rng.uniform(*cfg.scale_range, size=3)
    m = np.diag(scale)
    if cfg.rotate == "y":
        a = rng.uniform(0.0, 2 * np.pi)
        c, s = np.cos(a), np.sin(a)
        m = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ m
    v = vertices @ m.T
    seg = dequantize(q).reshape(-1, 3) @ m.T
    seg[src >= 0] = v[src[src >= 0]]  # the transformed vertex itself, row for row
    norm = fit_normalization(v)
    tokens = tokenize_segments(seg.reshape(-1, 2, 3), norm).tokens
    return norm.apply(v), tokens


def make_sample(rec: Record, cfg: SampleConfig, epoch: int, index: int) -> dict:
    """One training/eval sample: window tokens (L,), points (N, 7) float32, r."""
    rng = np.random.default_rng([cfg.seed, epoch, index, 11])
    if cfg.augment:
        vertices, tokens = _augment(rec, cfg, rng)
    else:
        vertices, tokens = rec.vertices.astype(np.float64), rec.tokens
    pts = sample_points(vertices, rec.faces, cfg.n_vertex_points, cfg.n_edge_points, rng).as_array()
    if cfg.augment:
        pts[:, :3] += rng.normal(0.0, cfg.jitter, size=(len(pts), 3)).astype(np.float32)
        if rng.random() < cfg.mask_prob and cfg.mask_max > 0:
            # masking: a fraction of the points is replaced by copies of kept ones of the same kind
            # (vertex or edge), keeping the count and the vertex-first layout the encoder expects
            for sel in (pts[:, 6] > 0.5, pts[:, 6] <= 0.5):
                idx = np.flatnonzero(sel)
                k = int(len(idx) * rng.uniform(0, cfg.mask_max))
                if k and len(idx) > k:
                    drop = rng.choice(idx, k, replace=False)
                    keep = np.setdiff1d(idx, drop)
                    pts[drop] = pts[rng.choice(keep, k)]
    offsets = segment_windows(len(tokens), cfg.max_window)
    start = int(rng.choice(offsets)) if cfg.augment else 0
    window = tokens[start : start + cfg.max_window]
    out = {"tokens": window.astype(np.int64), "points": pts, "r": np.float32(rec.r), "start": start}
    if cfg.n_anchors:
        a = vertex_anchors(vertices, cfg.n_anchors, rng)
        if cfg.anchor_degree:
            a = np.concatenate([a, anchor_neighbours(a, vertices, rec.faces, cfg.anchor_degree)], 1).astype(np.float32)
        out["anchors"] = a
    return out


def collate(samples: list[dict]) -> dict:
    """Pad windows with PAD: tokens (B, L) int64, points (B, N, 7) float32, r (B,) float32; with
    anchors, anchors (B, K, 4) float32: xyz and a valid flag (0 on the padding)."""
    length = max(len(s["tokens"]) for s in samples)
    tokens = np.full((len(samples), length), PAD, dtype=np.int64)
    for i, s in enumerate(samples):
        tokens[i, : len(s["tokens"])] = s["tokens"]
    out = {
        "tokens": torch.from_numpy(tokens),
        "points": torch.from_numpy(np.stack([s["points"] for s in samples])),
        "r": torch.from_numpy(np.array([s["r"] for s in samples], dtype=np.float32)),
    }
    if all("anchors" in s for s in samples):
        out["anchors"] = torch.from_numpy(pad_anchors([s["anchors"] for s in samples]))
    return out


def pad_anchors(anchors: list[np.ndarray]) -> np.ndarray:
    """Anchor sets (each (K_i, 3), or (K_i, 3 + D) with D neighbour indices, `anchor_neighbours`)
    -> (B, max(1, max K_i), 4 [+ D]) float32: xyz, 1 on real anchors, then the neighbour indices
    (-1 for none and on the padding; exact in float32 below 2^24)."""
    anchors = [np.asarray(a, dtype=np.float32).reshape(len(a), -1) for a in anchors]
    widths = {a.shape[1] for a in anchors if len(a)} or {3}
    if len(widths) > 1 or min(widths) < 3:
        raise ValueError(f"anchor sets must all be (K, 3) or all (K, 3 + D), got widths {sorted(widths)}")
    d = widths.pop() - 3
    k = max([1] + [len(a) for a in anchors])
    out = np.zeros((len(anchors), k, 4 + d), dtype=np.float32)
    out[..., 4:] = -1.0
    for i, a in enumerate(anchors):
        out[i, : len(a), :3] = a[:, :3]
        out[i, : len(a), 3] = 1.0
        out[i, : len(a), 4:] = a[:, 3:]
    return out


class BatchStream(torch.utils.data.Dataset):
    """Map-style dataset whose item s is this rank's micro-batches of optimizer step s.

    Lanes: the source's units (Parquet row groups; one record each for in-memory sources) are
    split once, disjointly and balanced by member count, into world * max(1, workers) lanes;
    rank r owns lanes r*W .. r*W+W-1 and step s of rank r reads lane r*W + s % W only. Under a
    DataLoader with W workers the step -> worker dealing is round-robin, so each worker reads
    one lane: row groups are disjoint across ranks and workers, and the number of workers shapes
    the order (the run records it; resume keeps it).

    Order within a lane: epoch e visits the lane's units in a permutation of (seed, e, lane);
    consecutive units are grouped into blocks of about `shuffle_buffer` members, and a block's
    members are permuted by (seed, e, lane, block) (one lane whose epoch fits one block: the
    whole split permuted by (seed, e), as before streaming). Only the current block of a lane is held in
    memory (the bounded shuffle buffer). Every position is a pure function of (seed, epoch) and
    the split's membership: a lane's consumed-sample count locates its (epoch, block, offset), so
    a resumed run restarts exactly where the saved position says.

    Micro-batches: `batch_size` samples, or with `token_budget` > 0 as many consecutive samples
    (at most batch_size) as keep count * longest window <= token_budget (windows measured by the
    stored token counts, min(n_tokens, max_window): an upper bound of the augmented windows)."""

    def __init__(self, source, cfg: SampleConfig, *, batch_size: int, grad_accum: int,
                 rank: int = 0, world: int = 1, workers: int = 0, shuffle_buffer: int = 256,
                 token_budget: int = 0) -> None:
        if len(source) == 0:
            raise ValueError(f"{source.name}: the split is empty")
        if shuffle_buffer < 1 or token_budget < 0:
            raise ValueError("BatchStream: shuffle_buffer >= 1 and token_budget >= 0")
        self.source, self.cfg = source, cfg
        self.bs, self.accum, self.rank, self.world = batch_size, grad_accum, rank, world
        self.per_rank = max(1, workers)
        self.n_lanes = world * self.per_rank
        self.buffer, self.budget = int(shuffle_buffer), int(token_budget)
        sizes = np.asarray(source.unit_sizes, np.int64)
        if len(sizes) < self.n_lanes:
            raise ValueError(f"{source.name}: {len(sizes)} row groups cannot feed {self.n_lanes} loader lanes "
                             f"(ranks x max(1, workers)); use fewer --workers or smaller row groups")
        self._sizes = sizes
        self._unit_start = np.concatenate([[0], np.cumsum(sizes)])
        # balanced, disjoint, fixed for the run: units in a seeded order, each to the emptiest lane
        load = np.zeros(self.n_lanes, np.int64)
        lane_of = np.empty(len(sizes), np.int64)
        for u in np.random.default_rng([cfg.seed, 17]).permutation(len(sizes)):
            lane = int(np.argmin(load))
            lane_of[u], load[lane] = lane, load[lane] + sizes[u]
        self.lane_units = [np.flatnonzero(lane_of == lane) for lane in range(self.n_lanes)]
        self.lane_len = load  # (n_lanes,) members per lane epoch
        self._base_step = 0
        self._base = np.zeros(self.n_lanes, np.int64)  # lane positions at _base_step
        self._layout: dict[int, tuple] = {}  # lane -> (epoch, unit order, member prefix)
        self._gid_cache: dict[int, tuple] = {}  # lane -> (epoch, block key, first offset, gids, units)
        self._block: dict[int, tuple] = {}  # lane -> (epoch, block key, first offset, gids, records)
        self._bounds: dict[int, list[int]] = {}  # token budget: lane -> lane-step start positions

    # ---------------------------------------------------------------------------- positions

    def _lane(self, step: int) -> int:
        return self.rank * self.per_rank + step % self.per_rank

    def _lane_steps(self, lane: int, a: int, b: int) -> int:
        """How many steps in [a, b) read `lane` (lane w of its rank reads steps s = w mod W)."""
        w, W = lane % self.per_rank, self.per_rank

        def upto(x: int) -> int:
            return max(0, (x - w + W - 1) // W)

        return upto(b) - upto(a)

    def _epoch_layout(self, lane: int, epoch: int) -> tuple[np.ndarray, np.ndarray]:
        got = self._layout.get(lane)
        if got is None or got[0] != epoch:
            units = self.lane_units[lane]
            order = units[np.random.default_rng([self.cfg.seed, epoch, lane, 3]).permutation(len(units))]
            got = (epoch, order, np.concatenate([[0], np.cumsum(self._sizes[order])]))
            self._layout[lane] = got
        return got[1], got[2]

    def _block_of(self, lane: int, epoch: int, offset: int) -> tuple:
        """(key, first offset, global member ids in shuffled order) of the block holding `offset`."""
        got = self._gid_cache.get(lane)
        if got is not None and got[0] == epoch and got[2] <= offset < got[2] + len(got[3]):
            return got[1:]
        order, cum = self._epoch_layout(lane, epoch)
        keys = cum[:-1] // self.buffer  # block of each unit: where its first member falls
        i = int(np.searchsorted(cum, offset, side="right") - 1)
        key = keys[i]
        lo, hi = np.searchsorted(keys, [key, key + 1])
        gids = np.concatenate([np.arange(self._unit_start[u], self._unit_start[u + 1]) for u in order[lo:hi]])
        if self.n_lanes == 1 and hi - lo == len(order):
            # the buffer holds the whole epoch: a plain permutation of the split by (seed, epoch),
            # the order of the in-memory stream before streaming, so small runs stay as they were
            gids = np.sort(gids)
            perm = np.random.default_rng([self.cfg.seed, epoch, 3]).permutation(len(gids))
        else:
            perm = np.random.default_rng([self.cfg.seed, epoch, lane, int(key), 13]).permutation(len(gids))
        got = (epoch, int(key), int(cum[lo]), gids[perm], (int(lo), int(hi)))
        self._gid_cache[lane] = got
        return got[1:]

    def gids(self, lane: int, start: int, n: int) -> list[tuple[int, int]]:
        """(epoch, global member id) of lane positions start .. start+n-1 (metadata only)."""
        out = []
        for p in range(start, start + n):
            e, k = divmod(p, int(self.lane_len[lane]))
            _, first, gids, _ = self._block_of(lane, e, k)
            out.append((e, int(gids[k - first])))
        return out

    def _records(self, lane: int, start: int, n: int) -> list[tuple[int, int, Record]]:
        out = []
        for p in range(start, start + n):
            e, k = divmod(p, int(self.lane_len[lane]))
            blk = self._block.get(lane)
            if blk is None or blk[0] != e or not (blk[2] <= k < blk[2] + len(blk[3])):
                self._block.pop(lane, None)  # one block per lane in memory, also while the next loads
                key, first, gids, (lo, hi) = self._block_of(lane, e, k)
                order, _ = self._epoch_layout(lane, e)
                recs = {}
                for u in order[lo:hi]:  # read the block's row groups; keep only this block
                    for j, rec in enumerate(self.source.read_unit(int(u))):
                        recs[int(self._unit_start[u]) + j] = rec
                blk = (e, key, first, gids, [recs[int(g)] for g in gids])
                self._block[lane] = blk
            out.append((e, int(blk[3][k - blk[2]]), blk[4][k - blk[2]]))
        return out

    def _micro_sizes(self, lane: int, start: int) -> list[int]:
        """Samples per micro-batch of the lane-step that starts at lane position `start`."""
        if not self.budget:
            return [self.bs] * self.accum
        sizes, p = [], start
        cap = self.cfg.max_window
        for _ in range(self.accum):
            n, longest = 0, 0
            while n < self.bs:
                e, g = self.gids(lane, p + n, 1)[0]
                cost = min(int(self.source.n_tokens[g]), cap)
                if n and (n + 1) * max(longest, cost) > self.budget:
                    break
                n, longest = n + 1, max(longest, cost)
            sizes.append(n)
            p += n
        return sizes

    def _lane_pos(self, lane: int, step: int) -> int:
        """Lane position before `step`: where the lane's next samples start."""
        if step < self._base_step:
            raise ValueError(f"step {step} is before the restored position (step {self._base_step})")
        j = self._lane_steps(lane, self._base_step, step)  # lane-steps done since the base
        if not self.budget:
            return int(self._base[lane]) + j * self.bs * self.accum
        bounds = self._bounds.setdefault(lane, [int(self._base[lane])])
        while len(bounds) <= j:
            bounds.append(bounds[-1] + sum(self._micro_sizes(lane, bounds[-1])))
        return bounds[j]

    def _shape(self) -> dict:
        return {"fingerprint": self.source.fingerprint, "n_samples": int(len(self.source)), "world": self.world,
                "lanes_per_rank": self.per_rank, "shuffle_buffer": self.buffer, "token_budget": self.budget}

    def position(self, step: int) -> dict:
        """Data position before optimizer step `step` (saved in checkpoints; `restore` takes it)."""
        lanes = []
        for lane in range(self.n_lanes):
            p = self._lane_pos(lane, step)
            lanes.append([int(p), int(p // self.lane_len[lane]), int(p % self.lane_len[lane])])  # samples, epoch, offset
        return {"step": int(step), "samples_seen": int(sum(x[0] for x in lanes)),
                "epoch": int(min(x[1] for x in lanes)), "lanes": lanes, "source": self.source.name, **self._shape()}

    def restore(self, pos: dict) -> int:
        """Continue from a saved position; returns its step. A position of another stream (other
        data, split, lanes or batching) is refused, naming the field that differs."""
        if not isinstance(pos, dict) or not pos:
            raise ValueError("no data position saved")
        for key, mine in self._shape().items():
            if key not in pos:
                raise ValueError(f"data position has no {key!r}")
            if pos[key] != mine:
                raise ValueError(f"data position is over {pos.get('source', '?')} with {key}={pos[key]!r}; "
                                 f"this run reads {self.source.name} with {key}={mine!r}")
        lanes, step = pos.get("lanes"), pos.get("step")
        if (not isinstance(step, int) or step < 0 or not isinstance(lanes, list) or len(lanes) != self.n_lanes
                or not all(isinstance(x, list) and x and isinstance(x[0], int) and x[0] >= 0 for x in lanes)):
            raise ValueError(f"data position is malformed (step {step!r}, lanes {str(lanes)[:60]}; "
                             f"expected {self.n_lanes} lanes)")
        self._base_step = step
        self._base = np.array([x[0] for x in lanes], np.int64)
        self._bounds = {}
        return step

    # ------------------------------------------------------------------------------- items

    def __len__(self) -> int:
        return 2**62  # unbounded: the sampler picks the steps

    def samples(self, step: int) -> list[list[tuple[int, int, Record]]]:
        """(epoch, member id, record) of this rank's samples of `step`, micro-batch by micro-batch."""
        lane = self._lane(step)
        start = self._lane_pos(lane, step)
        out = []
        for n in self._micro_sizes(lane, start):
            out.append(self._records(lane, start, n))
            start += n
        return out

    def __getitem__(self, step: int) -> list[dict]:
        return [collate([make_sample(rec, self.cfg, e, g) for e, g, rec in micro]) for micro in self.samples(step)]


def iter_samples(source, cfg: SampleConfig, *, shuffle_buffer: int = 256, rank: int = 0, world: int = 1,
                 steps: int | None = None):
    """Training samples of one rank in stream order (one lane, batch 1): dicts of `make_sample`,
    plus "asset_id". For benchmarks: `iter_samples(ShardSource(OUT, "pretrain"), cfg)`."""
    stream = BatchStream(source, cfg, batch_size=1, grad_accum=1, rank=rank, world=world,
                         shuffle_buffer=shuffle_buffer)
    step = 0
    while steps is None or step < steps:
        for micro in stream.samples(step):
            for e, g, rec in micro:
                yield {**make_sample(rec, cfg, e, g), "asset_id": rec.asset_id}
        step += 1


def eval_batches(source, cfg: SampleConfig, *, n_samples: int, batch_size: int, rank: int = 0,
                 world: int = 1):
    """Fixed evaluation batches (no augmentation, fixed points, first window), rank-strided."""
    n = min(n_samples, len(source)) if n_samples else len(source)
    mine = list(range(rank, n, world))
    for i in range(0, len(mine), batch_size):
        yield collate([make_sample(source[j], cfg, 0, j) for j in mine[i : i + batch_size]])

