"""Real meshes (../shared/meshes, skipped without it): spot's artist seams give its 13 islands."""

import numpy as np
import pytest

from seamgpt.seam_extract.geometry import signed_uv_areas
from seamgpt.infer.sources import seams_for
from seamgpt.infer.backend.bound import BoundConfig
from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap
from seamgpt.seam_extract.io import load_mesh
from seamgpt.seam_extract.seams import seam_edge_mask, uv_islands

pytestmark = pytest.mark.shared


def test_spot_artist_seams_give_13_charts(shared_meshes):
    m = load_mesh(shared_meshes / "fam" / "common3d" / "spot.obj")
    assert int(uv_islands(m).max()) + 1 == 13
    s = seams_for(m, "artist")
    assert np.array_equal(s.cut, seam_edge_mask(m))
    off = unwrap(m, s.cut, UnwrapConfig(bound=BoundConfig(max_distortion=0)))
    extra = sum(v["cuts"] for k, v in off.extra_cuts.items() if isinstance(v, dict))
    assert off.n_charts == 13 + extra
    # with the bound: every chart within it, the artist's seams all kept
    r = unwrap(m, s.cut)
    assert r.worst_chart <= BoundConfig().max_distortion + 1e-9
    assert not (s.cut & ~r.seams).any()
    for res in (off, r):
        assert (signed_uv_areas(res.uv[res.faces]) > 0).all() and np.isfinite(res.uv).all()
        # each chart lies in exactly one artist island
        isl = uv_islands(m)
        for c in range(res.n_charts):
            assert len(np.unique(isl[res.chart == c])) == 1


@pytest.mark.parametrize("rel", ["artist/bevy/Fox.glb", "artist/trimesh/fuze.obj", "artist/raylib/greenman.glb"])
def test_small_artist_meshes_unwrap_flip_free(shared_meshes, rel):
    m = load_mesh(shared_meshes / rel)
    cut = seams_for(m, "artist").cut
    r = unwrap(m, cut)
    alone = unwrap(m, cut, UnwrapConfig(bound=BoundConfig(sharp_proposals=False)))
    isl = uv_islands(m)
    n_isl = int(isl.max()) + 1
    # the artist's cut alone gives one chart per island (the sharp edges are proposals beside it)
    assert alone.extra_cuts["input_charts"] == n_isl
    for res in (r, alone):
        assert (signed_uv_areas(res.uv[res.faces]) > 0).all()
        # charts never merge islands: each final chart lies in one island, and every island
        # keeps at least one chart
        owner = [np.unique(isl[res.chart == c]) for c in range(res.n_charts)]
        assert all(len(o) == 1 for o in owner)
        assert sorted({int(o[0]) for o in owner}) == list(range(n_isl))
        assert res.distortion.flipped_frac == 0
