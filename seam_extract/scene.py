"""Flattening a scene: every instance of a piece of geometry placed by its world transform
into one vertex and face array. Both loaders (`seam_extract.gltf` for glTF, `seam_extract.io`
for the trimesh formats) hand their scene to `flatten_instances`."""

from __future__ import annotations

import numpy as np


def flatten_instances(pieces: list[tuple], instances: list[tuple[int, np.ndarray]]):
    """Lay out the instances of `pieces` one after another, in the order of `instances`.

    pieces    : [(positions (N, 3) float64, faces (F, 3) int64, uv (N, 2) float | None), ...]
    instances : [(piece index, world (4, 4) float64), ...]
    returns (positions (V, 3) float64, faces (F, 3) int64, uv (V, 2) float64 | None,
    face_part (F,) int32) where face_part is the instance number, uv is NaN on instances of a
    piece without UVs (None when no piece has them), and a mirroring transform (det < 0)
    reverses its faces' winding so that they still face outwards.
    """
    if not instances:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), None, np.zeros(0, np.int32)
    nv = np.array([len(pieces[p][0]) for p, _ in instances], np.int64)
    nf = np.array([len(pieces[p][1]) for p, _ in instances], np.int64)
    voff = np.concatenate([[0], np.cumsum(nv)])
    foff = np.concatenate([[0], np.cumsum(nf)])
    positions = np.empty((int(voff[-1]), 3))
    faces = np.empty((int(foff[-1]), 3), np.int64)
    uv = np.full((int(voff[-1]), 2), np.nan)
    parts = np.empty(int(foff[-1]), np.int32)
    groups: dict[int, list[int]] = {}
    for g, (p, _) in enumerate(instances):
        groups.setdefault(p, []).append(g)
    # all instances of one piece at once: a scene with thousands of instances stays vectorised
    for p, gs in groups.items():
        pos, f, puv = pieces[p]
        gs = np.asarray(gs)
        w = np.stack([instances[g][1] for g in gs])  # (K, 4, 4)
        rows = voff[gs][:, None] + np.arange(len(pos))  # (K, N)
        positions[rows.reshape(-1)] = (np.einsum("kij,nj->kni", w[:, :3, :3], pos) + w[:, None, :3, 3]).reshape(-1, 3)
        if puv is not None and len(puv) == len(pos):
            uv[rows.reshape(-1)] = np.tile(puv, (len(gs), 1))
        mirror = np.linalg.det(w[:, :3, :3]) < 0
        fk = np.where(mirror[:, None, None], f[None, :, ::-1], f[None]) + voff[gs][:, None, None]  # (K, F, 3)
        frows = (foff[gs][:, None] + np.arange(len(f))).reshape(-1)
        faces[frows] = fk.reshape(-1, 3)
        parts[frows] = np.repeat(gs.astype(np.int32), len(f))
    return positions, faces, (None if np.isnan(uv).all() else uv), parts
