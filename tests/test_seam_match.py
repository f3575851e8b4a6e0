"""Seam edge precision/recall against reference seams."""

from __future__ import annotations

import numpy as np

from seamgpt.infer.backend.seam_match import seam_edge_scores
from seamgpt.seam_extract.procedural import uv_torus
from seamgpt.seam_extract.seams import seam_edge_mask


def test_identity_disjoint_and_near_miss():
    m = uv_torus(24, 12)
    ref = seam_edge_mask(m)
    s = seam_edge_scores(m, ref, ref)
    assert (s["precision"], s["recall"], s["f1"], s["f1_1ring"]) == (1.0, 1.0, 1.0, 1.0)
    assert s["matched"] == s["cut_edges"] == s["reference_edges"] == int(ref.sum())
    empty = seam_edge_scores(m, np.zeros_like(ref), ref)
    assert empty["precision"] is None and empty["recall"] == 0.0 and empty["f1"] is None
    # a cut one edge over: every exact match lost, every 1-ring match kept
    topo = m.topology
    ref_v = np.zeros(m.n_vertices, bool)
    ref_v[topo.edges[ref].ravel()] = True
    e = topo.edges
    touch = ref_v[e[:, 0]] ^ ref_v[e[:, 1]]  # edges leaving the seam
    tv = np.zeros(m.n_vertices, bool)
    tv[e[touch].ravel()] = True
    tv &= ~ref_v  # the ring of vertices next to the seam
    shifted = tv[e[:, 0]] & tv[e[:, 1]] & ~ref
    s = seam_edge_scores(m, shifted, ref)
    assert s["matched"] == 0 and s["precision"] == 0.0 and s["recall"] == 0.0
    assert s["precision_1ring"] == 1.0 and s["recall_1ring"] == 1.0
