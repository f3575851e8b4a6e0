"""The `pymeshlab` back end (the optional `meshlab` extra, GPL-3.0): MeshLab's texture-aware
quadric edge collapse, which keeps per-corner UVs but guarantees nothing about islands."""

from __future__ import annotations

import numpy as np

from seamgpt.seam_extract.mesh import Mesh


def _decimate_pymeshlab(mesh: Mesh, target_faces: int) -> tuple[Mesh, np.ndarray]:
    """MeshLab's quadric edge collapse, texture-aware when the mesh has UVs; returns (mesh,
    birth face per output face (F',) int64). Boundaries and normals are preserved (as ours
    does); islands are not guaranteed. Parts (`face_part`) are kept apart by moving each part's
    UVs to its own unit-spaced range, so MeshLab sees a UV seam between them."""
    try:
        import pymeshlab
    except ImportError:
        raise ImportError("remesh backend 'pymeshlab' needs the optional meshlab extra (GPL-3.0): "
                          "pip install 'seamgpt[meshlab]'") from None
    n_f = mesh.n_faces
    faces32 = mesh.faces.astype(np.int32)
    birth_in = np.arange(n_f, dtype=np.float64)  # face quality survives a collapse: it names the birth face
    ms = pymeshlab.MeshSet()
    shift = None
    if mesh.corner_uv is None:
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=mesh.vertices, face_matrix=faces32, f_scalar_array=birth_in))
        ms.apply_filter("meshing_decimation_quadric_edge_collapse", targetfacenum=int(target_faces),
                        preserveboundary=True, preservenormal=True, autoclean=False)
    else:
        uv = mesh.corner_uv.astype(np.float64)  # (F, 3, 2)
        missing = np.isnan(uv).any(2)  # (F, 3) corners of parts without UVs
        finite = uv[~missing]
        lo = finite.min(0) if len(finite) else np.zeros(2)
        span = float(np.ptp(finite, axis=0).max()) + 1.0 if len(finite) else 1.0
        part = mesh.face_part if mesh.face_part is not None else np.zeros(n_f, np.int32)
        # per part: UVs moved to [part * 2 * span, ...); corners without UVs to a point beside them
        shift = (np.asarray(part, np.float64) * 2.0 * span)[:, None]  # (F, 1)
        uv = uv - lo
        uv[missing] = -0.5 * span
        uv[..., 0] += shift
        # MeshLab's texture-aware collapse needs per-wedge texture coordinates with a texture
        # index, which it sets when it moves vertex texture coordinates onto wedges: unweld by
        # (vertex, uv), transfer, then weld the positions back
        corner_v = mesh.faces.reshape(-1)
        flat = uv.reshape(-1, 2) + 0.0  # -0.0 -> 0.0
        bits = flat.view(np.int64)  # (3F, 2): exact keys, and a lexsort is far faster than unique(axis=0)
        order = np.lexsort((bits[:, 1], bits[:, 0], corner_v))
        k = np.stack([corner_v[order], bits[order, 0], bits[order, 1]], 1)
        first = np.ones(len(k), bool)
        first[1:] = (k[1:] != k[:-1]).any(1)
        inv = np.empty(len(k), np.int64)
        inv[order] = np.cumsum(first) - 1
        rep = order[first]  # one corner per (vertex, uv)
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=mesh.vertices[corner_v[rep]],
                                   face_matrix=inv.reshape(-1, 3).astype(np.int32),
                                   v_tex_coords_matrix=flat[rep], f_scalar_array=birth_in))
        ms.apply_filter("compute_texcoord_transfer_vertex_to_wedge")
        ms.apply_filter("meshing_remove_duplicate_vertices")
        ms.apply_filter("meshing_decimation_quadric_edge_collapse_with_texture", targetfacenum=int(target_faces),
                        preserveboundary=True, preservenormal=True)
    cm = ms.current_mesh()
    f = cm.face_matrix().astype(np.int64)
    birth = np.rint(cm.face_scalar_array()).astype(np.int64)
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    f, birth = f[ok], birth[ok]
    used, inv = np.unique(f.reshape(-1), return_inverse=True)
    new_uv = None
    if mesh.corner_uv is not None:
        w = cm.wedge_tex_coord_matrix().reshape(-1, 3, 2)[ok]
        w[..., 0] -= shift[birth]
        w = w + lo
        w[(w < lo - 0.25 * span).any(2)] = np.nan  # the corners that had no UVs
        new_uv = w.astype(np.float32)
    part = mesh.face_part[birth] if mesh.face_part is not None else None
    out = Mesh(vertices=cm.vertex_matrix()[used], faces=inv.reshape(-1, 3).astype(np.int64), corner_uv=new_uv,
               source=mesh.source, stats=dict(mesh.stats), face_part=part)
    return out, birth
