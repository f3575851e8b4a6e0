"""Build specs: the TOML files of `manifests/` parsed into one validated dataclass.

    python -c "from seamgpt.pipeline.spec import load_spec; print(load_spec('manifests/demo.toml').to_dict())"

The schema is documented in manifests/SCHEMA.md; `BuildSpec.to_dict()` is saved beside every
build as OUT/spec.json, and its hash guards resumption (a rerun into the same OUT with another
spec is refused).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from seamgpt.filters.base import FilterConfig
from seamgpt.seam_extract.options import check_keys, from_mapping
from seamgpt.seam_extract.remesh.config import RemeshConfig

SOURCE_SPEC_KINDS = ("objaverse", "objaverse-xl", "3d-future", "folder", "demo", "manifest")
DEDUP_MODES = ("sha256", "geometry")
HOLDOUT_KEYS = ("asset", "repository")


class SpecError(ValueError):
    """A build spec that cannot be used; the message names the file and the key."""


def sample_columns() -> dict[str, str]:
    """Columns `splits.finetune_where` may use: the shard rows' (pipeline.shards)."""
    from seamgpt.pipeline.expr import column_types
    from seamgpt.pipeline.shards import SAMPLE_SCHEMA

    return column_types(SAMPLE_SCHEMA)


def manifest_columns() -> dict[str, str]:
    """Columns the top-level `where` may use: the manifest's (pipeline.manifest.schema)."""
    from seamgpt.pipeline.expr import column_types
    from seamgpt.pipeline.manifest.schema import MANIFEST_SCHEMA

    return column_types(MANIFEST_SCHEMA)


def check_condition(key: str, text: str, columns: dict[str, str]) -> None:
    from seamgpt.pipeline.expr import ConditionError, parse_condition

    try:
        parse_condition(text, columns)
    except ConditionError as exc:
        raise ValueError(f"{key} {text!r}: {exc}") from None


@dataclass(frozen=True)
class SourceSpec:
    """One `[[sources]]` entry. `root` is resolved relative to the spec file's folder;
    kind "demo" generates `n_assets` procedural assets into OUT/demo_assets (no root)."""

    kind: str
    root: str = ""
    name: str = ""  # the `source` column; defaults to kind
    n_assets: int = 0  # demo only
    seed: int = 0  # demo only
    assemblies: float = 0.0  # demo only: fraction of assets with 1-4 smaller parts stuck on
    annotations: str = ""  # objaverse-xl only: an annotation Parquet read instead of ROOT's own (pipeline.corpus)

    def __post_init__(self) -> None:
        if self.kind not in SOURCE_SPEC_KINDS:
            raise ValueError(f"sources.kind must be one of {SOURCE_SPEC_KINDS}, got {self.kind!r}")
        if self.kind == "demo":
            if not isinstance(self.n_assets, int) or not 1 <= self.n_assets <= 100_000:
                raise ValueError(f"sources.n_assets must be in [1, 100000] for kind 'demo', got {self.n_assets!r}")
            if isinstance(self.assemblies, bool) or not isinstance(self.assemblies, (int, float)) \
                    or not 0.0 <= self.assemblies <= 1.0:
                raise ValueError(f"sources.assemblies must be a fraction in [0, 1], got {self.assemblies!r}")
        elif not self.root:
            raise ValueError(f"sources.root is required for kind {self.kind!r}")
        if self.annotations and self.kind != "objaverse-xl":
            raise ValueError(f"sources.annotations is read for kind 'objaverse-xl' only, not {self.kind!r}")
        if not self.name:
            object.__setattr__(self, "name", self.kind)


