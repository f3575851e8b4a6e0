"""Writing the unwrapped mesh: GLB (trimesh) and OBJ (our own writer: v, vt, f v/vt).

    python -c "from seamgpt.infer.outputs.export import write_uv_mesh; from seamgpt.infer.backend.unwrap import unwrap; \
from seamgpt.seam_extract.procedural import uv_cube; r = unwrap(uv_cube()); write_uv_mesh('/tmp/cube_uv.glb', r.vertices, r.faces, r.uv)"
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from seamgpt.seam_extract.files import json_default, write_bytes_atomic


def write_obj(path: str | Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray) -> None:
    """vertices (V, 3) float64, faces (F, 3) int64, uv (V, 2) float: one vt per vertex."""
    path = Path(path)
    lines = ["# seamgpt unwrap"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(vertices, np.float64)]
    lines += [f"vt {u:.9g} {v:.9g}" for u, v in np.asarray(uv, np.float64)]
    f1 = np.asarray(faces, np.int64) + 1
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in f1]
    write_bytes_atomic(path, ("\n".join(lines) + "\n").encode())


def write_glb(path: str | Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray) -> None:
    import trimesh
    from trimesh.visual import TextureVisuals

    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, visual=TextureVisuals(uv=uv), process=False)
    write_bytes_atomic(Path(path), mesh.export(file_type="glb"))


def write_uv_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray) -> None:
    """Write by suffix: .glb or .obj."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".glb":
        write_glb(path, vertices, faces, uv)
    elif suffix == ".obj":
        write_obj(path, vertices, faces, uv)
    else:
        raise ValueError(f"{path}: output must end in .glb or .obj")


def write_json(path: str | Path, data: dict) -> None:
    write_bytes_atomic(Path(path), (json.dumps(data, indent=2, default=json_default) + "\n").encode())

