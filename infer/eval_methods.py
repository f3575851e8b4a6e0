"""The methods of `seamgpt eval` and their runners: the baselines (xatlas alone, Blender Smart UV
Project) and our back end on a given cut. Each runner returns the row fields of one method on
one mesh (`stats`, `charts`, `seam_length`, `seconds`, `folded`) plus what the viewer shows.

    python -c "from seamgpt.infer.eval_methods import run_xatlas; from seamgpt.seam_extract.procedural import uv_sphere; print(run_xatlas(uv_sphere())[0]['stats'])"
"""

from __future__ import annotations

import time

import numpy as np

from seamgpt.infer.backend.cut import chart_labels
from seamgpt.infer.backend.metrics import atlas_metrics, distortion
from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap
from seamgpt.seam_extract.mesh import Mesh

METHODS = ("xatlas", "smartuv", "artist", "auto", "xatlas-seams", "disk-only", "seams", "model")
DEFAULT_METHODS = ("xatlas", "smartuv", "artist", "auto", "xatlas-seams")
# flipped_frac and folded_frac: `infer.backend.metrics.orientation` (flipped: signed UV area <= 0, which
# counts the charts xatlas mirrors as a whole; folded: against the face's own chart); angular,
# area, worst_chart, packing: `infer.backend.metrics.atlas_metrics`
# seam_precision / seam_recall / seam_f1: the atlas's seam edges against the mesh's own (artist)
# seams, edge by edge (`infer.backend.seam_match`); empty where the mesh has no UVs
COLUMNS = ("mesh", "method", "faces", "mean", "median", "p95", "flipped_frac", "charts", "seam_length", "seconds", "folded_frac",
           "angular", "area", "worst_chart", "packing", "seam_precision", "seam_recall", "seam_f1")


def _seam_length(mesh: Mesh, mask: np.ndarray) -> float:
    e = mesh.topology.edges[mask]
    return float(np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1).sum())


def run_xatlas(mesh: Mesh) -> tuple[dict, np.ndarray]:
    """xatlas alone; returns (row fields, its seam mask over mesh.topology.edges)."""
    from seamgpt.infer.sources import xatlas_atlas

    t = time.perf_counter()
    atlas = xatlas_atlas(mesh)
    seconds = time.perf_counter() - t
    idx, uv, seams = atlas["faces"], atlas["uv"], atlas["seams"]
    v = mesh.vertices[atlas["vmap"]]
    corner = uv[idx].astype(np.float32)  # as written
    st = distortion(v, idx, corner)
    chart = chart_labels(mesh.faces, mesh.topology, seams)
    row = dict(stats=st, charts=atlas["charts"], seam_length=_seam_length(mesh, seams), seconds=seconds,
               metrics=atlas_metrics(v, idx, corner, chart),
               corner_uv=uv[idx], chart=chart, seams=seams)  # the last three for the viewer
    return row, seams


def run_ours(mesh: Mesh, cut: np.ndarray, config: UnwrapConfig, seconds_before: float = 0.0,
             given: np.ndarray | None = None) -> dict:
    t = time.perf_counter()
    r = unwrap(mesh, cut, config, given=given)
    return ours_row(r, seconds_before + time.perf_counter() - t)


def ours_row(r, seconds: float) -> dict:
    """The row fields of one of our atlases (an UnwrapResult) that took `seconds`."""
    return dict(
        stats=distortion(r.vertices, r.faces, r.corner_uv), charts=r.n_charts, seam_length=r.seam_length,
        seconds=seconds, metrics=r.metrics,
        result=r,  # for the viewer
    )


def run_smartuv(mesh: Mesh) -> dict:
    from seamgpt.infer.backend.blender import smart_uv_project

    t = time.perf_counter()
    corner_uv = smart_uv_project(mesh.vertices, mesh.faces)
    seconds = time.perf_counter() - t
    m2 = mesh.with_(corner_uv=corner_uv)
    from seamgpt.seam_extract.seams import seam_edge_mask

    seams = seam_edge_mask(m2)
    labels = chart_labels(mesh.faces, mesh.topology, seams)
    return dict(
        stats=distortion(mesh.vertices, mesh.faces, corner_uv), charts=int(labels.max()) + 1,
        seam_length=_seam_length(mesh, seams), seconds=seconds,
        metrics=atlas_metrics(mesh.vertices, mesh.faces, corner_uv, labels),
        corner_uv=corner_uv, chart=labels, seams=seams,  # for the viewer
    )


def has_bpy() -> bool:
    import importlib.util

    return importlib.util.find_spec("bpy") is not None
