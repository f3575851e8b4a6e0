"""Training data: one split of the data engine's shards, or in-memory procedural meshes.

    seamgpt train --config tiny --data procedural --out runs/tiny      # in-memory, no data engine
    seamgpt train --config small --data OUT --out runs/small           # OUT/index.duckdb + OUT/shards

Shard layout read here (written by `seamgpt data build` / `seamgpt data index`):
    OUT/shards/*.parquet   asset_id string, tokens list<uint16>, n_tokens int, vertices list<float32>
                           (V*3, normalised frame), faces list<int32> (F*3), R float64
    OUT/index.duckdb       table splits(asset_id, split), split in pretrain / finetune / val / test

Every sample is rebuilt per (epoch, index): augmentation (scale, rotation about y) applied to the
mesh and its seam segments together, re-normalised and re-tokenized; fresh points sampled every
epoch; a random training window of at most `max_window` tokens starting on a segment boundary.
The stream of samples is a pure function of (seed, step), so a resumed run sees exactly the
batches the killed run would have seen, and each rank takes its own slice of every global batch.
"""

from __future__ import annotations

import glob
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from tokenizer import (
    PAD,
    decode,
    dequantize,
    fit_normalization,
    sample_points,
    segment_windows,
    tokenize_mesh,
    tokenize_segments,
)

SPLITS = ("pretrain", "finetune", "val", "test")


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
    from seam_extract.procedural import uv_cube, uv_cylinder, uv_sphere, uv_torus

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

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> Record:
        return self.records[i]


class ShardSource:
    """The rows of one split: asset ids from OUT/index.duckdb `splits`, joined with the shards.

    Columns are held as Arrow arrays (tokens stay uint16) and converted per sample."""

    COLUMNS = ("asset_id", "tokens", "vertices", "faces", "R")

    def __init__(self, root: Path, split: str) -> None:
        import duckdb

        root = Path(root)
        index = root / "index.duckdb"
        if not index.is_file():
            raise ValueError(f"{root}: no index.duckdb here (run `seamgpt data index`, or use --data procedural)")
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r} (one of {', '.join(SPLITS)})")
        # the index's `samples` view names the shards that count (absolute paths); an index
        # without it (older builds, hand-made folders) falls back to every shard file
        shards = sorted(glob.glob(str(root / "shards" / "*.parquet")))
        files = ", ".join("'" + s.replace("'", "''") + "'" for s in shards)
        cols = ", ".join(f"s.{c}" for c in self.COLUMNS)
        where = "JOIN splits AS p ON s.asset_id = p.asset_id WHERE p.split = ? ORDER BY s.asset_id"
        try:
            con = duckdb.connect(str(index), read_only=True)
        except duckdb.Error as exc:
            raise ValueError(f"{index}: cannot open ({exc})".replace("\n", " ")) from None
        try:
            if "samples" in {r[0] for r in con.execute("SHOW TABLES").fetchall()}:  # tables and views
                try:
                    rel = con.sql(f"SELECT {cols} FROM samples AS s {where}", params=[split])
                    table = rel.to_arrow_table() if hasattr(rel, "to_arrow_table") else rel.arrow()
                except duckdb.Error:
                    table = None  # e.g. the view's shard paths moved with the folder
            else:
                table = None
            if table is None:
                if not shards:
                    raise ValueError(f"{root / 'shards'}: no *.parquet shards")
                rel = con.sql(f"SELECT {cols} FROM read_parquet([{files}]) AS s {where}", params=[split])
                # duckdb 2 names it to_arrow_table; 1.x has arrow()
                table = rel.to_arrow_table() if hasattr(rel, "to_arrow_table") else rel.arrow()
        except duckdb.Error as exc:
            raise ValueError(f"{index}: cannot read split {split!r} ({exc})".replace("\n", " ")) from None
        finally:
            con.close()
        self.name = f"{root}[{split}]"
        # flatten each list column once into (values, offsets) numpy arrays: per-sample access is
        # then plain slicing (Arrow scalar access costs ~10 ms per row on a busy machine) and the
        # source pickles cheaply into DataLoader workers
        self.asset_ids = table.column("asset_id").to_pylist()
        self.r = table.column("R").to_numpy().astype(np.float64)
        self._lists = {}
        for c in ("tokens", "vertices", "faces"):
            arr = table.column(c).combine_chunks()
            self._lists[c] = (arr.values.to_numpy(zero_copy_only=False), arr.offsets.to_numpy().astype(np.int64))

    def __len__(self) -> int:
        return len(self.asset_ids)

    def _row(self, c: str, i: int) -> np.ndarray:
        values, off = self._lists[c]
        return values[off[i] : off[i + 1]]

    def __getitem__(self, i: int) -> Record:
        aid = self.asset_ids[i]
        tokens = self._row("tokens", i).astype(np.int64)
        v = self._row("vertices", i).astype(np.float32)
        f = self._row("faces", i).astype(np.int64)
        where = f"{self.name} asset {aid}"
        if len(v) % 3 or len(f) % 3 or len(f) == 0:
            raise ValueError(f"{where}: vertices/faces are not flattened (V*3)/(F*3) arrays")
        v, f = v.reshape(-1, 3), f.reshape(-1, 3)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{where}: non-finite vertices")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"{where}: face index out of range")
        return Record(aid, tokens, v, f, float(self.r[i]))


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


