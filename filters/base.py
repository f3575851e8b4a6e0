"""Filter result, the closed set of reason codes, and the filter configuration.

    python -c "from seamgpt.filters import run_filters; from seamgpt.seam_extract.procedural import uv_cube; print(run_filters(uv_cube()))"

Every filter is a pure function `f(mesh, cfg, facts) -> FilterResult` (STYLE.md 7): keep or
reject, one reason code from `REASONS`, and the metrics it measured (floats/ints, JSON-able).
`facts` is the `MeshFacts` of the mesh, the quantities several filters share, computed once.
The same codes become counters in the build summary and the `reason` column of reject rows.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property

import numpy as np

from seamgpt.seam_extract.geometry import signed_uv_areas
from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.options import check_keys
from seamgpt.seam_extract.seams import seam_edge_mask, uv_islands

# Reason codes of the filters. The pipeline adds its own stage codes (see pipeline.stages).
OK = "ok"
REASONS = (
    OK,
    "too_few_faces",
    "too_many_faces",
    "degenerate_faces",
    "nonmanifold",
    "no_uv",
    "palette_uv",
    "random_uv",
    "overlapping_uv",
    "scan_like",
)


@dataclass(frozen=True)
class FilterResult:
    keep: bool
    reason: str
    metrics: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.reason not in REASONS:
            raise ValueError(f"unknown filter reason {self.reason!r}; known: {REASONS}")
        if self.keep != (self.reason == OK):
            raise ValueError(f"keep={self.keep} contradicts reason {self.reason!r}")


def _band(name: str, band) -> tuple[float, float]:
    lo, hi = (float(x) for x in band)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or lo > hi:
        raise ValueError(f"filters.{name} must be [lo, hi] with 0 <= lo <= hi, got {band!r}")
    return lo, hi


@dataclass(frozen=True)
class FilterConfig:
    """Thresholds of every filter; the `[filters]` table of a build spec (manifests/SCHEMA.md).

    Fractions are in [0, 1]. A filter listed in `disabled` still measures its metrics but
    never rejects.
    """

    # poor topology
    min_faces: int = 4
    max_faces: int = 2_000_000  # absurd sizes are refused before any remesh work
    max_degenerate_frac: float = 0.25  # dropped degenerate faces / raw faces
    max_nonmanifold_frac: float = 0.02  # edges with > 2 faces / edges
    # missing and palette UVs
    max_missing_uv_frac: float = 0.05  # faces without UVs (NaN corners) / faces
    max_zero_area_uv_frac: float = 0.5  # "palette": UV triangles of zero area / faces
    # overlapping UVs (rasterised coverage in the UV plane, no wrapping of tiling UVs)
    max_overlap_frac: float = 0.05  # texels covered twice by damage (folds, partly overlapping islands) / covered
    max_stacked_frac: float = 1.0  # texels shared by copies stacked on purpose / covered (1: keep them all)
    overlap_resolution: int = 128  # raster cells along the longer side of the UV bbox
    overlap_max_samples: int = 250_000  # candidate (triangle, cell) tests before coarsening
    # random UVs (fragmentation, R band, seam structure)
    max_islands_per_face: float = 0.4
    max_single_tri_island_frac: float = 0.5  # islands of one triangle / islands
    r_band: tuple[float, float] = (0.0, 1.5)
    max_seam_junction_frac: float = 0.6  # seam vertices of seam degree >= 3 / seam vertices
    # scan-like heuristic (dense, uniform triangles with a fragmented auto-atlas or none)
    scan_min_faces: int = 50_000
    scan_max_edge_cv: float = 0.35
    scan_min_islands_per_kface: float = 5.0
    # quality score (feeds the finetune rule): the artists' R band of the paper
    quality_r_band: tuple[float, float] = (0.1, 0.35)
    disabled: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_frac") and not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"filters.{f.name} must be a fraction in [0, 1], got {v!r}")
        for name in ("min_faces", "max_faces", "overlap_resolution", "overlap_max_samples", "scan_min_faces"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"filters.{name} must be a non-negative integer, got {v!r}")
        if self.min_faces > self.max_faces:
            raise ValueError(f"filters.min_faces ({self.min_faces}) > max_faces ({self.max_faces})")
        if not 8 <= self.overlap_resolution <= 8192:
            raise ValueError(f"filters.overlap_resolution must be in [8, 8192], got {self.overlap_resolution}")
        for name in ("max_islands_per_face", "scan_max_edge_cv", "scan_min_islands_per_kface"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"filters.{name} must be a non-negative number, got {v!r}")
        object.__setattr__(self, "r_band", _band("r_band", self.r_band))
        object.__setattr__(self, "quality_r_band", _band("quality_r_band", self.quality_r_band))
        names = {n for n in REASONS if n != OK} | {"topology", "uv"}
        disabled = tuple(self.disabled)
        unknown = sorted(set(disabled) - names)
        if unknown:
            raise ValueError(f"filters.disabled: unknown filter(s) {unknown}; known: {sorted(names)}")
        object.__setattr__(self, "disabled", disabled)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["r_band"] = list(self.r_band)
        d["quality_r_band"] = list(self.quality_r_band)
        d["disabled"] = list(self.disabled)
        return d

    @classmethod
    def from_dict(cls, d: dict | None) -> "FilterConfig":
        d = dict(d or {})
        check_keys(d, (f.name for f in fields(cls)), "[filters]")
        for k in ("r_band", "quality_r_band", "disabled"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


@dataclass(eq=False)
class MeshFacts:
    """Per-mesh quantities several filters share, computed once and lazily."""

    mesh: Mesh

    @cached_property
    def uv_valid(self) -> np.ndarray:
        """(F,) bool: faces whose three corner UVs are finite."""
        if self.mesh.corner_uv is None:
            return np.zeros(self.mesh.n_faces, dtype=bool)
        return np.isfinite(self.mesh.corner_uv).all(axis=(1, 2))

    @cached_property
    def uv_signed_area(self) -> np.ndarray:
        """(F,) float64 signed UV area (NaN where UVs are missing)."""
        if self.mesh.corner_uv is None:
            return np.full(self.mesh.n_faces, np.nan)
        return signed_uv_areas(self.mesh.corner_uv)

    @cached_property
    def uv_zero_area(self) -> np.ndarray:
        """(F,) bool: valid-UV faces whose UV triangle has (numerically) zero area."""
        area = np.abs(self.uv_signed_area)
        valid = self.uv_valid
        if not valid.any():
            return np.zeros(self.mesh.n_faces, dtype=bool)
        uv = self.mesh.corner_uv[valid].reshape(-1, 2).astype(np.float64)
        span = float(np.max(uv.max(0) - uv.min(0)))
        # relative to the UV extent: a palette texel is a point or a line at any scale
        eps = 1e-12 + 1e-10 * span * span
        return valid & ~(area > eps)

    @cached_property
    def seam_mask(self) -> np.ndarray:
        return seam_edge_mask(self.mesh)

    @cached_property
    def islands(self) -> np.ndarray:
        return uv_islands(self.mesh)

    @cached_property
    def n_islands(self) -> int:
        return int(self.islands.max() + 1) if len(self.islands) else 0


def is_disabled(cfg: FilterConfig, reason: str, group: str) -> bool:
    """Whether `cfg.disabled` names the reason or its filter group ("topology", "uv", ...):
    the filter then measures but never rejects."""
    return reason in cfg.disabled or group in cfg.disabled
