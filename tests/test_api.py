"""The Python API (seamgpt/api.py): `seamgpt.unwrap` equals `seamgpt infer`, takes every mesh
kind and only typed options; `seamgpt.open_index` reads a build as `data sql` does; `import
seamgpt` stays cheap; and the README's own examples run as written (extracted from it)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import seamgpt
from seamgpt.infer.inference import Atlas, InferOptions
from seamgpt.seam_extract.procedural import uv_torus
from seamgpt.seam_extract.seams import uv_islands
from seamgpt.cli import build_parser, main
from test_infer_cli import write_obj_with_uv

REPO = Path(__file__).resolve().parents[1]
SPOT = REPO.parent / "shared" / "meshes" / "fam" / "common3d" / "spot.obj"
FAST = dict(flattener="lscm", max_distortion=0.0, previews=False, html=False)


def test_import_seamgpt_is_cheap():
    code = ("import sys, seamgpt; heavy = [m for m in ('numpy', 'torch', 'trimesh', 'duckdb', 'pyarrow', 'scipy', 'seamgpt.infer', "
            "'seamgpt.pipeline', 'seamgpt.train') if m in sys.modules]; print(heavy); assert not heavy, heavy; "
            "assert {'unwrap', 'open_index', 'InferOptions', 'Atlas', 'Index'} <= set(dir(seamgpt))")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        seamgpt.nope


def test_unwrap_equals_infer(tmp_path):
    src = tmp_path / "torus.obj"
    write_obj_with_uv(src, uv_torus())
    out = tmp_path / "cli" / "t.glb"
    assert main(["infer", str(src), "-o", str(out), "--flattener", "lscm", "--max-distortion", "0.1"]) == 0
    cli = json.loads(out.with_suffix(".json").read_text())
    atlas = seamgpt.unwrap(src, seams="artist", flattener="lscm", max_distortion=0.1)
    assert isinstance(atlas, Atlas)
    assert atlas.n_charts == cli["charts"] and atlas.distortion == pytest.approx(cli["distortion"]["mean"], abs=1e-12)
    assert atlas.metrics["worst_chart"] == pytest.approx(cli["worst_chart"], abs=1e-12) and atlas.worst_chart <= 0.1
    # the arrays the docstring promises
    m = atlas.mesh
    assert atlas.faces.shape == m.faces.shape
    assert np.array_equal(atlas.result.parent[atlas.faces], m.faces)  # the input's faces, in order
    assert atlas.uv.shape == (len(atlas.vertices), 2) and atlas.uv.min() >= 0 and atlas.uv.max() <= 1
    assert atlas.corner_uv.shape == (m.n_faces, 3, 2) and atlas.corner_uv.dtype == np.float32
    assert atlas.chart.shape == (m.n_faces,) and atlas.chart.max() + 1 == atlas.n_charts
    assert atlas.seams.shape == (len(m.topology.edges),) and atlas.seam_segments.shape == (int(atlas.seams.sum()), 2, 3)
    # save writes exactly infer's files, and refuses to replace them
    rep = atlas.save(tmp_path / "api" / "t.glb")
    assert sorted(p.name for p in (tmp_path / "api").iterdir()) == sorted(p.name for p in out.parent.iterdir())
    assert rep["charts"] == cli["charts"] and rep["distortion"] == cli["distortion"]
    with pytest.raises(FileExistsError, match="overwrite=True"):
        atlas.save(tmp_path / "api" / "t.glb")
    atlas.save(tmp_path / "api" / "t.glb", overwrite=True)
    # to_trimesh: the atlas as trimesh holds it
    tm = atlas.to_trimesh()
    assert np.array_equal(tm.faces, atlas.faces) and np.allclose(tm.visual.uv, atlas.uv)


def test_unwrap_takes_a_path_a_trimesh_and_a_mesh(tmp_path):
    import trimesh
    from trimesh.visual import TextureVisuals

    m = uv_torus()
    # a trimesh as a glTF loader gives it: vertices split where the UVs are, uv per vertex
    tm = trimesh.Trimesh(m.vertices[m.faces].reshape(-1, 3), np.arange(3 * m.n_faces).reshape(-1, 3),
                         visual=TextureVisuals(uv=m.corner_uv.reshape(-1, 2)), process=False)
    a = seamgpt.unwrap(tm, **FAST)  # has UVs: artist by default, welded back to the torus
    b = seamgpt.unwrap(m, **FAST)
    assert a.source == b.source == "artist" and a.n_charts == b.n_charts == int(uv_islands(m).max()) + 1
    assert a.mesh.n_vertices == m.n_vertices and a.distortion == pytest.approx(b.distortion, abs=1e-9)
    plain = seamgpt.unwrap(trimesh.creation.icosphere(2), **FAST)  # no UVs: auto
    assert plain.source == "auto" and plain.metrics["flipped_frac"] == 0
    with pytest.raises(TypeError, match="mesh must be a path"):
        seamgpt.unwrap(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="is a folder"):
        seamgpt.unwrap(tmp_path)


def test_options_are_typed():
    with pytest.raises(TypeError, match=r"unknown option max_distorsion; the known options are .*max_distortion, "):
        seamgpt.unwrap(uv_torus(), max_distorsion=0.1)
    with pytest.raises(ValueError, match="flattener must be one of"):
        seamgpt.unwrap(uv_torus(), flattener="best")
    with pytest.raises(TypeError, match="not both"):
        seamgpt.unwrap(uv_torus(), options=InferOptions(), flattener="lscm")
    with pytest.raises(TypeError):
        InferOptions(0.1)  # keyword-only
    a = seamgpt.unwrap(uv_torus(), options=InferOptions(**FAST))
    assert a.config.unwrap.flatten.method == "lscm" and a.config.unwrap.bound.max_distortion == 0
    assert InferOptions(compare="xatlas, auto").compare == ("xatlas", "auto")


def test_cli_defaults_are_the_options_defaults():
    from seamgpt.infer.cli import infer_options

    args = build_parser().parse_args(["infer", "m.obj"])
    assert infer_options(args) == InferOptions()
    args = build_parser().parse_args(["infer", "m.obj", "--max-distortion", "0.3", "--no-html", "--compare", "xatlas"])
    assert infer_options(args) == InferOptions(max_distortion=0.3, html=False, compare=("xatlas",))
    args = build_parser().parse_args(["infer", "m.obj", "--no-sharp-proposals"])
    assert infer_options(args) == InferOptions(sharp_proposals=False)
    assert not InferOptions(sharp_proposals=False).unwrap_config().bound.sharp_proposals
    assert InferOptions().unwrap_config().bound.sharp_proposals


def test_model_seams_use_the_shipped_weights(monkeypatch, tmp_path):
    import seamgpt.infer.inference
    import seamgpt.train.shipped

    monkeypatch.setattr(seamgpt.train.shipped, "shipped_weights", lambda: None)
    with pytest.raises(ValueError, match="no shipped weights"):
        seamgpt.unwrap(uv_torus(), seams="model")
    seen = {}
    monkeypatch.setattr(seamgpt.train.shipped, "shipped_weights", lambda: tmp_path / "shipped.safetensors")
    monkeypatch.setattr(seamgpt.infer.inference, "unwrap_mesh", lambda mesh, config: seen.setdefault("config", config))
    seamgpt.unwrap(uv_torus(), seams="model", r=0.2)
    assert seen["config"].ckpt == str(tmp_path / "shipped.safetensors") and seen["config"].generate.r == 0.2


@pytest.fixture(scope="module")
def build(tmp_path_factory) -> Path:
    from conftest import demo_index

    return demo_index(tmp_path_factory.mktemp("api_index"), "api", 24, 3,
                      "[build]\nshard_rows = 8\nrow_group_rows = 4\n[splits]\nval_fraction = 0.2\ntest_fraction = 0.1\n")


def test_open_index_reads_as_data_sql(build, capsys):
    from seamgpt.pipeline.index import DataIndexError
    from seamgpt.train.data import Record, SampleConfig

    index = seamgpt.open_index(build)
    rows = index.sql("SELECT split, count(*) AS n FROM splits GROUP BY split ORDER BY split").to_pylist()
    assert main(["data", "sql", str(build), "SELECT split, count(*) AS n FROM splits GROUP BY split ORDER BY split",
                 "--format", "json"]) == 0
    assert rows == json.loads(capsys.readouterr().out)
    assert index.sql("SELECT count(*) AS n FROM samples WHERE n_tokens > ?", [0]).column("n")[0].as_py() == len(index) > 0
    with pytest.raises(DataIndexError, match="query refused: DELETE statement"):
        index.sql("DELETE FROM samples")
    with pytest.raises(DataIndexError, match="query failed"):
        index.sql("SELECT * FROM read_text('/etc/hostname')")
    n = {r["split"]: r["n"] for r in rows}
    recs = list(index.samples("pretrain"))
    assert len(recs) == n["pretrain"] and all(isinstance(r, Record) for r in recs)
    ids = index.sql("SELECT asset_id FROM splits WHERE split = 'pretrain'").column("asset_id").to_pylist()
    assert sorted(r.asset_id for r in recs) == sorted(ids)
    assert recs[0].vertices.shape[1] == 3 and recs[0].faces.shape[1] == 3 and recs[0].tokens[0] == 1024  # BOS
    cfg = SampleConfig(n_vertex_points=64, n_edge_points=64, max_window=64, augment=True)
    train = list(index.samples("pretrain", sample=cfg))  # one epoch in training order
    assert sorted(s["asset_id"] for s in train) == sorted(ids)
    assert train[0]["points"].shape == (128, 7) and len(train[0]["tokens"]) <= 64
    with pytest.raises(DataIndexError, match="no index"):
        seamgpt.open_index(build.parent / "nowhere")


def _readme_api_code() -> str:
    text = (REPO / "README.md").read_text()
    section = text.split("### Python API", 1)[1].split("\n### ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert blocks, "the README's Python API section has no python block"
    return "\n".join(blocks)


def test_readme_api_examples_run(build, tmp_path, monkeypatch):
    # the README's paths, relative to a checkout: ../shared/meshes (the real spot where it is
    # there, else a procedural mesh of that name) and seamgpt_out/data (a small build)
    work = tmp_path / "work"
    (work / "seamgpt_out").mkdir(parents=True)
    spot = tmp_path / "shared" / "meshes" / "fam" / "common3d" / "spot.obj"
    spot.parent.mkdir(parents=True)
    if SPOT.is_file():
        spot.symlink_to(SPOT)
    else:
        write_obj_with_uv(spot, uv_torus())
    (work / "seamgpt_out" / "data").symlink_to(build)
    monkeypatch.chdir(work)
    code = _readme_api_code()
    exec(compile(code, "README.md (Python API)", "exec"), {"__name__": "readme"})
    assert (work / "seamgpt_out" / "spot.api.json").is_file() and (work / "seamgpt_out" / "spot.api.ply").is_file()
    assert (work / "seamgpt_out" / "spot.api.html").is_file()
