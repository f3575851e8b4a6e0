"""The ``3d-future`` source: ``<model_id>/raw_model.obj`` (companions: its mtllib and textures)
and ``model_info.json`` (a list of {model_id, super-category, category, style, ...})."""

from __future__ import annotations

import os
from pathlib import Path

from seamgpt.pipeline.manifest.files import _read_json, _tmp_of, allowed_roots, companions_of, inside
from seamgpt.pipeline.manifest.schema import Candidate, ManifestError, missing_row

_FUTURE_FILES = ("raw_model.obj", "normalized_model.obj", "model.mtl", "texture.png", "image.jpg")


def _future_typed(info: dict | None) -> dict:
    if not isinstance(info, dict):
        return {}
    cats = [str(info[k]) for k in ("super-category", "category") if info.get(k)]
    tags = [f"{k}:{info[k]}" for k in ("style", "theme", "material") if info.get(k)]
    return {"categories": cats, "tags": tags}


def scan_3d_future(root: Path, source: str = "3d-future") -> tuple[list[Candidate], list[dict]]:
    root = Path(root)
    roots = allowed_roots(root)
    info_file = next((p for p in (root / "model_info.json", root.parent / "model_info.json") if p.is_file()), None)
    if info_file is None:
        raise ManifestError(f"{root}: no model_info.json here or one folder up (the 3D-FUTURE model list; it ships with 3D-FUTURE-model)")
    items = _read_json(info_file)
    if not isinstance(items, list):
        raise ManifestError(f"{info_file}: expected a JSON list of models")
    info = {str(i.get("model_id")): i for i in items if isinstance(i, dict) and i.get("model_id") is not None}
    folders: dict[str, Path] = {}
    for base in (root, root / "3D-FUTURE-model"):
        if not base.is_dir():
            continue
        for d in sorted(base.iterdir()):
            if d.is_dir() and d.name != "3D-FUTURE-model" and (d.name in info or any((d / f).exists() for f in _FUTURE_FILES)):
                folders.setdefault(d.name, d)
    if not folders and not info:
        raise ManifestError(f"{root}: no <model_id>/raw_model.obj found (not a 3D-FUTURE layout)")
    lic = "3D-FUTURE terms of use (research, non-commercial)"
    out, missing = [], []
    for mid in sorted(set(folders) | set(info)):
        d = folders.get(mid)
        if d is None:
            missing.append(missing_row(source, None, mid, "not_downloaded", f"in {info_file}, no folder {root / mid}"))
            continue
        p = d / "raw_model.obj"
        if not p.is_file():
            cause = "partial_download" if _tmp_of(p) else "not_downloaded"
            missing.append(missing_row(source, None, mid, cause, f"{d}: no raw_model.obj"))
            continue
        if not inside(p, roots):
            missing.append(missing_row(source, None, mid, "outside_root", f"{p} resolves to {os.path.realpath(p)}"))
            continue
        comp = set(companions_of(p, roots))
        tex = d / "texture.png"
        if tex.is_file() and inside(tex, roots):
            comp.add(os.path.abspath(tex))
        # a mesh on disk is data: one without a model_info.json entry is kept, its metadata null
        notes = () if mid in info else ("no_metadata",)
        out.append(Candidate(source, mid, p, lic, tuple(sorted(comp)), info.get(mid), None, _future_typed(info.get(mid)), notes=notes))
    return out, missing
