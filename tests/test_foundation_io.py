"""Loading: formats, scenes with transforms, Draco, confined URIs, corrupt files; real meshes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gltf_fixtures import gltf_document, write_glb, write_gltf
from seamgpt.seam_extract.io import MeshLoadError, load_mesh
from seamgpt.seam_extract.procedural import uv_cube, uv_cylinder
from seamgpt.seam_extract.seams import seam_stats


def _unwelded(mesh):
    """UV-split arrays as a file would store them: one vertex per (position, uv) pair."""
    key = np.concatenate([mesh.vertices[mesh.faces].reshape(-1, 3), mesh.corner_uv.reshape(-1, 2)], 1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    return uniq[:, :3], inv.reshape(-1, 3), uniq[:, 3:]


@pytest.mark.parametrize("draco", [False, True])
@pytest.mark.parametrize("material", [False, True])
def test_glb_round_trip_keeps_seams(tmp_path, draco, material):
    cube = uv_cube(n=2)
    p, f, uv = _unwelded(cube)
    path = write_glb(tmp_path / "cube.glb", *gltf_document(p, f, uv, draco=draco, material=material))
    m = load_mesh(path)
    assert m.n_vertices == cube.n_vertices and m.n_faces == cube.n_faces
    s = seam_stats(m)
    assert (s.seam_edges, s.islands) == (14, 1)
    assert np.allclose(np.sort(m.vertices, 0), np.sort(cube.vertices, 0), atol=1e-5)


def test_scene_nodes_apply_transforms(tmp_path):
    cube = uv_cube(n=1)
    p, f, uv = _unwelded(cube)
    nodes = [
        {"children": [1, 2], "translation": [10, 0, 0]},
        {"mesh": 0, "scale": [2, 2, 2]},
        {"mesh": 0, "translation": [0, 5, 0], "rotation": [0, 0, 0.7071068, 0.7071068]},
    ]
    doc, blob = gltf_document(p, f, uv, nodes=nodes)
    doc["scenes"] = [{"nodes": [0]}]
    m = load_mesh(write_glb(tmp_path / "scene.glb", doc, blob))
    assert m.n_faces == 2 * cube.n_faces
    assert m.stats["geometries"] == 2
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    assert np.allclose(lo, [9, -1, -1], atol=1e-5) and np.allclose(hi, [11, 5.5, 1], atol=1e-5)
    assert seam_stats(m).islands == 2  # one per instance


def test_gltf_external_buffer_and_escape_refused(tmp_path):
    cube = uv_cube(n=1)
    p, f, uv = _unwelded(cube)
    doc, blob = gltf_document(p, f, uv)
    ok = write_gltf(tmp_path / "ok.gltf", doc, blob, "ok.bin")
    assert load_mesh(ok).n_faces == 12
    secret = tmp_path / "secret.bin"
    secret.write_bytes(blob)
    sub = tmp_path / "asset"
    sub.mkdir()
    for uri in ("../secret.bin", str(secret), "%2e%2e/secret.bin", "sub/../../secret.bin"):
        bad = write_gltf(sub / "bad.gltf", doc, blob, uri)
        with pytest.raises(MeshLoadError, match="outside the asset's folder|absolute"):
            load_mesh(bad)
    doc2 = json.loads(json.dumps(doc))
    doc2["images"] = [{"uri": "../../etc/passwd"}]
    with pytest.raises(MeshLoadError, match="outside"):
        load_mesh(write_glb(sub / "img.glb", doc2, blob))


def test_obj_ply_off_stl(tmp_path):
    import trimesh

    cyl = uv_cylinder(n_around=10, n_height=2)
    p, f, uv = _unwelded(cyl)
    tm = trimesh.Trimesh(p, f, visual=trimesh.visual.TextureVisuals(uv=uv), process=False)
    obj = tmp_path / "c.obj"
    obj.write_text(trimesh.exchange.obj.export_obj(tm, include_texture=True, write_texture=False))
    m = load_mesh(obj)
    assert (seam_stats(m).seam_edges, seam_stats(m).islands) == (2 + 20, 3)
    for ext in ("ply", "off", "stl"):
        path = tmp_path / f"c.{ext}"
        trimesh.Trimesh(cyl.vertices, cyl.faces, process=False).export(path)
        g = load_mesh(path)
        assert g.n_faces == cyl.n_faces and not g.has_uv
        assert g.n_vertices == cyl.n_vertices  # STL's triangle soup is welded back


def test_obj_mtllib_outside_folder_is_not_read(tmp_path, monkeypatch):
    from trimesh.resolvers import FilePathResolver

    read = []
    real_get = FilePathResolver.get

    def spy(self, name):  # the unconfined read underneath the loader's confined resolver
        read.append(name)
        return real_get(self, name)

    monkeypatch.setattr(FilePathResolver, "get", spy)
    (tmp_path / "outside.mtl").write_text("newmtl x\n")
    sub = tmp_path / "a"
    sub.mkdir()
    (sub / "inside.mtl").write_text("newmtl y\n")
    (sub / "ok.obj").write_text("mtllib inside.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert load_mesh(sub / "ok.obj").n_faces == 1
    assert "inside.mtl" in read  # the spy sees reads: a companion inside the folder is read
    read.clear()
    (sub / "m.obj").write_text("mtllib ../outside.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert load_mesh(sub / "m.obj").n_faces == 1
    assert not any("outside" in str(n) for n in read), read


@pytest.mark.parametrize(
    "name,content,reason",
    [
        ("empty.glb", b"", "empty file"),
        ("trunc.glb", None, "truncated"),
        ("badjson.glb", b"glTF\x02\x00\x00\x00\x1c\x00\x00\x00\x08\x00\x00\x00JSON{nope!!}", "bad JSON"),
        ("text.obj", b"this is not an obj file\n", "no triangle faces"),
        ("nan.obj", b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite"),
        ("range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "face indices out of range"),
        ("mesh.xyz", b"1 2 3\n", "unsupported file type"),
    ],
)
def test_corrupt_files_give_clear_errors(tmp_path, name, content, reason):
    path = tmp_path / name
    if content is None:
        cube = uv_cube(n=1)
        full = write_glb(tmp_path / "full.glb", *gltf_document(*_unwelded(cube))).read_bytes()
        content = full[: len(full) // 2]
    path.write_bytes(content)
    with pytest.raises(MeshLoadError) as err:
        load_mesh(path)
    assert reason and str(path) in str(err.value)
    assert reason in err.value.reason


def test_missing_and_zero_byte_buffer(tmp_path):
    cube = uv_cube(n=1)
    doc, blob = gltf_document(*_unwelded(cube))
    gl = write_gltf(tmp_path / "m.gltf", doc, blob, "m.bin")
    (tmp_path / "m.bin").write_bytes(b"")
    with pytest.raises(MeshLoadError, match="truncated"):
        load_mesh(gl)
    (tmp_path / "m.bin").unlink()
    with pytest.raises(MeshLoadError, match="missing file"):
        load_mesh(gl)


def test_indices_out_of_range_in_glb(tmp_path):
    cube = uv_cube(n=1)
    p, f, uv = _unwelded(cube)
    f = f.copy()
    f[0, 0] = 10_000
    with pytest.raises(MeshLoadError, match="out of range"):
        load_mesh(write_glb(tmp_path / "idx.glb", *gltf_document(p, f, uv)))
