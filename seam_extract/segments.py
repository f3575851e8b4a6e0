"""Seam files: 3D line segments as PLY (vertex + edge elements) or OBJ ('l' lines).

    seamgpt seams mesh.glb --out seams.ply       writes one
    seamgpt infer mesh.glb --seams seams.ply     reads one
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seamgpt.seam_extract.files import write_bytes_atomic

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


class SegmentFileError(ValueError):
    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")


def write_segments_ply(path: str | Path, segments: np.ndarray) -> None:
    """segments : (S, 2, 3) float -> binary PLY with 2S vertices and S edges (written atomically)."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)
    path = Path(path)
    n = len(seg)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment seamgpt seam segments\n"
        f"element vertex {2 * n}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element edge {n}\nproperty int vertex1\nproperty int vertex2\nend_header\n"
    ).encode("ascii")
    edges = np.arange(2 * n, dtype="<i4").reshape(n, 2)
    write_bytes_atomic(path, header + seg.reshape(-1, 3).astype("<f8").tobytes() + edges.tobytes())


def _read_ply(path: Path, data: bytes) -> np.ndarray:
    end = data.find(b"end_header")
    if end < 0:
        raise SegmentFileError(path, "PLY header has no end_header")
    nl = data.find(b"\n", end)
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[nl + 1 :]
    fmt, elements = None, []
    for line in header:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            elements.append([parts[1], int(parts[2]), []])
        elif parts[0] == "property" and elements:
            if parts[1] == "list":
                elements[-1][2].append((parts[4], "list", parts[2], parts[3]))
            else:
                if parts[1] not in _PLY_TYPES:
                    raise SegmentFileError(path, f"unknown PLY type {parts[1]!r}")
                elements[-1][2].append((parts[2], _PLY_TYPES[parts[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise SegmentFileError(path, f"unsupported PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names or "edge" not in names:
        raise SegmentFileError(path, "PLY seam file needs 'vertex' and 'edge' elements")
    out: dict[str, np.ndarray] = {}
    if fmt == "ascii":
        tokens = body.split()
        pos = 0
        for name, count, props in elements:
            if any(p[1] == "list" for p in props):
                raise SegmentFileError(path, f"list properties in element {name!r} are not supported in seam files")
            k = len(props)
            vals = np.asarray(tokens[pos : pos + count * k], dtype=np.float64)
            if len(vals) != count * k:
                raise SegmentFileError(path, f"truncated PLY element {name!r}")
            out[name] = vals.reshape(count, k)
            out[name + ":props"] = [p[0] for p in props]
            pos += count * k
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        offset = 0
        for name, count, props in elements:
            if any(p[1] == "list" for p in props):
                raise SegmentFileError(path, f"list properties in element {name!r} are not supported in seam files")
            dt = np.dtype([(p[0], order + p[1]) for p in props])
            if offset + dt.itemsize * count > len(body):
                raise SegmentFileError(path, f"truncated PLY element {name!r}")
            rec = np.frombuffer(body, dtype=dt, count=count, offset=offset)
            out[name] = np.stack([rec[p[0]].astype(np.float64) for p in props], axis=1) if count else np.zeros((0, len(props)))
            out[name + ":props"] = [p[0] for p in props]
            offset += dt.itemsize * count
    vp = out["vertex:props"]
    try:
        xyz = out["vertex"][:, [vp.index("x"), vp.index("y"), vp.index("z")]]
    except ValueError:
        raise SegmentFileError(path, "PLY vertex element needs x, y, z") from None
    ep = out["edge:props"]
    try:
        e = out["edge"][:, [ep.index("vertex1"), ep.index("vertex2")]].astype(np.int64)
    except ValueError:
        raise SegmentFileError(path, "PLY edge element needs vertex1, vertex2") from None
    if len(e) and (e.min() < 0 or e.max() >= len(xyz)):
        raise SegmentFileError(path, "edge indices out of range")
    return xyz[e]


def _read_obj_lines(path: Path, text: str) -> np.ndarray:
    verts, segs = [], []
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "l":
            idx = [int(p.split("/")[0]) for p in parts[1:]]
            segs.extend(zip(idx[:-1], idx[1:]))
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    e = np.asarray(segs, dtype=np.int64).reshape(-1, 2)
    e = np.where(e < 0, e + len(v), e - 1)  # OBJ is 1-based, negatives count from the end
    if len(e) and (e.min() < 0 or e.max() >= len(v)):
        raise SegmentFileError(path, "line indices out of range")
    return v[e]


def read_segments(path: str | Path) -> np.ndarray:
    """Read a seam file -> (S, 2, 3) float64. Errors name the file and the reason."""
    path = Path(path)
    if not path.is_file():
        raise SegmentFileError(path, "no such file")
    data = path.read_bytes()
    if not data:
        raise SegmentFileError(path, "empty file")
    try:
        if data[:3] == b"ply":
            seg = _read_ply(path, data)
        elif path.suffix.lower() == ".obj":
            seg = _read_obj_lines(path, data.decode("utf-8", "replace"))
        else:
            raise SegmentFileError(path, "not a PLY or OBJ seam file")
    except SegmentFileError:
        raise
    except OverflowError:
        raise SegmentFileError(path, "an index or coordinate is too large to be a seam vertex") from None
    except (ValueError, IndexError) as exc:
        raise SegmentFileError(path, f"malformed seam file ({exc})") from None
    if not np.all(np.isfinite(seg)):
        raise SegmentFileError(path, "non-finite coordinates")
    return seg
