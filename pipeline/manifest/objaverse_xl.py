"""The ``objaverse-xl`` source: the download dir of the ``objaverse`` package (release 0.1.7), ROOT:
annotations ``ROOT/<source>/<source>.parquet`` (and ``alignment.parquet``, a subset: rows
count once), columns fileIdentifier, source, license, fileType, sha256, metadata. The file
of a row is where ``download_objects`` puts it:

========== ==============================================================================
github      ``github/repos/<org>/<repo>/<path in repo>`` (save_repo_format "files"), or the
            member ``<path in repo>`` of ``github/repos/<org>/<repo>.zip|.tar|.tar.gz``,
            read in place (an OBJ keeps the .mtl companions of the same archive)
thingiverse ``thingiverse/thing-<thingId>-file-<fileId>.stl``
sketchfab   ``hf-objaverse-v1/glbs/NNN-NNN/<uid>.glb`` by ``hf-objaverse-v1/object-paths.json.gz``;
            metadata from the 1.0 annotations ``hf-objaverse-v1/metadata/*.json.gz`` by uid
smithsonian ``smithsonian/objects/<uuid5(NAMESPACE_DNS, fileIdentifier)>.glb``
========== ==============================================================================

A ``local_path`` column, when present and set, overrides that (relative to ROOT or
absolute; ``<archive>/<member>`` as ``download_objects`` returns it); every file must stay
inside ROOT. The annotation's sha256 is checked against the file."""

from __future__ import annotations

import json
import os
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pyarrow.parquet as pq

from pipeline.archives import ArchiveError, RepoArchive, member_leaves, split_archive_path
from pipeline.licenses import normalize_license
from pipeline.manifest.files import _tmp_of, allowed_roots, companions_of, inside, sha256_file
from pipeline.manifest.objaverse import _objaverse_candidate, read_objaverse_annotations
from pipeline.manifest.parquet import _one_line, check_read_budget
from pipeline.manifest.schema import Candidate, ManifestError, missing_row
from seam_extract.io import MESH_SUFFIXES


def _xl_annotation_files(root: Path) -> list[Path]:
    # ROOT/<source>/<source>.parquet and its alignment subset; never inside downloaded repos
    files = sorted(set(root.glob("*.parquet")) | set(root.glob("*/*.parquet")))
    out = []
    for pf in files:
        try:
            schema = pq.read_schema(pf)
        except Exception as exc:  # pyarrow raises several types for a bad file
            raise ManifestError(f"{pf}: unreadable Parquet ({type(exc).__name__}: {_one_line(exc)})") from None
        if {"fileIdentifier", "sha256", "source"} <= set(schema.names):
            out.append(pf)
    return out


def repository_of(file_identifier: str | None) -> str | None:
    """"<org>/<repo>" of a GitHub fileIdentifier (https://github.com/<org>/<repo>/blob/...), else None."""
    parts = _github_parts(str(file_identifier or ""))
    return f"{parts[0]}/{parts[1]}" if parts else None


def _github_parts(fid: str) -> tuple[str, str, str] | None:
    """https://github.com/<org>/<repo>/blob/<commit>/<path> -> (org, repo, path in repo)."""
    parts = fid.split("/")
    if len(parts) < 8 or parts[2] not in ("github.com", "www.github.com") or parts[5] != "blob":
        return None
    path = "/".join(parts[7:])
    if not path or ".." in path.split("/"):
        return None
    return parts[3], parts[4], path


def _thingiverse_name(fid: str) -> str | None:
    # the package: fileId = fid.split("fileId=")[-1], thingId = fid.split("/")[-2].split(":")[1]
    if "fileId=" not in fid:
        return None
    file_id = fid.split("fileId=")[-1]
    try:
        thing_id = fid.split("/")[-2].split(":")[1]
    except IndexError:
        return None
    if not file_id or not thing_id or "/" in file_id:
        return None
    return f"thing-{thing_id}-file-{file_id}.stl"


