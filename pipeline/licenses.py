"""Licenses: a source's wording normalised to an SPDX id where it is a known one
(`normalize_license`, for every manifest source), what a normalised license lets a model trained
on the asset do, and licence statements read from the files repositories keep beside their models.

    python -c "from seamgpt.pipeline.licenses import license_terms; print(license_terms('CC-BY-NC-4.0'))"

`license_terms(license)` sorts every license into one of `TERMS`:

    open            redistribution and derivatives allowed, commercial use included (CC0, CC-BY,
                    CC-BY-SA, MIT, Apache, BSD, Zlib, ISC, Unlicense, MPL, the GPL family, public
                    domain): usable for weights anyone may ship
    non_commercial  an NC term (CC-BY-NC*): weights trained on it could not be used commercially
    no_derivatives  an ND term (CC-BY-ND*, CC-BY-NC-ND*): a trained model is a derivative
    restricted      terms that forbid redistribution (Sketchfab Standard / Free Standard /
                    Editorial, "all rights reserved", "other")
    unknown         no license stated (null, NOASSERTION) or wording not recognised

The rule a spec states over it (manifests/corpus.toml): `where = "license_terms = 'open'"`.
The manifest carries the column for every source (pipeline.manifest), so the same rule works
for Objaverse 1.0 (whose licenses are by, by-sa, by-nc, ...) as for a repository corpus.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

TERMS = ("open", "non_commercial", "no_derivatives", "restricted", "unknown")

_OPEN_PREFIXES = ("CC0", "CC-BY", "MIT", "Apache", "BSD", "Zlib", "ISC", "Unlicense", "MPL", "GPL", "LGPL",
                  "AGPL", "PublicDomain", "LicenseRef-public-domain", "WTFPL", "BSL-1.0", "0BSD", "OFL")
_RESTRICTED = ("Sketchfab-Standard", "Sketchfab-Free-Standard", "Sketchfab-Editorial", "LicenseRef-Sketchfab-Standard",
               "LicenseRef-Sketchfab-Editorial", "other", "proprietary", "all rights reserved")


def license_terms(license: str | None) -> str:
    """One of TERMS for a normalised license (normalize_license's output)."""
    if license is None:
        return "unknown"
    lic = str(license).strip()
    if not lic or lic.upper() in ("NOASSERTION", "NONE", "UNKNOWN"):
        return "unknown"
    low = lic.lower()
    if any(low == r.lower() for r in _RESTRICTED) or "all rights reserved" in low:
        return "restricted"
    if lic.startswith("CC-BY") or lic.startswith("CC-"):
        parts = lic.split("-")
        if "ND" in parts:
            return "no_derivatives"
        if "NC" in parts:
            return "non_commercial"
        return "open"
    if lic.startswith(_OPEN_PREFIXES):
        return "open"
    return "unknown"


# ---------------------------------------------------------------------------------------------
# normalising what sources write


_CC_WORDS = {"attribution": "by", "by": "by", "sharealike": "sa", "share alike": "sa", "sa": "sa",
             "noncommercial": "nc", "non commercial": "nc", "nc": "nc", "noderivatives": "nd",
             "no derivatives": "nd", "noderivs": "nd", "nd": "nd"}
_EXACT_LICENSES = {
    "cc0": "CC0-1.0", "cc0 1 0": "CC0-1.0", "cc0 1.0": "CC0-1.0", "public domain": "PublicDomain",
    "creative commons public domain dedication": "CC0-1.0", "creative commons zero": "CC0-1.0",
    "mit": "MIT", "mit license": "MIT", "the mit license": "MIT",
    "apache 2 0": "Apache-2.0", "apache license 2 0": "Apache-2.0", "apache 2": "Apache-2.0",
    "bsd": "BSD", "bsd license": "BSD", "bsd 2 clause": "BSD-2-Clause", "bsd 3 clause": "BSD-3-Clause",
    "bsd 2 clause simplified license": "BSD-2-Clause", "bsd 3 clause new or revised license": "BSD-3-Clause",
    "gnu gpl": "GPL", "gpl": "GPL", "gnu general public license v3 0": "GPL-3.0", "gnu general public license v2 0": "GPL-2.0",
    "gnu lesser general public license v3 0": "LGPL-3.0", "gnu lesser general public license v2 1": "LGPL-2.1",
    "gnu lgpl": "LGPL", "lgpl": "LGPL", "gnu affero general public license v3 0": "AGPL-3.0",
    "mozilla public license 2 0": "MPL-2.0", "the unlicense": "Unlicense", "unlicense": "Unlicense",
    "zlib": "Zlib", "zlib license": "Zlib", "isc": "ISC", "isc license": "ISC",
    "standard": "Sketchfab-Standard", "free standard": "Sketchfab-Free-Standard", "editorial": "Sketchfab-Editorial",
    "other": "other", "none": None, "": None, "nan": None,
}


def normalize_license(raw) -> str | None:
    """A license as its SPDX id where the wording is a known one (Sketchfab's `by-nc` ->
    CC-BY-NC-4.0, GitHub's "MIT License" -> MIT); a Creative Commons wording without a version
    ("Creative Commons - Attribution - Share Alike", Thingiverse) -> CC-BY-SA; free text (a
    folder's INVENTORY.csv notes) is kept as given."""
    if raw is None:
        return None
    text = str(raw).strip()
    key = re.sub(r"[^a-z0-9.]+", " ", text.lower()).strip()
    if key in _EXACT_LICENSES:
        return _EXACT_LICENSES[key]
    key_nodot = key.replace(".", " ").strip()
    if key_nodot in _EXACT_LICENSES:
        return _EXACT_LICENSES[key_nodot]
    if len(text) > 64 or "(" in text:
        return text
    words = key_nodot
    cc = words.startswith("creative commons") or words.startswith("cc ") or re.fullmatch(r"(by|by sa|by nc|by nd|by nc sa|by nc nd)( \d( \d)?)?", words)
    if cc:
        body = words.removeprefix("creative commons").removeprefix("cc ").strip()
        version = re.search(r"(\d)(?: (\d))?\s*$", body)
        # Sketchfab's bare codes (by, by-nc, ...) are 4.0; other wordings keep only what they say
        sketchfab_code = not words.startswith(("creative commons", "cc "))
        ver = f"-{version.group(1)}.{version.group(2) or 0}" if version else ("-4.0" if sketchfab_code else "")
        body = re.sub(r"\d", " ", body)
        parts = set()
        for phrase, code in sorted(_CC_WORDS.items(), key=lambda kv: -len(kv[0])):
            if re.search(rf"\b{phrase}\b", body):
                parts.add(code)
                body = re.sub(rf"\b{phrase}\b", " ", body)
        if "by" in parts or parts:
            parts.add("by")
            order = [p for p in ("by", "nc", "nd", "sa") if p in parts]
            if "nd" in order and "sa" in order:
                return text
            return "CC-" + "-".join(p.upper() for p in order) + ver
        if "zero" in words:
            return "CC0-1.0"
    return text


# ---------------------------------------------------------------------------------------------
# what repositories write


def spdx_of_license_text(text: str) -> str | None:
    """The SPDX id of a LICENSE / COPYING file's text, where it is one of the common ones."""
    t = re.sub(r"\s+", " ", text[:20000]).lower()
    if not t.strip():
        return None
    if "creative commons" in t or "creativecommons.org" in t:
        if "cc0" in t or "publicdomain/zero" in t or "public domain dedication" in t:
            return "CC0-1.0"
        m = re.search(r"creativecommons\.org/licenses/([a-z-]+)/(\d\.\d)", t)
        if m:
            return "CC-" + m.group(1).upper() + "-" + m.group(2)
        for words, code in (("attribution-noncommercial-noderivatives", "BY-NC-ND"), ("attribution-noncommercial-sharealike", "BY-NC-SA"),
                            ("attribution-noncommercial", "BY-NC"), ("attribution-noderivatives", "BY-ND"),
                            ("attribution-sharealike", "BY-SA"), ("attribution", "BY")):
            if words in t.replace(" ", "-") or words.replace("-", " ") in t:
                v = re.search(r"\b([1-4]\.0)\b", t)
                return f"CC-{code}-{v.group(1) if v else '4.0'}"
    if "permission is hereby granted, free of charge" in t:
        return "MIT"
    if "apache license" in t and "version 2.0" in t:
        return "Apache-2.0"
    if "redistribution and use in source and binary forms" in t:
        return "BSD-3-Clause" if ("neither the name" in t or "endorse or promote" in t) else "BSD-2-Clause"
    if "this is free and unencumbered software released into the public domain" in t:
        return "Unlicense"
    if "gnu lesser general public license" in t:
        return "LGPL-3.0" if "version 3" in t else "LGPL-2.1"
    if "gnu affero general public license" in t:
        return "AGPL-3.0"
    if "gnu general public license" in t:
        return "GPL-3.0" if "version 3" in t else "GPL-2.0"
    if "mozilla public license" in t and "2.0" in t:
        return "MPL-2.0"
    if "this software is provided 'as-is'" in t and "altered source versions" in t:
        return "Zlib"
    if "permission to use, copy, modify, and/or distribute this software for any purpose" in t:
        return "ISC"
    if "do what the fuck you want" in t:
        return "WTFPL"
    return None


_SKETCHFAB_LICENSE = re.compile(r"license type:\s*(.+?)(?:\s*\(https?://[^)]*\))?\s*$", re.I | re.M)
_SKETCHFAB_FIELD = re.compile(r"^\*\s*(title|source|author):\s*(.+?)\s*$", re.I | re.M)


def parse_sketchfab_license(text: str) -> dict | None:
    """The license.txt Sketchfab puts in every download: {license, author, title, source_url}."""
    m = _SKETCHFAB_LICENSE.search(text)
    if not m or "model license" not in text.lower():
        return None
    raw = m.group(1).strip()
    fields = {k.lower(): v for k, v in _SKETCHFAB_FIELD.findall(text)}
    author = fields.get("author")
    if author:
        author = re.sub(r"\s*\(https?://[^)]*\)\s*$", "", author).strip()
    lic = {"cc-by-4.0": "CC-BY-4.0", "cc-by-sa-4.0": "CC-BY-SA-4.0", "cc-by-nc-4.0": "CC-BY-NC-4.0",
           "cc-by-nd-4.0": "CC-BY-ND-4.0", "cc-by-nc-sa-4.0": "CC-BY-NC-SA-4.0", "cc-by-nc-nd-4.0": "CC-BY-NC-ND-4.0",
           "cc0-1.0": "CC0-1.0", "cc0": "CC0-1.0"}.get(raw.lower())
    if lic is None:
        low = raw.lower()
        lic = ("Sketchfab-Standard" if "standard" in low else "Sketchfab-Editorial" if "editorial" in low
               else "CC0-1.0" if "cc0" in low or "public domain" in low else raw)
    return {"license": lic, "author": author, "title": fields.get("title"), "source_url": fields.get("source")}


def read_small_text(path: Path, limit: int = 262144) -> str | None:
    """A text file of at most `limit` bytes, or None (absent, larger, unreadable)."""
    try:
        if not path.is_file() or path.stat().st_size > limit:
            return None
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None


def model_license_beside(mesh: Path, repo_root: Path) -> dict | None:
    """A per-model licence statement in the mesh's own folder or one of its parents below the
    repository root: a Sketchfab `license.txt`, a glTF-Sample-Models style `metadata.json`
    ({"license": ..., "copyright"/"artist"}), or a `LICENSE*` file of that folder.
    Returns {license (raw), author, title, source_url, file} or None."""
    repo_root = repo_root.resolve()
    folder = mesh.resolve().parent
    while folder != repo_root and repo_root in folder.parents:
        for name in sorted(p.name for p in folder.iterdir() if p.is_file()):
            low = name.lower()
            path = folder / name
            if low in ("license.txt", "licence.txt", "license.md", "license", "licence", "copying", "credits.txt", "readme.txt"):
                text = read_small_text(path)
                if not text:
                    continue
                sk = parse_sketchfab_license(text)
                if sk:
                    return {**sk, "file": path}
                spdx = spdx_of_license_text(text)
                if spdx and low.startswith(("licen", "copying")):
                    return {"license": spdx, "author": None, "title": None, "source_url": None, "file": path}
            elif low == "metadata.json":
                text = read_small_text(path)
                try:
                    doc = json.loads(text) if text else None
                except json.JSONDecodeError:
                    doc = None
                if isinstance(doc, dict) and doc.get("license") is not None:
                    lic = doc["license"]
                    if isinstance(lic, list):  # [{"license": "CC-BY 4.0", "artist": ...}, ...]
                        names = [x.get("license") for x in lic if isinstance(x, dict) and x.get("license")]
                        artists = [x.get("artist") for x in lic if isinstance(x, dict) and x.get("artist")]
                        lic = names[0] if len(set(names)) == 1 else (" AND ".join(sorted(set(names))) if names else None)
                        author = ", ".join(dict.fromkeys(artists)) or None
                    else:
                        author = doc.get("artist") or doc.get("author") or doc.get("copyright")
                    if lic:
                        return {"license": str(lic), "author": author, "title": doc.get("name") or doc.get("title"), "source_url": None, "file": path}
        folder = folder.parent
    return None


def gltf_asset_license(path: Path, limit: int = 16 * 2**20) -> dict | None:
    """The licence a glTF exporter wrote into `asset.extras` (Sketchfab's downloads carry
    {license, author, title, source} there): {license, author, title, source_url} or None.
    Reads at most `limit` bytes of JSON (a .gltf, or a .glb's first chunk)."""
    import struct

    try:
        with open(path, "rb") as fh:
            if path.suffix.lower() == ".glb":
                head = fh.read(20)
                if len(head) < 20 or head[:4] != b"glTF":
                    return None
                n, kind = struct.unpack("<II", head[12:20])
                if kind != 0x4E4F534A or n > limit:
                    return None
                text = fh.read(n)
            else:
                if path.stat().st_size > limit:
                    return None
                text = fh.read()
        doc = json.loads(text)
    except (OSError, ValueError, struct.error):
        return None
    extras = doc.get("asset", {}).get("extras") if isinstance(doc, dict) and isinstance(doc.get("asset"), dict) else None
    if not isinstance(extras, dict) or not isinstance(extras.get("license"), str):
        return None
    raw = re.sub(r"\s*\(https?://[^)]*\)\s*$", "", extras["license"]).strip()
    sk = parse_sketchfab_license(f"Model License:\n* license type:\t{raw}\n")
    author = extras.get("author") if isinstance(extras.get("author"), str) else None
    if author:
        author = re.sub(r"\s*\(https?://[^)]*\)\s*$", "", author).strip()
    return {"license": sk["license"] if sk else raw, "author": author,
            "title": extras.get("title") if isinstance(extras.get("title"), str) else None,
            "source_url": extras.get("source") if isinstance(extras.get("source"), str) else None}
