"""Filters on constructed good and bad UV layouts: invariants, not fixed numbers."""

from __future__ import annotations

import numpy as np
import pytest

from seamgpt.filters import REASONS, FilterConfig, run_filters, uv_overlap_metrics
from seamgpt.filters.geometry import poor_topology, scan_like
from seamgpt.filters.uv import MeshFacts, overlapping_uv, random_uv
from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.procedural import PROCEDURAL, uv_cube, uv_cylinder, uv_sphere, uv_torus

GOOD = [uv_cube(1), uv_cube(3), uv_cylinder(12, 3), uv_cylinder(32, 8), uv_sphere(12, 6), uv_sphere(40, 20), uv_torus(12, 6), uv_torus(48, 16)]


def _copy_beside(m: Mesh, mirror: bool = False) -> Mesh:
    """The mesh plus a second copy beside it that reuses the same UV layout."""
    v2 = m.vertices + np.array([3.0 * m.bbox_diagonal, 0.0, 0.0])
    f2, uv2 = m.faces.copy(), m.corner_uv.copy()
    if mirror:
        v2[:, 2] = -v2[:, 2]
        f2, uv2 = f2[:, ::-1], uv2[:, ::-1]
    return Mesh(np.concatenate([m.vertices, v2]), np.concatenate([m.faces, f2 + m.n_vertices]), np.concatenate([m.corner_uv, uv2]), source="copy")


def _random_atlas(m: Mesh, seed: int = 0) -> Mesh:
    rng = np.random.default_rng(seed)
    n = m.n_faces
    cell = int(np.ceil(np.sqrt(n)))
    slot = rng.permutation(cell * cell)[:n]
    base = np.stack([slot % cell, slot // cell], 1)[:, None, :]
    tri = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.9]])[None] + rng.uniform(-0.05, 0.05, (n, 3, 2))
    return m.with_(corner_uv=((base + tri) / cell).astype(np.float32))


