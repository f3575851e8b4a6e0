"""The Python API: `seamgpt.unwrap` (what `seamgpt infer` does, in memory) and
`seamgpt.open_index` (a build's index, read-only, and a split's samples). `import seamgpt`
imports none of this: the names are looked up on first use (seamgpt/__init__.py).

    import seamgpt
    atlas = seamgpt.unwrap("../shared/meshes/fam/common3d/spot.obj", seams="artist", max_distortion=0.1)
    atlas.uv, atlas.chart, atlas.seams, atlas.metrics["mean"]; atlas.save("seamgpt_out/spot.api.glb")
    index = seamgpt.open_index("seamgpt_out/data")
    index.sql("SELECT split, count(*) AS n FROM splits GROUP BY split").to_pylist()
    for rec in index.samples("val"): ...
"""

from __future__ import annotations

import os
from pathlib import Path

SOURCES = ("artist", "auto", "xatlas", "model")  # anything else: a seam file (.ply edges, .obj 'l' lines)


def as_mesh(mesh, *, weld_tol: float = 1e-8):
    """A `seam_extract.mesh.Mesh` from a path (any file `seamgpt infer` reads), a
    `trimesh.Trimesh` (its per-vertex `visual.uv`, when it has them, become the corner UVs;
    positions are welded as the loader welds them) or a `trimesh.Scene` (flattened), or a Mesh."""
    from seamgpt.seam_extract.mesh import Mesh

    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, (str, os.PathLike)):
        from seamgpt.seam_extract.io import load_mesh

        path = Path(mesh)
        if path.is_dir():
            raise ValueError(f"{path}: is a folder; give one mesh file")
        return load_mesh(path, weld_tol=weld_tol)
    import numpy as np
    import trimesh

    if isinstance(mesh, trimesh.Scene):
        mesh = mesh.to_mesh()
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"mesh must be a path, a trimesh.Trimesh or Scene, or a seam_extract Mesh; got {type(mesh).__name__}")
    from seamgpt.seam_extract.weld import weld_mesh

    faces = np.asarray(mesh.faces, np.int64)
    uv = getattr(mesh.visual, "uv", None)
    corner_uv = None
    if uv is not None and len(uv) == len(mesh.vertices):
        corner_uv = np.asarray(uv, np.float64)[faces].astype(np.float32)
    name = str(mesh.metadata.get("file_path") or mesh.metadata.get("file_name") or "trimesh")
    out = weld_mesh(np.asarray(mesh.vertices, np.float64), faces, corner_uv, weld_tol=weld_tol, source=name)
    if out.n_faces == 0:
        raise ValueError(f"{name}: mesh has no faces")
    return out


def unwrap(mesh, seams: str | os.PathLike | None = None, *, options=None, **kw):
    """Unwrap `mesh` with the seams of `seams`: an `Atlas` (UVs, charts, seams, metrics,
    `.to_trimesh()`, `.save(path)`), nothing written.

    mesh    : a path, a `trimesh.Trimesh` / `Scene`, or a `seam_extract.mesh.Mesh`
    seams   : "artist" (the mesh's own UV islands) | "auto" (none: the distortion bound cuts the
              mesh) | "xatlas" (xatlas's chart boundaries) | "model" (the model's seams: `ckpt=`,
              or the package's shipped weights) | a seam file path (.ply edges, .obj 'l' lines);
              None: as `seamgpt infer` decides, the model with `ckpt=`, else "artist" for a mesh
              with UVs, else "auto"
    options : an `InferOptions`, or its fields as keywords (`max_distortion=0.1`,
              `flattener="lscm"`, `ckpt=...`, `compare=("xatlas",)`); an unknown keyword is a TypeError

    >>> import seamgpt, trimesh
    >>> atlas = seamgpt.unwrap(trimesh.creation.box(), seams="auto")
    >>> atlas.n_charts >= 1 and atlas.metrics["flipped_frac"] == 0
    True
    """
    from seamgpt.infer.inference import InferOptions, unwrap_mesh
    from seamgpt.infer.sources import model_checkpoint

    if options is not None and kw:
        raise TypeError("give options= or option keywords, not both")
    opts = options if options is not None else InferOptions.from_keywords(**kw)
    if not isinstance(opts, InferOptions):
        raise TypeError(f"options must be an InferOptions, got {type(opts).__name__}")
    m = as_mesh(mesh)
    if m.n_faces == 0:
        raise ValueError(f"{m.source or 'mesh'}: mesh has no faces")
    source = str(seams) if seams is not None else ("model" if opts.ckpt else ("artist" if m.has_uv else "auto"))
    if source not in SOURCES and not Path(source).is_file():
        raise FileNotFoundError(f"{source}: seam file not found (seams: {', '.join(SOURCES)} or a .ply/.obj seam file)")
    if (source == "model" or "model" in opts.compare) and not opts.ckpt:
        from dataclasses import replace

        opts = replace(opts, ckpt=model_checkpoint(None))  # the shipped weights, or its clear ValueError
    return unwrap_mesh(m, opts.config(source))


