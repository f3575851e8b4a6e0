"""Every inventoried mesh with UVs loads, and its island count matches the inventory.

The inventory was computed independently: positions merged, faces joined across an edge only
where both endpoints agree in position and UV, per input geometry, degenerate faces kept.
"""

from __future__ import annotations

import pytest

from conftest import SHARED_MESHES, inventory_rows, shared_meshes_or_skip
from seamgpt.seam_extract.io import MeshLoadError, load_mesh
from seamgpt.seam_extract.seams import seam_stats

# Files whose inventory count we do not reproduce, each with the reason we believe ours.
KNOWN_DEVIATIONS = {
    # TEXCOORD_0 without a material: trimesh (which the inventory used) drops such UVs, so the
    # inventory saw one geometric component; the file has 191 real UV islands.
    "artist/raylib/old_car_new.glb": "uv without material",
    # 14 islands that differ from their neighbours only in float noise in the UVs (they merge
    # at 4 decimals); exact comparison keeps them apart.
    "artist/bevy/PalmTree/PalmTree.gltf": "uv float noise",
    # one island short of ours; the difference is a single edge whose UVs differ in the last bit.
    "artist/quaternius/buildings_pack_3/2Story_Center_Mat.glb": "uv float noise",
}

UV_ROWS = [r for r in inventory_rows() if r["has_uv"] == "True"]


@pytest.mark.shared
@pytest.mark.parametrize("row", UV_ROWS or [None], ids=[r["path"] for r in UV_ROWS] or ["absent"])
def test_inventory_island_counts(row):
    shared_meshes_or_skip()
    if row is None:
        pytest.skip("inventory absent")
    path = SHARED_MESHES / row["path"]
    mesh = load_mesh(path, drop_degenerate=False)
    stats = seam_stats(mesh, chains=False)
    assert mesh.has_uv
    if row["path"] in KNOWN_DEVIATIONS:
        assert stats.islands != int(row["n_uv_islands"]), "deviation gone: remove it from the list"
        return
    assert stats.islands == int(row["n_uv_islands"])
    # the default load drops exactly the degenerate faces it counts
    dropped = load_mesh(path)
    assert dropped.n_faces == mesh.n_faces - mesh.stats["degenerate_faces"]


@pytest.mark.shared
def test_spot_has_13_islands(shared_meshes):
    s = seam_stats(load_mesh(shared_meshes / "fam/common3d/spot.obj"))
    assert s.islands == 13 and s.boundary_edges == 0


@pytest.mark.shared
def test_every_inventoried_file_loads_or_fails_clearly():
    shared_meshes_or_skip()
    for row in inventory_rows():
        path = SHARED_MESHES / row["path"]
        if path.stat().st_size > 3_000_000:
            continue  # the large scans are covered by the benchmark, not the test suite
        try:
            m = load_mesh(path)
        except MeshLoadError as exc:
            assert str(path) in str(exc)
            continue
        assert m.n_faces > 0
        if row["has_uv"] == "True":
            # (the converse does not hold: glTF UVs on primitives without a material, which
            # trimesh drops, are read here)
            assert m.has_uv
