"""A corpus of public-repository meshes, written as Objaverse-XL GitHub annotations.

    seamgpt data corpus ~/seamgpt-corpus --repos manifests/corpus/repositories.toml \\
        -o manifests/corpus/github.parquet            (the maintainers' step: repositories -> annotations)
    python -c "import objaverse.xl as x, pandas as pd; \\
        x.download_objects(pd.read_parquet('manifests/corpus/github.parquet'), download_dir='seamgpt_out/corpus', save_repo_format='files')"
    seamgpt data manifest objaverse-xl seamgpt_out/corpus --annotations manifests/corpus/github.parquet -o seamgpt_out/corpus.parquet
    seamgpt data build manifests/corpus.toml -o seamgpt_out/corpus_data   (the same, as a spec)

Objaverse-XL's GitHub source is itself a list of files in public repositories: each row's
`fileIdentifier` is `https://github.com/<org>/<repo>/blob/<commit>/<path>`, with the file's
sha256. The annotations written here have the package's columns (fileIdentifier, source,
license, fileType, sha256, metadata) and what attribution needs (repository, path, commit,
author, title, license_source, license_terms), so `objaverse.xl.download_objects` fetches them
(it clones each repository and checks out the pinned commit) and the XL reader of
pipeline.manifest reads the download unchanged: `ROOT/github/repos/<org>/<repo>/<path>`.

The repositories file (TOML, `[[repository]]` entries) is the curation: which repositories,
at which commit, the license the repository states for its assets, and per-path rules
(first match wins) that override it or exclude files that are not artist meshes (test
primitives, generated scenes). A file's license is, in order: a per-path rule's; a per-model
statement beside the file (Sketchfab's license.txt, a metadata.json, a LICENSE in the
model's folder: pipeline.licenses.model_license_beside) or inside it (a glTF's `asset.extras`
licence, as Sketchfab's exporter writes it); the repository's. Every row says
which in `license_source`. `license_terms` (pipeline.licenses) is the class a spec's rule
selects on; nothing is dropped here for its license.

Reserved for evaluation, never annotated: RESERVED_REPOSITORIES.
"""

from __future__ import annotations

import fnmatch
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa

from seamgpt.pipeline.licenses import gltf_asset_license, license_terms, model_license_beside, normalize_license
from seamgpt.pipeline.manifest.files import sha256_file
from seamgpt.pipeline.manifest.schema import ManifestError
from seamgpt.seam_extract.io import MESH_SUFFIXES

RESERVED_REPOSITORIES = ("playcanvas/engine", "assimp/assimp", "rehg-lab/lowshot-shapebias")

ANNOTATION_SCHEMA = pa.schema(
    [
        # the objaverse package's GitHub annotation columns
        pa.field("fileIdentifier", pa.string(), nullable=False),  # https://github.com/<org>/<repo>/blob/<commit>/<path>
        pa.field("source", pa.string(), nullable=False),  # "github"
        pa.field("license", pa.string()),  # normalised (SPDX id where known)
        pa.field("fileType", pa.string(), nullable=False),  # glb | gltf | obj | ...
        pa.field("sha256", pa.string(), nullable=False),
        pa.field("metadata", pa.string()),  # JSON: the attribution fields below, one object
        # attribution and provenance
        pa.field("repository", pa.string(), nullable=False),  # <org>/<repo>
        pa.field("path", pa.string(), nullable=False),  # path in the repository
        pa.field("commit", pa.string(), nullable=False),
        pa.field("author", pa.string()),
        pa.field("title", pa.string()),
        pa.field("source_url", pa.string()),  # where the model came from, when its licence file says (Sketchfab)
        pa.field("license_source", pa.string(), nullable=False),  # rule:<glob> | file:<path in repo> | repository:<file>
        pa.field("license_terms", pa.string(), nullable=False),  # pipeline.licenses.TERMS
    ]
)


@dataclass(frozen=True)
class PathRule:
    glob: str
    license: str | None = None
    author: str | None = None
    source: str = ""
    exclude: bool = False
    note: str = ""


