"""The model seam source's plumbing: big inputs are remeshed for the model, and the seams it
finds there are carried back onto the original mesh by snapping + shortest paths.

The model itself is replaced by a stand-in that returns artist seams lying on the mesh it is
given: the mesh's own, or (for a decimated copy, which has no UVs) the original's artist seams
moved onto the copy's surface. So the test checks our part (decimate, carry back, unwrap)
without a checkpoint."""

import json

import numpy as np
import pytest

import seamgpt.train.generate
from seamgpt.infer.inference import InferConfig, infer_mesh
from seamgpt.infer.sources import seams_for
from seamgpt.seam_extract.procedural import uv_cylinder
from seamgpt.seam_extract.seams import seam_edge_mask, seam_segments, uv_islands


@pytest.fixture
def fake_model(monkeypatch):
    seen = {}

    def fake_generate_seams(mesh, ckpt_path, **kw):
        import igl

        seen["faces"] = mesh.n_faces
        seen["has_uv"] = mesh.has_uv
        seen["kw"] = kw
        if "original" not in seen:
            return seam_segments(mesh), {"R": 0.0, "stand_in": True}
        seg = seam_segments(seen["original"]).reshape(-1, 3)
        on_copy = igl.point_mesh_squared_distance(seg, mesh.vertices, mesh.faces)[2]  # closest points
        return on_copy.reshape(-1, 2, 3), {"R": 0.0, "stand_in": True}

    def fake_generate_seam_sets(mesh, ckpt_path, **kw):  # `--samples N` (infer's default 4): N copies
        seg, info = fake_generate_seams(mesh, ckpt_path, **kw)
        n = kw.get("n_samples", 1)
        one = {"n_tokens": 6 * len(seg) + 2, "n_segments": len(seg), "r": 0.0, "ended": True,
               "endpoint_on_vertex_fraction": 1.0, "tokens": [0]}
        return [seg] * n, {**info, "generation_seconds": 0.0, "samples": [one] * n}

    monkeypatch.setattr(seamgpt.train.generate, "generate_seams", fake_generate_seams)
    monkeypatch.setattr(seamgpt.train.generate, "generate_seam_sets", fake_generate_seam_sets)
    monkeypatch.setattr(seamgpt.train.generate, "preload_model", lambda *a, **k: None)  # eval and infer load the model up front
    return seen


def test_big_mesh_is_remeshed_and_seams_carried_back(fake_model):
    m = uv_cylinder(48, 12)  # 1248 faces
    fake_model["original"] = m
    s = seams_for(m, "model", ckpt="unused", remesh_faces=400, r=0.2)
    assert fake_model["faces"] <= 400 and fake_model["kw"]["r"] == 0.2
    assert s.info["remeshed"] and s.info["stand_in"]
    # nothing to preserve on the model's copy: the shape-only simplifier made it
    assert s.info["remesh_backend"] == "fast-simplification" and not fake_model["has_uv"]
    # carried back onto the original: the cut set lives on the original's edges and separates
    # the same islands as the original's own seams
    assert s.cut.shape == (len(m.topology.edges),)
    from seamgpt.infer.backend.cut import chart_labels

    labels = chart_labels(m.faces, m.topology, s.cut)
    assert labels.max() + 1 == uv_islands(m).max() + 1
    assert (s.cut & seam_edge_mask(m)).sum() >= 0.9 * seam_edge_mask(m).sum()


def test_small_mesh_goes_to_the_model_as_is(fake_model, tmp_path):
    m = uv_cylinder()
    rep = infer_mesh(m, tmp_path / "o.glb", InferConfig(seams="model", ckpt="unused", previews=False))
    assert fake_model["faces"] == m.n_faces
    assert rep["seam_source"]["remeshed"] is False and rep["charts"] == 3
    assert json.loads((tmp_path / "o.json").read_text())["distortion"]["flipped_frac"] == 0


def test_model_source_without_ckpt_is_refused(tmp_path, monkeypatch):
    """Without --ckpt and without the shipped weights (a build that left the package data out)."""
    import seamgpt.train.shipped

    monkeypatch.setattr(seamgpt.train.shipped, "SHIPPED", tmp_path / "absent.safetensors")
    with pytest.raises(ValueError, match="--ckpt"):
        seams_for(uv_cylinder(), "model")



def test_eval_adds_the_model_row(fake_model, tmp_path):
    """`seamgpt eval --ckpt` puts the model's seams through our back end beside the others."""
    import trimesh

    from seamgpt.infer.evaluate import EvalConfig, run_eval
    from seamgpt.infer.sources import ModelOptions

    bench = tmp_path / "bench"
    bench.mkdir()
    m = uv_cylinder()
    tm = trimesh.Trimesh(m.vertices[m.faces].reshape(-1, 3), np.arange(3 * m.n_faces).reshape(-1, 3),
                         visual=trimesh.visual.TextureVisuals(uv=m.corner_uv.reshape(-1, 2)), process=False)
    (bench / "cyl.obj").write_text(trimesh.exchange.obj.export_obj(tm, include_texture=True, write_texture=False))
    cfg = EvalConfig(methods=("artist", "model"), ckpt="unused", generate=ModelOptions(r=0.3))
    rows = run_eval(bench, tmp_path / "out", cfg, log=lambda *a: None)
    by = {r["method"]: r for r in rows}
    assert set(by) == {"artist", "model"}
    assert fake_model["kw"]["r"] == 0.3
    # the stand-in returns the artist seams, so both rows cut the same charts
    assert by["model"]["charts"] == by["artist"]["charts"] == 3
    assert "model" in (tmp_path / "out" / "table.md").read_text()
    with pytest.raises(ValueError, match="checkpoint"):
        EvalConfig(methods=("model",))


def test_infer_cli_defaults_to_the_model_with_a_checkpoint(fake_model, tmp_path, capsys):
    import trimesh

    from seamgpt.cli import main

    m = uv_cylinder()
    path = tmp_path / "c.ply"
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(path)
    rc = main(["infer", str(path), "--ckpt", "unused", "-o", str(tmp_path / "o.glb"), "--no-previews",
               "--on-mesh", "--top-p", "0.9", "--max-tokens", "600"])
    assert rc == 0
    assert fake_model["kw"]["on_mesh"] is True and fake_model["kw"]["top_p"] == 0.9
    assert fake_model["kw"]["max_tokens"] == 600
    rep = json.loads((tmp_path / "o.json").read_text())
    assert rep["seams"] == "model"
    # infer's default decoding: 4 seam sets, the cheapest atlas kept (all four the same here: the first)
    assert len(rep["seam_source"]["selection"]) == 4 and rep["seam_source"]["chosen"] == 0
