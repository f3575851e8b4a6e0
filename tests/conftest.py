"""Shared test fixtures: the real-mesh folder (skip cleanly without it) and procedural meshes."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# ../shared/meshes beside the repo; $SEAMGPT_SHARED_MESHES for a checkout elsewhere (a worktree)
SHARED_MESHES = Path(os.environ.get("SEAMGPT_SHARED_MESHES") or REPO / ".." / "shared" / "meshes").resolve()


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


@pytest.fixture
def one_torch_thread():
    """Run a test with one torch thread: on 2 cores shared by parallel jobs, tiny ops lose far
    more to thread hand-offs than they gain."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def demo_index(tmp: Path, name: str, n_assets: int, seed: int, tables: str) -> Path:
    """A small indexed build of `n_assets` demo assets (the folder source, in-process, no Ray):
    the spec is `name` and the folder source plus `tables` (its [build] and [splits] TOML)."""
    from seamgpt.pipeline.build import run_build
    from seamgpt.pipeline.demo import make_demo_assets
    from seamgpt.pipeline.index import build_index
    from seamgpt.pipeline.spec import load_spec

    make_demo_assets(tmp / "assets", n_assets, seed=seed)
    spec = tmp / "spec.toml"
    spec.write_text(f"name = '{name}'\n[[sources]]\nkind = 'folder'\nroot = '{tmp / 'assets'}'\n" + tables)
    out = tmp / "out"
    run_build(load_spec(spec), out, use_ray=False, progress=False, log=lambda *a: None)
    build_index(out, log=lambda *a: None)
    return out


def slit_cut(mesh):
    """(E,) bool: a slit along the shortest path between two vertices of the capped cylinder far
    apart (its two rims). Cut along it alone, the cylinder is one disk that flattens stretched
    (uncut, the back end would open it through its cones, flat enough to compete)."""
    import numpy as np
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    e = mesh.topology.edges
    w = np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1)
    g = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(mesh.n_vertices,) * 2).tocsr()
    a = int(np.argmin(mesh.vertices[:, 1]))
    dist, pred = dijkstra(g, directed=False, indices=a, return_predecessors=True)
    v = int(np.argmax(np.where(np.isfinite(dist), dist, -1)))
    pairs = []
    while v != a:
        pairs.append(sorted((int(pred[v]), v)))
        v = int(pred[v])
    cut = np.zeros(len(e), bool)
    cut[np.searchsorted(e[:, 0] * mesh.n_vertices + e[:, 1], [p * mesh.n_vertices + q for p, q in pairs])] = True
    return cut