def _quads(offset_u: float) -> Mesh:
    """Two disconnected unit squares in 3D; UV squares [0,1]^2 and [offset_u, offset_u+1] x [0,1]."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    v = np.concatenate([v, v + [5, 0, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    uv = np.concatenate([sq[[0, 1, 2]][None], sq[[0, 2, 3]][None], (sq + [offset_u, 0])[[0, 1, 2]][None], (sq + [offset_u, 0])[[0, 2, 3]][None]])
    return Mesh(v, f, uv.astype(np.float32), source="quads")


@pytest.mark.parametrize("mesh", GOOD, ids=lambda m: m.source)
def test_artist_like_layouts_pass_with_no_overlap(mesh):
    res = run_filters(mesh)
    assert res.keep and res.reason == "ok", (res.reason, res.metrics)
    assert res.metrics["uv_overlap_frac"] == 0.0
    assert 0.0 < res.metrics["quality"] <= 1.0


@pytest.mark.parametrize("mirror", [False, True], ids=["stacked", "mirrored"])
@pytest.mark.parametrize("mesh", [uv_cube(2), uv_sphere(16, 8), uv_cylinder(16, 4)], ids=lambda m: m.source)
def test_copies_stacked_on_purpose_are_kept_and_counted(mesh, mirror):
    base = run_filters(mesh)
    twin = _copy_beside(mesh, mirror)
    res = run_filters(twin)
    # every texel is used twice, but by an exact (or mirrored) copy: not damage
    assert res.keep, (res.reason, res.metrics)
    assert res.metrics["uv_overlap_frac"] > 0.95 and res.metrics["uv_stacked_frac"] > 0.95
    assert res.metrics["uv_damaged_overlap_frac"] == 0.0 and res.metrics["uv_cross_overlap_frac"] == 0.0
    assert res.metrics["stacked_islands"] == base.metrics["islands"]
    assert res.metrics["mirrored_islands"] == (base.metrics["islands"] if mirror else 0)
    assert res.metrics["quality"] < base.metrics["quality"]  # the finetune rule can see them
    # a stricter build may refuse them
    strict = run_filters(twin, FilterConfig(max_stacked_frac=0.0))
    assert not strict.keep and strict.reason == "overlapping_uv"


@pytest.mark.parametrize("shift", [0.15, 0.3])
@pytest.mark.parametrize("mesh", [uv_cube(2), uv_sphere(16, 8)], ids=lambda m: m.source)
def test_partly_overlapping_copy_is_rejected(mesh, shift):
    twin = _copy_beside(mesh)
    uv = twin.corner_uv.copy()
    uv[mesh.n_faces:] += np.float32(shift)  # the copy slides off: unrelated texels now share
    res = run_filters(twin.with_(corner_uv=uv))
    assert not res.keep and res.reason == "overlapping_uv", res.metrics
    assert res.metrics["uv_cross_overlap_frac"] > 0.05 and res.metrics["stacked_islands"] == 0


def test_a_chart_folding_over_itself_is_rejected():
    n = 12  # one chart: a grid whose UVs are its (x, y), slightly bent in 3D
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    verts = np.stack([x.ravel(), y.ravel(), 0.1 * np.sin(3 * x.ravel())], 1)
    i = (np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]).ravel()
    faces = np.concatenate([np.stack([i, i + 1, i + n + 2], 1), np.stack([i, i + n + 2, i + n + 1], 1)])
    mesh = Mesh(verts, faces, verts[faces][..., :2].astype(np.float32), source="grid")
    assert run_filters(mesh, FilterConfig(disabled=("random_uv",))).keep
    uv = mesh.corner_uv.astype(np.float64)
    # fold a third of the chart back over the rest: u -> 2 * u0 - u beyond u0
    u0 = np.quantile(uv[..., 0], 0.66)
    uv[..., 0] = np.where(uv[..., 0] > u0, 2 * u0 - uv[..., 0], uv[..., 0])
    res = run_filters(mesh.with_(corner_uv=uv.astype(np.float32)), FilterConfig(disabled=("random_uv",)))
    assert not res.keep and res.reason == "overlapping_uv", res.metrics
    assert res.metrics["uv_self_overlap_frac"] > 0.05 and res.metrics["uv_cross_overlap_frac"] == 0.0


def test_overlap_is_measured_within_one_texture():
    # two separate parts whose UVs partly overlap: damage if they share a material, none if not
    a, b = uv_cube(2), uv_cube(2)
    shift = np.array([4.0, 0.0, 0.0])
    uv_b = b.corner_uv + np.float32(0.2)
    part = np.repeat([0, 1], a.n_faces).astype(np.int32)
    verts = np.concatenate([a.vertices, b.vertices + shift])
    faces = np.concatenate([a.faces, b.faces + a.n_vertices])
    uv = np.concatenate([a.corner_uv, uv_b])
    for mats, damaged in (([0, 0], True), ([0, 1], False)):
        m = Mesh(verts, faces, uv, source="two-parts", face_part=part, stats={"part_material": mats})
        res = overlapping_uv(m, FilterConfig())
        assert (res.metrics["uv_damaged_overlap_frac"] > 0.05) == damaged, (mats, res.metrics)
        assert res.keep != damaged


def test_gltf_parts_carry_their_material(tmp_path):
    """The glTF reader records each part's material (the texture group of the overlap filter)."""
    import base64
    import json as _json

    from seamgpt.seam_extract.io import load_mesh

    a, b = uv_cube(1), uv_cube(1)
    meshes, views, accessors, blob = [], [], [], b""
    for k, (m, mat) in enumerate(((a, 0), (b, 1))):
        corners = m.faces.reshape(-1)
        pos = (m.vertices[corners] + [3.0 * k, 0, 0]).astype(np.float32)
        uvs = m.corner_uv.reshape(-1, 2).astype(np.float32)
        idx = np.arange(len(pos), dtype=np.uint32)
        ids = []
        for arr, typ, ctype in ((pos, "VEC3", 5126), (uvs, "VEC2", 5126), (idx, "SCALAR", 5125)):
            views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": arr.nbytes})
            acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": len(arr), "type": typ}
            if typ == "VEC3":
                acc["min"], acc["max"] = pos.min(0).tolist(), pos.max(0).tolist()
            accessors.append(acc)
            ids.append(len(accessors) - 1)
            blob += arr.tobytes()
        meshes.append({"primitives": [{"attributes": {"POSITION": ids[0], "TEXCOORD_0": ids[1]}, "indices": ids[2], "material": mat}]})
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
           "nodes": [{"mesh": 0}, {"mesh": 1}], "meshes": meshes, "materials": [{"name": "x"}, {"name": "y"}],
           "accessors": accessors, "bufferViews": views,
           "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}]}
    (tmp_path / "two.gltf").write_text(_json.dumps(doc))
    mesh = load_mesh(tmp_path / "two.gltf")
    from seamgpt.filters import texture_groups

    groups = texture_groups(mesh)
    assert len(np.unique(groups)) == 2 and len(np.unique(groups[mesh.face_part == 0])) == 1


