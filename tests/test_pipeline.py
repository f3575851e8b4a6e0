"""Pipeline stages on plain dicts (no Ray), crash isolation, a corrupt-input corpus, accounting."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from seamgpt.pipeline.build import run_build
from seamgpt.pipeline.demo import glb_bytes, make_demo_assets, write_obj
from seamgpt.pipeline.isolate import IsolatedRunner
from seamgpt.pipeline.manifest.folder import scan_folder
from seamgpt.pipeline.manifest.table import build_manifest
from seamgpt.pipeline.shards import REJECT_SCHEMA, SAMPLE_SCHEMA
from seamgpt.seam_extract.tables import rows_to_table
from seamgpt.pipeline.spec import BuildSpec, load_spec
from seamgpt.pipeline.stages import (
    PIPELINE_REASONS,
    AssetPipeline,
    FilterStage,
    LoadStage,
    Reject,
    RemeshStage,
    RowStage,
    SeamStage,
    TokenizeStage,
)
from seamgpt.filters import REASONS
from seamgpt.seam_extract.procedural import uv_sphere, uv_torus
from seamgpt.seam_extract.seams import seam_segments
from seamgpt.tokenizer import BOS, EOS, N_BINS, decode, dequantize


def spec_for(folder: Path, tmp: Path, **build) -> BuildSpec:
    b = {"shard_rows": 8, "row_group_rows": 8, "asset_timeout_s": 60, **build}
    text = f"name = 'test'\n[[sources]]\nkind = 'folder'\nroot = '{folder}'\n[remesh]\nmax_faces = 3000\ntarget_faces = 2000\n[build]\n"
    text += "".join(f"{k} = {v!r}\n" for k, v in b.items())
    p = tmp / "spec.toml"
    p.write_text(text)
    return load_spec(p)


def manifest_rows(folder: Path) -> list[dict]:
    cands, _ = scan_folder(folder)
    return build_manifest(cands)[0].to_pylist()


@pytest.fixture(scope="module")
def assets(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("assets")
    make_demo_assets(root, 24, seed=3)
    m = uv_sphere(64, 40)  # dense enough for the test spec's remesh threshold
    write_obj(root / "dense_sphere.obj", m.vertices, m.faces, m.corner_uv)
    return root


def make_corrupt_corpus(folder: Path) -> dict[str, str]:
    """Broken inputs, each with the word its reject detail must contain."""
    folder.mkdir(parents=True, exist_ok=True)
    t = uv_torus(12, 6)
    good = glb_bytes(t.vertices, t.faces, t.corner_uv)
    (folder / "truncated.glb").write_bytes(good[: len(good) // 2])
    js = b'{"asset": {"version": "2.0"}, "meshes": [ oops'
    js += b" " * ((4 - len(js) % 4) % 4)
    (folder / "bad_json_chunk.glb").write_bytes(struct.pack("<4sII", b"glTF", 2, 20 + len(js)) + struct.pack("<I4s", len(js), b"JSON") + js)
    (folder / "nan_vertices.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n")
    (folder / "zero_faces.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    (folder / "index_out_of_range.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n")
    (folder / "empty.glb").write_bytes(b"")
    secret = folder.parent / "outside.bin"
    secret.write_bytes(b"\0" * 36)
    doc = {"asset": {"version": "2.0"}, "buffers": [{"uri": "../outside.bin", "byteLength": 36}],
           "bufferViews": [{"buffer": 0, "byteLength": 36}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0}
    (folder / "uri_escapes.gltf").write_text(json.dumps(doc))
    doc2 = dict(doc, buffers=[{"uri": "zero.bin", "byteLength": 36}])
    (folder / "zero.bin").write_bytes(b"")
    (folder / "zero_byte_bin.gltf").write_text(json.dumps(doc2))
    (folder / "garbage.ply").write_bytes(b"ply\nformat nonsense\n\x00\x01\x02")
    return {  # the reason, not the file name: a detail that only repeats the path must fail
        "truncated.glb": "truncated GLB: header says",
        "bad_json_chunk.glb": "bad JSON chunk",
        "nan_vertices.obj": "non-finite (NaN or infinite) vertex positions",
        "zero_faces.obj": "no triangle faces",
        "index_out_of_range.obj": "face indices out of range",
        "empty.glb": "empty file",
        "uri_escapes.gltf": "points outside the asset's folder",
        "zero_byte_bin.gltf": "buffer 0 is truncated: 0 bytes of 36",
        "garbage.ply": "unreadable PLY",
    }


def test_stages_on_plain_dicts(assets, tmp_path):
    spec = spec_for(assets, tmp_path)
    rows = {Path(r["path"]).name: r for r in manifest_rows(assets)}
    load, filt, seams, remesh, tok, rowst = (S(spec) for S in (LoadStage, FilterStage, SeamStage, RemeshStage, TokenizeStage, RowStage))
    good = [n for n in rows if "_good." in n] + ["dense_sphere.obj"]
    remeshed = 0
    out_rows = []
    for name in good:
        r = load(rows[name])
        mesh_in = r["mesh"]
        r = seams(filt(r))
        r = remesh(r)
        remeshed += r["remesh"]["remeshed"]
        assert r["mesh"].n_faces <= max(spec.remesh.max_faces, mesh_in.n_faces if not r["remesh"]["remeshed"] else 0)
        r = tok(r)
        out = rowst(r)
        out_rows.append(out)
        # geometry in the normalised frame, and the transform inverts back to the input frame
        v = out["vertices"].reshape(-1, 3)
        assert np.abs(v).max() <= 1.0 + 1e-6
        assert out["faces"].min() >= 0 and out["faces"].max() < len(v)
        back = v.astype(np.float64) * out["norm_scale"] + np.asarray(out["norm_center"])
        np.testing.assert_allclose(back, r["mesh"].vertices, atol=1e-5 * out["norm_scale"])
        # tokens: BOS, 6 per segment, EOS; decoding lands on the mesh's own seams
        t = out["tokens"].astype(np.int64)
        assert t[0] == BOS and t[-1] == EOS and np.all(t[1:-1] < N_BINS)
        assert out["n_tokens"] == len(t) == 6 * out["n_segments"] + 2
        seg = dequantize(decode(t))  # (S, 2, 3) in [-1, 1]
        truth = r["norm"].apply(seam_segments(r["mesh"]).reshape(-1, 3))
        d = np.linalg.norm(seg.reshape(-1, 1, 3) - truth[None], axis=2).min(1)
        assert d.max() < 2.0 * np.sqrt(3) / N_BINS
        assert out["islands"] == out["islands_orig"]
    assert remeshed >= 1
    table = rows_to_table(out_rows, SAMPLE_SCHEMA)
    assert table.schema.equals(SAMPLE_SCHEMA) and table.num_rows == len(good)


def test_filter_stage_rejects_with_reason_and_metrics(assets, tmp_path):
    spec = spec_for(assets, tmp_path)
    rows = [r for r in manifest_rows(assets) if "_palette." in r["path"] or "_no_uv." in r["path"]]
    assert rows
    for row in rows:
        with pytest.raises(Reject) as err:
            FilterStage(spec)(LoadStage(spec)(row))
        assert err.value.stage == "filter" and err.value.reason in ("palette_uv", "no_uv")
        assert err.value.metrics


def test_corrupt_corpus_becomes_reject_rows(tmp_path):
    corpus = tmp_path / "corpus"
    expect = make_corrupt_corpus(corpus)
    t = uv_torus(16, 8)
    write_obj(corpus / "fine.obj", t.vertices, t.faces, t.corner_uv)
    spec = spec_for(corpus, tmp_path, shard_rows=4, row_group_rows=4)
    out = tmp_path / "out"
    summary = run_build(spec, out, use_ray=False, progress=False, log=lambda *a: None)
    assert summary["accounted"] and summary["samples"] == 1
    rejects = pq.read_table(out / "rejects").to_pylist()
    by_name = {Path(r["path"]).name: r for r in rejects}
    manifest = pq.read_table(out / "manifest.parquet").to_pylist()
    for r in manifest:
        name = Path(r["path"]).name
        if name == "fine.obj":
            continue
        rej = by_name[name]
        assert rej["stage"] == "load" and rej["reason"] == "load_error", rej
        assert expect[name] in rej["detail"], (name, rej["detail"])


def test_isolated_child_turns_crashes_and_hangs_into_rejects(assets, tmp_path, monkeypatch):
    spec = spec_for(assets, tmp_path)
    rows = sorted(manifest_rows(assets), key=lambda r: r["source_uid"])
    victim, after = rows[0], rows[1]
    monkeypatch.setenv("SEAMGPT_TEST_CHILD_HOOK", "segv:" + victim["source_uid"])
    with IsolatedRunner(spec, timeout_s=60) as runner:
        kind, rec, _ = runner.run(victim)
        assert kind == "reject" and rec["reason"] == "crash" and "SIGSEGV" in rec["detail"]
        assert rec["asset_id"] == victim["asset_id"]
        kind2, _, _ = runner.run(after)  # a fresh child takes over
        assert runner.restarts == 1
    monkeypatch.setenv("SEAMGPT_TEST_CHILD_HOOK", "hang:" + victim["source_uid"])
    with IsolatedRunner(spec, timeout_s=3) as runner:
        kind, rec, _ = runner.run(victim)
        assert kind == "reject" and rec["reason"] == "timeout" and rec["stage"] == "load"
        runner.timeout_s = 60  # the fresh child's start-up alone can take 3 s on a loaded machine
        kind3, _, _ = runner.run(after)
    assert kind2 == kind3  # the asset after the victim is unaffected
    assert kind3 == AssetPipeline(spec)(after)[0]


def test_in_process_pipeline_never_raises(assets, tmp_path):
    spec = spec_for(assets, tmp_path)
    pipe = AssetPipeline(spec)
    for row in manifest_rows(assets) + [{"asset_id": "x", "path": str(tmp_path / "missing.obj"), "source_uid": "missing"}]:
        kind, payload, timing = pipe(row)
        assert kind in ("sample", "reject")
        if kind == "reject":
            assert payload["reason"] in REASONS + PIPELINE_REASONS and payload["stage"]
            rows_to_table([payload], REJECT_SCHEMA)


def test_build_accounts_for_every_manifest_row(assets, tmp_path):
    spec = spec_for(assets, tmp_path, shard_rows=5, row_group_rows=5)
    out = tmp_path / "out"
    s = run_build(spec, out, use_ray=False, progress=False, log=lambda *a: None)
    manifest = pq.read_table(out / "manifest.parquet")
    samples = pq.read_table(out / "shards")
    rejects = pq.read_table(out / "rejects")
    ids = samples.column("asset_id").to_pylist() + rejects.column("asset_id").to_pylist()
    assert sorted(ids) == sorted(manifest.column("asset_id").to_pylist())
    assert s["accounted"] and s["samples"] == samples.num_rows and s["rejects"] == rejects.num_rows
    assert s["shards"] == -(-manifest.num_rows // 5) == len(list((out / "shards").glob("*.parquet")))
    # explicit schema, row groups as configured
    f = pq.ParquetFile(sorted((out / "shards").glob("*.parquet"))[0])
    assert f.schema_arrow.equals(SAMPLE_SCHEMA)
    assert f.metadata.row_group(0).num_rows <= 5
    assert f.metadata.row_group(0).column(0).compression == "ZSTD"
    # a rerun finds everything done and changes nothing
    before = {p.name: p.read_bytes() for p in (out / "shards").glob("*.parquet")}
    s2 = run_build(spec, out, use_ray=False, progress=False, log=lambda *a: None)
    assert s2["this_run"]["shards_built"] == 0
    assert before == {p.name: p.read_bytes() for p in (out / "shards").glob("*.parquet")}


def test_rerun_with_another_spec_is_refused(assets, tmp_path):
    out = tmp_path / "out"
    spec = spec_for(assets, tmp_path, shard_rows=50, row_group_rows=50)
    run_build(spec, out, use_ray=False, progress=False, log=lambda *a: None)
    other = spec_for(assets, tmp_path, shard_rows=7, row_group_rows=7)
    with pytest.raises(ValueError, match="another spec"):
        run_build(other, out, use_ray=False, progress=False, log=lambda *a: None)


def test_cli_builds_a_bare_manifest_with_the_default_spec(assets, tmp_path, capsys):
    from seamgpt.seam_extract.tables import write_table_atomic
    from seamgpt.cli import main

    cands, _ = scan_folder(assets)
    table, _ = build_manifest(cands[:6])
    write_table_atomic(table, tmp_path / "m.parquet")
    out = tmp_path / "out"
    assert main(["data", "build", str(tmp_path / "m.parquet"), "-o", str(out), "--no-ray", "--quiet"]) == 0
    assert "every manifest row accounted for" in capsys.readouterr().out
    spec = json.loads((out / "spec.json").read_text())
    assert spec["spec"]["remesh"]["max_faces"] == 20000 and spec["spec"]["sources"][0]["kind"] == "manifest"
    n = pq.read_table(out / "shards").num_rows + pq.read_table(out / "rejects").num_rows
    assert n == 6
    assert main(["data", "build", str(tmp_path / "nope.toml"), "-o", str(out)]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_demo_source_variants_end_where_they_should(tmp_path):
    import re

    spec_file = tmp_path / "demo.toml"
    spec_file.write_text(
        "name = 'demo-small'\n[[sources]]\nkind = 'demo'\nn_assets = 80\nseed = 2\n"
        "[remesh]\nmax_faces = 6000\ntarget_faces = 4000\n[build]\nshard_rows = 20\nrow_group_rows = 20\n"
    )
    out = tmp_path / "out"
    s = run_build(load_spec(spec_file), out, use_ray=False, progress=False, log=lambda *a: None)
    assert s["accounted"]
    expected = {"good": None, "stacked": "overlapping_uv", "mirrored": "overlapping_uv", "random_atlas": "random_uv",
                "palette": "palette_uv", "no_uv": "no_uv", "corrupt": "load_error"}
    rejects = {r["asset_id"]: r["reason"] for r in pq.read_table(out / "rejects").to_pylist()}
    seen = set()
    for row in pq.read_table(out / "manifest.parquet").to_pylist():
        variant = re.search(r"_(good|stacked|mirrored|random_atlas|palette|no_uv|corrupt)\.(obj|glb)$", row["path"]).group(1)
        seen.add(variant)
        assert rejects.get(row["asset_id"]) == expected[variant], (row["path"], rejects.get(row["asset_id"]))
        assert row["source"] == "demo" and Path(row["path"]).parent == out / "demo_assets"
    assert {"good", "palette", "stacked"} <= seen
