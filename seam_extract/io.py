"""Loading meshes into the mesh model.

    seamgpt seams ../shared/meshes/fam/common3d/spot.obj

GLB/glTF go through `seam_extract.gltf` (UVs without materials, Draco, no textures decoded,
URIs confined to the asset's folder); OBJ, PLY, OFF and STL through trimesh, with a resolver
that refuses companion files (.mtl, textures) outside the asset's folder. Scenes are flattened
with their node transforms; positions are welded; per-corner UVs are kept.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from seamgpt.seam_extract.gltf import DEFAULT_MAX_FACES, GLTFError, GLTFFaceLimit, read_gltf, safe_relative
from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.scene import flatten_instances
from seamgpt.seam_extract.weld import weld_mesh

MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply", ".off", ".stl")
MAX_FILE_BYTES = 2 << 30  # 2 GiB: anything larger is refused before it is read
MAX_FACES = DEFAULT_MAX_FACES  # 5M; override per call (max_faces=) or with $SEAMGPT_MAX_FACES


class MeshLoadError(ValueError):
    """A mesh file that cannot be loaded: the message is '<path>: <reason>'."""

    def __init__(self, path, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class FaceLimitError(MeshLoadError):
    """A mesh file over the face limit (`max_faces`), refused before its arrays are built."""


def _trimesh_raw(path: Path):
    import trimesh
    from trimesh.resolvers import FilePathResolver

    class _ConfinedResolver(FilePathResolver):
        """Reads companion files only from inside the asset's folder."""

        def get(self, name):
            safe_relative(Path(self.parent), name)  # raises GLTFError on escape
            return super().get(name)

    logging.getLogger("trimesh").setLevel(logging.ERROR)
    resolver = _ConfinedResolver(str(path))
    loaded = trimesh.load(str(path), resolver=resolver, force="scene", process=False)
    pieces: list[tuple] = []
    piece_of: dict[str, int] = {}
    instances: list[tuple[int, np.ndarray]] = []
    part_material: list[int] = []
    materials: dict[str, int] = {}
    for node in loaded.graph.nodes_geometry:
        transform, name = loaded.graph[node]
        geom = loaded.geometry.get(name)
        if not isinstance(geom, trimesh.Trimesh) or not len(geom.faces):
            continue
        if name not in piece_of:
            v = np.asarray(geom.vertices, dtype=np.float64)
            uv = getattr(geom.visual, "uv", None)
            uv = np.asarray(uv, dtype=np.float64)[:, :2] if uv is not None and len(uv) == len(v) else None
            piece_of[name] = len(pieces)
            pieces.append((v, np.asarray(geom.faces, dtype=np.int64), uv))
        instances.append((piece_of[name], np.asarray(transform, dtype=np.float64)))
        # the material (so the texture) of each part: UV overlap is measured per texture
        mat = getattr(getattr(geom, "visual", None), "material", None)
        part_material.append(materials.setdefault(getattr(mat, "name", None) or f"#{id(mat)}", len(materials)) if mat is not None else -1)
    info = {"geometries": len(instances), "part_material": part_material}
    return (*flatten_instances(pieces, instances), info)


def max_faces_limit() -> int:
    """The face limit: $SEAMGPT_MAX_FACES when set (a positive integer), else MAX_FACES."""
    env = os.environ.get("SEAMGPT_MAX_FACES")
    if not env:
        return MAX_FACES
    try:
        n = int(env)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"SEAMGPT_MAX_FACES={env!r}: must be a positive integer")
    return n


def _count_lines(path: Path, prefixes: tuple[bytes, ...], chunk: int = 1 << 24) -> list[int]:
    """Lines starting with each prefix, counted in chunks (nothing of the file is kept)."""
    counts = [0] * len(prefixes)
    keep = max(len(x) for x in prefixes)
    tail = b"\n"  # the first line counts too
    with path.open("rb") as fh:
        while block := fh.read(chunk):
            data = tail + block
            # a match ("\n" + prefix) is longer than the carried tail: never counted twice
            for i, pre in enumerate(prefixes):
                counts[i] += data.count(b"\n" + pre)
            tail = data[-keep:]
    return counts


