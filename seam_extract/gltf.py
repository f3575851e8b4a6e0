"""A small, strict glTF 2.0 / GLB reader for geometry and UVs.

Why not trimesh for glTF: trimesh keeps TEXCOORD_0 only on primitives that have a material,
decodes every texture image (slow, and useless for seams), and returns placeholder geometry
for Draco-compressed primitives. This reader reads positions, indices and TEXCOORD_0 (Draco
through DracoPy, EXT_meshopt_compression through meshopt), applies node transforms, never
opens an image, and refuses any external URI that leaves the asset's folder. Every accessor
is bounded by its buffer, counts are checked against a face limit before anything is
allocated (node instances counted as the scene is flattened), and a required extension that
may change geometry is refused by name.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from seamgpt.seam_extract.scene import flatten_instances

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORMALIZE_DIV = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_DRACO = "KHR_draco_mesh_compression"
_MESHOPT = "EXT_meshopt_compression"
# Required extensions this reader decodes itself.
DECODED_EXTENSIONS = frozenset({_DRACO, _MESHOPT, "KHR_mesh_quantization"})
# Required extensions that touch only materials, textures, lights or texture coordinates'
# sampling, never positions, indices or which faces share a UV: safe to ignore for seams.
# Any other required extension may change geometry and is refused by name.
IGNORABLE_EXTENSIONS = frozenset({
    "KHR_texture_basisu", "KHR_texture_transform", "EXT_texture_webp", "EXT_texture_avif",
    "KHR_lights_punctual", "KHR_materials_variants", "KHR_materials_unlit",
})
IGNORABLE_PREFIXES = ("KHR_materials_",)
# Over this many faces (after instancing) a file is refused before its arrays are built.
DEFAULT_MAX_FACES = 5_000_000
MAX_BUFFER_BYTES = 2 << 30  # an external .bin, as the main file (seam_extract.io.MAX_FILE_BYTES)


def check_required_extensions(doc: dict) -> None:
    required = doc.get("extensionsRequired", []) or []
    if not isinstance(required, list) or not all(isinstance(x, str) for x in required):
        raise GLTFError("extensionsRequired must be a list of names")
    bad = sorted(x for x in set(required)
                 if x not in DECODED_EXTENSIONS and x not in IGNORABLE_EXTENSIONS and not x.startswith(IGNORABLE_PREFIXES))
    if bad:
        raise GLTFError(f"required extension{'s' if len(bad) > 1 else ''} not supported: {', '.join(bad)} "
                        "(may change geometry; only material/texture extensions are ignored)")


class GLTFError(ValueError):
    """A glTF file that cannot be read; the message says why (the caller adds the path)."""


class GLTFFaceLimit(GLTFError):
    """A glTF file over the face limit (refused before its arrays are built)."""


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
        if uri is None and ((buf.get("extensions") or {}).get(_MESHOPT) or {}).get("fallback"):
            out.append(b"")  # placeholder of compressed views: reading it plainly fails the bounds check
            continue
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
            if target.stat().st_size > MAX_BUFFER_BYTES:
                raise GLTFError(f"buffer {i}: {uri!r} is {target.stat().st_size} bytes, over the {MAX_BUFFER_BYTES}-byte limit")
            data = target.read_bytes()
        need = int(buf.get("byteLength", len(data)))
        if len(data) < need:
            raise GLTFError(f"buffer {i} is truncated: {len(data)} bytes of {need}")
        out.append(data)
    return out


def _at(items, index):
    """items[index] for a glTF index: an int in range (Python's negative indices refused)."""
    i = int(index)
    if i < 0 or isinstance(index, bool):
        raise IndexError(index)
    return items[i]


_MESHOPT_MODES = ("ATTRIBUTES", "TRIANGLES", "INDICES")
_MESHOPT_FILTERS = ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL", "COLOR")


def decode_meshopt_views(doc: dict, buffers: list[bytes], max_faces: int) -> None:
    """Decode every EXT_meshopt_compression bufferView (the `meshopt` package) into a buffer of
    its own, and point the view at it: the accessors then read plain, bounded bytes. Counts over
    a mesh of `max_faces` faces cannot use are refused before decoding."""
    max_count = 3 * max_faces + 2
    views = doc.get("bufferViews", []) or []
    todo = [(i, v) for i, v in enumerate(views) if isinstance(v, dict) and _MESHOPT in (v.get("extensions") or {})]
    if not todo:
        return
    try:
        import meshopt
    except ImportError:
        raise GLTFError(f"{_MESHOPT} needs the meshopt package (pip install meshopt)") from None
    for i, view in todo:
        ext = view["extensions"][_MESHOPT]
        try:
            src = _at(buffers, ext["buffer"])
            start, length = int(ext.get("byteOffset", 0)), int(ext["byteLength"])
            stride, count = int(ext["byteStride"]), int(ext["count"])
            mode, filt = ext["mode"], ext.get("filter", "NONE")
        except (KeyError, IndexError, TypeError, ValueError):
            raise GLTFError(f"bufferView {i}: malformed {_MESHOPT} extension") from None
        if mode not in _MESHOPT_MODES or filt not in _MESHOPT_FILTERS:
            raise GLTFError(f"bufferView {i}: {_MESHOPT} mode {mode!r} / filter {filt!r} unknown")
        if not 1 <= stride <= 256 or count < 0 or count > max_count:
            raise GLTFError(f"bufferView {i}: {_MESHOPT} count {count} x stride {stride} is invalid or over the limit of {max_faces} faces")
        if start < 0 or length < 0 or start + length > len(src):
            raise GLTFError(f"bufferView {i}: {_MESHOPT} data runs past the end of its buffer")
        try:
            raw = meshopt.decode_gltf_buffer(bytes(src[start:start + length]), count, stride, mode,
                                             None if filt == "NONE" else filt)
        except (ValueError, RuntimeError) as exc:
            raise GLTFError(f"bufferView {i}: {_MESHOPT} decoding failed ({exc})") from None
        data = np.ascontiguousarray(raw).tobytes()
        buffers.append(data)
        views[i] = {"buffer": len(buffers) - 1, "byteOffset": 0, "byteLength": len(data),
                    **({"byteStride": view["byteStride"]} if "byteStride" in view else {})}


def _view_bytes(doc: dict, buffers: list[bytes], view_index: int) -> tuple[bytes, int | None]:
    try:
        view = _at(doc["bufferViews"], view_index)
        data = _at(buffers, view["buffer"])
        start = int(view.get("byteOffset", 0))
        end = start + int(view["byteLength"])
    except (KeyError, IndexError, TypeError, ValueError):
        raise GLTFError(f"bufferView {view_index} is missing, malformed or points to a missing buffer") from None
    if start < 0 or end < start or end > len(data):
        raise GLTFError(f"bufferView {view_index} runs past the end of its buffer")
    return data[start:end], view.get("byteStride")


def _accessor_meta(doc: dict, index) -> tuple[dict, np.dtype, int, int]:
    try:
        acc = _at(doc["accessors"], index)
        dtype = np.dtype(_COMPONENT[acc["componentType"]])
        width = _WIDTH[acc["type"]]
        count = int(acc["count"])
    except (KeyError, IndexError, TypeError, ValueError):
        raise GLTFError(f"accessor {index} is missing or malformed") from None
    if count < 0:
        raise GLTFError(f"accessor {index} has a negative count {count}")
    return acc, dtype, width, count


def _accessor_type(doc: dict, index) -> str:
    try:
        return str(_at(doc["accessors"], index)["type"])
    except (KeyError, IndexError, TypeError, ValueError):
        raise GLTFError(f"accessor {index} is missing or malformed") from None


def _view_for(doc: dict, buffers: list[bytes], index: int, part: dict, name: str, dtype, n: int, width: int) -> np.ndarray:
    """n x width items of `dtype` at part["byteOffset"] of part["bufferView"], bounded by the view."""
    if "bufferView" not in part:
        raise GLTFError(f"accessor {index}: sparse {name} without a bufferView")
    raw, _ = _view_bytes(doc, buffers, part["bufferView"])
    off = int(part.get("byteOffset", 0))
    if off < 0 or off + n * width * dtype.itemsize > len(raw):
        raise GLTFError(f"accessor {index}: sparse {name} run past the end of their bufferView")
    return np.frombuffer(raw, dtype=dtype, count=n * width, offset=off).reshape(n, width)


def _accessor(doc: dict, buffers: list[bytes], index: int, max_faces: int) -> np.ndarray:
    """Accessor `index` as (count, width); every byte it reads is inside its buffer, and a count
    no mesh of `max_faces` faces needs is refused before anything is allocated."""
    acc, dtype, width, count = _accessor_meta(doc, index)
    if count > 3 * max_faces + 2:
        raise GLTFFaceLimit(f"accessor {index} has {count} elements, over the limit of {max_faces} faces")
    if "bufferView" not in acc and "sparse" not in acc:
        # legal glTF (all zeros), but only ever seen in hostile files: nothing bounds its count
        raise GLTFError(f"accessor {index} has neither a bufferView nor sparse values")
    if "bufferView" in acc:
        raw, stride = _view_bytes(doc, buffers, acc["bufferView"])
        offset = int(acc.get("byteOffset", 0))
        item = dtype.itemsize * width
        stride = int(stride or item)
        if offset < 0 or stride < item:
            raise GLTFError(f"accessor {index}: byteOffset {offset} / byteStride {stride} invalid for {item}-byte elements")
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
        try:
            sp = acc["sparse"]
            n = int(sp["count"])
            idx_part, val_part = sp["indices"], sp["values"]
            idx_type = np.dtype(_COMPONENT[idx_part["componentType"]])
        except (KeyError, TypeError, ValueError):
            raise GLTFError(f"accessor {index}: malformed sparse part") from None
        if not 1 <= n <= count:
            raise GLTFError(f"accessor {index}: sparse count {n} is not in [1, {count}]")
        idx = _view_for(doc, buffers, index, idx_part, "indices", idx_type, n, 1).reshape(-1)
        val = _view_for(doc, buffers, index, val_part, "values", dtype, n, width)
        arr = arr.copy()
        if idx.max() >= count:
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


def _primitive_arrays(doc: dict, buffers: list[bytes], prim: dict, max_faces: int):
    """One primitive -> (positions (N,3), faces (F,3), uv (N,2) | None), or None if not triangles."""
    mode = prim.get("mode", 4)
    if mode not in (4, 5, 6):
        return None  # points and lines carry no surface
    attrs = prim.get("attributes", {})
    max_count = 3 * max_faces + 2  # a triangle soup of max_faces, or its index list
    ext = (prim.get("extensions") or {}).get(_DRACO)
    if ext is not None:
        import DracoPy

        # the extension keeps the accessors' counts: refuse oversized geometry before decoding
        for name, ai in [("POSITION", attrs.get("POSITION")), ("indices", prim.get("indices"))]:
            if ai is not None and _accessor_meta(doc, ai)[3] > max_count:
                raise GLTFFaceLimit(f"Draco {name} count {_accessor_meta(doc, ai)[3]} is over the limit of {max_faces} faces")
        raw, _ = _view_bytes(doc, buffers, ext["bufferView"])
        try:
            dm = DracoPy.decode(bytes(raw))
        except Exception as exc:  # DracoPy raises its own error types
            raise GLTFError(f"Draco decoding failed: {exc}") from None
        ids = ext.get("attributes") or {}
        if not isinstance(ids, dict) or "POSITION" not in ids:
            raise GLTFError(f"{_DRACO}: no POSITION attribute id")

        def draco_attribute(name: str, width: int) -> np.ndarray:
            # the extension maps glTF attribute names to Draco unique ids: honour them
            att = dm.get_attribute_by_unique_id(int(ids[name]))
            data = None if att is None else att.get("data")
            if data is None:
                raise GLTFError(f"{_DRACO}: {name} is Draco attribute {ids[name]}, which the Draco data does not have")
            data = np.asarray(data, dtype=np.float64)
            if data.ndim != 2 or data.shape[1] != width:
                raise GLTFError(f"{_DRACO}: {name} (Draco attribute {ids[name]}) has {data.shape[-1] if data.ndim else 0} components, expected {width}")
            return data

        pos = draco_attribute("POSITION", 3)
        faces = np.asarray(getattr(dm, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
        declared = _accessor_meta(doc, prim["indices"])[3] // 3 if "indices" in prim else None
        if declared is not None and len(faces) > declared or len(faces) > max_faces or len(pos) > max_count:
            raise GLTFError(f"{_DRACO}: decoded {len(faces)} faces / {len(pos)} vertices, more than the accessors "
                            f"declare ({declared}) or the limit of {max_faces} faces")
        uv = None
        if "TEXCOORD_0" in ids:
            uv = draco_attribute("TEXCOORD_0", 2)
            if len(uv) != len(pos):
                raise GLTFError(f"{_DRACO}: TEXCOORD_0 has {len(uv)} values for {len(pos)} positions")
        # accessor normalisation (KHR_mesh_quantization with Draco) is undone by the decoder
        return pos, faces, uv, mode == 4
    if "POSITION" not in attrs:
        raise GLTFError("primitive without POSITION")
    for name, want in (("POSITION", ("VEC3",)), ("TEXCOORD_0", ("VEC2",))):
        if name in attrs and _accessor_type(doc, attrs[name]) not in want:
            raise GLTFError(f"{name} accessor {attrs[name]} has type {_accessor_type(doc, attrs[name])!r}, not {want[0]}")
    if "indices" in prim and _accessor_type(doc, prim["indices"]) != "SCALAR":
        raise GLTFError(f"indices accessor {prim['indices']} has type {_accessor_type(doc, prim['indices'])!r}, not SCALAR")
    pos = _accessor(doc, buffers, attrs["POSITION"], max_faces)[:, :3]
    if "indices" in prim:
        idx = _accessor(doc, buffers, prim["indices"], max_faces).reshape(-1).astype(np.int64)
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
    uv = _accessor(doc, buffers, attrs["TEXCOORD_0"], max_faces)[:, :2] if "TEXCOORD_0" in attrs else None
    return pos, faces, uv, True


def _declared_faces(doc: dict, prim: dict) -> int:
    """Faces a primitive declares through its accessor counts (before any data is read)."""
    mode = prim.get("mode", 4)
    if mode not in (4, 5, 6):
        return 0
    ai = prim.get("indices", (prim.get("attributes") or {}).get("POSITION"))
    if ai is None:
        return 0
    n = _accessor_meta(doc, ai)[3]
    return n // 3 if mode == 4 else max(n - 2, 0)


def count_scene_faces(doc: dict, roots: list, max_faces: int) -> int:
    """Faces of the flattened scene, every node instance counted, from accessor counts alone;
    refuses past max_faces (and cyclic, too deep or too wide hierarchies) while walking."""
    nodes = doc.get("nodes", []) or []
    meshes = doc.get("meshes", []) or []
    per_mesh: dict[int, int] = {}
    stack = [(r, 0) for r in roots]
    visits = total = instances = 0
    while stack:
        ni, depth = stack.pop()
        visits += 1
        if depth > 64 or visits > 1_000_000 or not isinstance(ni, int) or not 0 <= ni < len(nodes) or not isinstance(nodes[ni], dict):
            raise GLTFError("node hierarchy is cyclic, too deep, or refers to missing nodes")
        node = nodes[ni]
        if "mesh" in node:
            mi = node["mesh"]
            if not isinstance(mi, int) or not 0 <= mi < len(meshes):
                raise GLTFError(f"node {ni} refers to missing mesh {mi}")
            if mi not in per_mesh:
                per_mesh[mi] = sum(_declared_faces(doc, p) for p in (meshes[mi].get("primitives") or []))
            total += per_mesh[mi]
            instances += 1
            if total > max_faces:
                raise GLTFFaceLimit(f"over the limit of {max_faces} faces once node instances are counted "
                                f"({instances} mesh instances reach {total} faces)")
        stack.extend((c, depth + 1) for c in node.get("children", []) or [])
    return total


def read_gltf(path: str | Path, max_faces: int = DEFAULT_MAX_FACES) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, dict]:
    """Read a .glb/.gltf into raw arrays in the scene's frame.

    returns (positions (N,3) float64, faces (F,3) int64, uv (N,2) float64 | None,
    face_part (F,) int32, info) where uv is NaN for vertices of primitives without TEXCOORD_0
    (None when no primitive has UVs) and face_part numbers the primitive instances.
    V is flipped (v -> 1 - v) so the UV origin is lower-left, as in OBJ.
    More than `max_faces` faces (instances counted as the scene is flattened) is refused before
    the arrays are built.
    """
    path = Path(path)
    folder = path.parent
    doc, binary = _parse_container(path)
    check_required_extensions(doc)
    check_uris(doc, folder)
    nodes = doc.get("nodes", []) or []
    meshes = doc.get("meshes", []) or []
    scenes = doc.get("scenes") or []
    try:
        if scenes:
            roots = scenes[int(doc.get("scene", 0))].get("nodes", [])
        else:
            children = {c for n in nodes for c in n.get("children", [])}
            roots = [i for i in range(len(nodes)) if i not in children]
    except (IndexError, TypeError, ValueError, AttributeError):
        raise GLTFError("malformed scenes or nodes") from None
    count_scene_faces(doc, roots, max_faces)  # before any buffer is read or decoded
    buffers = _load_buffers(doc, binary, folder)
    decode_meshopt_views(doc, buffers, max_faces)
    info = {"geometries": 0, "draco": _DRACO in (doc.get("extensionsUsed") or []), "part_material": []}
    materials: dict[int, list] = {}  # per cached primitive: its material (so its texture)
    cache: dict[int, list] = {}
    local: dict[int, np.ndarray] = {}  # node matrices: a node shared by many parents is parsed once
    instances: list[tuple[int, np.ndarray]] = []  # (mesh, world) in traversal order
    stack = [(int(r), np.eye(4), 0) for r in roots]
    visits = n_faces = n_verts = 0
    while stack:
        ni, parent, depth = stack.pop()
        visits += 1
        if depth > 64 or visits > 1_000_000 or not 0 <= ni < len(nodes):
            raise GLTFError("node hierarchy is cyclic, too deep, or refers to missing nodes")
        node = nodes[ni]
        if ni not in local:
            local[ni] = _node_matrix(node)
        world = parent @ local[ni]
        if "mesh" in node:
            mi = int(node["mesh"])
            if not 0 <= mi < len(meshes):
                raise GLTFError(f"node {ni} refers to missing mesh {mi}")
            if mi not in cache:
                read = [(_primitive_arrays(doc, buffers, p, max_faces), p.get("material")) for p in meshes[mi].get("primitives", [])]
                cache[mi] = [a for a, _ in read if a]
                materials[mi] = [m for a, m in read if a]
                for pos, f, _, _ in cache[mi]:
                    if len(f) and (f.min() < 0 or f.max() >= len(pos)):
                        raise GLTFError(f"mesh {mi}: indices out of range")
            n_faces += sum(len(a[1]) for a in cache[mi])
            n_verts += sum(len(a[0]) for a in cache[mi])
            if n_faces > max_faces or n_verts > 3 * max_faces:
                raise GLTFFaceLimit(f"over the limit of {max_faces} faces once node instances are counted "
                                f"({len(instances) + 1} mesh instances)")
            instances.append((mi, world))
        for c in node.get("children", []):
            stack.append((int(c), world, depth + 1))
    # one geometry per (instance, primitive), numbered in traversal order; vertices and faces
    # are laid out in that order, then filled per primitive for all its instances at once
    geo = [(k, pi) for k, (mi, _) in enumerate(instances) for pi in range(len(cache[mi]))]
    info["geometries"] = len(geo)
    # the material (so the texture) of each part: UV overlap is measured per texture
    info["part_material"] = [int(m) if isinstance(m, int) else -1 for m in (materials[instances[k][0]][pi] for k, pi in geo)]
    piece_of = {key: i for i, key in enumerate(dict.fromkeys((instances[k][0], pi) for k, pi in geo))}
    pieces = [cache[mi][pi][:3] for mi, pi in piece_of]
    positions, faces, uv, parts = flatten_instances(pieces, [(piece_of[instances[k][0], pi], instances[k][1]) for k, pi in geo])
    if uv is not None:
        uv[:, 1] = 1.0 - uv[:, 1]
    return positions, faces, uv, parts, info
