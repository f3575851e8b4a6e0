"""Mesh files read in place from the repository archives the `objaverse` package writes.

    python -c "from pipeline.archives import split_archive_path as s; print(s('/x/github/repos/o/r.zip/a/b.obj'))"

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


class ArchiveError(ValueError):
    """An archive that cannot be read; the message names the file and the reason."""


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
        self._infos = infos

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

    def companions(self, member: str) -> list[str]:
        """Members `member` references that the archive holds: an OBJ's mtllib (and the
        textures each library names), a glTF's buffers and images. References that leave the
        repository are ignored (the loader refuses them anyway)."""
        names = self._infos
        folder = posixpath.dirname(member)
        out: list[str] = []

        def ref(base_dir: str, name: str) -> str | None:
            name = name.strip().replace("\\", "/")
            if not name or name.startswith("/") or "://" in name:
                return None
            p = posixpath.normpath(posixpath.join(base_dir, name))
            return p if not p.startswith("../") and p != ".." and p in names else None

        low = member.lower()
        try:
            if low.endswith(".obj"):
                for line in self.read(member, 512 << 20).decode("utf-8", "replace").splitlines():
                    parts = line.split(maxsplit=1)
                    if len(parts) == 2 and parts[0] in _OBJ_REFS:
                        mtl = ref(folder, parts[1])
                        if mtl is None:
                            continue
                        out.append(mtl)
                        mdir = posixpath.dirname(mtl)
                        for mline in self.read(mtl).decode("utf-8", "replace").splitlines():
                            mp = mline.split()
                            if len(mp) >= 2 and mp[0] in _MTL_REFS:
                                tex = ref(mdir, mp[-1])
                                if tex is not None:
                                    out.append(tex)
            elif low.endswith(".gltf"):
                doc = json.loads(self.read(member).decode("utf-8"))
                for key in ("buffers", "images"):
                    for item in doc.get(key, []) or []:
                        uri = item.get("uri") if isinstance(item, dict) else None
                        if isinstance(uri, str) and not uri.startswith("data:"):
                            r = ref(folder, uri)
                            if r is not None:
                                out.append(r)
        except (ArchiveError, ValueError, AttributeError, TypeError):
            pass
        seen: set[str] = set()
        return [m for m in out if not (m in seen or seen.add(m))]

    def extract(self, member: str, dest: str | Path, max_bytes: int) -> Path:
        """Write `member` and its companions under `dest` (their paths within the repository
        kept, so relative references still resolve); returns the main file's path."""
        dest = Path(dest)
        for m in [member] + self.companions(member):
            norm = posixpath.normpath(m)
            if norm.startswith("../") or norm == ".." or norm.startswith("/"):
                # a member named to land outside the folder ("zip slip") is never written
                raise ArchiveError(f"{self.path}: member {m!r} leaves the archive's folder")
            target = dest / norm
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(self.read(m, max_bytes))
        return dest / member


def extract_archive_member(path: str | Path, dest: str | Path, max_bytes: int) -> Path | None:
    """For `path` = `<archive>/<member>`: extract it (with companions) under `dest` and return
    the local file; None when `path` is not an archive member. Raises ArchiveError."""
    split = split_archive_path(path)
    if split is None:
        return None
    archive, member = split
    with RepoArchive(archive) as ar:
        if member not in ar.names():
            raise ArchiveError(f"{archive}: no member {member!r}")
        return ar.extract(member, dest, max_bytes)