@dataclass(frozen=True)
class BuildConfig:
    """The `[build]` table: sharding, parallelism and per-asset isolation."""

    shard_rows: int = 512  # assets per shard (the unit of work, resume and output file)
    row_group_rows: int = 128  # Parquet row group: hundreds of rows for a trainer's random access
    workers: int = 0  # Ray workers (0: one per available CPU)
    asset_timeout_s: float = 300.0  # per asset, load to tokens, in the isolated child
    asset_memory_mb: int = 8192  # address-space limit of the isolated child (0: none)
    max_tokens: int = 0  # reject seam sequences longer than this (0: no limit)
    min_segments: int = 1  # reject meshes with fewer seam segments (nothing to learn)
    max_file_mb: int = 512  # refuse main files larger than this before reading them
    max_file_faces: int = 5_000_000  # refuse files with more faces before reading them (reason face_limit)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "asset_timeout_s":
                if not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= 86400:
                    raise ValueError(f"build.asset_timeout_s must be in (0, 86400], got {v!r}")
                continue
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"build.{f.name} must be a non-negative integer, got {v!r}")
        if not 1 <= self.shard_rows <= 1_000_000:
            raise ValueError(f"build.shard_rows must be in [1, 1000000], got {self.shard_rows}")
        if not 1 <= self.row_group_rows <= self.shard_rows:
            raise ValueError(f"build.row_group_rows must be in [1, shard_rows={self.shard_rows}], got {self.row_group_rows}")
        if self.workers > 1024:
            raise ValueError(f"build.workers must be <= 1024, got {self.workers}")
        if self.max_file_mb < 1:
            raise ValueError("build.max_file_mb must be >= 1")
        if self.max_file_faces < 1:
            raise ValueError("build.max_file_faces must be >= 1")