@dataclass
class SampleConfig:
    n_vertex_points: int
    n_edge_points: int
    max_window: int
    augment: bool
    scale_range: tuple = (0.95, 1.05)
    rotate: str = "y"
    jitter: float = 0.01
    mask_prob: float = 0.5
    mask_max: float = 0.2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_vertex_points < 0 or self.n_edge_points < 0 or self.max_window < 7:
            raise ValueError("SampleConfig: point counts >= 0 and max_window >= 7")


def _augment(rec: Record, cfg: SampleConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Scale and rotate the mesh and its seams together, then re-normalise and re-tokenize.
    Returns (vertices (V, 3) float64, tokens (N,) int64)."""
    seg = dequantize(decode(rec.tokens))  # (S, 2, 3) normalised frame
    scale = rng.uniform(*cfg.scale_range, size=3)
    m = np.diag(scale)
    if cfg.rotate == "y":
        a = rng.uniform(0.0, 2 * np.pi)
        c, s = np.cos(a), np.sin(a)
        m = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ m
    v = rec.vertices.astype(np.float64) @ m.T
    norm = fit_normalization(v)
    tokens = tokenize_segments(seg @ m.T, norm).tokens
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
    return {"tokens": window.astype(np.int64), "points": pts, "r": np.float32(rec.r), "start": start}


def collate(samples: list[dict]) -> dict:
    """Pad windows with PAD: tokens (B, L) int64, points (B, N, 7) float32, r (B,) float32."""
    length = max(len(s["tokens"]) for s in samples)
    tokens = np.full((len(samples), length), PAD, dtype=np.int64)
    for i, s in enumerate(samples):
        tokens[i, : len(s["tokens"])] = s["tokens"]
    return {
        "tokens": torch.from_numpy(tokens),
        "points": torch.from_numpy(np.stack([s["points"] for s in samples])),
        "r": torch.from_numpy(np.array([s["r"] for s in samples], dtype=np.float32)),
    }


class BatchStream(torch.utils.data.Dataset):
    """Map-style dataset whose item s is this rank's micro-batches of optimizer step s.

    Global sample k of the stream is record perm_e[k mod n] of epoch e = k // n, the permutation a
    function of (seed, e). Step s, micro-batch m, rank r, slot j take k = ((s*A + m)*W + r)*B + j.
    DataLoader workers each load whole steps, so they shard the work without overlap."""

    def __init__(self, source, cfg: SampleConfig, *, batch_size: int, grad_accum: int,
                 rank: int = 0, world: int = 1) -> None:
        if len(source) == 0:
            raise ValueError(f"{source.name}: the split is empty")
        self.source, self.cfg = source, cfg
        self.bs, self.accum, self.rank, self.world = batch_size, grad_accum, rank, world
        self._perm_cache: dict[int, np.ndarray] = {}

    def _perm(self, epoch: int) -> np.ndarray:
        if epoch not in self._perm_cache:
            self._perm_cache = {epoch: np.random.default_rng([self.cfg.seed, epoch, 3]).permutation(len(self.source))}
        return self._perm_cache[epoch]

    def position(self, step: int) -> dict:
        """Data position before optimizer step `step` (saved in checkpoints)."""
        k = step * self.accum * self.world * self.bs
        return {"samples_seen": int(k), "epoch": int(k // len(self.source)), "step": int(step)}

    def __len__(self) -> int:
        return 2**62  # unbounded: the sampler picks the steps

    def sample_ids(self, step: int) -> list[int]:
        """Stream positions k of this rank's samples of `step`, micro-batch by micro-batch."""
        return [((step * self.accum + m) * self.world + self.rank) * self.bs + j
                for m in range(self.accum) for j in range(self.bs)]

    def __getitem__(self, step: int) -> list[dict]:
        n = len(self.source)
        samples = []
        for k in self.sample_ids(step):
            epoch = k // n
            idx = int(self._perm(epoch)[k % n])
            samples.append(make_sample(self.source[idx], self.cfg, epoch, idx))
        return [collate(samples[m * self.bs : (m + 1) * self.bs]) for m in range(self.accum)]


def eval_batches(source, cfg: SampleConfig, *, n_samples: int, batch_size: int, rank: int = 0,
                 world: int = 1):
    """Fixed evaluation batches (no augmentation, fixed points, first window), rank-strided."""
    n = min(n_samples, len(source)) if n_samples else len(source)
    mine = list(range(rank, n, world))
    for i in range(0, len(mine), batch_size):
        yield collate([make_sample(source[j], cfg, 0, j) for j in mine[i : i + batch_size]])