class Index:
    """A build's index (`OUT/index.duckdb`), read-only: `sql(query)` on the connection that
    `seamgpt data sql` uses (`pipeline.index.connect_ro`: reads no file but the index and its
    shards, installs no extension, configuration locked), and `samples(split)` streamed from the
    shards a Parquet row group at a time (`train.data.ShardSource`). Each query opens its own
    connection (a few milliseconds), so nothing stays open between calls."""

    def __init__(self, out: str | os.PathLike, *, memory_mb: int | None = None, threads: int | None = None) -> None:
        from seamgpt.pipeline.index import SQL_MEMORY_MB, connect_ro, verify_shards

        self.out = Path(out)
        self.path = self.out / "index.duckdb"
        self.memory_mb = memory_mb or SQL_MEMORY_MB
        self.threads = threads
        if (self.out / "_done").is_dir():
            verify_shards(self.out, checksum=False)  # sizes, as data sql checks them
        connect_ro(self.out, memory_mb=self.memory_mb, threads=threads).close()  # refused now, not at the first query

    def __repr__(self) -> str:
        return f"Index({str(self.out)!r})"

    def sql(self, query: str, params: list | tuple | dict | None = None):
        """The rows of one read-only query (SELECT, WITH ... SELECT, DESCRIBE, SUMMARIZE, SHOW;
        `?` or `$name` parameters from `params`) as a `pyarrow.Table`: `.to_pylist()`,
        `.to_pandas()`, `.column(name)`. Tables: samples, assets, missing, rejects, splits,
        build; view samples_full (the arrays too). A refused or failed query raises
        `pipeline.index.DataIndexError` with the reason, as `seamgpt data sql` prints it."""
        import duckdb

        from seamgpt.pipeline.index import DataIndexError, connect_ro, read_only_statement

        st = read_only_statement(query)
        con = connect_ro(self.out, memory_mb=self.memory_mb, threads=self.threads)
        try:
            return con.sql(st.query, params=params).to_arrow_table()
        except duckdb.Error as exc:
            raise DataIndexError(f"{self.path}: query failed: {str(exc).splitlines()[0]}") from None
        finally:
            con.close()

    def samples(self, split: str, *, sample=None):
        """Iterate one split's samples.

        sample None: every member once, in storage order, as `train.data.Record` (asset_id,
        tokens (N,) int64 [BOS, 6 per segment, EOS], vertices (V, 3) float32 in the normalised
        frame, faces (F, 3) int64, r). With a `train.data.SampleConfig`: one epoch in training
        order as the trainer sees it (augmented, points sampled, a window): dicts with tokens,
        points, asset_id (`train.data.iter_samples`)."""
        from seamgpt.train.data import ShardSource, iter_samples

        src = ShardSource(self.out, split)
        if sample is None:
            return src.iter_records()
        return iter_samples(src, sample, steps=len(src))

    def __len__(self) -> int:
        return int(self.sql("SELECT count(*) AS n FROM samples").column("n")[0].as_py())


def open_index(out: str | os.PathLike, *, memory_mb: int | None = None, threads: int | None = None) -> Index:
    """The index of build folder `out` (the -o of `seamgpt data build`, after `seamgpt data
    index`), read-only. Raises `pipeline.index.DataIndexError` when there is none.

    memory_mb / threads: DuckDB's limits per query (default: those of `seamgpt data sql`)."""
    return Index(out, memory_mb=memory_mb, threads=threads)