def smithsonian_name(fid: str) -> str:
    """The file name `objaverse.xl.SmithsonianDownloader` saves an object as."""
    return f"{uuid.uuid5(uuid.NAMESPACE_DNS, fid)}.glb"


class _ArchiveCache:
    """Open repository archives, a few at a time (rows are visited repository by repository)."""

    def __init__(self, size: int = 4):
        self.size, self.open = size, {}

    def get(self, path: Path) -> RepoArchive:
        key = str(path)
        if key not in self.open:
            if len(self.open) >= self.size:
                self.open.pop(next(iter(self.open))).close()
            self.open[key] = RepoArchive(path)  # ArchiveError propagates
        return self.open[key]

    def close(self) -> None:
        for a in self.open.values():
            a.close()
        self.open.clear()


def scan_objaverse_xl(root: Path, source: str = "objaverse-xl", threads: int = 4, annotations: str | Path | None = None) -> tuple[list[Candidate], list[dict]]:
    """`annotations`: read this annotation Parquet (e.g. a committed corpus, pipeline.corpus)
    instead of ROOT's own; the files are still looked for where the downloader put them in ROOT."""
    root = Path(root)
    roots = allowed_roots(root)
    if annotations is not None:
        ann_file = Path(annotations).expanduser()
        if not ann_file.is_file():
            raise ManifestError(f"{ann_file}: annotations file not found")
        try:
            names = pq.read_schema(ann_file).names
        except Exception as exc:  # pyarrow raises several types for a bad file
            raise ManifestError(f"{ann_file}: unreadable Parquet ({type(exc).__name__}: {exc})") from None
        lacking = sorted({"fileIdentifier", "sha256", "source"} - set(names))
        if lacking:
            raise ManifestError(f"{ann_file}: not Objaverse-XL annotations (no column(s) {lacking})")
        files = [ann_file]
    else:
        files = _xl_annotation_files(root)
    if not files:
        raise ManifestError(f"{root}: no Objaverse-XL annotation Parquet (ROOT/<source>/<source>.parquet with fileIdentifier, source, sha256) found")
    # one row per fileIdentifier: alignment.parquet repeats rows of <source>.parquet
    rows: dict[str, dict] = {}
    conflicts: dict[str, str] = {}
    wanted = ("fileIdentifier", "source", "license", "fileType", "sha256", "metadata", "local_path")
    for pf in files:
        pfile = pq.ParquetFile(pf)
        cols = [c for c in wanted if c in pfile.schema_arrow.names]
        check_read_budget(pf, cols)
        for row in (r for b in pfile.iter_batches(batch_size=65536, columns=cols) for r in b.to_pylist()):
            fid = str(row.get("fileIdentifier") or "")
            if not fid:
                continue
            if fid in rows:
                old = str(rows[fid].get("sha256") or "")
                new = str(row.get("sha256") or "")
                if old and new and old != new:
                    conflicts[fid] = f"sha256 {old} in one annotation file, {new} in {pf}"
                if not rows[fid].get("local_path") and row.get("local_path"):
                    rows[fid]["local_path"] = row["local_path"]
                continue
            rows[fid] = row
    hf = root / "hf-objaverse-v1"
    ann = read_objaverse_annotations(hf, required=False) if hf.is_dir() else None
    hf_roots = allowed_roots(hf) if hf.is_dir() else ()
    sketch_glbs: dict[str, list[Path]] | None = None
    repo_state: dict[tuple[str, str], list[Path]] = {}

    found: list[tuple[Candidate, str]] = []  # (candidate, expected sha256)
    archived: dict[Path, list[tuple[Candidate, str, str]]] = {}  # archive -> (candidate, member, expected)
    missing: list[dict] = []

    def lost(fid, origin, cause, detail=""):
        missing.append(missing_row(source, origin, fid, cause, detail))

    for fid in sorted(rows):
        row = rows[fid]
        origin = str(row.get("source") or "").lower() or None
        sha = str(row.get("sha256") or "").lower()
        ftype = str(row.get("fileType") or Path(fid).suffix.lstrip(".")).lower().lstrip(".")
        if fid in conflicts:
            lost(fid, origin, "ambiguous", conflicts[fid])
            continue
        if f".{ftype}" not in MESH_SUFFIXES:
            lost(fid, origin, "unsupported_type", f"fileType {ftype!r}; readable: {', '.join(s[1:] for s in MESH_SUFFIXES)}")
            continue
        md = row.get("metadata")
        if isinstance(md, str):
            try:
                md = json.loads(md)
            except json.JSONDecodeError:
                md = {"raw": md}
        lic = row.get("license")
        p: Path | None = None
        member: tuple[Path, str] | None = None
        where = ""
        extra_roots: tuple[Path, ...] = ()
        uid = None
        if row.get("local_path"):
            lp = Path(str(row["local_path"])).expanduser()
            p = lp if lp.is_absolute() else root / lp
            member = split_archive_path(p)
            if member is not None and member_leaves(member[1]):
                lost(fid, origin, "outside_root", f"local_path {row['local_path']}: archive member {member[1]!r} leaves {member[0].name}")
                continue
            where = f"local_path {p}"
        elif origin == "github":
            parts = _github_parts(fid)
            if parts is None:
                lost(fid, origin, "not_downloaded", "not a https://github.com/<org>/<repo>/blob/<commit>/<path> identifier")
                continue
            org, repo, rel = parts
            repo_dir = root / "github" / "repos" / org / repo
            if (org, repo) not in repo_state:  # one look per repository, not per file
                found_archives = [root / "github" / "repos" / org / f"{repo}{s}" for s in (".zip", ".tar", ".tar.gz")]
                repo_state[(org, repo)] = [a for a in found_archives if a.is_file()]
            archives = repo_state[(org, repo)]
            if repo_dir.is_dir() and (repo_dir / rel).is_file():
                p = repo_dir / rel
            elif archives:
                member = (archives[0], rel)
                p = archives[0] / rel
            elif repo_dir.is_dir():
                p = repo_dir / rel
                where = f"{p} (the repository is downloaded, this file is not in it)"
            else:
                tmps = [a for a in (root / "github" / "repos" / org / f"{repo}{s}" for s in (".zip", ".tar", ".tar.gz")) if _tmp_of(a)]
                if tmps:
                    lost(fid, origin, "partial_download", f"{tmps[0]}.tmp")
                else:
                    lost(fid, origin, "not_downloaded", f"no {repo_dir} nor {repo_dir}.zip|.tar|.tar.gz (repository deleted or renamed upstream, or not fetched)")
                continue
        elif origin == "thingiverse":
            name = _thingiverse_name(fid)
            if name is None:
                lost(fid, origin, "not_downloaded", "not a .../thing:<thingId>/...fileId=<fileId> identifier")
                continue
            p = root / "thingiverse" / name
        elif origin == "smithsonian":
            p = root / "smithsonian" / "objects" / smithsonian_name(fid)
        elif origin == "sketchfab":
            uid = fid.rstrip("/").split("/")[-1]
            extra_roots = hf_roots
            rel = ann.paths.get(uid) if ann is not None else None
            if rel:
                p = hf / str(rel)
            else:
                if sketch_glbs is None:
                    sketch_glbs = {}
                    for g in sorted(hf.glob("glbs/*/*.glb")) if hf.is_dir() else []:
                        sketch_glbs.setdefault(g.stem, []).append(g)
                hits = sketch_glbs.get(uid, [])
                if len(hits) > 1:
                    lost(fid, origin, "ambiguous", f"{len(hits)} files {uid}.glb under {hf / 'glbs'}: " + ", ".join(map(str, hits[:4])))
                    continue
                p = hits[0] if hits else hf / "glbs" / "*" / f"{uid}.glb"
        else:
            lost(fid, origin, "not_downloaded", f"unknown source {row.get('source')!r} and no local_path")
            continue

        if member is not None:
            archive, mem = member
            if not inside(archive, roots):
                lost(fid, origin, "outside_root", f"{archive} resolves to {os.path.realpath(archive)}, outside {root}")
                continue
            cand = Candidate(source, fid, archive / mem, normalize_license(lic), (), {"fileIdentifier": fid, "source": row.get("source"), "sha256": sha, "metadata": md}, origin)
            archived.setdefault(archive, []).append((cand, mem, sha))
            continue
        if not p.is_file():
            cause = "partial_download" if _tmp_of(p) else "not_downloaded"
            lost(fid, origin, cause, (f"{p}.tmp" if cause == "partial_download" else (where or str(p))))
            continue
        if not inside(p, roots + extra_roots):
            lost(fid, origin, "outside_root", f"{p} resolves to {os.path.realpath(p)}, outside {root}")
            continue
        meta = {"fileIdentifier": fid, "source": row.get("source"), "sha256": sha, "metadata": md}
        if uid is not None and ann is not None:
            cand = _objaverse_candidate(source, uid, p, ann, license_override=lic if lic is not None else None)
            cand.source_uid = fid
            if ann.meta.get(uid) is not None:
                meta["objaverse_1_0"] = ann.meta[uid]
            cand.metadata = meta
        else:
            cand = Candidate(source, fid, p, normalize_license(lic), (), meta, origin)
        cand.companions = companions_of(p, roots)
        found.append((cand, sha))

    def hash_one(item):
        c, _ = item
        try:
            return sha256_file(c.path), c.path.stat().st_size, None
        except OSError as exc:
            return None, None, f"{c.path}: {exc.strerror or exc}"

    out: list[Candidate] = []
    with ThreadPoolExecutor(max(1, threads)) as ex:
        hashed = list(ex.map(hash_one, found))
    for (c, expected), (digest, size, err) in zip(found, hashed):
        if digest is None:
            lost(c.source_uid, c.origin, "not_downloaded", f"listed file unreadable: {err}")
        elif expected and digest != expected:
            lost(c.source_uid, c.origin, "sha256_mismatch", f"{c.path}: sha256 {digest}, annotation {expected}")
        else:
            c.digest, c.size = digest, size
            out.append(c)

    cache = _ArchiveCache()
    try:
        for archive in sorted(archived):
            items = archived[archive]
            try:
                ar = cache.get(archive)
            except ArchiveError as exc:
                for c, _, _ in items:
                    lost(c.source_uid, c.origin, "unreadable_archive", str(exc))
                continue
            names = ar.names()
            for c, mem, expected in items:
                if mem not in names:
                    lost(c.source_uid, c.origin, "not_downloaded", f"{archive}: no member {mem!r} (the repository is downloaded, this file is not in it)")
                    continue
                try:
                    digest = ar.sha256(mem)
                except ArchiveError as exc:
                    lost(c.source_uid, c.origin, "unreadable_archive", str(exc))
                    continue
                if expected and digest != expected:
                    lost(c.source_uid, c.origin, "sha256_mismatch", f"{archive}/{mem}: sha256 {digest}, annotation {expected}")
                    continue
                try:  # bounded reads (pipeline.archives): one hostile member costs its own row only
                    comp = ar.companions(mem)
                except (ArchiveError, MemoryError) as exc:
                    lost(c.source_uid, c.origin, "unreadable_archive", str(exc) if isinstance(exc, ArchiveError) else f"{archive}/{mem}: out of memory reading it")
                    continue
                c.digest, c.size = digest, ar.size(mem)
                c.companions = tuple(str(archive / m) for m in comp)
                out.append(c)
    finally:
        cache.close()
    out.sort(key=lambda c: c.source_uid)
    return out, missing
