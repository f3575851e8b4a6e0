"""The ``folder`` source: every mesh file (.glb .gltf .obj .ply .off .stl) under ROOT; glTF
buffers/images and OBJ mtllib are companions; an ``INVENTORY.csv`` at ROOT with ``path`` and
``license`` columns supplies licenses."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from seamgpt.pipeline.licenses import normalize_license
from seamgpt.pipeline.manifest.files import allowed_roots, companions_of, inside
from seamgpt.pipeline.manifest.schema import Candidate, missing_row
from seamgpt.seam_extract.io import MESH_SUFFIXES


def scan_folder(root: Path, source: str = "folder") -> tuple[list[Candidate], list[dict]]:
    root = Path(root)
    roots = allowed_roots(root)
    licenses: dict[str, str] = {}
    inv = root / "INVENTORY.csv"
    if inv.is_file():
        with inv.open(newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                if row.get("path"):
                    licenses[row["path"]] = row.get("license") or None
    out, missing = [], []
    for p in sorted(root.rglob("*")):
        if p.suffix.lower() not in MESH_SUFFIXES:
            continue
        rel = p.relative_to(root).as_posix()
        if not inside(p, roots):
            if p.is_file() or p.is_symlink():
                missing.append(missing_row(source, None, rel, "outside_root", f"{p} resolves to {os.path.realpath(p)}, outside {root}"))
            continue
        if p.is_file():
            out.append(Candidate(source, rel, p, normalize_license(licenses.get(rel)), companions_of(p, roots)))
    return out, missing
