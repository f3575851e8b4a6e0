"""Demo assemblies (issue 9): multi-part procedural assets whose parts keep their own seams."""

from __future__ import annotations

import numpy as np
import pytest

from seamgpt.filters import run_filters
from seamgpt.filters.base import FilterConfig
from seamgpt.pipeline.demo import _assembly, _procedural, make_demo_assets
from seamgpt.pipeline.spec import SourceSpec
from seamgpt.seam_extract.io import load_mesh
from seamgpt.seam_extract.seams import uv_islands


def test_an_assembly_adds_parts_with_their_own_islands_and_passes_the_uv_filters():
    for i in range(4):
        _, main = _procedural(np.random.default_rng([0, i]), dense=False)
        a = _assembly(np.random.default_rng([0, i, 11]), main)
        assert a.n_faces > main.n_faces
        # each part is its own component: the islands add up, and the tiled layouts do not overlap
        assert len(np.unique(uv_islands(a))) > len(np.unique(uv_islands(main)))
        uv = a.corner_uv.reshape(-1, 2)
        assert uv.min() >= 0 and uv.max() <= 1
        res = run_filters(a, FilterConfig())
        assert res.keep, (i, res.reason)


def test_assemblies_fraction_leaves_the_other_assets_byte_identical(tmp_path):
    plain = make_demo_assets(tmp_path / "plain", 30, seed=4)
    mixed = make_demo_assets(tmp_path / "mixed", 30, seed=4, assemblies=0.5)
    assert [p.name for p in plain] != [p.name for p in mixed]
    n_asm = 0
    for a, b in zip(plain, mixed):
        if "_assembly_" in b.name:
            n_asm += 1
            assert load_mesh(b).n_faces > load_mesh(a).n_faces
        else:
            assert a.name == b.name and a.read_bytes() == b.read_bytes()
    assert 5 <= n_asm <= 20
    with pytest.raises(ValueError, match="assemblies"):
        make_demo_assets(tmp_path / "bad", 3, assemblies=1.5)


def test_source_spec_checks_assemblies():
    assert SourceSpec(kind="demo", n_assets=4, assemblies=0.25).assemblies == 0.25
    for bad in (-0.1, 2, True, "half"):
        with pytest.raises(ValueError, match="sources.assemblies"):
            SourceSpec(kind="demo", n_assets=4, assemblies=bad)
