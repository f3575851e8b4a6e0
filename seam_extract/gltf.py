"""A small, strict glTF 2.0 / GLB reader for geometry and UVs.

Why not trimesh for glTF: trimesh keeps TEXCOORD_0 only on primitives that have a material,
decodes every texture image (slow, and useless for seams), and returns placeholder geometry
for Draco-compressed primitives. This reader reads positions, indices and TEXCOORD_0 (Draco
through DracoPy), applies node transforms, never opens an image, and refuses any external
URI that leaves the asset's folder.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORMALIZE_DIV = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_DRACO = "KHR_draco_mesh_compression"
# required extensions that change geometry in ways this reader cannot decode; the others
# (materials, lights, texture formats, KHR_mesh_quantization) leave positions/UVs readable
_UNSUPPORTED_GEOMETRY = {"EXT_meshopt_compression", "KHR_meshopt_compression", "EXT_mesh_gpu_instancing"}


class GLTFError(ValueError):
    """A glTF file that cannot be read; the message says why (the caller adds the path)."""


def safe_relative(folder: Path, uri: str) -> Path:
    """Resolve an external URI inside `folder`, refusing absolute paths and `..` escapes."""
    name = unquote(uri)
    if not name or "\x00" in name:
        raise GLTFError(f"invalid URI {uri!r}")
    p = Path(name)
    if p.is_absolute() or name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":"):
        raise GLTFError(f"refusing URI {uri!r}: absolute paths are not allowed")
    if "://" in name:
        raise GLTFError(f"refusing URI {uri!r}: remote resources are not allowed")
    root = folder.resolve()
    target = (root / p).resolve()
    if target != root and root not in target.parents:
        raise GLTFError(f"refusing URI {uri!r}: it points outside the asset's folder")
    return target


def _parse_container(path: Path) -> tuple[dict, bytes | None]:
    data = path.read_bytes()
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise GLTFError("truncated GLB header")
        _, version, length = struct.unpack_from("<4sII", data, 0)
        if version != 2:
            raise GLTFError(f"GLB version {version} is not supported (only 2)")
        if length > len(data):
            raise GLTFError(f"truncated GLB: header says {length} bytes, file has {len(data)}")
        offset, header, binary = 12, None, None
        while offset + 8 <= length:
            chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
            body = data[offset + 8 : offset + 8 + chunk_len]
            if len(body) != chunk_len:
                raise GLTFError("truncated GLB chunk")
            if chunk_type == 0x4E4F534A and header is None:  # JSON
                header = body
            elif chunk_type == 0x004E4942 and binary is None:  # BIN
                binary = body
            offset += 8 + chunk_len  # chunks are padded to 4 bytes by the writer
        if header is None:
            raise GLTFError("GLB has no JSON chunk")
    else:
        header, binary = data, None
    try:
        doc = json.loads(header.decode("utf-8").rstrip("\x00 "))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GLTFError(f"bad JSON chunk: {exc}") from None
    if not isinstance(doc, dict):
        raise GLTFError("glTF JSON is not an object")
    return doc, binary


def check_uris(doc: dict, folder: Path) -> None:
    """Refuse buffers or images whose URI leaves `folder` (before anything is read)."""
    for kind in ("buffers", "images"):
        for item in doc.get(kind, []) or []:
            uri = item.get("uri") if isinstance(item, dict) else None
            if uri and not uri.startswith("data:"):
                safe_relative(folder, uri)


def _load_buffers(doc: dict, binary: bytes | None, folder: Path) -> list[bytes]:
    out = []
    for i, buf in enumerate(doc.get("buffers", []) or []):
        uri = buf.get("uri")
        if uri is None:
            if binary is None:
                raise GLTFError(f"buffer {i} has no URI and there is no GLB binary chunk")
            data = binary
        elif uri.startswith("data:"):
            try:
                data = base64.b64decode(uri.split(",", 1)[1])
            except (IndexError, ValueError) as exc:
                raise GLTFError(f"buffer {i}: bad data URI ({exc})") from None
        else:
            target = safe_relative(folder, uri)
            if not target.is_file():
                raise GLTFError(f"buffer {i}: missing file {uri!r}")
            data = target.read_bytes()
        need = int(buf.get("byteLength", len(data)))
        if len(data) < need:
            raise GLTFError(f"buffer {i} is truncated: {len(data)} bytes of {need}")
        out.append(data)
    return out


def _view_bytes(doc: dict, buffers: list[bytes], view_index: int) -> tuple[bytes, int | None]:
    try:
        view = doc["bufferViews"][view_index]
        data = buffers[view["buffer"]]
    except (KeyError, IndexError, TypeError):
        raise GLTFError(f"bufferView {view_index} is missing or points to a missing buffer") from None
    start = int(view.get("byteOffset", 0))
    end = start + int(view["byteLength"])
    if end > len(data):
        raise GLTFError(f"bufferView {view_index} runs past the end of its buffer")
    return data[start:end], view.get("byteStride")


def _accessor(doc: dict, buffers: list[bytes], index: int) -> np.ndarray:
    try:
        acc = doc["accessors"][index]
        dtype = np.dtype(_COMPONENT[acc["componentType"]])
        width = _WIDTH[acc["type"]]
        count = int(acc["count"])
    except (KeyError, IndexError, TypeError):
        raise GLTFError(f"accessor {index} is missing or malformed") from None
    if count < 0 or count > 1 << 31:
        raise GLTFError(f"accessor {index} has an absurd count {count}")
    if "bufferView" in acc:
        raw, stride = _view_bytes(doc, buffers, acc["bufferView"])
        offset = int(acc.get("byteOffset", 0))
        item = dtype.itemsize * width
        stride = int(stride or item)
        need = offset + (count - 1) * stride + item if count else 0
        if need > len(raw):
            raise GLTFError(f"accessor {index} runs past the end of its bufferView")
        if stride == item:
            arr = np.frombuffer(raw, dtype=dtype, count=count * width, offset=offset).reshape(count, width)
        else:
            rows = np.lib.stride_tricks.as_strided(
                np.frombuffer(raw, dtype=np.uint8, offset=offset), shape=(count, item), strides=(stride, 1)
            )
            arr = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
    else:
        arr = np.zeros((count, width), dtype=dtype)
    if "sparse" in acc:
        sp = acc["sparse"]
        n = int(sp["count"])
        idx_raw, _ = _view_bytes(doc, buffers, sp["indices"]["bufferView"])
        idx = np.frombuffer(idx_raw, dtype=_COMPONENT[sp["indices"]["componentType"]], count=n,
                            offset=int(sp["indices"].get("byteOffset", 0)))
        val_raw, _ = _view_bytes(doc, buffers, sp["values"]["bufferView"])
        val = np.frombuffer(val_raw, dtype=dtype, count=n * width,
                            offset=int(sp["values"].get("byteOffset", 0))).reshape(n, width)
        arr = arr.copy()
        if len(idx) and idx.max() >= count:
            raise GLTFError(f"accessor {index}: sparse index out of range")
        arr[idx] = val
    out = arr.astype(np.float64) if dtype.kind == "f" else arr
    if acc.get("normalized") and acc["componentType"] in _NORMALIZE_DIV:
        out = np.maximum(arr.astype(np.float64) / _NORMALIZE_DIV[acc["componentType"]], -1.0)
    return out


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        m = np.asarray(node["matrix"], dtype=np.float64)
        if m.shape != (16,):
            raise GLTFError("node matrix must have 16 numbers")
        return m.reshape(4, 4).T  # glTF stores column-major
    t = np.asarray(node.get("translation", [0, 0, 0]), dtype=np.float64)
    x, y, z, w = np.asarray(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
    s = np.asarray(node.get("scale", [1, 1, 1]), dtype=np.float64)
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _primitive_arrays(doc: dict, buffers: list[bytes], prim: dict):
    """One primitive -> (positions (N,3), faces (F,3), uv (N,2) | None), or None if not triangles."""
    mode = prim.get("mode", 4)
    if mode not in (4, 5, 6):
        return None  # points and lines carry no surface
    attrs = prim.get("attributes", {})
    ext = (prim.get("extensions") or {}).get(_DRACO)
    if ext is not None:
        import DracoPy

        raw, _ = _view_bytes(doc, buffers, ext["bufferView"])
        try:
            dm = DracoPy.decode(bytes(raw))
        except Exception as exc:  # DracoPy raises its own error types
            raise GLTFError(f"Draco decoding failed: {exc}") from None
        pos = np.asarray(dm.points, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(getattr(dm, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
        uv = None
        uid = (ext.get("attributes") or {}).get("TEXCOORD_0")
        if uid is not None:
            att = dm.get_attribute_by_unique_id(uid)
            data = None if att is None else att.get("data")
            if data is not None and np.asarray(data).size == 2 * len(pos):
                uv = np.asarray(data, dtype=np.float64).reshape(-1, 2)
            elif dm.tex_coord is not None and np.asarray(dm.tex_coord).size == 2 * len(pos):
                uv = np.asarray(dm.tex_coord, dtype=np.float64).reshape(-1, 2)
        # accessor normalisation (KHR_mesh_quantization with Draco) is undone by the decoder
        return pos, faces, uv, mode == 4
    if "POSITION" not in attrs:
        raise GLTFError("primitive without POSITION")
    pos = _accessor(doc, buffers, attrs["POSITION"])[:, :3]
    if "indices" in prim:
        idx = _accessor(doc, buffers, prim["indices"]).reshape(-1).astype(np.int64)
    else:
        idx = np.arange(len(pos), dtype=np.int64)
    if mode == 4:
        faces = idx[: len(idx) // 3 * 3].reshape(-1, 3)
    elif mode == 5:  # strip: alternate winding
        k = np.arange(max(len(idx) - 2, 0))
        faces = np.stack([idx[k], idx[k + 1 + (k % 2)], idx[k + 2 - (k % 2)]], 1)
    elif len(idx) >= 3:  # fan around the first index
        k = np.arange(1, len(idx) - 1)
        faces = np.stack([np.full(len(k), idx[0]), idx[k], idx[k + 1]], 1)
    else:
        faces = np.zeros((0, 3), np.int64)
    uv = _accessor(doc, buffers, attrs["TEXCOORD_0"])[:, :2] if "TEXCOORD_0" in attrs else None
    return pos, faces, uv, True


def read_gltf(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, dict]:
    """Read a .glb/.gltf into raw arrays in the scene's frame.

    returns (positions (N,3) float64, faces (F,3) int64, uv (N,2) float64 | None,
    face_part (F,) int32, info) where uv is NaN for vertices of primitives without TEXCOORD_0
    (None when no primitive has UVs) and face_part numbers the primitive instances.
    V is flipped (v -> 1 - v) so the UV origin is lower-left, as in OBJ.
    """
    path = Path(path)
    folder = path.parent
    doc, binary = _parse_container(path)
    required = set(doc.get("extensionsRequired", []) or [])
    unknown = required & _UNSUPPORTED_GEOMETRY
    if unknown:
        raise GLTFError(f"required extensions not supported: {sorted(unknown)}")
    check_uris(doc, folder)
    buffers = _load_buffers(doc, binary, folder)
    nodes = doc.get("nodes", []) or []
    meshes = doc.get("meshes", []) or []
    scenes = doc.get("scenes") or []
    if scenes:
        roots = scenes[int(doc.get("scene", 0))].get("nodes", [])
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    positions, faces, uvs, parts, offset = [], [], [], [], 0
    info = {"geometries": 0, "draco": _DRACO in (doc.get("extensionsUsed") or []), "part_material": []}
    cache: dict[int, list] = {}
    stack = [(int(r), np.eye(4), 0) for r in roots]
    visits = 0
    while stack:
        ni, parent, depth = stack.pop()
        visits += 1
        if depth > 64 or visits > 1_000_000 or not 0 <= ni < len(nodes):
            raise GLTFError("node hierarchy is cyclic, too deep, or refers to missing nodes")
        node = nodes[ni]
        world = parent @ _node_matrix(node)
        if "mesh" in node:
            mi = int(node["mesh"])
            if not 0 <= mi < len(meshes):
                raise GLTFError(f"node {ni} refers to missing mesh {mi}")
            if mi not in cache:
                prims = meshes[mi].get("primitives", [])
                cache[mi] = [(a, p.get("material")) for a, p in ((_primitive_arrays(doc, buffers, p), p) for p in prims) if a]
            for (pos, f, uv, _), material in cache[mi]:
                if len(f) and (f.min() < 0 or f.max() >= len(pos)):
                    raise GLTFError(f"mesh {mi}: indices out of range")
                wp = pos @ world[:3, :3].T + world[:3, 3]
                if np.linalg.det(world[:3, :3]) < 0:
                    f = f[:, ::-1]  # a mirroring transform flips the winding back
                positions.append(wp)
                faces.append(f + offset)
                parts.append(np.full(len(f), info["geometries"], np.int32))
                # the material (so the texture) of each part: UV overlap is measured per texture
                info["part_material"].append(int(material) if isinstance(material, int) else -1)
                uvs.append(uv if uv is not None and len(uv) == len(pos) else np.full((len(pos), 2), np.nan))
                offset += len(pos)
                info["geometries"] += 1
        for c in node.get("children", []):
            stack.append((int(c), world, depth + 1))
    if not positions:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), None, np.zeros(0, np.int32), info
    uv = np.concatenate(uvs)
    if np.isnan(uv).all():
        uv = None
    else:
        uv = uv.copy()
        uv[:, 1] = 1.0 - uv[:, 1]
    faces_all = np.concatenate(faces).astype(np.int64)
    return np.concatenate(positions), faces_all, uv, np.concatenate(parts), info
