"""Shared test fixtures: the real-mesh folder (skip cleanly without it) and procedural meshes."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_MESHES = (REPO / ".." / "shared" / "meshes").resolve()


def shared_meshes_or_skip() -> Path:
    if not (SHARED_MESHES / "INVENTORY.csv").is_file():
        pytest.skip(f"real meshes not found at {SHARED_MESHES} (../shared/meshes beside the repo)")
    return SHARED_MESHES


@pytest.fixture
def shared_meshes() -> Path:
    return shared_meshes_or_skip()


def inventory_rows() -> list[dict]:
    """Rows of ../shared/meshes/INVENTORY.csv, or [] when the folder is absent."""
    path = SHARED_MESHES / "INVENTORY.csv"
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))
