"""Filters: pure functions on one mesh returning keep/reject, a reason code and metrics.

    python -c "from seamgpt.filters import run_filters; from seamgpt.seam_extract.procedural import uv_cube; print(run_filters(uv_cube()))"
    python -m pytest tests/test_filters.py -q

`run_filters(mesh, cfg)` runs them in a fixed order (cheap first, so the reason of a reject is
the first failing check), merges their metrics, and adds the quality score that feeds the
finetune rule of a build spec.
"""

from __future__ import annotations

import math

from seamgpt.filters.base import OK, REASONS, FilterConfig, FilterResult
from seamgpt.filters.geometry import poor_topology, scan_like
from seamgpt.filters.uv import MeshFacts, no_uv, overlapping_uv, palette_uv, random_uv, texture_groups, uv_overlap_metrics

# Order matters: the first failing filter names the reason.
FILTERS = (poor_topology, no_uv, palette_uv, random_uv, overlapping_uv, scan_like)

# The metric columns of a shard row, in schema order (pipeline.shards uses this list).
METRIC_COLUMNS = (
    "degenerate_frac",
    "nonmanifold_edge_frac",
    "boundary_edge_frac",
    "uv_missing_frac",
    "uv_zero_area_frac",
    "uv_outside_unit_frac",
    "islands_per_face",
    "single_tri_island_frac",
    "seam_junction_frac",
    "seam_dihedral_ratio",
    "uv_overlap_frac",
    "uv_damaged_overlap_frac",
    "uv_cross_overlap_frac",
    "uv_self_overlap_frac",
    "uv_stacked_frac",
    "stacked_islands",
    "mirrored_islands",
    "scan_edge_cv",
    "scan_score",
)


def quality_score(metrics: dict, cfg: FilterConfig) -> float:
    """Quality in [0, 1] of an accepted asset: 1 for a clean artist-like atlas.

    The product of soft penalties: UV overlap, R outside the artists' band (the paper's
    [0.1, 0.35]), fragmentation (islands per face, single-triangle islands), seam junctions,
    and stacked/mirrored islands. The finetune rule of a spec thresholds it.
    """
    lo, hi = cfg.quality_r_band
    r = float(metrics.get("R", 0.0))
    dist = (lo - r) if r < lo else (r - hi) if r > hi else 0.0
    width = max(hi - lo, 1e-6)
    terms = [
        1.0 - min(1.0, metrics.get("uv_damaged_overlap_frac", metrics.get("uv_overlap_frac", 0.0)) / max(cfg.max_overlap_frac, 1e-6)) * 0.8,
        math.exp(-dist / width),
        1.0 - min(1.0, metrics.get("islands_per_face", 0.0) / max(cfg.max_islands_per_face, 1e-6)),
        1.0 - metrics.get("single_tri_island_frac", 0.0),
        1.0 - 0.5 * metrics.get("seam_junction_frac", 0.0),
        1.0 - 0.5 * min(1.0, metrics.get("stacked_islands", 0) / max(1, metrics.get("islands", 1))),
    ]
    q = 1.0
    for t in terms:
        q *= min(1.0, max(0.0, t))
    return float(q)


def run_filters(mesh, cfg: FilterConfig | None = None) -> FilterResult:
    """All filters in order; the first reject wins. Metrics of every filter that ran are kept;
    accepted meshes also get `quality`."""
    cfg = cfg or FilterConfig()
    facts = MeshFacts(mesh)
    metrics: dict = {}
    for f in FILTERS:
        res = f(mesh, cfg, facts)
        metrics.update(res.metrics)
        if not res.keep:
            return FilterResult(False, res.reason, metrics)
    metrics["quality"] = quality_score(metrics, cfg)
    return FilterResult(True, OK, metrics)


__all__ = [
    "FILTERS",
    "METRIC_COLUMNS",
    "OK",
    "REASONS",
    "FilterConfig",
    "FilterResult",
    "MeshFacts",
    "no_uv",
    "overlapping_uv",
    "palette_uv",
    "poor_topology",
    "quality_score",
    "random_uv",
    "run_filters",
    "scan_like",
    "texture_groups",
    "uv_overlap_metrics",
]
