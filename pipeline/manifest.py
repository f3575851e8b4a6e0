"""Manifests: walk an offline dataset layout into one Parquet table of assets.

    seamgpt data manifest folder ../shared/meshes -o /tmp/manifest.parquet
    seamgpt data manifest objaverse /data/objaverse -o objaverse.parquet
    seamgpt data manifest objaverse-xl /data/objaverse-xl -o xl.parquet
    seamgpt data manifest 3d-future /data/3D-FUTURE-model -o future.parquet

Layouts understood (all offline, files already on disk):

- ``objaverse``: Objaverse 1.0, ``object-paths.json.gz`` ({uid: "glbs/NNN-NNN/<uid>.glb"}),
  ``glbs/NNN-NNN/<uid>.glb`` and ``metadata/NNN-NNN.json.gz`` ({uid: annotation}; the
  annotation's ``license`` is the license). Objects listed but not downloaded are counted, not
  listed.
- ``objaverse-xl``: one or more annotation Parquet files (columns fileIdentifier, source,
  license, fileType, sha256, metadata) anywhere under ROOT; the file of a row is its
  ``local_path`` column when present (relative to ROOT or absolute), else
  ``ROOT/<source>/<sha256>.<fileType>``, else the only file under ``ROOT/<source>/`` named like
  the basename of fileIdentifier (or that basename + ``.<fileType>``, as Sketchfab uids are saved).
- ``3d-future``: ``<model_id>/raw_model.obj`` (companions: its mtllib and textures) and
  ``model_info.json`` (a list of {model_id, super-category, category, style, ...}).
- ``folder``: every mesh file (.glb .gltf .obj .ply .off .stl) under ROOT; glTF buffers/images
  and OBJ mtllib are companions; an ``INVENTORY.csv`` at ROOT with ``path`` and ``license``
  columns supplies licenses.

``asset_id`` is the sha256 of the main file; rows with the same asset_id collapse into the
first (sources in the order given, then path), the others are listed in ``duplicates`` (and
lend their license when the first has none).
"""

from __future__ import annotations

import csv
import gzip
import hashlib
import json
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

SOURCE_KINDS = ("objaverse", "objaverse-xl", "3d-future", "folder")
MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply", ".off", ".stl")

MANIFEST_SCHEMA = pa.schema(
    [
        pa.field("asset_id", pa.string(), nullable=False),  # sha256 hex of the main file
        pa.field("source", pa.string(), nullable=False),
        pa.field("source_uid", pa.string(), nullable=False),
        pa.field("path", pa.string(), nullable=False),  # absolute
        pa.field("file_type", pa.string(), nullable=False),
        pa.field("license", pa.string()),
        pa.field("companions", pa.list_(pa.string())),  # absolute paths of files the main file references
        pa.field("metadata", pa.string()),  # raw source metadata, JSON
        pa.field("size_bytes", pa.int64()),
        pa.field("duplicates", pa.list_(pa.string())),  # "source:source_uid" of collapsed duplicates
    ]
)


@dataclass
class Candidate:
    source: str
    source_uid: str
    path: Path
    license: str | None = None
    companions: tuple[str, ...] = ()
    metadata: dict | None = None


class ManifestError(ValueError):
    """A layout that cannot be read; the message names the file and the reason."""


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while True:
            b = fh.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


def _read_json_gz(path: Path):
    try:
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path}: unreadable gzipped JSON ({type(exc).__name__}: {exc})") from None


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path}: unreadable JSON ({type(exc).__name__}: {exc})") from None


def companions_of(path: Path) -> tuple[str, ...]:
    """Files a mesh file references that exist next to it: glTF buffers/images, OBJ mtllib
    (and the textures that library names). Unreadable files have none (the build rejects them)."""
    out: list[Path] = []
    folder = path.parent
    try:
        if path.suffix.lower() == ".gltf":
            doc = json.loads(path.read_text(encoding="utf-8"))
            for key in ("buffers", "images"):
                for item in doc.get(key, []) or []:
                    uri = item.get("uri") if isinstance(item, dict) else None
                    if isinstance(uri, str) and not uri.startswith("data:"):
                        out.append(folder / uri)
        elif path.suffix.lower() in (".obj", ".mtl"):
            with open(path, encoding="utf-8", errors="replace") as fh:
                for line in fh:
                    parts = line.split(maxsplit=1)
                    if len(parts) == 2 and parts[0] in ("mtllib", "map_Kd", "map_Ka", "map_Bump", "bump", "map_Ks"):
                        ref = folder / parts[1].strip()
                        out.append(ref)
                        if parts[0] == "mtllib" and ref.is_file():
                            out.extend(Path(c) for c in companions_of(ref))
    except (OSError, ValueError, AttributeError, TypeError):
        return ()
    seen, res = set(), []
    for p in out:
        if p.is_file():
            s = str(p.resolve())
            if s not in seen:
                seen.add(s)
                res.append(s)
    return tuple(res)