@pytest.mark.parametrize("offset", [0.25, 0.5, 0.75])
def test_overlap_fraction_matches_the_covered_area(offset):
    # overlap area (1 - offset), union (1 + offset): the raster estimate must match the geometry
    m = run_filters(_quads(offset), FilterConfig(min_faces=1, r_band=(0.0, 10.0), max_islands_per_face=1.0, max_single_tri_island_frac=1.0, disabled=("overlapping_uv",))).metrics
    expected = (1 - offset) / (1 + offset)
    assert abs(m["uv_overlap_frac"] - expected) < 0.03
    assert abs(m["uv_cross_overlap_frac"] - expected) < 0.03
    assert abs(m["uv_damaged_overlap_frac"] - expected) < 0.03
    assert m["uv_self_overlap_frac"] == 0.0 and m["stacked_islands"] == 0


def test_overlap_is_invariant_to_uv_similarity_transforms():
    mesh = _copy_beside(uv_sphere(16, 8))
    half = mesh.n_faces // 2
    uv = mesh.corner_uv.astype(np.float64)
    uv[half:] += [0.4, 0.0]  # half-overlapping copy
    ref = uv_overlap_metrics(uv, MeshFacts(mesh.with_(corner_uv=uv.astype(np.float32))).islands)
    c, s = np.cos(0.7), np.sin(0.7)
    moved = (uv @ np.array([[c, -s], [s, c]]).T) * 7.5 + [-3.0, 11.0]
    out = uv_overlap_metrics(moved, MeshFacts(mesh.with_(corner_uv=moved.astype(np.float32))).islands)
    assert 0.05 < ref["uv_overlap_frac"] < 0.95
    assert abs(out["uv_overlap_frac"] - ref["uv_overlap_frac"]) < 0.05


@pytest.mark.parametrize("mesh", [uv_sphere(16, 8), uv_torus(24, 8), uv_cube(3)], ids=lambda m: m.source)
def test_random_per_triangle_atlas_is_rejected_as_random(mesh):
    res = run_filters(_random_atlas(mesh))
    assert not res.keep and res.reason == "random_uv"
    assert res.metrics["islands_per_face"] == 1.0
    assert res.metrics["single_tri_island_frac"] == 1.0
    # the atlas itself does not overlap: the rejection is for fragmentation, not overlap
    direct = overlapping_uv(_random_atlas(mesh), FilterConfig())
    assert direct.keep and direct.metrics["uv_overlap_frac"] == 0.0


def test_quality_orders_clean_above_fragmented_layouts():
    cfg = FilterConfig(disabled=("random_uv",))
    for mesh in (uv_sphere(16, 8), uv_torus(24, 8)):
        good = run_filters(mesh, cfg)
        frag = run_filters(_random_atlas(mesh), cfg)
        assert good.keep and frag.keep  # disabled filters measure but never reject
        assert frag.metrics["quality"] < good.metrics["quality"]


def test_palette_uvs_are_rejected():
    mesh = uv_torus(16, 8)
    texel = np.random.default_rng(1).uniform(0, 1, (mesh.n_faces, 1, 2))
    res = run_filters(mesh.with_(corner_uv=np.repeat(texel, 3, 1).astype(np.float32)))
    assert not res.keep and res.reason == "palette_uv"
    assert res.metrics["uv_zero_area_frac"] == 1.0


def test_missing_uvs_are_rejected():
    mesh = uv_sphere(16, 8)
    assert run_filters(mesh.with_(corner_uv=None)).reason == "no_uv"
    uv = mesh.corner_uv.copy()
    uv[: mesh.n_faces // 3] = np.nan  # a part without UVs
    res = run_filters(mesh.with_(corner_uv=uv))
    assert res.reason == "no_uv" and res.metrics["uv_missing_frac"] > 0.3


def test_poor_topology():
    tri = Mesh(np.eye(3), np.array([[0, 1, 2]]), source="tri")
    assert poor_topology(tri, FilterConfig()).reason == "too_few_faces"
    # three triangles on one edge: non-manifold
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    fin = Mesh(v, np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [2, 3, 4]]), source="fin")
    res = poor_topology(fin, FilterConfig(min_faces=1))
    assert res.reason == "nonmanifold" and res.metrics["nonmanifold_edge_frac"] > 0
    deg = uv_cube(2).with_(stats={"degenerate_faces": 100})
    assert poor_topology(deg, FilterConfig()).reason == "degenerate_faces"
    assert poor_topology(uv_cube(2), FilterConfig(max_faces=10)).reason == "too_many_faces"


def test_scan_like_dense_uniform_meshes():
    trimesh = pytest.importorskip("trimesh")
    ico = trimesh.creation.icosphere(subdivisions=6)  # 81920 near-uniform faces, no UVs
    scan = Mesh(ico.vertices, ico.faces, source="ico")
    res = scan_like(scan, FilterConfig())
    assert not res.keep and res.reason == "scan_like"
    assert run_filters(scan, FilterConfig(disabled=("no_uv",))).reason == "scan_like"
    # the same density with a clean artist layout is not scan-like
    assert scan_like(uv_sphere(256, 160), FilterConfig()).keep


