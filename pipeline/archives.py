"""Mesh files read in place from the repository archives the `objaverse` package writes.

    python -c "from seamgpt.pipeline.archives import split_archive_path as s; print(s('/x/github/repos/o/r.zip/a/b.obj'))"

`objaverse.xl.GitHubDownloader.download_objects(..., save_repo_format="zip" | "tar" | "tar.gz")`
saves a repository as `ROOT/github/repos/<org>/<repo>.<format>` and names an object inside it
`<archive path>/<path in repo>`: this module takes that path convention as is. A zip holds
the repository's files at its top level (`shutil.make_archive(repo_dir, "zip", repo_dir)`); a
tar or tar.gz holds them under `<repo>/` (`tar.add(repo_dir, arcname=repo)`). Member paths
here are always the path within the repository.

The manifest lists such a member with `path` = `<archive>/<member>`; the build's load stage
extracts it (and the companions it references from the same archive: an OBJ's mtllib and the
textures the library names, a glTF's buffers and images) into a temporary folder and loads it
from there.
"""

from __future__ import annotations

import hashlib
import json
import posixpath
import tarfile
import zipfile
from pathlib import Path

ARCHIVE_SUFFIXES = (".tar.gz", ".zip", ".tar")
_OBJ_REFS = ("mtllib",)
_MTL_REFS = ("map_Kd", "map_Ka", "map_Ks", "map_Bump", "bump", "map_d", "norm", "map_Ns")


# Bounds of the reads a scan makes to find a mesh's companions (README "Data engine"): an OBJ is
# streamed up to the build's default build.max_file_mb, its libraries and a glTF's JSON are small
MAX_SCAN_BYTES = 512 << 20
MAX_MTL_BYTES = 16 << 20
MAX_GLTF_JSON_BYTES = 64 << 20
REF_LINE_MAX = 4096  # a line longer than this holds no file reference (mtllib, map_Kd): skipped


class ArchiveError(ValueError):
    """An archive that cannot be read; the message names the file and the reason."""


def ref_lines(fh, keys: tuple[str, ...], max_bytes: int, what: str):
    """(keyword, rest of the line) for each line of the binary stream `fh` whose first word is
    one of `keys`, read in 1 MB chunks: memory stays bounded by the chunk and REF_LINE_MAX
    whatever the file holds (a 500 MB line, no newline at all), and a stream longer than
    `max_bytes` raises ArchiveError naming `what`."""
    total, carry, skipping = 0, b"", False
    wanted = tuple(k.encode() for k in keys)

    def parse(line: bytes):
        parts = line.decode("utf-8", "replace").split(maxsplit=1)
        if len(parts) == 2 and parts[0] in keys:
            return parts[0], parts[1].strip()
        return None

    while True:
        chunk = fh.read(1 << 20)
        if not chunk:
            break
        total += len(chunk)
        if total > max_bytes:
            raise ArchiveError(f"{what}: over the {max_bytes}-byte limit of a scan")
        lines = (carry + chunk).split(b"\n")
        carry = lines.pop()
        for line in lines:
            if skipping:  # the tail of an over-long line
                skipping = False
                continue
            if len(line) <= REF_LINE_MAX and line.lstrip().startswith(wanted):
                hit = parse(line)
                if hit is not None:
                    yield hit
        if len(carry) > REF_LINE_MAX:
            carry, skipping = b"", True
    if carry and not skipping and carry.lstrip().startswith(wanted):
        hit = parse(carry)
        if hit is not None:
            yield hit


def archive_suffix(name: str) -> str | None:
    low = name.lower()
    return next((s for s in ARCHIVE_SUFFIXES if low.endswith(s)), None)


def split_archive_path(path: str | Path) -> tuple[Path, str] | None:
    """`/a/repo.zip/dir/m.obj` -> (Path('/a/repo.zip'), 'dir/m.obj') when /a/repo.zip is a
    file; None for a path that is not inside an archive."""
    p = Path(path)
    if p.is_file():
        return None
    parts = p.parts
    for i in range(len(parts) - 1, 0, -1):
        head = Path(*parts[:i])
        if archive_suffix(head.name) and head.is_file():
            member = "/".join(parts[i:])
            return (head, member) if member else None
    return None


def _norm_member(name: str) -> str:
    name = name.replace("\\", "/")
    while name.startswith("./"):
        name = name[2:]
    return name.lstrip("/")