@dataclass(frozen=True)
class SplitConfig:
    """The `[splits]` table. val/test: a stable hash of asset_id (disjoint from training), or
    with `holdout_by = "repository"` of the asset's repository (a GitHub corpus: one
    repository's meshes are near-copies, so val and test hold out whole repositories; assets
    with no repository fall back to their asset_id); pretrain: every other accepted asset;
    finetune: those of them passing `finetune_where`, one boolean expression over the `samples`
    columns (pipeline.expr: parsed, checked, compiled with parameters)."""

    val_fraction: float = 0.02
    test_fraction: float = 0.02
    finetune_where: str = "quality >= 0.6"
    salt: str = "seamgpt-split-v1"
    holdout_by: str = "asset"
    # a repository holding more than this share of the accepted assets is never held out: one
    # giant repository drawn into test would both starve training and make the test set its own
    holdout_max_share: float = 1.0

    def __post_init__(self) -> None:
        for name in ("val_fraction", "test_fraction"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not 0.0 <= v < 1.0:
                raise ValueError(f"splits.{name} must be in [0, 1), got {v!r}")
        if self.val_fraction + self.test_fraction >= 1.0:
            raise ValueError("splits.val_fraction + test_fraction must be < 1")
        if not isinstance(self.finetune_where, str) or not self.finetune_where.strip():
            raise ValueError("splits.finetune_where must be a non-empty boolean expression over the samples columns")
        check_condition("splits.finetune_where", self.finetune_where, sample_columns())
        if isinstance(self.holdout_max_share, bool) or not isinstance(self.holdout_max_share, (int, float)) \
                or not 0.0 < self.holdout_max_share <= 1.0:
            raise ValueError(f"splits.holdout_max_share must be in (0, 1], got {self.holdout_max_share!r}")
        if self.holdout_by not in HOLDOUT_KEYS:
            raise ValueError(f"splits.holdout_by must be one of {HOLDOUT_KEYS}, got {self.holdout_by!r}")


@dataclass(frozen=True)
class BuildSpec:
    name: str
    sources: tuple[SourceSpec, ...]
    filters: FilterConfig = field(default_factory=FilterConfig)
    remesh: RemeshConfig = field(default_factory=RemeshConfig)
    build: BuildConfig = field(default_factory=BuildConfig)
    splits: SplitConfig = field(default_factory=SplitConfig)
    where: str = ""  # a condition over the manifest columns: only matching assets are built
    # "sha256": byte-identical files collapse; "geometry": also the same model in another file
    # (format, Draco, vertex order, pose, scale: pipeline.dedup), at the cost of one load per asset
    dedup: str = "sha256"
    spec_path: str = ""  # where it was read from (not part of the hash)

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c in "-_." for c in self.name):
            raise ValueError(f"name must be non-empty [A-Za-z0-9-_.], got {self.name!r}")
        if not self.sources:
            raise ValueError("at least one [[sources]] entry is needed")
        if not isinstance(self.where, str):
            raise ValueError(f"where must be a string (a condition over the manifest columns), got {self.where!r}")
        if self.where.strip():
            check_condition("where", self.where, manifest_columns())
        if self.dedup not in DEDUP_MODES:
            raise ValueError(f"dedup must be one of {DEDUP_MODES}, got {self.dedup!r}")

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            # keys at their default are left out, so specs written before them keep their hash
            "sources": [{k: v for k, v in asdict(s).items() if not (k == "annotations" and not v)} for s in self.sources],
            "filters": self.filters.to_dict(),
            # the default backend is left out, so specs written before it existed keep their hash
            "remesh": {k: v for k, v in asdict(self.remesh).items() if not (k == "backend" and v == "ours")},
            # max_file_faces at its default is left out, so specs written before it keep their hash
            "build": {k: v for k, v in asdict(self.build).items() if not (k == "max_file_faces" and v == BuildConfig.max_file_faces)},
            "splits": asdict(self.splits),
        }
        if self.where.strip():
            d["where"] = self.where  # only when set: specs without it keep their hash
        if self.dedup != "sha256":
            d["dedup"] = self.dedup
        if self.splits.holdout_by == "asset":
            d["splits"].pop("holdout_by")
        if self.splits.holdout_max_share == 1.0:
            d["splits"].pop("holdout_max_share")
        return d

    @property
    def content_hash(self) -> str:
        """Hash of everything that changes shard contents (not workers, timeouts or splits)."""
        d = self.to_dict()
        for k in ("workers", "asset_timeout_s", "asset_memory_mb"):
            d["build"].pop(k)
        d.pop("splits")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, d: dict, base_dir: Path | None = None, spec_path: str = "") -> "BuildSpec":
        d = dict(d)
        check_keys(d, ("name", "sources", "filters", "remesh", "build", "splits", "where", "dedup"), "build spec (top level)")
        srcs = []
        for i, s in enumerate(d.get("sources") or []):
            if not isinstance(s, dict):
                raise ValueError(f"sources[{i}] must be a table")
            check_keys(s, (f.name for f in fields(SourceSpec)), f"sources[{i}]")
            s = dict(s)
            for key in ("root", "annotations"):
                if s.get(key) and base_dir is not None and not os.path.isabs(os.path.expanduser(s[key])):
                    s[key] = str((base_dir / s[key]).resolve())
            srcs.append(SourceSpec(**s))

        def table(key, klass):
            t = d.get(key) or {}
            if not isinstance(t, dict):
                raise ValueError(f"[{key}] must be a table")
            return from_mapping(klass, t, f"[{key}]")

        return cls(
            name=str(d.get("name") or "build"),
            sources=tuple(srcs),
            filters=FilterConfig.from_dict(d.get("filters")),
            remesh=RemeshConfig.from_dict(d.get("remesh")),
            build=table("build", BuildConfig),
            splits=table("splits", SplitConfig),
            where=d.get("where", ""),
            dedup=d.get("dedup", "sha256"),
            spec_path=spec_path,
        )


def load_spec(path: str | Path) -> BuildSpec:
    """Read and validate a TOML build spec; errors name the file and the reason."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: unreadable ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: invalid TOML ({exc})") from None
    try:
        return BuildSpec.from_dict(raw, base_dir=path.resolve().parent, spec_path=str(path.resolve()))
    except (TypeError, ValueError) as exc:
        raise SpecError(f"{path}: {exc}") from None


def default_spec_for_manifest(manifest_path: str | Path) -> BuildSpec:
    """The spec a bare manifest Parquet builds with: default thresholds, one 'manifest' source."""
    p = Path(manifest_path).resolve()
    return BuildSpec(name=p.stem.replace(" ", "_") or "manifest", sources=(SourceSpec(kind="manifest", root=str(p)),), spec_path=str(p))