def test_filters_are_pure_and_reasons_closed():
    meshes = GOOD + [_random_atlas(uv_sphere(16, 8)), _copy_beside(uv_cube(2))]
    for m in meshes:
        before = (m.vertices.copy(), m.faces.copy(), m.corner_uv.copy())
        a, b = run_filters(m), run_filters(m)
        assert a == b
        assert a.reason in REASONS
        np.testing.assert_array_equal(before[0], m.vertices)
        np.testing.assert_array_equal(before[2], m.corner_uv)


def test_random_uv_r_band():
    m = uv_cube(2)
    r = random_uv(m, FilterConfig()).metrics["R"]
    assert random_uv(m, FilterConfig(r_band=(0.0, r / 2))).reason == "random_uv"
    assert random_uv(m, FilterConfig(r_band=(r / 2, 2 * r))).keep


@pytest.mark.parametrize(
    "bad",
    [{"max_overlap_frac": 1.5}, {"max_overlap_frac": -0.1}, {"r_band": (1.0, 0.5)}, {"min_faces": 10, "max_faces": 5},
     {"overlap_resolution": 2}, {"disabled": ("nonsense",)}, {"max_islands_per_face": float("nan")}],
)
def test_config_validation(bad):
    with pytest.raises(ValueError):
        FilterConfig(**bad)


def test_config_round_trip_and_unknown_keys():
    cfg = FilterConfig(max_overlap_frac=0.2, r_band=(0.05, 0.9), disabled=("scan_like",))
    assert FilterConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        FilterConfig.from_dict({"max_overlap": 0.1})


@pytest.mark.shared
def test_real_meshes_palette_and_artist(shared_meshes):
    from seamgpt.seam_extract.io import load_mesh

    casual = load_mesh(shared_meshes / "artist/quaternius/modular_men/Casual.glb")
    assert run_filters(casual).reason == "palette_uv"
    spot = load_mesh(shared_meshes / "fam/common3d/spot.obj")
    res = run_filters(spot)
    assert res.keep, res.metrics
    duck = load_mesh(shared_meshes / "artist/trimesh/Duck.glb")  # left/right halves share UVs
    res = run_filters(duck)
    m = res.metrics
    # mirrored halves stacked on purpose: kept, counted, not damage
    assert res.keep, (res.reason, m)
    assert m["uv_overlap_frac"] > 0.5 and m["uv_stacked_frac"] > 0.5 and m["uv_damaged_overlap_frac"] < 0.05
    assert m["mirrored_islands"] > 0 and m["stacked_islands"] >= m["mirrored_islands"]


def test_procedural_registry_covered():
    assert {m.source.split(":")[1].split("(")[0] for m in GOOD} == set(PROCEDURAL)


def test_review_sheet_of_a_build(tmp_path, capsys):
    """`seamgpt data review OUT --reason R`: one card per asset of that reason, UV panels and a view."""
    from seamgpt.pipeline.demo import glb_bytes
    from seamgpt.cli import main

    assets = tmp_path / "assets"
    assets.mkdir()
    base = uv_sphere(16, 8)
    slid = _copy_beside(base)
    uv = slid.corner_uv.copy()
    uv[base.n_faces:] += np.float32(0.3)
    for name, m in (("clean", base), ("twin", _copy_beside(base, mirror=True)), ("slid", slid.with_(corner_uv=uv))):
        (assets / f"{name}.glb").write_bytes(glb_bytes(m.vertices, m.faces, m.corner_uv))
    spec = tmp_path / "s.toml"
    spec.write_text(f"name = 'rv'\n[[sources]]\nkind = 'folder'\nroot = '{assets}'\n")
    out = tmp_path / "out"
    assert main(["data", "build", str(spec), "-o", str(out), "--no-ray", "--workers", "1", "--quiet"]) == 0
    sheet = tmp_path / "sheet.html"
    assert main(["data", "review", str(out), "--reason", "overlapping_uv", "-o", str(sheet)]) == 0
    page = sheet.read_text()
    assert page.count("<div class=card>") == 1 and "slid.glb" in page and "twin.glb" not in page
    assert page.count("data:image/png;base64,") == 2  # the UV layout and the mesh view
    assert main(["data", "review", str(out), "--reason", "accepted", "--order", "uv_stacked_frac", "-o", str(sheet)]) == 0
    page = sheet.read_text()
    assert page.index("twin.glb") < page.index("clean.glb")  # the stacked copy first
    capsys.readouterr()
    assert main(["data", "review", str(out), "--reason", "palette_uv", "-o", str(sheet)]) == 2
    assert "overlapping_uv" in capsys.readouterr().err  # names the reasons the build has
