"""Blender worker process (see infer/backend/blender.py): python -m seamgpt.infer.backend._blender_worker IN.npz OUT.npy

Reads vertices/faces/mode, resets Blender to an empty factory scene, unwraps, writes (F, 3, 2)
per-corner UVs in face-corner order.
"""

from __future__ import annotations

import math
import sys

import numpy as np


def main(inp: str, out: str) -> int:
    import bpy

    d = np.load(inp)
    vertices, faces, mode = d["vertices"], d["faces"], str(d["mode"])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    me = bpy.data.meshes.new("seamgpt")
    me.from_pydata(vertices.tolist(), [], faces.tolist())
    me.update()
    ob = bpy.data.objects.new("seamgpt", me)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    me.uv_layers.new(name="UVMap")
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    if mode == "smart":
        bpy.ops.uv.smart_project(angle_limit=math.radians(66.0), island_margin=0.0)
    elif mode == "min_stretch":
        bpy.ops.uv.unwrap(method="MINIMUM_STRETCH", margin=0.0)
    else:
        raise SystemExit(f"unknown mode {mode}")
    bpy.ops.object.mode_set(mode="OBJECT")
    n_loops = len(me.loops)
    uv = np.zeros(2 * n_loops)
    me.uv_layers.active.data.foreach_get("uv", uv)
    vidx = np.zeros(n_loops, np.int64)
    me.loops.foreach_get("vertex_index", vidx)
    if len(me.polygons) != len(faces) or n_loops != 3 * len(faces):
        raise SystemExit(f"Blender changed the mesh: {len(me.polygons)} polygons, {n_loops} loops")
    starts = np.zeros(len(me.polygons), np.int64)
    me.polygons.foreach_get("loop_start", starts)
    order = (starts[:, None] + np.arange(3)).reshape(-1)
    if not np.array_equal(vidx[order].reshape(-1, 3), faces):
        raise SystemExit("Blender reordered face corners")
    np.save(out, uv.reshape(-1, 2)[order].reshape(-1, 3, 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1], sys.argv[2]))
