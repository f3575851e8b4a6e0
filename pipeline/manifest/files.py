"""Files, hashing and confinement, for every source: a file's sha256, the JSON a layout keeps,
the roots a scan may read inside (ROOT, and the Hugging Face cache it is a snapshot of), and
the companion files a mesh file references."""

from __future__ import annotations

import gzip
import hashlib
import json
import os
from pathlib import Path

from seamgpt.pipeline.archives import MAX_GLTF_JSON_BYTES, ref_lines
from seamgpt.pipeline.manifest.schema import ManifestError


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


def hf_cache_repo(path: Path) -> Path | None:
    """The Hugging Face cache repo folder (holding `snapshots/` and `blobs/`) that `path` lies
    in, if any: `.../datasets--allenai--objaverse/snapshots/<rev>/...` -> `.../datasets--allenai--objaverse`."""
    p = Path(os.path.abspath(path))
    for a in [p, *p.parents]:
        if a.name == "snapshots" and (a.parent / "blobs").is_dir():
            return a.parent
    return None


def allowed_roots(root: Path) -> tuple[Path, ...]:
    """Folders the files of a scan of ROOT may resolve into: ROOT itself, and the Hugging Face
    cache repo ROOT (or the folder ROOT links to) is a snapshot of."""
    out = [Path(root).resolve()]
    for p in (Path(root), Path(root).resolve()):
        repo = hf_cache_repo(p)
        if repo is not None:
            out.append(repo.resolve())
    return tuple(dict.fromkeys(out))


def inside(path: Path, roots: tuple[Path, ...]) -> bool:
    """Whether `path`, every symlink resolved, lies inside one of `roots`."""
    try:
        real = Path(path).resolve()
    except (OSError, RuntimeError):
        return False
    return any(real == r or r in real.parents for r in roots)


def companions_of(path: Path, roots: tuple[Path, ...] | None = None) -> tuple[str, ...]:
    """Files a mesh file references that exist next to it: glTF buffers/images, OBJ mtllib
    (and the textures that library names). Unreadable files have none (the build rejects them).
    With `roots`, references resolving outside them are left out."""
    out: list[Path] = []
    folder = path.parent
    try:
        if path.suffix.lower() == ".gltf":
            if path.stat().st_size > MAX_GLTF_JSON_BYTES:  # bounded: its buffers are then the loader's to name
                return ()
            doc = json.loads(path.read_text(encoding="utf-8"))
            for key in ("buffers", "images"):
                for item in doc.get(key, []) or []:
                    uri = item.get("uri") if isinstance(item, dict) else None
                    if isinstance(uri, str) and not uri.startswith("data:"):
                        out.append(folder / uri)
        elif path.suffix.lower() in (".obj", ".mtl"):
            keys = ("mtllib", "map_Kd", "map_Ka", "map_Bump", "bump", "map_Ks")
            with open(path, "rb") as fh:  # streamed: a file of one 500 MB line costs a chunk
                for key, rest in ref_lines(fh, keys, 1 << 62, str(path)):
                    ref = folder / rest
                    out.append(ref)
                    # a library's own mtllib lines are not followed (one that names itself would loop)
                    if key == "mtllib" and path.suffix.lower() == ".obj" and ref.is_file() and (roots is None or inside(ref, roots)):
                        out.extend(Path(c) for c in companions_of(ref, roots))
    except (OSError, ValueError, AttributeError, TypeError, RecursionError, MemoryError):
        return ()
    seen, res = set(), []
    for p in out:
        if p.is_file() and (roots is None or inside(p, roots)):
            s = os.path.abspath(p)
            if s not in seen:
                seen.add(s)
                res.append(s)
    return tuple(res)


def _tmp_of(p: Path) -> bool:
    return Path(str(p) + ".tmp").is_file()