@dataclass(frozen=True)
class RepositoryEntry:
    repository: str
    commit: str
    license: str | None = None
    license_file: str = ""
    note: str = ""
    paths: tuple[PathRule, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        parts = self.repository.split("/")
        if len(parts) != 2 or not all(parts) or any(p in (".", "..") for p in parts):
            raise ValueError(f"repository must be <org>/<repo>, got {self.repository!r}")
        if len(self.commit) != 40 or any(c not in "0123456789abcdef" for c in self.commit):
            raise ValueError(f"{self.repository}: commit must be a 40-hex commit id, got {self.commit!r}")
        if self.repository.lower() in RESERVED_REPOSITORIES:
            raise ValueError(f"{self.repository} is reserved for evaluation and never part of a training corpus")

    def rule_for(self, path: str) -> PathRule | None:
        for r in self.paths:
            if fnmatch.fnmatch(path, r.glob):
                return r
        return None


def read_repositories(path: str | Path) -> list[RepositoryEntry]:
    """The curated repositories file; errors name the file and the entry."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path}: unreadable repositories file ({exc})") from None
    out, seen = [], set()
    for i, e in enumerate(doc.get("repository", [])):
        try:
            known = {"repository", "commit", "license", "license_file", "note", "paths"}
            unknown = sorted(set(e) - known)
            if unknown:
                raise ValueError(f"unknown key(s) {unknown}")
            rules = []
            for r in e.get("paths", []):
                extra = sorted(set(r) - {"glob", "license", "author", "source", "exclude", "note"})
                if extra:
                    raise ValueError(f"paths: unknown key(s) {extra}")
                rules.append(PathRule(**r))
            entry = RepositoryEntry(**{**{k: v for k, v in e.items() if k != "paths"}, "paths": tuple(rules)})
        except (TypeError, ValueError) as exc:
            raise ManifestError(f"{path}: repository entry {i} ({e.get('repository', '?')}): {exc}") from None
        if entry.repository.lower() in seen:
            raise ManifestError(f"{path}: {entry.repository} is listed twice")
        seen.add(entry.repository.lower())
        out.append(entry)
    return out


def github_identifier(repository: str, commit: str, path: str) -> str:
    return f"https://github.com/{repository}/blob/{commit}/{path}"


def _license_of(entry: RepositoryEntry, rel: str, file: Path, repo_dir: Path) -> tuple[str | None, str, dict]:
    """(raw license, license_source, attribution {author, title, source_url})."""
    rule = entry.rule_for(rel)
    beside = model_license_beside(file, repo_dir)
    if beside is None and file.suffix.lower() in (".gltf", ".glb"):
        extras = gltf_asset_license(file)
        if extras is not None:
            beside = {**extras, "file": file}
    attribution = {"author": None, "title": None, "source_url": None}
    if beside is not None:
        attribution = {k: beside.get(k) for k in attribution}
    if rule is not None and rule.license:
        if rule.author:
            attribution["author"] = rule.author
        return rule.license, f"rule:{rule.glob}", attribution
    if beside is not None:
        return beside["license"], f"file:{beside['file'].resolve().relative_to(repo_dir.resolve()).as_posix()}", attribution
    if rule is not None and rule.author:
        attribution["author"] = rule.author
    return entry.license, f"repository:{entry.license_file or 'stated'}", attribution


def annotate(root: str | Path, entries: list[RepositoryEntry], log=print) -> tuple[pa.Table, dict]:
    """Annotation rows for every mesh file of every listed repository laid out under
    ROOT/github/repos/<org>/<repo>/ (the objaverse package's "files" layout). Returns
    (table sorted by fileIdentifier, counts {repositories, files, excluded, absent})."""
    root = Path(root).expanduser()
    rows, counts = [], {"repositories": 0, "files": 0, "excluded": 0, "absent_repositories": []}
    for entry in entries:
        repo_dir = root / "github" / "repos" / entry.repository
        if not repo_dir.is_dir():
            counts["absent_repositories"].append(entry.repository)
            log(f"warning: {entry.repository}: not laid out under {repo_dir}; skipped")
            continue
        counts["repositories"] += 1
        for file in sorted(p for p in repo_dir.rglob("*") if p.is_file() and p.suffix.lower() in MESH_SUFFIXES):
            if file.is_symlink():
                continue
            rel = file.relative_to(repo_dir).as_posix()
            if any(part.startswith(".git") for part in rel.split("/")):
                continue
            rule = entry.rule_for(rel)
            if rule is not None and rule.exclude:
                counts["excluded"] += 1
                continue
            raw, src, attribution = _license_of(entry, rel, file, repo_dir)
            lic = normalize_license(raw) if raw not in (None, "NOASSERTION") else None
            meta = {"repository": entry.repository, "path": rel, "commit": entry.commit, **attribution,
                    "license_source": src, "license_stated": raw}
            rows.append({
                "fileIdentifier": github_identifier(entry.repository, entry.commit, rel),
                "source": "github",
                "license": lic,
                "fileType": file.suffix.lower().lstrip("."),
                "sha256": sha256_file(file),
                "metadata": json.dumps(meta, sort_keys=True),
                "repository": entry.repository,
                "path": rel,
                "commit": entry.commit,
                **attribution,
                "license_source": src,
                "license_terms": license_terms(lic),
            })
            counts["files"] += 1
    rows.sort(key=lambda r: r["fileIdentifier"])
    return pa.Table.from_pylist(rows, schema=ANNOTATION_SCHEMA), counts


def annotation_summary(table: pa.Table) -> dict:
    """Counts per repository, per license and per license class, for the note and the model card."""
    from collections import Counter

    return {
        "files": table.num_rows,
        "repositories": dict(sorted(Counter(table.column("repository").to_pylist()).items())),
        "licenses": dict(Counter(str(v) for v in table.column("license").to_pylist()).most_common()),
        "license_terms": dict(Counter(table.column("license_terms").to_pylist()).most_common()),
    }
