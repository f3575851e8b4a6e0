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
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow.parquet as pq

from seamgpt.pipeline.archives import ArchiveError, RepoArchive, member_leaves, split_archive_path
from seamgpt.pipeline.licenses import normalize_license
from seamgpt.pipeline.manifest.files import _tmp_of, allowed_roots, companions_of, inside, sha256_file
from seamgpt.pipeline.manifest.objaverse import ObjaverseAnnotations, _objaverse_candidate, read_objaverse_annotations
from seamgpt.pipeline.manifest.parquet import _one_line, check_read_budget
from seamgpt.pipeline.manifest.schema import Candidate, ManifestError, missing_row
from seamgpt.seam_extract.io import MESH_SUFFIXES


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
    rows, conflicts = _read_rows(_annotation_files(root, annotations))
    layout = _layout(root, roots)
    res = _Outcomes(source)
    for fid in sorted(rows):
        _place_row(layout, fid, rows[fid], conflicts.get(fid), res)
    out = _hashed_files(res, threads) + _archive_members(res)
    out.sort(key=lambda c: c.source_uid)
    return out, res.missing


def _annotation_files(root: Path, annotations: str | Path | None) -> list[Path]:
    """The given annotation Parquet, checked, or ROOT's own (`_xl_annotation_files`)."""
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
    return files


def _read_rows(files: list[Path]) -> tuple[dict[str, dict], dict[str, str]]:
    """({fileIdentifier: row}, {fileIdentifier: why its rows disagree}): one row per
    fileIdentifier, as alignment.parquet repeats rows of <source>.parquet."""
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
    return rows, conflicts


@dataclass
class _Layout:
    """ROOT as the downloader left it, and what the scan looks up once in it."""

    root: Path
    roots: tuple[Path, ...]  # folders a file may resolve into (allowed_roots)
    hf: Path  # ROOT/hf-objaverse-v1, the sketchfab objects
    ann: ObjaverseAnnotations | None  # its 1.0 annotations, if it is there
    hf_roots: tuple[Path, ...]
    repo_archives: dict[tuple[str, str], list[Path]] = field(default_factory=dict)  # (org, repo) -> its archives
    sketch_glbs: dict[str, list[Path]] | None = None  # uid -> ROOT/hf-objaverse-v1/glbs/*/<uid>.glb, listed on first use


def _layout(root: Path, roots: tuple[Path, ...]) -> _Layout:
    hf = root / "hf-objaverse-v1"
    ann = read_objaverse_annotations(hf, required=False) if hf.is_dir() else None
    return _Layout(root, roots, hf, ann, allowed_roots(hf) if hf.is_dir() else ())


@dataclass
class _Outcomes:
    """What became of each annotation row so far."""

    source: str
    found: list[tuple[Candidate, str]] = field(default_factory=list)  # (candidate, expected sha256): a file to hash
    archived: dict[Path, list[tuple[Candidate, str, str]]] = field(default_factory=dict)  # archive -> (candidate, member, expected)
    missing: list[dict] = field(default_factory=list)  # missing_row records

    def lost(self, fid: str, origin: str | None, cause: str, detail: str = "") -> None:
        self.missing.append(missing_row(self.source, origin, fid, cause, detail))


@dataclass
class _Where:
    """Where a row's file should be."""

    path: Path
    member: tuple[Path, str] | None = None  # (archive, member), read in place
    where: str = ""  # how the path was found, for the detail of a missing row
    extra_roots: tuple[Path, ...] = ()  # folders it may also resolve into
    uid: str | None = None  # a sketchfab object's Objaverse 1.0 uid


