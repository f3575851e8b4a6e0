"""The back end as a judge: the atlas cost, and `--samples N` keeping the cheapest of the model's
seam sets (infer.judge). The model is replaced by a stand-in whose sets are known seams of the
mesh (none, the artist's, a part of them), so the choice can be checked; one test runs a tiny
untrained model through `seamgpt infer` for the plumbing."""

import json
from dataclasses import replace

import numpy as np
import pytest

import seamgpt.train.generate
from seamgpt.infer.backend.bound import BoundConfig
from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap
from seamgpt.infer.inference import InferOptions, unwrap_mesh
from seamgpt.infer.judge import FAIL_COST, AtlasCost, best_model_seams, choose
from seamgpt.infer.sources import SELECT_TEMPERATURE, ModelOptions, model_seam_sets
from seamgpt.seam_extract.procedural import uv_cylinder
from seamgpt.seam_extract.seams import seam_edge_mask, seam_segments

from conftest import slit_cut

OFF = UnwrapConfig(bound=BoundConfig(max_distortion=0.0))


def _sets(mesh):
    """The stand-in's seam sets of a capped cylinder, in turn: a slit (one stretched chart), the
    artist's (three unstretched islands), the slit again."""
    slit = mesh.vertices[mesh.topology.edges[slit_cut(mesh)]]
    return [slit, seam_segments(mesh), slit]


@pytest.fixture
def stand_in(monkeypatch):
    calls = []

    def fake(mesh, ckpt_path, **kw):
        calls.append(kw)
        sets = _sets(mesh)
        n = kw.get("n_samples", 1)
        start = 0 if len(calls) == 1 else 1
        out = [sets[(start + i) % len(sets)] for i in range(n)]
        samples = [{"n_tokens": 6 * len(s) + 2, "n_segments": len(s), "r": len(s) / mesh.n_vertices, "ended": True,
                    "endpoint_on_vertex_fraction": 1.0, "tokens": [0]} for s in out]
        return out, {"seconds": 0.0, "generation_seconds": 0.0, "r_target": 0.2, "samples": samples, "stand_in": True}

    monkeypatch.setattr(seamgpt.train.generate, "generate_seam_sets", fake)
    return calls


def test_atlas_cost_counts_distortion_charts_and_seam():
    m = uv_cylinder()
    area = float(m.face_areas.sum())
    cost = AtlasCost()
    none = cost.score(area, unwrap(m, slit_cut(m), OFF))
    art = cost.score(area, unwrap(m, seam_edge_mask(m), OFF))
    assert none["valid"] and art["valid"]
    assert art["distortion"] < 0.05 < none["distortion"]  # the artist's islands lie flat
    for s in (none, art):
        assert s["cost"] == pytest.approx(s["distortion"] + 0.01 * s["charts"] + 0.02 * s["seam"])
    assert art["cost"] < none["cost"]
    # charts alone: the weight on charts decides
    assert AtlasCost(w_distortion=0.0, w_seam=0.0).score(area, unwrap(m, seam_edge_mask(m), OFF))["cost"] == pytest.approx(0.01 * art["charts"])
    failed = cost.score(area, None)
    assert not failed["valid"] and failed["cost"] >= FAIL_COST
    with pytest.raises(ValueError, match="weights"):
        AtlasCost(w_charts=-1.0)
    with pytest.raises(ValueError, match="weights"):
        AtlasCost(w_seam=float("nan"))


def test_choose_keeps_the_cheapest_and_the_first_of_equals():
    m = uv_cylinder()
    none, art = slit_cut(m), seam_edge_mask(m)
    best, results, scores = choose(m, [none, art, none], OFF)
    assert best == 1 and len(results) == len(scores) == 3
    assert scores[1]["cost"] == min(s["cost"] for s in scores)
    assert results[1].n_charts == 3
    assert choose(m, [art, art], OFF)[0] == 0  # a tie keeps the first (the greedy decode)
    with pytest.raises(ValueError, match="no seam sets"):
        choose(m, [], OFF)


