"""Write small glTF/GLB files for tests (plain accessors, Draco, external buffers, node trees)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np


def _pad(b: bytes, fill: bytes = b"\x00") -> bytes:
    return b + fill * (-len(b) % 4)


def gltf_document(positions, faces, uv=None, *, draco: bool = False, meshopt: bool = False, nodes=None, material: bool = False):
    """(json dict, binary blob) for one mesh; `nodes` is a glTF nodes list using mesh 0.
    meshopt: every bufferView EXT_meshopt_compression-encoded (the `meshopt` package), with a
    fallback buffer as gltfpack writes it."""
    positions = np.asarray(positions, np.float32)
    faces = np.asarray(faces, np.uint32)
    blob = b""
    views, accessors = [], []

    fallback = 0  # bytes of the uncompressed fallback buffer (never stored)

    def add_view(data: bytes, rows: np.ndarray | None = None, mode: str = "ATTRIBUTES") -> int:
        nonlocal blob, fallback
        if not meshopt or rows is None:
            views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
            blob += _pad(data)
            return len(views) - 1
        import meshopt as mo

        enc = mo.encode_gltf_buffer(rows, mode)
        stride = rows.dtype.itemsize * (rows.shape[1] if rows.ndim == 2 else 1)
        count = rows.shape[0] if mode == "ATTRIBUTES" else rows.size
        views.append({"buffer": 1, "byteOffset": fallback, "byteLength": len(data),
                      **({"byteStride": stride} if mode == "ATTRIBUTES" else {}),
                      "extensions": {"EXT_meshopt_compression": {
                          "buffer": 0, "byteOffset": len(blob), "byteLength": len(enc),
                          "byteStride": stride, "count": count, "mode": mode}}})
        blob += _pad(enc)
        fallback += len(_pad(data))
        return len(views) - 1

    prim: dict = {"mode": 4, "attributes": {}}
    if draco:
        import DracoPy

        kw = {"tex_coord": np.asarray(uv, np.float64)} if uv is not None else {}
        enc = DracoPy.encode(positions.astype(np.float64), faces.astype(np.uint32), preserve_order=True,
                             quantization_bits=20, tex_coord_quantization_bits=20, **kw)
        view = add_view(enc)
        # the ids DracoPy gave each attribute (it numbers TEX_COORD before POSITION)
        by_type = {a["attribute_type"]: a["unique_id"] for a in DracoPy.decode(enc).attributes}
        attrs = {"POSITION": by_type[0], **({"TEXCOORD_0": by_type[3]} if uv is not None else {})}
        prim["extensions"] = {"KHR_draco_mesh_compression": {"bufferView": view, "attributes": attrs}}
        # accessors without bufferView: counts only, as the extension prescribes
        accessors.append({"componentType": 5126, "count": len(positions), "type": "VEC3"})
        prim["attributes"]["POSITION"] = 0
        if uv is not None:
            accessors.append({"componentType": 5126, "count": len(positions), "type": "VEC2"})
            prim["attributes"]["TEXCOORD_0"] = 1
        accessors.append({"componentType": 5125, "count": faces.size, "type": "SCALAR"})
        prim["indices"] = len(accessors) - 1
    else:
        v = add_view(positions.tobytes(), positions)
        accessors.append({"bufferView": v, "componentType": 5126, "count": len(positions), "type": "VEC3",
                          "min": positions.min(0).tolist(), "max": positions.max(0).tolist()})
        prim["attributes"]["POSITION"] = 0
        if uv is not None:
            t = np.asarray(uv, np.float32).copy()
            t[:, 1] = 1.0 - t[:, 1]  # glTF's origin is top-left
            v = add_view(t.tobytes(), t)
            accessors.append({"bufferView": v, "componentType": 5126, "count": len(t), "type": "VEC2"})
            prim["attributes"]["TEXCOORD_0"] = len(accessors) - 1
        v = add_view(faces.reshape(-1).tobytes(), faces.reshape(-1), "TRIANGLES")
        accessors.append({"bufferView": v, "componentType": 5125, "count": faces.size, "type": "SCALAR"})
        prim["indices"] = len(accessors) - 1
    if material:
        prim["material"] = 0
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": nodes or [{"mesh": 0}],
        "meshes": [{"primitives": [prim]}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob)}],
    }
    if material:
        doc["materials"] = [{"name": "m"}]
    if meshopt:
        doc["buffers"].append({"byteLength": fallback, "extensions": {"EXT_meshopt_compression": {"fallback": True}}})
        doc["extensionsUsed"] = ["EXT_meshopt_compression"]
        doc["extensionsRequired"] = ["EXT_meshopt_compression"]
    if draco:
        doc["extensionsUsed"] = ["KHR_draco_mesh_compression"]
        doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    return doc, blob


def write_glb(path, doc: dict, blob: bytes) -> Path:
    path = Path(path)
    j = _pad(json.dumps(doc).encode(), b" ")
    b = _pad(blob)
    body = struct.pack("<II", len(j), 0x4E4F534A) + j + struct.pack("<II", len(b), 0x004E4942) + b
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    return path


def write_gltf(path, doc: dict, blob: bytes, bin_name: str = "mesh.bin") -> Path:
    """A .gltf with an external buffer file `bin_name` (which may be made to escape on purpose)."""
    path = Path(path)
    doc = json.loads(json.dumps(doc))
    doc["buffers"][0]["uri"] = bin_name
    target = (path.parent / bin_name)
    if target.parent.exists() and ".." not in bin_name and not Path(bin_name).is_absolute():
        target.write_bytes(blob)
    path.write_text(json.dumps(doc))
    return path
