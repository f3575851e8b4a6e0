"""Bounded loaders and glTF extensions (issue 11): hostile files built here, a few hundred
bytes each, are refused with the reason before anything large is allocated."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from gltf_fixtures import gltf_document, write_glb
from seamgpt.seam_extract.io import MeshLoadError, declared_size, load_mesh
from seamgpt.seam_extract.procedural import uv_cube
from seamgpt.seam_extract.seams import seam_stats
from seamgpt.seam_extract.segments import SegmentFileError, read_segments


def _unwelded(mesh):
    key = np.concatenate([mesh.vertices[mesh.faces].reshape(-1, 3), mesh.corner_uv.reshape(-1, 2)], 1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    return uniq[:, :3], inv.reshape(-1, 3), uniq[:, 3:]


def _triangle_doc(index_count: int | None = None, **index_extra):
    """One triangle; its index accessor can be replaced by a hostile one."""
    doc, blob = gltf_document([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    if index_count is not None:
        acc = {"componentType": 5125, "count": index_count, "type": "SCALAR", **index_extra}
        doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]] = acc
    return doc, blob


@pytest.fixture
def no_trimesh(monkeypatch):
    """Fails the test if a loader reaches trimesh (the file should be refused before)."""
    import trimesh

    def boom(*a, **k):
        raise AssertionError("trimesh.load was called: the file was not refused early")

    monkeypatch.setattr(trimesh, "load", boom)


def test_accessor_without_buffer_view_or_sparse_is_refused(tmp_path):
    path = write_glb(tmp_path / "huge_count.glb", *_triangle_doc(1 << 27))
    assert path.stat().st_size < 1024
    with pytest.raises(MeshLoadError, match="neither a bufferView nor sparse"):
        load_mesh(path, max_faces=1 << 30)
    with pytest.raises(MeshLoadError, match="over the limit"):  # the default limit sees it first
        load_mesh(path)


@pytest.mark.parametrize(
    "change,reason",
    [
        ({"byteOffset": -8}, "invalid"),
        ({"count": 4}, "past the end"),
        ({"sparse": {"count": 1, "indices": {"bufferView": 0, "componentType": 5125, "byteOffset": 4096},
                     "values": {"bufferView": 0}}}, "sparse indices run past"),
        ({"sparse": {"count": 9, "indices": {"bufferView": 0, "componentType": 5125},
                     "values": {"bufferView": 0}}}, r"sparse count 9 is not in \[1, 3\]"),
        ({"sparse": {"count": 1, "indices": {"componentType": 5125}, "values": {"bufferView": 0}}}, "without a bufferView"),
    ],
)
def test_accessors_are_bounded_by_their_buffers(tmp_path, change, reason):
    doc, blob = _triangle_doc()
    doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]].update(change)
    with pytest.raises(MeshLoadError, match=reason):
        load_mesh(write_glb(tmp_path / "bad.glb", doc, blob))


def test_face_limit_is_configurable(tmp_path, monkeypatch):
    cube = uv_cube(n=2)
    path = write_glb(tmp_path / "cube.glb", *gltf_document(*_unwelded(cube)))
    assert load_mesh(path).n_faces == cube.n_faces
    with pytest.raises(MeshLoadError, match="over the limit of 10"):
        load_mesh(path, max_faces=10)
    monkeypatch.setenv("SEAMGPT_MAX_FACES", "10")
    with pytest.raises(MeshLoadError, match="over the limit of 10"):
        load_mesh(path)
    monkeypatch.setenv("SEAMGPT_MAX_FACES", "lots")
    with pytest.raises(MeshLoadError, match="SEAMGPT_MAX_FACES"):
        load_mesh(path)


def test_instanced_faces_are_counted_while_flattening(tmp_path):
    """100 faces instanced 10^5 times through 5 levels of shared nodes: 10^7 faces from <2 KB."""
    doc, blob = gltf_document([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.tile([[0, 1, 2]], (100, 1)))
    doc["nodes"] = [{"children": [k + 1] * 10} for k in range(5)] + [{"mesh": 0}]  # 10 children per level
    path = write_glb(tmp_path / "instances.glb", doc, blob)
    assert path.stat().st_size < 2048
    with pytest.raises(MeshLoadError, match="over the limit of 5000000 faces once node instances are counted"):
        load_mesh(path)
    with pytest.raises(MeshLoadError, match="over the limit of 1000 faces once node instances"):
        load_mesh(path, max_faces=1000)


def test_obj_of_ten_million_faces_is_refused_before_reading(tmp_path, no_trimesh):
    path = tmp_path / "many.obj"
    with path.open("wb") as fh:
        fh.write(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n")
        fh.write(b"f 1 2 3\n" * 10_000_000)
    with pytest.raises(MeshLoadError, match="10000000 faces / 3 vertices, over the limit of 5000000 faces"):
        load_mesh(path)


@pytest.mark.parametrize(
    "name,content,faces",
    [
        ("h.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                  b"property float z\nelement face 90000000\nproperty list uchar int vertex_indices\nend_header\n", 90_000_000),
        ("h.off", b"OFF\n# comment\n3 70000000 0\n0 0 0\n", 70_000_000),
        ("h.stl", b"\0" * 80 + struct.pack("<I", 6000) + bytes(50 * 6000), 6000),  # the count matches the size
        ("a.stl", b"solid x\n" + b" facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0\n"
                  b"  endloop\n endfacet\n" * 6000 + b"endsolid x\n", 6000),
    ],
    ids=["ply", "off", "stl-binary", "stl-ascii"],
)
def test_headers_declaring_huge_meshes_are_refused_early(tmp_path, no_trimesh, monkeypatch, name, content, faces):
    path = tmp_path / name
    path.write_bytes(content)
    if faces < 5_000_000:
        monkeypatch.setenv("SEAMGPT_MAX_FACES", "5000")
    assert declared_size(path, path.suffix)[0] == faces
    with pytest.raises(MeshLoadError, match=f"{faces} faces"):
        load_mesh(path)


def test_seam_file_with_a_twenty_digit_index(tmp_path):
    from seamgpt.cli import main

    seams = tmp_path / "s.obj"
    seams.write_text("v 0 0 0\nv 1 0 0\nl 1 12345678901234567890\n")
    with pytest.raises(SegmentFileError, match="too large"):
        read_segments(seams)
    cube = uv_cube(n=1)
    mesh = write_glb(tmp_path / "cube.glb", *gltf_document(*_unwelded(cube)))
    assert main(["infer", str(mesh), "--seams", str(seams), "-o", str(tmp_path / "o.glb"), "--no-previews"]) == 2


@pytest.mark.parametrize("ext", ["EXT_mesh_gpu_instancing", "KHR_meshopt_compression", "ACME_displacement"])
def test_required_geometry_extensions_are_refused_by_name(tmp_path, ext):
    cube = uv_cube(n=1)
    doc, blob = gltf_document(*_unwelded(cube))
    doc["extensionsUsed"] = doc["extensionsRequired"] = [ext]
    with pytest.raises(MeshLoadError, match=f"not supported: {ext}"):
        load_mesh(write_glb(tmp_path / "e.glb", doc, blob))


@pytest.mark.parametrize("ext", ["KHR_texture_basisu", "KHR_materials_emissive_strength", "KHR_texture_transform",
                                 "KHR_mesh_quantization"])
def test_material_and_texture_extensions_are_ignored(tmp_path, ext):
    cube = uv_cube(n=1)
    doc, blob = gltf_document(*_unwelded(cube))
    doc["extensionsUsed"] = doc["extensionsRequired"] = [ext]
    assert load_mesh(write_glb(tmp_path / "e.glb", doc, blob)).n_faces == cube.n_faces


def test_unknown_used_but_not_required_extension_is_read(tmp_path):
    cube = uv_cube(n=1)
    doc, blob = gltf_document(*_unwelded(cube))
    doc["extensionsUsed"] = ["ACME_displacement"]
    assert load_mesh(write_glb(tmp_path / "e.glb", doc, blob)).n_faces == cube.n_faces


def test_meshopt_compressed_glb_reads_like_the_plain_one(tmp_path):
    pytest.importorskip("meshopt")
    cube = uv_cube(n=3)
    p, f, uv = _unwelded(cube)
    plain = load_mesh(write_glb(tmp_path / "plain.glb", *gltf_document(p, f, uv)))
    doc, blob = gltf_document(p, f, uv, meshopt=True)
    assert doc["extensionsRequired"] == ["EXT_meshopt_compression"]
    assert all("EXT_meshopt_compression" in v["extensions"] for v in doc["bufferViews"])
    m = load_mesh(write_glb(tmp_path / "mo.glb", doc, blob))
    def rotated(f):  # the index codec may rotate a triangle's corners (winding kept)
        k = np.argmin(f, 1)
        return f[np.arange(len(f))[:, None], (k[:, None] + np.arange(3)) % 3]

    assert np.array_equal(m.vertices, plain.vertices) and np.array_equal(rotated(m.faces), rotated(plain.faces))
    order = np.lexsort(rotated(m.faces).T[::-1]), np.lexsort(rotated(plain.faces).T[::-1])
    uv_at = lambda mesh: {tuple(mesh.faces[i, c] for c in range(3)): mesh.corner_uv[i] for i in range(mesh.n_faces)}
    a, b = uv_at(m), uv_at(plain)
    assert all(np.array_equal(a[k], b[k]) for k in b if k in a) and len(a) == len(b)
    assert (seam_stats(m).seam_edges, seam_stats(m).islands) == (seam_stats(plain).seam_edges, seam_stats(plain).islands)


def test_meshopt_hostile_views_are_refused(tmp_path):
    pytest.importorskip("meshopt")
    cube = uv_cube(n=1)
    doc, blob = gltf_document(*_unwelded(cube), meshopt=True)
    bad = json.loads(json.dumps(doc))
    bad["bufferViews"][0]["extensions"]["EXT_meshopt_compression"]["count"] = 1 << 28
    with pytest.raises(MeshLoadError, match="over the limit"):
        load_mesh(write_glb(tmp_path / "count.glb", bad, blob))
    bad = json.loads(json.dumps(doc))
    bad["bufferViews"][0]["extensions"]["EXT_meshopt_compression"]["byteLength"] = 1 << 20
    with pytest.raises(MeshLoadError, match="past the end of its buffer"):
        load_mesh(write_glb(tmp_path / "len.glb", bad, blob))
    garbage = bytearray(blob)
    garbage[: len(garbage) // 2] = bytes(len(garbage) // 2)
    with pytest.raises(MeshLoadError, match="decoding failed"):
        load_mesh(write_glb(tmp_path / "garbage.glb", doc, bytes(garbage)))


def test_draco_attribute_ids_are_honoured(tmp_path):
    pytest.importorskip("DracoPy")
    import DracoPy

    cube = uv_cube(n=2)
    p, f, uv = _unwelded(cube)
    doc, blob = gltf_document(p, f, uv, draco=True)
    ids = doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["attributes"]
    view = doc["bufferViews"][doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["bufferView"]]
    dm = DracoPy.decode(blob[view["byteOffset"]: view["byteOffset"] + view["byteLength"]])
    kinds = {a["unique_id"]: a["attribute_type"] for a in dm.attributes}
    assert kinds[ids["POSITION"]] == 0 and kinds[ids["TEXCOORD_0"]] == 3  # the fixture conforms
    good = load_mesh(write_glb(tmp_path / "ok.glb", doc, blob))
    assert seam_stats(good).islands == 1 and np.allclose(np.sort(good.vertices, 0), np.sort(cube.vertices, 0), atol=1e-5)
    swapped = json.loads(json.dumps(doc))
    swapped["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["attributes"] = {
        "POSITION": ids["TEXCOORD_0"], "TEXCOORD_0": ids["POSITION"]}
    with pytest.raises(MeshLoadError, match="POSITION .*has 2 components, expected 3"):
        load_mesh(write_glb(tmp_path / "swapped.glb", swapped, blob))
    missing = json.loads(json.dumps(doc))
    missing["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["attributes"]["TEXCOORD_0"] = 7
    with pytest.raises(MeshLoadError, match="Draco attribute 7"):
        load_mesh(write_glb(tmp_path / "missing.glb", missing, blob))


def test_accessor_types_are_the_ones_the_spec_requires(tmp_path):
    doc, blob = _triangle_doc()
    doc["accessors"][0]["type"] = "MAT4"  # 16 floats per "position": a 5x larger allocation
    with pytest.raises(MeshLoadError, match="POSITION accessor 0 has type 'MAT4', not VEC3"):
        load_mesh(write_glb(tmp_path / "mat4.glb", doc, blob))


def test_draco_data_larger_than_its_accessors_is_refused(tmp_path):
    pytest.importorskip("DracoPy")
    cube = uv_cube(n=2)
    doc, blob = gltf_document(*_unwelded(cube), draco=True)
    doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]]["count"] = 3
    with pytest.raises(MeshLoadError, match="more than the accessors declare"):
        load_mesh(write_glb(tmp_path / "d.glb", doc, blob))


def test_external_buffer_over_the_size_limit_is_not_read(tmp_path, monkeypatch):
    import seamgpt.seam_extract.gltf as G
    from gltf_fixtures import write_gltf

    doc, blob = _triangle_doc()
    path = write_gltf(tmp_path / "m.gltf", doc, blob, "m.bin")
    assert load_mesh(path).n_faces == 1
    monkeypatch.setattr(G, "MAX_BUFFER_BYTES", 16)
    with pytest.raises(MeshLoadError, match="'m.bin' is \\d+ bytes, over the 16-byte limit"):
        load_mesh(path)


def test_obj_polygon_of_millions_of_corners_is_counted_as_its_triangles(tmp_path, no_trimesh):
    path = tmp_path / "poly.obj"
    path.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf " + b"1 2 3 " * 2_000_000 + b"\n")  # one 'f' line, 12 MB
    assert declared_size(path, ".obj", 5_000_000) == (5_999_998, 3)
    with pytest.raises(MeshLoadError, match="5999998 faces / 3 vertices, over the limit of 5000000 faces"):
        load_mesh(path)
    small = tmp_path / "quads.obj"
    small.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\nf 1/1 2/2 3/3\n")
    assert declared_size(small, ".obj", 2) == (3, 4)  # a quad fans into 2 triangles


@pytest.mark.parametrize("where", ["accessor", "bufferView"])
def test_negative_indices_are_refused(tmp_path, where):
    doc, blob = _triangle_doc()
    prim = doc["meshes"][0]["primitives"][0]
    if where == "accessor":
        prim["attributes"]["POSITION"] = -1  # Python would read the last accessor (the indices)
    else:
        doc["accessors"][0]["bufferView"] = -1
    with pytest.raises(MeshLoadError, match="missing"):
        load_mesh(write_glb(tmp_path / "neg.glb", doc, blob))
