"""The Blender add-on: its bpy-free bridge (Blender mesh arrays -> `seamgpt infer` out of process
-> loop UVs and seam edges), the installable zip, and the operator itself where `bpy` is installed."""

import sys
import tomllib
import zipfile

import numpy as np
import pytest

from seamgpt.blender_addon import bridge
from seamgpt.blender_addon.cli import ADDON_NAME, write_zip
from seamgpt.cli import main
from seamgpt.seam_extract.weld import weld_mesh
from seamgpt.seam_extract.seams import seam_edge_mask

SEAMGPT = f"{sys.executable} -m seamgpt"


def quad_cube(n=3):
    """A cube of n x n quads per side, as Blender holds it: co (V, 3), polygons as loops, and a
    UV net with one island per side. returns co, edges, loop_start, loop_total, loop_vert, loop_uv"""
    pts, loops, uvs = {}, [], []
    axes = [(0, 1, 2, 1), (0, 1, 2, -1), (1, 2, 0, 1), (1, 2, 0, -1), (2, 0, 1, 1), (2, 0, 1, -1)]
    for side, (a, b, c, sgn) in enumerate(axes):
        for i in range(n):
            for j in range(n):
                quad = []
                for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)) if sgn > 0 else ((0, 0), (0, 1), (1, 1), (1, 0)):
                    p = [0.0, 0.0, 0.0]
                    p[a], p[b], p[c] = (i + di) / n * 2 - 1, (j + dj) / n * 2 - 1, float(sgn)
                    key = tuple(round(x, 6) for x in p)
                    quad.append(pts.setdefault(key, len(pts)))
                    uvs.append([(side % 3 + 0.05 + 0.9 * (i + di) / n) / 3, (side // 3 + 0.05 + 0.9 * (j + dj) / n) / 2])
                loops.append(quad)
    co = np.array(list(pts), float)
    loop_vert = np.array(loops).reshape(-1)
    sides = np.array([[q[k], q[(k + 1) % 4]] for q in loops for k in range(4)])
    edges = np.unique(np.sort(sides, axis=1), axis=0)
    return co, edges, np.arange(len(loops)) * 4, np.full(len(loops), 4), loop_vert, np.array(uvs, np.float32)


def test_seam_edges_agree_with_the_glossary():
    co, edges, ls, lt, lv, luv = quad_cube()
    got = bridge.seam_edges(edges, ls, lt, lv, luv)
    # the independent definition: seam_extract on the fan triangles, restricted to polygon edges
    tri = bridge.fan(ls, lt)
    assert len(tri) == 2 * len(ls)
    mesh = weld_mesh(co, lv[tri], luv[tri], weld_tol=0.0)
    mask = seam_edge_mask(mesh)
    # welding may renumber vertices: compare edges by the input index of each position
    index = {tuple(np.round(p, 6)): i for i, p in enumerate(co.tolist())}
    back = np.array([index[tuple(np.round(p, 6))] for p in mesh.vertices.tolist()])
    ref = {tuple(sorted(e)) for e in back[mesh.topology.edges[mask]].tolist()}
    assert ref and {tuple(e) for e in edges[got].tolist()} == ref & {tuple(e) for e in edges.tolist()}
    assert got.sum() == 12 * 3  # every cube edge, 3 segments each: each side is its own island


def test_loop_uvs_take_the_first_triangle():
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    corner = np.array([[[0, 0], [1, 0], [1, 1]], [[9, 9], [8, 8], [0, 1]]], float)
    assert np.array_equal(bridge.loop_uvs(tri, corner, 4), np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32))
    with pytest.raises(ValueError, match="no triangle"):
        bridge.loop_uvs(tri, corner, 5)


@pytest.mark.parametrize("source", ["artist", "xatlas"])
def test_unwrap_out_of_process(source):
    co, edges, ls, lt, lv, luv = quad_cube()
    res = bridge.unwrap_arrays(co, edges, ls, lt, lv, luv, source, seamgpt=SEAMGPT)
    uv = res.loop_uv
    assert uv.shape == (len(lv), 2) and np.isfinite(uv).all() and uv.min() >= -1e-6 and uv.max() <= 1 + 1e-6
    assert res.report["distortion"]["flipped_frac"] == 0
    # what Blender gets is the report's atlas: every seam it marks is a cut of the back end
    assert 0 < res.seams.sum() <= res.report["seam_edges"]
    if source == "artist":
        assert res.report["charts"] == 6 and res.seams.sum() == 36  # the net's six islands, kept


def test_bridge_errors():
    co, edges, ls, lt, lv, _ = quad_cube(1)
    with pytest.raises(ValueError, match="UV map"):
        bridge.unwrap_arrays(co, edges, ls, lt, lv, None, "artist", seamgpt=SEAMGPT)
    with pytest.raises(RuntimeError, match="not found"):
        bridge.unwrap_arrays(co, edges, ls, lt, lv, None, "xatlas", seamgpt="/nonexistent/seamgpt")
    with pytest.raises(ValueError, match="checkpoint"):
        bridge.command("seamgpt", "m.obj", "o.obj", "model")
    # seamgpt's own error comes back as the message
    with pytest.raises(RuntimeError, match="seamgpt infer failed: .*--flattener.*nope"):
        bridge.unwrap_arrays(co, edges, ls, lt, lv, None, "xatlas", seamgpt=SEAMGPT, extra="--flattener nope")


def test_zip_installs_without_bpy(tmp_path, capsys):
    out = tmp_path / "addon.zip"
    assert main(["blender-addon", "-o", str(out)]) == 0
    with zipfile.ZipFile(out) as z:
        names = set(z.namelist())
        assert names == {f"{ADDON_NAME}/__init__.py", f"{ADDON_NAME}/bridge.py", f"{ADDON_NAME}/blender_manifest.toml"}
        m = tomllib.loads(z.read(f"{ADDON_NAME}/blender_manifest.toml").decode())
        z.extractall(tmp_path / "x")
    for key in ("schema_version", "id", "version", "name", "tagline", "maintainer", "type", "blender_version_min", "license"):
        assert key in m
    assert m["id"] == ADDON_NAME and m["type"] == "add-on"
    sys.path.insert(0, str(tmp_path / "x"))
    try:
        import importlib

        mod = importlib.import_module(ADDON_NAME)
        assert mod.bl_info["name"] == "seamgpt" and mod.bl_info["category"] == "UV"
        if mod.bpy is None:
            with pytest.raises(ImportError, match="inside Blender"):
                mod.register()
    finally:
        sys.path.remove(str(tmp_path / "x"))
        sys.modules.pop(ADDON_NAME, None)
    with pytest.raises(ValueError, match="zip"):
        write_zip(tmp_path / "addon.tar")


def test_operator_in_blender(tmp_path):
    bpy = pytest.importorskip("bpy")  # the `blender` extra
    import importlib

    write_zip(tmp_path / "addon.zip")
    with zipfile.ZipFile(tmp_path / "addon.zip") as z:
        z.extractall(tmp_path / "x")
    sys.path.insert(0, str(tmp_path / "x"))
    try:
        mod = importlib.import_module(ADDON_NAME)
        co, edges, ls, lt, lv, luv = quad_cube()
        me = bpy.data.meshes.new("cube")
        me.from_pydata(co.tolist(), [], lv.reshape(-1, 4).tolist())
        me.update()
        uvl = me.uv_layers.new(name="UVMap")
        uvl.data.foreach_set("uv", luv.reshape(-1))
        res = mod.unwrap_mesh(me, "artist", seamgpt=SEAMGPT)
        assert me.uv_layers.active.name == "seamgpt"
        seams = np.zeros(len(me.edges), bool)
        me.edges.foreach_get("use_seam", seams)
        assert seams.sum() == res.seams.sum() == 36
        got = np.zeros(2 * len(me.loops), np.float32)
        me.uv_layers["seamgpt"].data.foreach_get("uv", got)
        assert np.allclose(got.reshape(-1, 2), res.loop_uv)
        # the registered operator on the active object, as the menu runs it
        mod.register()
        try:
            me2 = bpy.data.meshes.new("cube2")
            me2.from_pydata(co.tolist(), [], lv.reshape(-1, 4).tolist())
            obj = bpy.data.objects.new("cube2", me2)
            bpy.context.scene.collection.objects.link(obj)
            bpy.context.view_layer.objects.active = obj
            obj.select_set(True)
            assert bpy.ops.seamgpt.unwrap(source="BASELINE", command=SEAMGPT) == {"FINISHED"}
            seams = np.zeros(len(me2.edges), bool)
            me2.edges.foreach_get("use_seam", seams)
            assert seams.any() and me2.uv_layers.active.name == "seamgpt"
            # artist seams on a mesh without UVs: refused with a message (bpy.ops raises the
            # operator's ERROR report), nothing written
            me3 = bpy.data.meshes.new("bare")
            me3.from_pydata(co.tolist(), [], lv.reshape(-1, 4).tolist())
            obj3 = bpy.data.objects.new("bare", me3)
            bpy.context.scene.collection.objects.link(obj3)
            bpy.context.view_layer.objects.active = obj3
            with pytest.raises(RuntimeError, match="UV map"):
                bpy.ops.seamgpt.unwrap(source="ARTIST", command=SEAMGPT)
            assert len(me3.uv_layers) == 0
        finally:
            mod.unregister()
    finally:
        sys.path.remove(str(tmp_path / "x"))
        sys.modules.pop(ADDON_NAME, None)