def _place_row(layout: _Layout, fid: str, row: dict, conflict: str | None, res: _Outcomes) -> None:
    """Sort one row into res: a file to hash, an archive member to read, or a missing row."""
    origin = str(row.get("source") or "").lower() or None
    sha = str(row.get("sha256") or "").lower()
    ftype = str(row.get("fileType") or Path(fid).suffix.lstrip(".")).lower().lstrip(".")
    if conflict is not None:
        res.lost(fid, origin, "ambiguous", conflict)
        return
    if f".{ftype}" not in MESH_SUFFIXES:
        res.lost(fid, origin, "unsupported_type", f"fileType {ftype!r}; readable: {', '.join(s[1:] for s in MESH_SUFFIXES)}")
        return
    md = row.get("metadata")
    if isinstance(md, str):
        try:
            md = json.loads(md)
        except json.JSONDecodeError:
            md = {"raw": md}
    lic = row.get("license")
    w = _where(layout, fid, row, origin)
    if isinstance(w, tuple):
        res.lost(fid, origin, *w)
        return
    meta = {"fileIdentifier": fid, "source": row.get("source"), "sha256": sha, "metadata": md}
    if w.member is not None:
        archive, mem = w.member
        if not inside(archive, layout.roots):
            res.lost(fid, origin, "outside_root", f"{archive} resolves to {os.path.realpath(archive)}, outside {layout.root}")
            return
        cand = Candidate(res.source, fid, archive / mem, normalize_license(lic), (), meta, origin)
        res.archived.setdefault(archive, []).append((cand, mem, sha))
        return
    p = w.path
    if not p.is_file():
        cause = "partial_download" if _tmp_of(p) else "not_downloaded"
        res.lost(fid, origin, cause, (f"{p}.tmp" if cause == "partial_download" else (w.where or str(p))))
        return
    if not inside(p, layout.roots + w.extra_roots):
        res.lost(fid, origin, "outside_root", f"{p} resolves to {os.path.realpath(p)}, outside {layout.root}")
        return
    if w.uid is not None and layout.ann is not None:
        cand = _objaverse_candidate(res.source, w.uid, p, layout.ann, license_override=lic if lic is not None else None)
        cand.source_uid = fid
        if layout.ann.meta.get(w.uid) is not None:
            meta["objaverse_1_0"] = layout.ann.meta[w.uid]
        cand.metadata = meta
    else:
        cand = Candidate(res.source, fid, p, normalize_license(lic), (), meta, origin)
    cand.companions = companions_of(p, layout.roots)
    res.found.append((cand, sha))


def _where(layout: _Layout, fid: str, row: dict, origin: str | None) -> _Where | tuple[str, str]:
    """Where the downloader put a row's file (a local_path overrides it), or (missing cause, detail)."""
    if row.get("local_path"):
        lp = Path(str(row["local_path"])).expanduser()
        p = lp if lp.is_absolute() else layout.root / lp
        member = split_archive_path(p)
        if member is not None and member_leaves(member[1]):
            return "outside_root", f"local_path {row['local_path']}: archive member {member[1]!r} leaves {member[0].name}"
        return _Where(p, member, where=f"local_path {p}")
    if origin == "github":
        return _github_where(layout, fid)
    if origin == "thingiverse":
        name = _thingiverse_name(fid)
        if name is None:
            return "not_downloaded", "not a .../thing:<thingId>/...fileId=<fileId> identifier"
        return _Where(layout.root / "thingiverse" / name)
    if origin == "smithsonian":
        return _Where(layout.root / "smithsonian" / "objects" / smithsonian_name(fid))
    if origin == "sketchfab":
        return _sketchfab_where(layout, fid)
    return "not_downloaded", f"unknown source {row.get('source')!r} and no local_path"


_REPO_ARCHIVES = (".zip", ".tar", ".tar.gz")  # save_repo_format "zip", "tar", "tar.gz"


def _github_where(layout: _Layout, fid: str) -> _Where | tuple[str, str]:
    """ROOT/github/repos/<org>/<repo>/<path>, or the member <path> of that repository's archive."""
    parts = _github_parts(fid)
    if parts is None:
        return "not_downloaded", "not a https://github.com/<org>/<repo>/blob/<commit>/<path> identifier"
    org, repo, rel = parts
    repos = layout.root / "github" / "repos" / org
    repo_dir = repos / repo
    if (org, repo) not in layout.repo_archives:  # one look per repository, not per file
        layout.repo_archives[(org, repo)] = [a for a in (repos / f"{repo}{s}" for s in _REPO_ARCHIVES) if a.is_file()]
    archives = layout.repo_archives[(org, repo)]
    if repo_dir.is_dir() and (repo_dir / rel).is_file():
        return _Where(repo_dir / rel)
    if archives:
        return _Where(archives[0] / rel, (archives[0], rel))
    if repo_dir.is_dir():
        p = repo_dir / rel
        return _Where(p, where=f"{p} (the repository is downloaded, this file is not in it)")
    tmps = [a for a in (repos / f"{repo}{s}" for s in _REPO_ARCHIVES) if _tmp_of(a)]
    if tmps:
        return "partial_download", f"{tmps[0]}.tmp"
    return "not_downloaded", f"no {repo_dir} nor {repo_dir}.zip|.tar|.tar.gz (repository deleted or renamed upstream, or not fetched)"


