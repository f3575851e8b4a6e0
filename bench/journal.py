"""A long benchmark's finished records, one JSON line each, appended as each one finishes.

A run that dies (a crash in native code, a killed job, a full disk) loses no finished mesh:
rerun it with `--resume` and the records already in the journal are kept, not run again. A
torn last line (the write the crash cut short) is skipped. The journal sits beside the run's
JSON (`OUT.partial.jsonl` for `OUT.json`); without `--resume` a run starts it afresh.

    from journal import Journal
    j = Journal(Path("bench/results/run.json"), resume=True)
    for name in meshes:
        if (rec := j.get(name)) is None:
            rec = j.add(name, measure(name))
"""

from __future__ import annotations

import json
from pathlib import Path


class Journal:
    def __init__(self, out: Path | None, resume: bool = False):
        """`out` the run's JSON (None: no journal, every record run and kept in memory only)."""
        self.path = None if out is None else Path(out).with_suffix(".partial.jsonl")
        self.done: dict[str, dict] = {}
        if self.path is None:
            return
        if not resume:
            self.path.unlink(missing_ok=True)
        elif self.path.is_file():
            for line in self.path.read_text().splitlines():
                try:
                    r = json.loads(line)
                    self.done[r["key"]] = r["record"]
                except (ValueError, KeyError, TypeError):
                    continue  # a torn last line
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def get(self, key: str) -> dict | None:
        """The finished record of `key`, or None."""
        return self.done.get(key)

    def add(self, key: str, record: dict) -> dict:
        """Keep `record` as `key`'s, on disk at once; returns it."""
        self.done[key] = record
        if self.path is not None:
            with self.path.open("a") as fh:
                fh.write(json.dumps({"key": key, "record": record}, default=float) + "\n")
        return record