def scan_folder(root: Path, source: str = "folder") -> tuple[list[Candidate], dict]:
    licenses: dict[str, str] = {}
    inv = root / "INVENTORY.csv"
    if inv.is_file():
        with inv.open(newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                if row.get("path"):
                    licenses[row["path"]] = row.get("license") or None
    out = []
    for p in sorted(root.rglob("*")):
        if p.suffix.lower() in MESH_SUFFIXES and p.is_file():
            rel = p.relative_to(root).as_posix()
            out.append(Candidate(source, rel, p, licenses.get(rel), companions_of(p)))
    return out, {}


def scan_objaverse(root: Path) -> tuple[list[Candidate], dict]:
    paths_file = root / "object-paths.json.gz"
    if not paths_file.is_file():
        raise ManifestError(f"{paths_file}: missing (not an Objaverse 1.0 layout)")
    paths = _read_json_gz(paths_file)
    if not isinstance(paths, dict):
        raise ManifestError(f"{paths_file}: expected a JSON object {{uid: path}}")
    meta: dict = {}
    for mf in sorted((root / "metadata").glob("*.json.gz")):
        part = _read_json_gz(mf)
        if isinstance(part, dict):
            meta.update(part)
    out, missing = [], 0
    for uid in sorted(paths):
        rel = paths[uid]
        p = (root / str(rel)).resolve()
        if not str(p).startswith(str(root.resolve()) + os.sep) or not p.is_file():
            missing += 1
            continue
        m = meta.get(uid) if isinstance(meta.get(uid), dict) else None
        lic = m.get("license") if m else None
        out.append(Candidate("objaverse", uid, p, str(lic) if lic is not None else None, (), m))
    return out, {"listed_not_on_disk": missing}


def scan_objaverse_xl(root: Path) -> tuple[list[Candidate], dict]:
    tables = []
    for pf in sorted(root.rglob("*.parquet")):
        try:
            schema = pq.read_schema(pf)
        except Exception as exc:  # pyarrow raises several types for a bad file
            raise ManifestError(f"{pf}: unreadable Parquet ({type(exc).__name__}: {exc})") from None
        if {"fileIdentifier", "sha256", "source"} <= set(schema.names):
            tables.append((pf, pq.read_table(pf)))
    if not tables:
        raise ManifestError(f"{root}: no Objaverse-XL annotation Parquet (with fileIdentifier, source, sha256) found")
    by_name: dict[tuple[str, str], list[Path]] = {}
    for src_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for p in src_dir.rglob("*"):
            if p.is_file():
                by_name.setdefault((src_dir.name, p.name), []).append(p)
    out, missing = [], 0
    for pf, t in tables:
        for row in t.to_pylist():
            fid, src, sha = str(row.get("fileIdentifier")), str(row.get("source")), str(row.get("sha256") or "")
            ftype = str(row.get("fileType") or Path(fid).suffix.lstrip(".")).lower()
            p = None
            if row.get("local_path"):
                lp = Path(str(row["local_path"]))
                p = lp if lp.is_absolute() else root / lp
            elif sha and (root / src / f"{sha}.{ftype}").is_file():
                p = root / src / f"{sha}.{ftype}"
            else:
                base = Path(fid).name
                hits = by_name.get((src, base), []) or by_name.get((src, f"{base}.{ftype}"), [])
                p = hits[0] if len(hits) == 1 else None
            if p is None or not p.is_file():
                missing += 1
                continue
            md = row.get("metadata")
            if isinstance(md, str):
                try:
                    md = json.loads(md)
                except json.JSONDecodeError:
                    md = {"raw": md}
            meta = {"fileIdentifier": fid, "source": src, "sha256": sha, "metadata": md}
            lic = row.get("license")
            out.append(Candidate("objaverse-xl", fid, p.resolve(), str(lic) if lic is not None else None, companions_of(p), meta))
    return out, {"listed_not_on_disk": missing}


def scan_3d_future(root: Path) -> tuple[list[Candidate], dict]:
    info_file = next((p for p in (root / "model_info.json", root.parent / "model_info.json") if p.is_file()), None)
    info: dict[str, dict] = {}
    if info_file is not None:
        items = _read_json(info_file)
        if not isinstance(items, list):
            raise ManifestError(f"{info_file}: expected a JSON list of models")
        info = {str(i.get("model_id")): i for i in items if isinstance(i, dict)}
    out = []
    for p in sorted(root.glob("*/raw_model.obj")) + sorted(root.glob("3D-FUTURE-model/*/raw_model.obj")):
        mid = p.parent.name
        comp = set(companions_of(p))
        tex = p.parent / "texture.png"
        if tex.is_file():
            comp.add(str(tex.resolve()))
        out.append(Candidate("3d-future", mid, p.resolve(), "3D-FUTURE terms of use (research, non-commercial)", tuple(sorted(comp)), info.get(mid)))
    if not out:
        raise ManifestError(f"{root}: no <model_id>/raw_model.obj found (not a 3D-FUTURE layout)")
    return out, {}


SCANNERS = {
    "objaverse": scan_objaverse,
    "objaverse-xl": scan_objaverse_xl,
    "3d-future": scan_3d_future,
    "folder": scan_folder,
}


def scan(kind: str, root: str | Path, source: str | None = None) -> tuple[list[Candidate], dict]:
    root = Path(root)
    if kind not in SCANNERS:
        raise ManifestError(f"unknown source kind {kind!r}; choose from {', '.join(SOURCE_KINDS)}")
    if not root.is_dir():
        raise ManifestError(f"{root}: not a folder")
    if kind == "folder":
        return scan_folder(root, source or "folder")
    return SCANNERS[kind](root)


def build_manifest(candidates: list[Candidate], threads: int = 4) -> tuple[pa.Table, dict]:
    """Hash every candidate's main file and collapse duplicates; returns (table sorted by
    asset_id, counters)."""
    def one(c: Candidate):
        try:
            return sha256_file(c.path), c.path.stat().st_size
        except OSError:
            return None, None

    with ThreadPoolExecutor(max(1, threads)) as ex:
        hashed = list(ex.map(one, candidates))
    rows: dict[str, dict] = {}
    unreadable = 0
    for c, (digest, size) in zip(candidates, hashed):
        if digest is None:
            unreadable += 1
            continue
        if digest in rows:
            kept = rows[digest]
            kept["duplicates"].append(f"{c.source}:{c.source_uid}")
            if kept["license"] is None and c.license is not None:
                kept["license"] = c.license  # a copy without provenance must not hide the license
            continue
        rows[digest] = {
            "asset_id": digest,
            "source": c.source,
            "source_uid": c.source_uid,
            "path": str(Path(c.path).resolve()),
            "file_type": Path(c.path).suffix.lower().lstrip("."),
            "license": c.license,
            "companions": list(c.companions),
            "metadata": json.dumps(c.metadata, sort_keys=True, default=str) if c.metadata is not None else None,
            "size_bytes": int(size),
            "duplicates": [],
        }
    ordered = [rows[k] for k in sorted(rows)]
    table = pa.Table.from_pylist(ordered, schema=MANIFEST_SCHEMA)
    n_dup = sum(len(r["duplicates"]) for r in ordered)
    return table, {"candidates": len(candidates), "assets": len(ordered), "duplicates": n_dup, "unreadable": unreadable}


def write_table_atomic(table: pa.Table, path: Path, **kw) -> None:
    """Write Parquet to a temporary name in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    pq.write_table(table, tmp, compression="zstd", **kw)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_manifest(path: str | Path) -> pa.Table:
    path = Path(path)
    try:
        t = pq.read_table(path)
    except FileNotFoundError:
        raise ManifestError(f"{path}: no such file") from None
    except Exception as exc:
        raise ManifestError(f"{path}: unreadable Parquet ({type(exc).__name__}: {exc})") from None
    missing = [f.name for f in MANIFEST_SCHEMA if f.name not in t.column_names and f.name in ("asset_id", "path")]
    if missing:
        raise ManifestError(f"{path}: not a manifest (missing column(s) {missing})")
    # a hand-made manifest: wrong types and NULLs are named, not left to a cast traceback
    for f in MANIFEST_SCHEMA:
        if f.name not in t.column_names:
            continue
        col = t.column(f.name)
        if pa.types.is_string(f.type) and not (pa.types.is_string(col.type) or pa.types.is_large_string(col.type)):
            raise ManifestError(f"{path}: column {f.name!r} must hold strings, not {col.type}")
        if not f.nullable and col.null_count:
            first = next(i for i, v in enumerate(col.to_pylist()) if v is None)
            raise ManifestError(f"{path}: column {f.name!r} has {col.null_count} NULL value(s) (first in row {first})")
    # fill optional columns so older/hand-made manifests still build
    cols = []
    for f in MANIFEST_SCHEMA:
        if f.name in t.column_names:
            try:
                cols.append(t.column(f.name).cast(f.type))
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError) as exc:
                raise ManifestError(f"{path}: column {f.name!r} of type {t.column(f.name).type} is not {f.type} ({exc})") from None
        elif f.name == "source":
            cols.append(pa.array(["manifest"] * len(t), f.type))
        elif f.name == "source_uid":
            cols.append(t.column("path").cast(pa.string()))
        elif f.name == "file_type":
            cols.append(pa.array([Path(p).suffix.lower().lstrip(".") for p in t.column("path").to_pylist()], f.type))
        else:
            cols.append(pa.nulls(len(t), f.type))
    t = pa.Table.from_arrays(cols, schema=MANIFEST_SCHEMA)
    ids = t.column("asset_id").to_pylist()
    if len(set(ids)) != len(ids):
        raise ManifestError(f"{path}: duplicate asset_id values (a manifest has one row per asset)")
    return t.sort_by("asset_id")
