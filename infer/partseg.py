"""Seam-guided part segmentation (the paper's patch-based use of seams).

Patches are faces joined across non-seam edges; each patch takes the majority label of its
faces (ties go to the smallest label). Labels come from PartField or anything else: a per-face
`.npy` of shape (F,) or (F, 1) (any integer values, not necessarily contiguous), or a text file
with one label per face.

    seamgpt partseg MESH --labels partfield.npy --seams artist -o parts.ply
    python -c "from seamgpt.infer.partseg import patch_majority; import numpy as np; \
print(patch_majority(np.array([0, 0, 1, 1]), np.array([5, 5, 7, 9])))"
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seamgpt.infer.backend.cut import chart_labels
from seamgpt.seam_extract.files import write_bytes_atomic
from seamgpt.seam_extract.mesh import Mesh


def load_labels(path: str | Path, n_faces: int) -> np.ndarray:
    """(F,) int64 labels from `.npy` ((F,) or (F, 1)) or text (one integer per line)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: label file not found")
    try:
        if path.suffix.lower() == ".npy":
            arr = np.load(path, allow_pickle=False)  # never unpickle a user's file
        else:
            arr = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except (ValueError, OSError, EOFError) as exc:
        raise ValueError(f"{path}: cannot read labels ({exc})") from exc
    arr = np.asarray(arr)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise ValueError(f"{path}: labels must be (F,) or (F, 1), got shape {arr.shape}")
    if len(arr) != n_faces:
        raise ValueError(f"{path}: {len(arr)} labels for a mesh of {n_faces} faces")
    if arr.dtype.kind not in "iub":
        if arr.dtype.kind != "f" or not np.isfinite(arr).all() or (arr != np.round(arr)).any():
            raise ValueError(f"{path}: labels must be integers (got {arr.dtype} with non-integer values)")
    return arr.astype(np.int64)


def patch_majority(patch: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(F,) int64: each face gets the most frequent label of its patch.

    patch : (F,) int64 patch id; labels : (F,) int64 arbitrary integer labels
    """
    patch = np.asarray(patch, np.int64)
    values, lab = np.unique(np.asarray(labels, np.int64), return_inverse=True)
    lab = lab.reshape(-1)
    n_p = int(patch.max()) + 1 if len(patch) else 0
    counts = np.zeros((n_p, len(values)), np.int64)
    np.add.at(counts, (patch, lab), 1)
    winner = np.argmax(counts, axis=1)  # first maximum: the smallest label wins a tie
    return values[winner][patch]


def seam_patches(mesh: Mesh, cut: np.ndarray) -> np.ndarray:
    """(F,) int64 patch per face: faces joined across edges not in `cut (E,) bool`."""
    return chart_labels(mesh.faces, mesh.topology, cut)


def label_colours(labels: np.ndarray) -> np.ndarray:
    """(F, 4) uint8 RGBA, one colour per distinct label."""
    _, inv = np.unique(labels, return_inverse=True)
    h = (inv.reshape(-1) * 0.618034) % 1.0
    k = np.stack([(5 + h * 6) % 6, (3 + h * 6) % 6, (1 + h * 6) % 6], 1)
    rgb = 1 - np.clip(np.minimum(k, 4 - k), 0, 1) * 0.8
    out = np.full((len(labels), 4), 255, np.uint8)
    out[:, :3] = (rgb * 255).astype(np.uint8)
    return out


def write_coloured(path: str | Path, mesh: Mesh, labels: np.ndarray) -> None:
    """A face-coloured PLY or GLB (by suffix)."""
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in (".ply", ".glb"):
        raise ValueError(f"{path}: output must end in .ply or .glb")
    # faces get their own vertices so that per-face colour survives formats that colour vertices
    v = mesh.vertices[mesh.faces].reshape(-1, 3)
    f = np.arange(3 * mesh.n_faces).reshape(-1, 3)
    col = np.repeat(label_colours(labels), 3, axis=0)
    tm = trimesh.Trimesh(vertices=v, faces=f, vertex_colors=col, process=False)
    data = tm.export(file_type=path.suffix.lower()[1:])
    write_bytes_atomic(path, data if isinstance(data, bytes) else data.encode())
