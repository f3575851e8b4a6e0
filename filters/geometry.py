"""Geometry filters: poor topology (face-count bounds, degenerate and non-manifold fractions)
and a scan-like heuristic.

    python -m pytest tests/test_filters.py -q
"""

from __future__ import annotations

import numpy as np

from seamgpt.filters.base import OK, FilterConfig, FilterResult, MeshFacts, is_disabled
from seamgpt.seam_extract.mesh import Mesh


def poor_topology(mesh: Mesh, cfg: FilterConfig, facts: MeshFacts | None = None) -> FilterResult:
    """Reject meshes outside the face-count bounds or with too many degenerate (dropped at load)
    or non-manifold faces."""
    n_f = mesh.n_faces
    dropped = int(mesh.stats.get("degenerate_faces", 0) or 0)
    topo = mesh.topology
    n_e = len(topo.edges)
    m = {
        "n_faces": n_f,
        "n_vertices": mesh.n_vertices,
        "degenerate_frac": dropped / (n_f + dropped) if (n_f + dropped) else 0.0,
        "nonmanifold_edge_frac": float(topo.nonmanifold.sum() / n_e) if n_e else 0.0,
        "boundary_edge_frac": float(topo.boundary.sum() / n_e) if n_e else 0.0,
    }
    checks = (
        ("too_few_faces", n_f < cfg.min_faces),
        ("too_many_faces", n_f > cfg.max_faces),
        ("degenerate_faces", m["degenerate_frac"] > cfg.max_degenerate_frac),
        ("nonmanifold", m["nonmanifold_edge_frac"] > cfg.max_nonmanifold_frac),
    )
    for reason, bad in checks:
        if bad and not is_disabled(cfg, reason, "topology"):
            return FilterResult(False, reason, m)
    return FilterResult(True, OK, m)


def scan_like(mesh: Mesh, cfg: FilterConfig, facts: MeshFacts | None = None) -> FilterResult:
    """Flag scans and photogrammetry: many faces of near-uniform size (marching cubes, isotropic
    remeshing) with no UVs or a fragmented auto-generated atlas (many small charts).

    scan_edge_cv        : std / mean of edge lengths (artist meshes mix long and short edges)
    islands_per_kface   : islands per 1000 faces (auto-atlases of scans have many)
    A mesh is scan-like when it is dense (>= scan_min_faces), uniform (cv <= scan_max_edge_cv)
    and its atlas is missing or fragmented (>= scan_min_islands_per_kface).
    """
    facts = facts or MeshFacts(mesh)
    topo = mesh.topology
    if len(topo.edges):
        d = mesh.vertices[topo.edges[:, 0]] - mesh.vertices[topo.edges[:, 1]]
        length = np.linalg.norm(d, axis=1)
        mean = float(length.mean())
        cv = float(length.std() / mean) if mean > 0 else 0.0
    else:
        cv = 0.0
    per_k = 1000.0 * facts.n_islands / mesh.n_faces if (mesh.n_faces and mesh.has_uv) else 0.0
    dense = mesh.n_faces >= cfg.scan_min_faces
    uniform = cv <= cfg.scan_max_edge_cv
    fragmented = (not mesh.has_uv) or per_k >= cfg.scan_min_islands_per_kface
    score = (float(dense) + float(uniform) + float(fragmented)) / 3.0
    m = {"scan_edge_cv": cv, "islands_per_kface": per_k, "scan_score": score}
    if dense and uniform and fragmented and not is_disabled(cfg, "scan_like", "scan_like"):
        return FilterResult(False, "scan_like", m)
    return FilterResult(True, OK, m)
