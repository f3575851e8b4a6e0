"""`seamgpt infer --seams xatlas`: a baseline atlas for a mesh with no UVs and no checkpoint,
the same cut and distortion as `seamgpt eval`'s `xatlas-seams` row."""

import json

import numpy as np
import pytest

from seamgpt.cli import main
from seamgpt.seam_extract.io import load_mesh
from seamgpt.seam_extract.procedural import uv_torus

pytest.importorskip("xatlas")


def _no_uv_obj(path, mesh):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in mesh.vertices]
    lines += [f"f {a} {b} {c}" for a, b, c in mesh.faces + 1]
    path.write_text("\n".join(lines) + "\n")


def test_no_uvs_no_checkpoint_unwraps_with_auto(tmp_path, capsys):
    src = tmp_path / "bare.obj"
    _no_uv_obj(src, uv_torus())
    assert main(["infer", str(src), "-o", str(tmp_path / "o.glb"), "--no-html", "--no-previews"]) == 0
    assert "auto seams" in capsys.readouterr().out
    rep = json.loads((tmp_path / "o.json").read_text())
    assert rep["seams"] == "auto" and rep["worst_chart"] <= rep["config"]["bound"]["max_distortion"] + 1e-9
    # asking for artist seams on a mesh without UVs is still refused, naming the alternatives
    assert main(["infer", str(src), "--seams", "artist", "-o", str(tmp_path / "a.glb"), "--no-html", "--no-previews"]) == 2
    err = capsys.readouterr().err
    assert "bare.obj" in err and "no UVs" in err and "--seams auto" in err


def test_xatlas_source_matches_eval_row(tmp_path):
    from seamgpt.infer.evaluate import EvalConfig, evaluate_mesh
    from seamgpt.infer.sources import seams_for, xatlas_atlas

    src = tmp_path / "bare.obj"
    _no_uv_obj(src, uv_torus())
    mesh = load_mesh(src)
    assert not mesh.has_uv
    out = tmp_path / "o.glb"
    assert main(["infer", str(src), "--seams", "xatlas", "-o", str(out), "--no-html", "--no-previews"]) == 0
    rep = json.loads(out.with_suffix(".json").read_text())
    atlas = xatlas_atlas(mesh)
    cut = seams_for(mesh, "xatlas").cut
    assert np.array_equal(cut, atlas["seams"]) and cut.any()
    assert rep["seam_edges"] >= int(cut.sum())  # the back end may add disk / orientation cuts, never drop one
    assert rep["distortion"]["flipped_frac"] == 0 and rep["charts"] >= 1
    rows, errors = evaluate_mesh("torus", mesh, EvalConfig(methods=("xatlas-seams",)), blender_ok=False)
    assert not errors
    assert rows[0]["mean"] == pytest.approx(rep["distortion"]["mean"], abs=1e-6)
    assert rows[0]["charts"] == rep["charts"]
