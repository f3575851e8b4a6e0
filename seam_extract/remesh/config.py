"""The remesh stage's config: the `[remesh]` table of a build spec."""

from __future__ import annotations

import math
from dataclasses import dataclass

from seamgpt.seam_extract.options import from_mapping

BACKENDS = ("ours", "pymeshlab")


@dataclass(frozen=True)
class RemeshConfig:
    """The `[remesh]` table of a build spec: meshes over `max_faces` are decimated to
    `target_faces` (the paper: anything over 20K faces)."""

    max_faces: int = 20_000
    target_faces: int = 20_000
    feature_weight: float = 10.0  # quadric weight of the planes that hold seams/boundaries in place
    max_normal_turn_deg: float = 90.0
    backend: str = "ours"  # "ours" (seams guaranteed) | "pymeshlab" (the `meshlab` extra)

    def __post_init__(self) -> None:
        for name in ("max_faces", "target_faces"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"remesh.{name} must be a positive integer, got {v!r}")
        if self.target_faces > self.max_faces:
            raise ValueError(f"remesh.target_faces ({self.target_faces}) > max_faces ({self.max_faces})")
        if not (math.isfinite(self.feature_weight) and self.feature_weight >= 0):
            raise ValueError(f"remesh.feature_weight must be >= 0, got {self.feature_weight!r}")
        if not 0 < self.max_normal_turn_deg <= 180:
            raise ValueError(f"remesh.max_normal_turn_deg must be in (0, 180], got {self.max_normal_turn_deg!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"remesh.backend must be one of {BACKENDS}, got {self.backend!r}")

    @classmethod
    def from_dict(cls, d: dict | None) -> "RemeshConfig":
        return from_mapping(cls, d, "[remesh]")
