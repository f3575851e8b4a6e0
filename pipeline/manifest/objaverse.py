"""The ``objaverse`` source: Objaverse 1.0 (``objaverse.load_objects`` writes
``~/.objaverse/hf-objaverse-v1``): ``object-paths.json.gz`` ({uid: "glbs/NNN-NNN/<uid>.glb"}),
the GLBs, ``metadata/NNN-NNN.json.gz`` ({uid: annotation}) and ``lvis-annotations.json.gz``
({category: [uid, ...]}) when present. Objaverse-XL's Sketchfab rows read the same annotations
(`pipeline.manifest.objaverse_xl`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from seamgpt.pipeline.licenses import normalize_license
from seamgpt.pipeline.manifest.files import _read_json_gz, _tmp_of, allowed_roots, inside
from seamgpt.pipeline.manifest.schema import Candidate, ManifestError, missing_row


def _objaverse_typed(m: dict | None) -> dict:
    if not isinstance(m, dict):
        return {}

    def count(k):
        v = m.get(k)
        return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    def names(k):
        v = m.get(k)
        if not isinstance(v, list):
            return None
        out = []
        for x in v:
            n = x.get("name") if isinstance(x, dict) else x
            if isinstance(n, str) and n:
                out.append(n)
        return out

    age = m.get("isAgeRestricted")
    return {
        "face_count": count("faceCount"),
        "vertex_count": count("vertexCount"),
        "animation_count": count("animationCount"),
        "age_restricted": bool(age) if isinstance(age, bool) else None,
        "categories": names("categories"),
        "tags": names("tags"),
    }


@dataclass
class ObjaverseAnnotations:
    """What an Objaverse 1.0 folder says about its objects (the files aside)."""

    paths: dict  # uid -> "glbs/NNN-NNN/<uid>.glb"
    meta: dict  # uid -> annotation
    lvis: dict  # uid -> LVIS category


def read_objaverse_annotations(root: Path, required: bool = True) -> ObjaverseAnnotations | None:
    paths_file = root / "object-paths.json.gz"
    if not paths_file.is_file():
        if required:
            raise ManifestError(f"{paths_file}: missing (not an Objaverse 1.0 layout)")
        paths = None
    else:
        paths = _read_json_gz(paths_file)
        if not isinstance(paths, dict):
            raise ManifestError(f"{paths_file}: expected a JSON object {{uid: path}}")
    meta: dict = {}
    # the package downloads metadata chunks as NNN-NNN.json.gz.tmp, then renames: glob skips partials
    for mf in sorted((root / "metadata").glob("*.json.gz")):
        part = _read_json_gz(mf)
        if isinstance(part, dict):
            meta.update(part)
    lvis: dict = {}
    lf = root / "lvis-annotations.json.gz"
    if lf.is_file():
        cats = _read_json_gz(lf)
        if not isinstance(cats, dict):
            raise ManifestError(f"{lf}: expected a JSON object {{category: [uid, ...]}}")
        for cat, uids in sorted(cats.items()):
            for u in uids or []:
                lvis.setdefault(str(u), str(cat))
    if paths is None and not meta and not lvis:
        return None
    return ObjaverseAnnotations(paths or {}, meta, lvis)


def _objaverse_candidate(source: str, uid: str, path: Path, ann: ObjaverseAnnotations, license_override=None) -> Candidate:
    m = ann.meta.get(uid) if isinstance(ann.meta.get(uid), dict) else None
    lic = m.get("license") if m else None
    typed = _objaverse_typed(m)
    typed["lvis_category"] = ann.lvis.get(uid)
    lic = license_override if license_override is not None else lic
    return Candidate(source, uid, path, normalize_license(lic), (), m, "sketchfab", typed)


def scan_objaverse(root: Path, source: str = "objaverse") -> tuple[list[Candidate], list[dict]]:
    root = Path(root)
    roots = allowed_roots(root)
    ann = read_objaverse_annotations(root)
    out, missing = [], []
    for uid in sorted(ann.paths):
        rel = str(ann.paths[uid])
        p = root / rel
        if not p.is_file():
            cause = "partial_download" if _tmp_of(p) else "not_downloaded"
            missing.append(missing_row(source, "sketchfab", uid, cause, str(p)))
            continue
        if not inside(p, roots):
            missing.append(missing_row(source, "sketchfab", uid, "outside_root", f"{p} resolves to {os.path.realpath(p)}"))
            continue
        out.append(_objaverse_candidate(source, uid, p, ann))
    return out, missing