def test_sets_at_temperature_zero_are_the_greedy_decode_then_samples(stand_in):
    m = uv_cylinder()
    sets, info = model_seam_sets(m, "unused", n_samples=4, temperature=0.0, beam=2, seed=3)
    assert len(sets) == 4 and len(info["samples"]) == 4
    first, rest = stand_in
    assert first["n_samples"] == 1 and first["temperature"] == 0.0 and first["beam"] == 2
    assert rest["n_samples"] == 3 and rest["temperature"] == SELECT_TEMPERATURE and rest["beam"] == 1
    assert first["seed"] == rest["seed"] == 3
    assert np.array_equal(sets[0], _sets(m)[0])  # the stand-in's greedy set: the slit
    stand_in.clear()
    sets, _ = model_seam_sets(m, "unused", n_samples=3, temperature=0.7)
    assert len(stand_in) == 1 and stand_in[0]["n_samples"] == 3 and stand_in[0]["temperature"] == 0.7


def test_best_model_seams_keeps_the_cheapest_atlas_under_the_runs_config(stand_in):
    m = uv_cylinder()
    seam_in, result = best_model_seams(m, "unused", OFF, ModelOptions(n_samples=3, on_mesh=True))
    info = seam_in.info
    costs = [s["cost"] for s in info["selection"]]
    assert len(costs) == 3 and info["chosen"] == int(np.argmin(costs))
    assert info["chosen"] == 1  # the artist's seams, sampled second
    assert result.n_charts == 3 and result.distortion.mean < 0.05
    assert np.array_equal(seam_in.segments, seam_segments(m)) and seam_in.cut[seam_edge_mask(m)].all()
    assert info["selection"][1]["n_segments"] == len(seam_in.segments)
    assert "tokens" not in info["samples"][0] and info["seconds_select"] > 0


def test_infer_with_samples_keeps_the_chosen_atlas_and_reports_every_set(stand_in, tmp_path):
    m = uv_cylinder()
    atlas = unwrap_mesh(m, InferOptions(ckpt="unused", samples=3, max_distortion=0.0, previews=False, html=False).config("model"))
    assert atlas.seam_input.info["chosen"] == 1 and atlas.result.n_charts == 3
    assert "select" in atlas.timings
    rep = atlas.save(tmp_path / "o.glb")
    sel = json.loads((tmp_path / "o.json").read_text())["seam_source"]["selection"]
    assert [s["charts"] for s in sel] == [s["charts"] for s in rep["seam_source"]["selection"]] and len(sel) == 3


def test_model_options_refuse_a_bad_rule_or_count():
    with pytest.raises(ValueError, match="select"):
        ModelOptions(select="best")
    with pytest.raises(ValueError, match="n_samples"):
        ModelOptions(n_samples=0)
    assert ModelOptions(n_samples=2).by_atlas and not ModelOptions(n_samples=2, select="r").by_atlas
    assert not ModelOptions().by_atlas


def test_cli_samples_with_a_tiny_model(tmp_path):
    """The real sampler (a tiny untrained model) through `seamgpt infer --samples 2`."""
    import torch

    from seamgpt.cli import main
    from seamgpt.pipeline.demo import write_obj
    from seamgpt.train.checkpoint import save_checkpoint
    from seamgpt.train.config import named_run_config
    from seamgpt.train.model import SeamGPT

    m = uv_cylinder(12, 3)
    write_obj(tmp_path / "cyl.obj", m.vertices, m.faces, m.corner_uv)
    cfg = named_run_config("tiny")
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "run", step=0, config=cfg.to_dict(), model=SeamGPT(cfg.model))
    rc = main(["infer", str(tmp_path / "cyl.obj"), "--seams", "model", "--ckpt", str(tmp_path / "run"), "--samples", "2",
               "--on-mesh", "--max-tokens", "61", "--no-previews", "--no-html", "-o", str(tmp_path / "out.glb")])
    assert rc == 0
    src = json.loads((tmp_path / "out.json").read_text())["seam_source"]
    assert len(src["selection"]) == 2 and src["chosen"] in (0, 1) and src["sampled_temperature"] == SELECT_TEMPERATURE
    assert src["selection"][src["chosen"]]["cost"] == min(s["cost"] for s in src["selection"])