def _obj_counts(path: Path, chunk: int = 1 << 24) -> tuple[int, int]:
    """(triangles, vertices) of an OBJ without parsing it into arrays: each 'f' line of k
    corners counts k - 2 triangles (as trimesh fans polygons), each 'v' line one vertex."""
    tris = verts = 0
    rest = b""
    with path.open("rb") as fh:
        while True:
            block = fh.read(chunk)
            data = rest + block
            if block:
                cut = data.rfind(b"\n") + 1
                data, rest = data[:cut], data[cut:]
            else:
                rest = b""
            if data:
                a = np.frombuffer(data, np.uint8)
                nl = np.flatnonzero(a == 10)
                starts = np.concatenate([[0], nl + 1])
                starts = starts[starts < len(a)]
                nxt = np.minimum(starts + 1, len(a) - 1)
                ws = (a == 32) | (a == 9) | (a == 13) | (a == 10)
                is_f = (a[starts] == ord("f")) & ws[nxt] & (a[nxt] != 10)
                is_v = (a[starts] == ord("v")) & ws[nxt] & (a[nxt] != 10)
                verts += int(is_v.sum())
                if is_f.any():
                    first = ~ws
                    first[1:] &= ws[:-1]  # first byte of each word
                    cs = np.cumsum(first, dtype=np.int32)  # a chunk holds < 2^31 words
                    ends = np.concatenate([nl, [len(a) - 1]])[: len(starts)]
                    fs, fe = starts[is_f], ends[is_f]
                    words = cs[fe] - cs[fs] + first[fs]
                    tris += int(np.maximum(words - 3, 0).sum())  # 'f' + k corners -> k - 2 triangles
            if not block:
                return tris, verts


def declared_size(path: Path, suffix: str, limit: int | None = None) -> tuple[int, int] | None:
    """(faces, vertices) a non-glTF file declares or holds at least, read without building
    arrays; None when the format gives no cheap count. For OBJ, polygons are counted as the
    triangles they become when the 'f' lines alone stay under `limit` but the file is large
    enough (2 bytes per extra corner) to hold more."""
    if suffix == ".obj":
        f, v, f2 = _count_lines(path, (b"f ", b"v ", b"f\t"))
        if limit is not None and f + f2 <= limit < f + f2 + path.stat().st_size // 2:
            return _obj_counts(path)
        return f + f2, v
    if suffix in (".ply", ".off"):
        with path.open("rb") as fh:
            head = fh.read(1 << 16)
        if suffix == ".off":
            words = [w for line in head.split(b"\n") if not line.lstrip().startswith(b"#") for w in line.split()]
            if words and words[0].endswith(b"OFF"):
                words = words[1:]
            try:
                return int(words[1]), int(words[0])
            except (IndexError, ValueError):
                return None
        faces = verts = 0
        for line in head.split(b"end_header")[0].split(b"\n"):
            w = line.split()
            if len(w) == 3 and w[0] == b"element":
                try:
                    n = int(w[2])
                except ValueError:
                    continue
                if w[1] == b"face":
                    faces = n
                elif w[1] == b"vertex":
                    verts = n
        return faces, verts
    if suffix == ".stl":
        with path.open("rb") as fh:
            head = fh.read(84)
        size = path.stat().st_size
        if len(head) == 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
            n = int.from_bytes(head[80:84], "little")
            return n, 3 * n
        n = _count_lines(path, (b"facet", b" facet", b"  facet"))
        return sum(n), 3 * sum(n)
    return None