def _sketchfab_where(layout: _Layout, fid: str) -> _Where | tuple[str, str]:
    """hf-objaverse-v1/<path> by object-paths.json.gz, else the one glbs/*/<uid>.glb."""
    uid = fid.rstrip("/").split("/")[-1]
    hf = layout.hf
    rel = layout.ann.paths.get(uid) if layout.ann is not None else None
    if rel:
        return _Where(hf / str(rel), extra_roots=layout.hf_roots, uid=uid)
    if layout.sketch_glbs is None:
        layout.sketch_glbs = {}
        for g in sorted(hf.glob("glbs/*/*.glb")) if hf.is_dir() else []:
            layout.sketch_glbs.setdefault(g.stem, []).append(g)
    hits = layout.sketch_glbs.get(uid, [])
    if len(hits) > 1:
        return "ambiguous", f"{len(hits)} files {uid}.glb under {hf / 'glbs'}: " + ", ".join(map(str, hits[:4]))
    return _Where(hits[0] if hits else hf / "glbs" / "*" / f"{uid}.glb", extra_roots=layout.hf_roots, uid=uid)


def _hash_one(item: tuple[Candidate, str]) -> tuple[str | None, int | None, str | None]:
    c, _ = item
    try:
        return sha256_file(c.path), c.path.stat().st_size, None
    except OSError as exc:
        return None, None, f"{c.path}: {exc.strerror or exc}"


def _hashed_files(res: _Outcomes, threads: int) -> list[Candidate]:
    """The found files whose sha256 matches their annotation's (or that has none)."""
    out: list[Candidate] = []
    with ThreadPoolExecutor(max(1, threads)) as ex:
        hashed = list(ex.map(_hash_one, res.found))
    for (c, expected), (digest, size, err) in zip(res.found, hashed):
        if digest is None:
            res.lost(c.source_uid, c.origin, "not_downloaded", f"listed file unreadable: {err}")
        elif expected and digest != expected:
            res.lost(c.source_uid, c.origin, "sha256_mismatch", f"{c.path}: sha256 {digest}, annotation {expected}")
        else:
            c.digest, c.size = digest, size
            out.append(c)
    return out


def _archive_members(res: _Outcomes) -> list[Candidate]:
    """The archive members that are there, readable, and match their annotation's sha256, with
    the companions of the same archive; archives in name order, a few open at a time."""
    out: list[Candidate] = []
    cache = _ArchiveCache()
    try:
        for archive in sorted(res.archived):
            items = res.archived[archive]
            try:
                ar = cache.get(archive)
            except ArchiveError as exc:
                for c, _, _ in items:
                    res.lost(c.source_uid, c.origin, "unreadable_archive", str(exc))
                continue
            names = ar.names()
            for c, mem, expected in items:
                if _read_member(ar, archive, names, c, mem, expected, res):
                    out.append(c)
    finally:
        cache.close()
    return out


def _read_member(ar: RepoArchive, archive: Path, names, c: Candidate, mem: str, expected: str, res: _Outcomes) -> bool:
    """Hash one member and list its companions into `c`; False (and a missing row) if it cannot."""
    if mem not in names:
        res.lost(c.source_uid, c.origin, "not_downloaded", f"{archive}: no member {mem!r} (the repository is downloaded, this file is not in it)")
        return False
    try:
        digest = ar.sha256(mem)
    except ArchiveError as exc:
        res.lost(c.source_uid, c.origin, "unreadable_archive", str(exc))
        return False
    if expected and digest != expected:
        res.lost(c.source_uid, c.origin, "sha256_mismatch", f"{archive}/{mem}: sha256 {digest}, annotation {expected}")
        return False
    try:  # bounded reads (pipeline.archives): one hostile member costs its own row only
        comp = ar.companions(mem)
    except (ArchiveError, MemoryError) as exc:
        res.lost(c.source_uid, c.origin, "unreadable_archive", str(exc) if isinstance(exc, ArchiveError) else f"{archive}/{mem}: out of memory reading it")
        return False
    c.digest, c.size = digest, ar.size(mem)
    c.companions = tuple(str(archive / m) for m in comp)
    return True
