"""Blender paths (the optional seamgpt[blender] extra): skipped without bpy."""

import numpy as np
import pytest

pytest.importorskip("bpy")

from seamgpt.infer.backend.blender import smart_uv_project  # noqa: E402
from seamgpt.infer.backend.flatten import FlattenConfig  # noqa: E402
from seamgpt.seam_extract.geometry import signed_uv_areas  # noqa: E402
from seamgpt.infer.backend.metrics import distortion  # noqa: E402
from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap  # noqa: E402
from seamgpt.seam_extract.procedural import uv_cylinder, uv_torus  # noqa: E402
from seamgpt.seam_extract.seams import seam_edge_mask, uv_islands  # noqa: E402


def test_smart_uv_project_gives_corner_uvs():
    m = uv_torus()
    uv = smart_uv_project(m.vertices, m.faces)
    assert uv.shape == (m.n_faces, 3, 2) and np.isfinite(uv).all()
    assert uv.min() >= -1e-6 and uv.max() <= 1 + 1e-6
    st = distortion(m.vertices, m.faces, uv)
    assert np.isfinite(st.mean)


def test_blender_min_stretch_flattener_is_flip_free():
    m = uv_cylinder()
    r = unwrap(m, seam_edge_mask(m), UnwrapConfig(flatten=FlattenConfig(method="blender")))
    assert (signed_uv_areas(r.uv[r.faces]) > 0).all()
    assert r.n_charts == int(uv_islands(m).max()) + 1
    assert "blender_fallback" in r.extra_cuts