def member_leaves(member: str) -> bool:
    """Whether an archive member's name, normalised, leaves the archive's folder: `..` past its
    top (`../x`, `a/../../x`) or an absolute name. Such a member is refused (`outside_root`)
    before any path is built from it: joined to the archive's path, `os.path.abspath` would
    collapse the `..` into a file outside the archive."""
    name = member.replace("\\", "/")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return True
    norm = posixpath.normpath(name)
    return norm == ".." or norm.startswith("../")


class RepoArchive:
    """One repository archive, members keyed by their path within the repository.

    For tar archives the leading `<repo>/` folder is taken off when every member has it (how
    the package writes them); a zip is read as is."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.suffix = archive_suffix(self.path.name)
        if self.suffix is None:
            raise ArchiveError(f"{self.path}: not a .zip, .tar or .tar.gz archive")
        try:
            if self.suffix == ".zip":
                self._zip = zipfile.ZipFile(self.path)
                infos = {(_norm_member(i.filename)): i for i in self._zip.infolist() if not i.is_dir()}
                self._tar = None
            else:
                self._zip = None
                self._tar = tarfile.open(self.path, "r:*")
                infos = {_norm_member(m.name): m for m in self._tar.getmembers() if m.isfile()}
        except (OSError, EOFError, zipfile.BadZipFile, tarfile.TarError, ValueError) as exc:
            raise ArchiveError(f"{self.path}: unreadable archive ({type(exc).__name__}: {exc})") from None
        if self._tar is not None and infos:
            repo = self.path.name[: -len(self.suffix)]
            prefix = repo + "/"
            if all(k.startswith(prefix) for k in infos):
                infos = {k[len(prefix):]: v for k, v in infos.items()}
        # members whose names leave the archive are never readable (`member_leaves`)
        self._infos = {k: v for k, v in infos.items() if not member_leaves(k)}

    def close(self) -> None:
        for h in (self._zip, self._tar):
            if h is not None:
                h.close()

    def __enter__(self) -> "RepoArchive":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def names(self) -> set[str]:
        return set(self._infos)

    def size(self, member: str) -> int:
        info = self._infos[member]
        return int(info.file_size if self._zip is not None else info.size)

    def open(self, member: str):
        info = self._infos.get(member)
        if info is None:
            raise ArchiveError(f"{self.path}: no member {member!r}")
        try:
            fh = self._zip.open(info) if self._zip is not None else self._tar.extractfile(info)
        except (OSError, EOFError, zipfile.BadZipFile, tarfile.TarError, RuntimeError, ValueError) as exc:
            raise ArchiveError(f"{self.path}/{member}: unreadable ({type(exc).__name__}: {exc})") from None
        if fh is None:
            raise ArchiveError(f"{self.path}/{member}: not a regular file")
        return fh

    def read(self, member: str, max_bytes: int = 64 << 20) -> bytes:
        if self.size(member) > max_bytes:
            raise ArchiveError(f"{self.path}/{member}: {self.size(member)} bytes, over the {max_bytes}-byte limit")
        try:
            with self.open(member) as fh:
                data = fh.read(max_bytes + 1)
        except (OSError, EOFError, zipfile.BadZipFile, tarfile.TarError, ValueError) as exc:
            raise ArchiveError(f"{self.path}/{member}: unreadable ({type(exc).__name__}: {exc})") from None
        if len(data) > max_bytes:
            raise ArchiveError(f"{self.path}/{member}: over the {max_bytes}-byte limit")
        return data

    def sha256(self, member: str) -> str:
        h = hashlib.sha256()
        try:
            with self.open(member) as fh:
                for chunk in iter(lambda: fh.read(1 << 20), b""):
                    h.update(chunk)
        except (OSError, EOFError, zipfile.BadZipFile, tarfile.TarError, ValueError) as exc:
            raise ArchiveError(f"{self.path}/{member}: unreadable ({type(exc).__name__}: {exc})") from None
        return h.hexdigest()

    def companions(self, member: str, max_bytes: int | None = None) -> list[str]:
        """Members `member` references that the archive holds: an OBJ's mtllib (and the
        textures each library names), a glTF's buffers and images. References that leave the
        repository are ignored (the loader refuses them anyway).

        Every read is bounded: the OBJ is streamed in chunks up to `max_bytes` (a declared or
        actual size past it raises ArchiveError, as does an unreadable member), a library up to
        MAX_MTL_BYTES, a glTF's JSON up to MAX_GLTF_JSON_BYTES; a glTF that does not parse has
        no companions (the build's loader names its fault)."""
        max_bytes = MAX_SCAN_BYTES if max_bytes is None else max_bytes
        names = self._infos
        folder = posixpath.dirname(member)
        out: list[str] = []

        def ref(base_dir: str, name: str) -> str | None:
            name = name.strip().replace("\\", "/")
            if not name or name.startswith("/") or "://" in name:
                return None
            p = posixpath.normpath(posixpath.join(base_dir, name))
            return p if not p.startswith("../") and p != ".." and p in names else None

        def lines_of(m: str, keys: tuple[str, ...], limit: int):
            if self.size(m) > limit:
                raise ArchiveError(f"{self.path}/{m}: {self.size(m)} bytes, over the {limit}-byte limit of a scan")
            try:
                with self.open(m) as fh:
                    yield from ref_lines(fh, keys, limit, f"{self.path}/{m}")
            except (OSError, EOFError, zipfile.BadZipFile, tarfile.TarError, ValueError) as exc:
                if isinstance(exc, ArchiveError):
                    raise
                raise ArchiveError(f"{self.path}/{m}: unreadable ({type(exc).__name__}: {exc})") from None

        low = member.lower()
        if low.endswith(".obj"):
            for _, rest in lines_of(member, _OBJ_REFS, max_bytes):
                mtl = ref(folder, rest)
                if mtl is None:
                    continue
                out.append(mtl)
                mdir = posixpath.dirname(mtl)
                for _, mrest in lines_of(mtl, _MTL_REFS, min(max_bytes, MAX_MTL_BYTES)):
                    tex = ref(mdir, mrest.split()[-1]) if mrest.split() else None
                    if tex is not None:
                        out.append(tex)
        elif low.endswith(".gltf"):
            try:
                doc = json.loads(self.read(member, MAX_GLTF_JSON_BYTES).decode("utf-8"))
            except (ValueError, RecursionError):  # not JSON: the loader names it
                doc = {}
            for key in ("buffers", "images"):
                items = doc.get(key) if isinstance(doc, dict) else None
                for item in items if isinstance(items, list) else []:
                    uri = item.get("uri") if isinstance(item, dict) else None
                    if isinstance(uri, str) and not uri.startswith("data:"):
                        r = ref(folder, uri)
                        if r is not None:
                            out.append(r)
        seen: set[str] = set()
        return [m for m in out if not (m in seen or seen.add(m))]

    def extract(self, member: str, dest: str | Path, max_bytes: int) -> Path:
        """Write `member` and its companions under `dest` (their paths within the repository
        kept, so relative references still resolve); returns the main file's path."""
        dest = Path(dest)
        for m in [member] + self.companions(member, max_bytes):
            norm = posixpath.normpath(m)
            if member_leaves(m):
                # a member named to land outside the folder ("zip slip") is never written
                raise ArchiveError(f"{self.path}: member {m!r} leaves the archive's folder")
            target = dest / norm
            target.parent.mkdir(parents=True, exist_ok=True)
            self._copy(m, target, max_bytes)
        return dest / member

    def _copy(self, member: str, target: Path, max_bytes: int) -> None:
        """Stream `member` into `target`, in chunks, refusing past `max_bytes` (declared or read)."""
        if self.size(member) > max_bytes:
            raise ArchiveError(f"{self.path}/{member}: {self.size(member)} bytes, over the {max_bytes}-byte limit")
        total = 0
        try:
            with self.open(member) as fh, open(target, "wb") as dst:
                for chunk in iter(lambda: fh.read(1 << 20), b""):
                    total += len(chunk)
                    if total > max_bytes:
                        raise ArchiveError(f"{self.path}/{member}: over the {max_bytes}-byte limit")
                    dst.write(chunk)
        except (OSError, EOFError, zipfile.BadZipFile, tarfile.TarError, ValueError) as exc:
            if isinstance(exc, ArchiveError):
                raise
            raise ArchiveError(f"{self.path}/{member}: unreadable ({type(exc).__name__}: {exc})") from None


def extract_archive_member(path: str | Path, dest: str | Path, max_bytes: int) -> Path | None:
    """For `path` = `<archive>/<member>`: extract it (with companions) under `dest` and return
    the local file; None when `path` is not an archive member. Raises ArchiveError."""
    split = split_archive_path(path)
    if split is None:
        return None
    archive, member = split
    if member_leaves(member):
        raise ArchiveError(f"{archive}: member {member!r} leaves the archive's folder")
    with RepoArchive(archive) as ar:
        if member not in ar.names():
            raise ArchiveError(f"{archive}: no member {member!r}")
        return ar.extract(member, dest, max_bytes)
