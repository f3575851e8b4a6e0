"""How well a cut matches reference seams (the artist's), edge by edge on the mesh.

    python -c "from seamgpt.infer.backend.seam_match import seam_edge_scores; from seamgpt.seam_extract.procedural import uv_torus; \\
from seamgpt.seam_extract.seams import seam_edge_mask; m = uv_torus(); s = seam_edge_mask(m); print(seam_edge_scores(m, s, s))"

Both cuts are boolean masks over `mesh.topology.edges`, so a seam source that was snapped onto
the mesh (the model's, a seam file) is compared where it actually cuts. Reported:

- exact: precision = |cut & ref| / |cut| (of the edges cut, how many the artist cut too),
  recall = |cut & ref| / |ref|, F1 their harmonic mean;
- within one edge (`*_1ring`): an edge counts as matched when both its endpoints lie on, or
  one edge away from, a vertex of the other cut: a seam that runs parallel to the artist's one
  edge over is a near miss, not a miss. The exact figures are the headline.

Open mesh boundaries are never seams (../shared/DESIGN.md), so they are left out of both.
An empty reference (a mesh whose artist UVs form one island) gives recall and F1 of None.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix

from seamgpt.seam_extract.mesh import Mesh


def _f1(p: float | None, r: float | None) -> float | None:
    if p is None or r is None:
        return None
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


def _near(vmask: np.ndarray, adj) -> np.ndarray:
    """(V,) bool: vertices in `vmask` or one edge away from one."""
    return vmask | (adj @ vmask.astype(np.int8) > 0)


def seam_edge_scores(mesh: Mesh, cut: np.ndarray, reference: np.ndarray) -> dict:
    """cut, reference : (E,) bool over mesh.topology.edges -> {precision, recall, f1,
    precision_1ring, recall_1ring, f1_1ring, cut_edges, reference_edges, matched}."""
    topo = mesh.topology
    edges = topo.edges
    interior = topo.face_count >= 2
    cut = np.asarray(cut, bool) & interior
    ref = np.asarray(reference, bool) & interior
    if cut.shape != (len(edges),) or ref.shape != (len(edges),):
        raise ValueError(f"cut and reference must be ({len(edges)},) bool over the mesh's edges")
    n_cut, n_ref = int(cut.sum()), int(ref.sum())
    hit = int((cut & ref).sum())
    p = hit / n_cut if n_cut else None
    r = hit / n_ref if n_ref else None
    nv = mesh.n_vertices
    adj = coo_matrix((np.ones(len(edges), np.int8), (edges[:, 0], edges[:, 1])), shape=(nv, nv)).tocsr()
    adj = adj + adj.T

    def on(mask):
        v = np.zeros(nv, bool)
        v[edges[mask].ravel()] = True
        return _near(v, adj)

    near_ref, near_cut = on(ref), on(cut)
    p1 = float((near_ref[edges[cut, 0]] & near_ref[edges[cut, 1]]).mean()) if n_cut else None
    r1 = float((near_cut[edges[ref, 0]] & near_cut[edges[ref, 1]]).mean()) if n_ref else None
    return {"precision": p, "recall": r, "f1": _f1(p, r), "precision_1ring": p1, "recall_1ring": r1,
            "f1_1ring": _f1(p1, r1), "cut_edges": n_cut, "reference_edges": n_ref, "matched": hit}