def load_mesh(
    path: str | os.PathLike,
    *,
    weld_tol: float = 1e-8,
    drop_degenerate: bool = True,
    max_bytes: int = MAX_FILE_BYTES,
    max_faces: int | None = None,
) -> Mesh:
    """Load a mesh file into a welded `Mesh` with per-corner UVs.

    weld_tol        : welding tolerance relative to the bounding-box diagonal (0: exact).
    drop_degenerate : drop faces with a repeated vertex or zero area (counted in
                      mesh.stats["degenerate_faces"]). Keeping them reproduces UV islands that
                      are joined only through a zero-area sliver, as some inventories count them.
    max_faces       : refuse files with more faces (default max_faces_limit(): 5M, or
                      $SEAMGPT_MAX_FACES), counted before arrays are built: glTF accessor
                      counts and node instances, OBJ 'f' lines, PLY/OFF/STL headers.
    Raises MeshLoadError naming the file and the reason for anything it cannot read.
    """
    path = Path(path)
    if not path.exists():
        raise MeshLoadError(path, "no such file")
    if not path.is_file():
        raise MeshLoadError(path, "not a regular file")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshLoadError(path, f"unsupported file type {suffix or '(none)'}; expected one of {', '.join(MESH_SUFFIXES)}")
    size = path.stat().st_size
    if size == 0:
        raise MeshLoadError(path, "empty file")
    if size > max_bytes:
        raise MeshLoadError(path, f"file is {size} bytes, over the {max_bytes}-byte limit")
    try:
        limit = max_faces if max_faces is not None else max_faces_limit()
    except ValueError as exc:
        raise MeshLoadError(path, str(exc)) from None
    if suffix not in (".glb", ".gltf"):
        declared = declared_size(path, suffix, limit)
        if declared is not None and (declared[0] > limit or declared[1] > 3 * limit):
            raise FaceLimitError(path, f"{declared[0]} faces / {declared[1]} vertices, over the limit of {limit} faces "
                                      "(refused before reading; set SEAMGPT_MAX_FACES to raise it)")
    try:
        if suffix in (".glb", ".gltf"):
            positions, faces, uv, part, info = read_gltf(path, max_faces=limit)
        else:
            positions, faces, uv, part, info = _trimesh_raw(path)
    except GLTFError as exc:
        raise (FaceLimitError if isinstance(exc, GLTFFaceLimit) else MeshLoadError)(path, str(exc)) from None
    except MemoryError:
        raise MeshLoadError(path, "out of memory while reading") from None
    except IndexError as exc:
        if suffix == ".obj":  # trimesh indexes vertices with the face indices as they are
            raise MeshLoadError(path, f"face indices out of range ({exc})") from None
        raise MeshLoadError(path, f"unreadable {suffix[1:].upper()} ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # trimesh and numpy raise many kinds on corrupt input
        raise MeshLoadError(path, f"unreadable {suffix[1:].upper()} ({type(exc).__name__}: {exc})") from None
    if len(faces) == 0:
        raise MeshLoadError(path, "no triangle faces")
    if len(faces) > limit:
        raise FaceLimitError(path, f"{len(faces)} faces, over the limit of {limit} faces")
    if faces.min() < 0 or faces.max() >= len(positions):
        raise MeshLoadError(path, "face indices out of range")
    used = positions[np.unique(faces)]
    if not np.all(np.isfinite(used)):
        raise MeshLoadError(path, "non-finite (NaN or infinite) vertex positions")
    corner_uv = None
    if uv is not None:
        corner_uv = uv[faces].astype(np.float32)
        finite = np.isfinite(corner_uv) | np.isnan(uv[faces])  # NaN marks parts without UVs
        if not finite.all():
            raise MeshLoadError(path, "infinite UV coordinates")
    try:
        mesh = weld_mesh(
            positions, faces, corner_uv, weld_tol=weld_tol, source=str(path), stats=dict(info),
            face_part=part, drop_degenerate=drop_degenerate,
        )
    except ValueError as exc:
        raise MeshLoadError(path, str(exc)) from None
    if mesh.n_faces == 0:
        raise MeshLoadError(path, "every face is degenerate")
    return mesh