def test_a_set_that_cannot_be_snapped_is_left_out_of_the_choice(monkeypatch):
    """One seam set the snapper refuses (NaN coordinates) costs FAIL_COST and the others are still
    chosen from; when none can be used, the error names the mesh."""
    m = uv_cylinder()
    good = seam_segments(m)
    bad = np.full((3, 2, 3), np.nan)

    def fake(mesh, ckpt_path, **kw):
        n = kw.get("n_samples", 1)
        sets = ([bad, good, bad] if n == 3 else [bad] * n)
        one = {"n_tokens": 8, "n_segments": 1, "r": 0.0, "ended": True, "endpoint_on_vertex_fraction": 1.0, "tokens": [0]}
        return sets, {"generation_seconds": 0.0, "samples": [one] * n}

    monkeypatch.setattr(seamgpt.train.generate, "generate_seam_sets", fake)
    seam_in, result = best_model_seams(m, "unused", OFF, ModelOptions(n_samples=3, temperature=0.5))
    sel = seam_in.info["selection"]
    assert seam_in.info["chosen"] == 1 and result.n_charts == 3
    assert sel[0]["error"] and sel[0]["cost"] >= FAIL_COST and sel[2]["cost"] >= FAIL_COST
    with pytest.raises(ValueError, match="none of the model's 2 seam sets"):
        best_model_seams(m, "unused", OFF, ModelOptions(n_samples=2, temperature=0.5), name="cyl.obj")


def test_select_r_keeps_the_set_nearest_r_among_the_greedy_and_sampled(stand_in):
    """`--select r` draws the same sets (the greedy decode, then samples) and keeps the one whose
    length is closest to R, unwrapping only that one."""
    m = uv_cylinder()
    atlas = unwrap_mesh(m, InferOptions(ckpt="unused", samples=3, select="r", max_distortion=0.0, previews=False,
                                        html=False).config("model"))
    info = atlas.seam_input.info
    rs = [s["r"] for s in info["samples"]]
    assert len(stand_in) == 2 and stand_in[0]["n_samples"] == 1 and stand_in[1]["n_samples"] == 2
    assert info["chosen"] == min(range(3), key=lambda i: abs(rs[i] - info["r_target"])) and "selection" not in info
    assert "select" not in atlas.timings and info["select"] == "r"


def test_a_big_mesh_is_judged_on_the_models_copy_and_only_the_kept_set_unwrapped_on_it(monkeypatch):
    """Over remesh_faces the sets are judged on the decimated copy the model read; only the kept
    one is snapped onto the full mesh and unwrapped there."""
    import seamgpt.infer.backend.unwrap as unwrap_mod

    m = uv_cylinder(48, 12)  # 1248 faces
    art = seam_segments(m)  # the original's seams, in its frame: near the copy's surface too
    seen = {}

    def fake(mesh, ckpt_path, **kw):
        seen.setdefault("faces", mesh.n_faces)
        n = kw.get("n_samples", 1)
        sets = [[np.zeros((0, 2, 3))], [art, np.zeros((0, 2, 3))]][len(seen.setdefault("calls", [])) > 0][:n]
        seen["calls"].append(n)
        one = {"n_tokens": 8, "n_segments": 1, "r": 0.0, "ended": True, "endpoint_on_vertex_fraction": 1.0, "tokens": [0]}
        return sets, {"generation_seconds": 0.0, "r_target": 0.2, "samples": [one] * n}

    monkeypatch.setattr(seamgpt.train.generate, "generate_seam_sets", fake)
    sizes = []
    real = unwrap_mod.unwrap

    def counting(mesh, *a, **k):
        sizes.append(mesh.n_faces)
        return real(mesh, *a, **k)

    monkeypatch.setattr(unwrap_mod, "unwrap", counting)
    atlas = unwrap_mesh(m, replace(InferOptions(ckpt="unused", samples=3, max_distortion=0.0, previews=False, html=False).config("model"),
                                   remesh_faces=400))
    info = atlas.seam_input.info
    assert seen["faces"] <= 400 and info["remeshed"] and info["judged_on_faces"] == seen["faces"]
    assert info["chosen"] == 1 and atlas.result.n_charts == 3  # the artist's seams, carried back
    assert sorted(sizes) == [seen["faces"]] * 3 + [m.n_faces]  # three judged on the copy, one on the mesh
    assert atlas.seam_input.cut.shape == (len(m.topology.edges),) and atlas.result.faces.shape == m.faces.shape
