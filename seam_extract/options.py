"""The one check of option mappings against the dataclass they configure: an unknown key is
refused by name, with the known ones listed (a misspelt TOML key, `--set` field or keyword
otherwise silently does nothing).

    python -c "from seamgpt.seam_extract.options import from_mapping; from seamgpt.seam_extract.remesh import RemeshConfig; from_mapping(RemeshConfig, {'max_face': 1}, '[remesh]')"
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import fields


def check_keys(mapping: Mapping, known: Iterable[str], where: str, *, error: type[Exception] = ValueError,
               noun: str = "key") -> None:
    """Raise `error` naming `where`, the unknown keys of `mapping` and the known ones, if any key is unknown."""
    known = sorted(known)
    bad = sorted(set(mapping) - set(known))
    if bad:
        raise error(f"{where}: unknown {noun}{'s' if len(bad) > 1 else ''} {', '.join(map(str, bad))}; "
                    f"the known {noun}s are {', '.join(known)}")


def from_mapping(cls, mapping: Mapping | None, where: str, *, error: type[Exception] = ValueError, noun: str = "key"):
    """`cls(**mapping)` for a dataclass `cls`, every key checked against its fields first."""
    mapping = dict(mapping or {})
    check_keys(mapping, (f.name for f in fields(cls)), where, error=error, noun=noun)
    return cls(**mapping)
