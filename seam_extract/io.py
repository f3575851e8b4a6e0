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

from seam_extract.gltf import GLTFError, read_gltf, safe_relative
from seam_extract.mesh import Mesh
from seam_extract.weld import weld_mesh

MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply", ".off", ".stl")
MAX_FILE_BYTES = 2 << 30  # 2 GiB: anything larger is refused before it is read
MAX_FACES = 50_000_000


class MeshLoadError(ValueError):
    """A mesh file that cannot be loaded: the message is '<path>: <reason>'."""

    def __init__(self, path, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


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
    positions, faces, uvs, parts, offset, n_geom = [], [], [], [], 0, 0
    part_material: list[int] = []
    materials: dict[str, int] = {}
    for node in loaded.graph.nodes_geometry:
        transform, name = loaded.graph[node]
        geom = loaded.geometry.get(name)
        if not isinstance(geom, trimesh.Trimesh) or not len(geom.faces):
            continue
        v = np.asarray(geom.vertices, dtype=np.float64)
        v = v @ transform[:3, :3].T + transform[:3, 3]
        f = np.asarray(geom.faces, dtype=np.int64)
        if np.linalg.det(transform[:3, :3]) < 0:
            f = f[:, ::-1]
        uv = getattr(geom.visual, "uv", None)
        uv = np.asarray(uv, dtype=np.float64) if uv is not None and len(uv) == len(v) else np.full((len(v), 2), np.nan)
        positions.append(v)
        faces.append(f + offset)
        uvs.append(uv[:, :2])
        parts.append(np.full(len(f), n_geom, np.int32))
        # the material (so the texture) of each part: UV overlap is measured per texture
        mat = getattr(getattr(geom, "visual", None), "material", None)
        part_material.append(materials.setdefault(getattr(mat, "name", None) or f"#{id(mat)}", len(materials)) if mat is not None else -1)
        offset += len(v)
        n_geom += 1
    info = {"geometries": n_geom, "part_material": part_material}
    if not positions:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), None, np.zeros(0, np.int32), info
    uv = np.concatenate(uvs)
    uv = None if np.isnan(uv).all() else uv
    return np.concatenate(positions), np.concatenate(faces), uv, np.concatenate(parts), info


def load_mesh(
    path: str | os.PathLike,
    *,
    weld_tol: float = 1e-8,
    drop_degenerate: bool = True,
    max_bytes: int = MAX_FILE_BYTES,
) -> Mesh:
    """Load a mesh file into a welded `Mesh` with per-corner UVs.

    weld_tol        : welding tolerance relative to the bounding-box diagonal (0: exact).
    drop_degenerate : drop faces with a repeated vertex or zero area (counted in
                      mesh.stats["degenerate_faces"]). Keeping them reproduces UV islands that
                      are joined only through a zero-area sliver, as some inventories count them.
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
        if suffix in (".glb", ".gltf"):
            positions, faces, uv, part, info = read_gltf(path)
        else:
            positions, faces, uv, part, info = _trimesh_raw(path)
    except GLTFError as exc:
        raise MeshLoadError(path, str(exc)) from None
    except MemoryError:
        raise MeshLoadError(path, "out of memory while reading") from None
    except Exception as exc:  # trimesh and numpy raise many kinds on corrupt input
        raise MeshLoadError(path, f"unreadable {suffix[1:].upper()} ({type(exc).__name__}: {exc})") from None
    if len(faces) == 0:
        raise MeshLoadError(path, "no triangle faces")
    if len(faces) > MAX_FACES:
        raise MeshLoadError(path, f"{len(faces)} faces, over the {MAX_FACES} limit")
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
