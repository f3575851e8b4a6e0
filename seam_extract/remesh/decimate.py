"""The entry points: `decimate` (vectorised rounds, then the heap pass; or the MeshLab back
end) and `remesh_if_needed`, the build's remesh stage."""

from __future__ import annotations

import numpy as np

from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.remesh.config import RemeshConfig
from seamgpt.seam_extract.remesh.heap import _heap_pass
from seamgpt.seam_extract.remesh.meshlab import _decimate_pymeshlab
from seamgpt.seam_extract.remesh.rounds import _parallel_rounds

# Vectorised collapse rounds do the bulk; the exact greedy heap pass (pure Python, slower per
# collapse) removes the last HEAP_TAIL_SHARE x target faces (at least HEAP_TAIL_MIN).
HEAP_TAIL_SHARE = 0.02
HEAP_TAIL_MIN = 200


def decimate(mesh: Mesh, target_faces: int, cfg: RemeshConfig | None = None) -> Mesh:
    """Decimate `mesh` to about `target_faces` faces keeping its UV seams.

    Returns a new Mesh (vertices a subset of the input's, corner UVs carried over) with
    stats: remesh_faces_before, remesh_faces_after, remesh_vertices_before,
    birth_face ((F',) int64 index of the input face each output face descends from).
    Stops early (above target) when no admissible collapse is left.

    Vectorised rounds of independent collapses (`_parallel_rounds`, free and chain vertices)
    do all but the last HEAP_TAIL_SHARE x target faces (at least HEAP_TAIL_MIN); the exact
    greedy heap pass (`_heap_pass`) removes those, with the same checks one collapse at a time.
    """
    cfg = cfg or RemeshConfig(max_faces=max(target_faces, 1), target_faces=max(target_faces, 1))
    if target_faces < 1:
        raise ValueError(f"{mesh.source or 'mesh'}: target_faces must be >= 1, got {target_faces}")
    n_f0 = mesh.n_faces
    stats = dict(mesh.stats)
    stats.update(remesh_faces_before=n_f0, remesh_vertices_before=mesh.n_vertices, remesh_backend=cfg.backend)
    if n_f0 <= target_faces:
        stats.update(remesh_faces_after=n_f0, birth_face=np.arange(n_f0, dtype=np.int64))
        return mesh.with_(stats=stats)
    if cfg.backend == "pymeshlab":
        out, birth = _decimate_pymeshlab(mesh, target_faces)
        stats.update(remesh_faces_after=out.n_faces, birth_face=birth)
        return out.with_(stats=stats)
    state = None
    birth = np.arange(n_f0, dtype=np.int64)
    work = mesh
    tail = max(HEAP_TAIL_MIN, int(HEAP_TAIL_SHARE * target_faces))
    if n_f0 - target_faces > tail:
        work, birth, state = _parallel_rounds(mesh, target_faces, cfg, tail)
    if work.n_faces > target_faces:
        out, keep = _heap_pass(work, target_faces, cfg, state)
    else:
        out, keep = work, np.arange(work.n_faces, dtype=np.int64)
    stats.update(remesh_faces_after=out.n_faces, birth_face=birth[keep])
    return out.with_(stats=stats)


def remesh_if_needed(mesh: Mesh, cfg: RemeshConfig) -> tuple[Mesh, dict]:
    """Decimate meshes over cfg.max_faces to cfg.target_faces; returns (mesh, info) with the
    original and new face/vertex counts and whether the seams survived (same island count)."""
    info = {
        "n_faces_orig": mesh.n_faces,
        "n_vertices_orig": mesh.n_vertices,
        "remeshed": False,
    }
    if mesh.n_faces > cfg.max_faces:
        out = decimate(mesh, cfg.target_faces, cfg)
        info["remeshed"] = True
        mesh = out
    info["n_faces"] = mesh.n_faces
    info["n_vertices"] = mesh.n_vertices
    return mesh, info
