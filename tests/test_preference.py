"""Preference pairs and DPO (issue 25): the loss, the pair stream, the pair maker on a small
indexed build with a tiny trained model, its index, resume and refusals, and a DPO run that
resumes bit for bit."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from seamgpt.train.preference import PAIR_SCHEMA, PairSource, PairStream, collate_pairs, dpo_loss

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_dpo_loss_is_log2_at_the_reference_and_falls_as_the_chosen_gains():
    ref = torch.tensor([-10.0, -12.0, -11.0, -9.0])  # 2 pairs: chosen -10, -12; rejected -11, -9
    counts = torch.tensor([5, 6, 5, 4])
    loss, m = dpo_loss(ref.clone(), ref, counts, beta=0.1)
    assert loss.item() == pytest.approx(math.log(2))
    assert m["pair_acc"] == 0.0 and m["margin"] == 0.0 and m["ref_kl"] == 0.0
    policy = ref.clone().requires_grad_(True)
    loss, _ = dpo_loss(policy, ref, counts, beta=0.1)
    loss.backward()
    assert (policy.grad[:2] < 0).all() and (policy.grad[2:] > 0).all()  # raise the chosen, lower the rejected
    better = ref + torch.tensor([1.0, 1.0, -1.0, -1.0])
    loss2, m2 = dpo_loss(better, ref, counts, beta=0.1)
    assert loss2.item() < math.log(2) and m2["pair_acc"] == 1.0 and m2["margin"] == pytest.approx(2.0)
    assert m2["ref_kl"] == pytest.approx(0.0)  # +1 and -1 nats cancel over the tokens
    with_sft, m3 = dpo_loss(better, ref, counts, beta=0.1, sft_weight=0.5)
    assert with_sft.item() == pytest.approx(loss2.item() + 0.5 * m3["chosen_ce"])
    assert m3["chosen_ce"] == pytest.approx(np.mean([9 / 5, 11 / 6]))


def _row(i: int, split: str = "finetune", n_points: int = 8) -> dict:
    rng = np.random.default_rng(i)
    return {"asset_id": f"a{i:03d}", "split": split, "n_faces": 12, "n_vertices": 8, "r": 0.2, "seed": i,
            "points": rng.random(n_points * 7).astype(np.float32), "anchors": rng.random(3 * 4).astype(np.float32),
            "anchor_width": 4, "chosen": np.array([1024, 5, 6, 7, 8, 9, 10, 1025], np.uint16),
            "rejected": np.array([1024, 5, 6, 7, 8, 9, 11, 3, 4, 5, 6, 7, 8, 1025], np.uint16),
            "chosen_cost": 0.1, "rejected_cost": 0.3 + i, "gap": 0.2 + i, "n_samples": 4, "n_valid": 4,
            "samples_json": "[]"}


def _pairs_folder(tmp: Path, rows: list[dict]) -> Path:
    import pyarrow as pa

    (tmp / "shards").mkdir(parents=True)
    table = pa.Table.from_pylist([{f.name: r.get(f.name) for f in PAIR_SCHEMA} for r in rows], schema=PAIR_SCHEMA)
    pq.write_table(table, tmp / "shards" / "pairs-00000.parquet")
    return tmp


def test_collate_puts_chosen_then_rejected_with_their_condition(tmp_path):
    rows = [_row(0), _row(1)]
    b = collate_pairs(rows)
    assert b["tokens"].shape == (4, 14) and b["points"].shape == (4, 8, 7) and b["anchors"].shape[:2] == (4, 3)
    assert b["tokens"][0, 7].item() == 1025 and b["tokens"][0, 8].item() != 1025  # chosen padded after EOS
    assert torch.equal(b["points"][0], b["points"][2]) and not torch.equal(b["points"][0], b["points"][1])
    assert b["gap"].tolist() == [0.2, 1.2]


def test_pair_stream_is_a_function_of_the_step_and_refuses_another_shape(tmp_path):
    src = PairSource(_pairs_folder(tmp_path, [_row(i) for i in range(5)] + [_row(9, "val")]), "finetune")
    assert len(src) == 5
    a = PairStream(src, batch_size=2, grad_accum=2, seed=3)
    b = PairStream(src, batch_size=2, grad_accum=2, seed=3)
    assert [a.indices(s) for s in range(6)] == [b.indices(s) for s in (0, 1, 2, 3, 4, 5)]
    epoch0 = sorted(i for s in (0,) for m in a.indices(s) for i in m) + [i for m in a.indices(1) for i in m][:1]
    assert sorted(epoch0) == list(range(5))  # the first 5 pairs drawn are each pair once
    assert b.restore(a.position(7)) == 7
    with pytest.raises(ValueError, match="pair stream"):
        PairStream(src, batch_size=1, grad_accum=2, seed=3).restore(a.position(7))


def test_pair_source_errors_name_the_folder_and_the_reason(tmp_path):
    with pytest.raises(ValueError, match="no pair shards"):
        PairSource(tmp_path / "none", "finetune")
    folder = _pairs_folder(tmp_path / "p", [_row(0)])
    with pytest.raises(ValueError, match="no pairs in split 'val'.*finetune"):
        PairSource(folder, "val")
    assert len(PairSource(folder, "val", missing_ok=True)) == 0
    bad = _row(1)
    bad["points"] = np.full(14, np.nan, np.float32)
    folder2 = _pairs_folder(tmp_path / "q", [bad])
    with pytest.raises(ValueError, match="a001.*points"):
        PairSource(folder2, "finetune")
    import pyarrow as pa

    build_like = tmp_path / "build" / "shards"
    build_like.mkdir(parents=True)
    pq.write_table(pa.table({"asset_id": ["a"], "tokens": [[1, 2]]}), build_like / "shard-00000.parquet")
    with pytest.raises(ValueError, match="shard-00000.parquet: not a pair shard.*seamgpt pairs"):
        PairSource(tmp_path / "build", "finetune")
    (folder / "shards" / "pairs-00001.parquet").write_bytes(b"not parquet")
    with pytest.raises(ValueError, match="pairs-00001.parquet: not a readable pair shard"):
        PairSource(folder, "finetune")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    from seamgpt.train.config import named_run_config
    from seamgpt.train.trainer import train

    cfg = named_run_config("tiny")
    t = cfg.train
    t.max_steps, t.ckpt_every, t.eval_samples, t.batch_size, t.procedural_assets, t.max_window = 2, 2, 0, 2, 8, 60
    out = tmp_path_factory.mktemp("pref_tiny") / "run"
    torch.set_num_threads(1)
    train(cfg, "procedural", out, progress=False)
    return out


@pytest.fixture(scope="module")
def build(tmp_path_factory) -> Path:
    from conftest import demo_index

    return demo_index(tmp_path_factory.mktemp("pref_index"), "pref", 16, 4,
                      "[build]\nshard_rows = 8\nrow_group_rows = 4\n[splits]\nval_fraction = 0.25\ntest_fraction = 0.0\n")


def test_score_prefers_artist_seams_to_none_on_a_cylinder():
    from seamgpt.infer.pairs import FAIL_COST, PairSpec, score_seams
    from seamgpt.seam_extract.procedural import uv_cylinder
    from seamgpt.seam_extract.seams import seam_segments

    mesh = uv_cylinder()
    spec = PairSpec(data="unused")
    artist = score_seams(mesh, seam_segments(mesh), spec)
    from conftest import slit_cut

    none = score_seams(mesh, mesh.vertices[mesh.topology.edges[slit_cut(mesh)]], spec)
    assert artist["valid"] and none["valid"]
    assert artist["distortion"] < 0.1 < none["distortion"]  # slit once, rim to rim: one stretched disk
    assert artist["cost"] < none["cost"] < FAIL_COST
    assert artist["cost"] == pytest.approx(artist["distortion"] + 0.01 * artist["charts"] + 0.02 * artist["seam"])


def test_a_spec_from_before_min_chart_area_reads_as_zero_and_resumes_only_as_zero(tmp_path):
    from seamgpt.infer.backend.snap import MIN_CHART_AREA
    from seamgpt.infer.pairs import PairsError, PairSpec, _check_out

    new = PairSpec(data="unused")
    assert new.min_chart_area == MIN_CHART_AREA and PairSpec.from_dict(new.to_dict()) == new
    old = {k: v for k, v in new.to_dict().items() if k != "min_chart_area"}
    assert PairSpec.from_dict(old).min_chart_area == 0.0
    (tmp_path / "spec.json").write_text(json.dumps(old))
    _check_out(tmp_path, PairSpec(data="unused", min_chart_area=0.0))  # the same spec: resumes
    with pytest.raises(PairsError, match=r"min_chart_area: 0.0 -> 0.005"):
        _check_out(tmp_path, new)
    with pytest.raises(ValueError, match="min_chart_area"):
        PairSpec(data="unused", min_chart_area=1.0)


def test_make_pairs_writes_indexed_shards_resumes_and_refuses_another_spec(tiny_run, build, tmp_path):
    import duckdb

    from seamgpt.infer.pairs import PairsError, PairSpec, make_pairs

    spec = PairSpec(data=str(build), ckpt=str(tiny_run), samples=3, limit=3, min_gap=0.0, shard_assets=2,
                    timeout_s=120)
    out = tmp_path / "pairs"
    lines: list[str] = []
    s = make_pairs(spec, out, use_ray=False, log=lines.append)
    assert s["pairs"] + s["rejects"] == 6 and s["pairs"] >= 1, s
    con = duckdb.connect(str(out / "index.duckdb"), read_only=True)
    n_pairs, bad = con.execute("SELECT count(*), count(*) FILTER (WHERE NOT (gap >= 0 AND rejected_cost - chosen_cost "
                               "BETWEEN gap - 1e-9 AND gap + 1e-9)) FROM pairs").fetchone()
    per_mesh = con.execute("SELECT count(*) FROM samples GROUP BY asset_id").fetchall()
    best = con.execute("SELECT bool_and(p.chosen_cost = s.lo AND p.rejected_cost = s.hi) FROM pairs p JOIN "
                       "(SELECT asset_id, min(cost) lo, max(cost) hi FROM samples GROUP BY asset_id) s USING (asset_id)").fetchone()[0]
    con.close()
    assert n_pairs == s["pairs"] and bad == 0 and best
    assert all(n == 3 for (n,) in per_mesh)
    src = PairSource(out, "finetune", missing_ok=True)
    for row in src.rows:
        assert row["chosen"][0] == 1024 and len(row["points"]) % 7 == 0
    # a rerun of the same spec finds every shard done and rewrites nothing
    before = {p.name: p.stat().st_mtime_ns for p in (out / "shards").iterdir()}
    lines.clear()
    make_pairs(spec, out, use_ray=False, log=lines.append)
    assert "3 shards, 3 already done" in lines[0]
    assert before == {p.name: p.stat().st_mtime_ns for p in (out / "shards").iterdir()}
    with pytest.raises(PairsError, match="another spec.*samples: 3 -> 4"):
        make_pairs(PairSpec(**{**spec.to_dict(), "samples": 4, "splits": spec.splits}), out, use_ray=False, log=lines.append)
    with pytest.raises(PairsError, match="not an indexed build"):
        make_pairs(PairSpec(data=str(tmp_path), ckpt=str(tiny_run)), tmp_path / "p2", use_ray=False, log=lines.append)
    # an index whose shards are gone: refused before any task would read them
    import shutil

    (tmp_path / "bare").mkdir()
    shutil.copy(build / "index.duckdb", tmp_path / "bare" / "index.duckdb")
    with pytest.raises(PairsError, match="no finished"):
        make_pairs(PairSpec(data=str(tmp_path / "bare"), ckpt=str(tiny_run)), tmp_path / "p3", use_ray=False, log=lines.append)


def test_dpo_run_starts_at_log2_and_resumes_bit_for_bit(tiny_run, tmp_path):
    from seamgpt.train.checkpoint import load_checkpoint
    from seamgpt.train.config import RunConfig, named_run_config
    from seamgpt.train.trainer import train

    rng = np.random.default_rng(0)
    rows = []
    for i in range(6):  # real-looking pairs on the tiny model's condition size
        r = _row(i, "finetune" if i < 4 else "val", n_points=named_run_config("tiny").model.encoder.n_points)
        r["points"] = rng.uniform(-1, 1, len(r["points"])).astype(np.float32)
        r["anchors"] = np.zeros(0, np.float32)
        r["anchor_width"] = 0
        rows.append(r)
    folder = _pairs_folder(tmp_path / "pairs", rows)
    cfg = RunConfig.from_dict(json.loads((tiny_run / "config.json").read_text()))
    t = cfg.train
    t.objective, t.max_steps, t.ckpt_every, t.log_every, t.eval_every, t.eval_samples = "dpo", 4, 2, 1, 2, 2
    t.batch_size, t.grad_accum, t.lr, t.warmup_steps, t.split = 2, 1, 1e-3, 1, "finetune"
    with pytest.raises(ValueError, match="needs --init-from"):
        train(cfg, str(folder), tmp_path / "none", progress=False)
    assert not (tmp_path / "none").exists()
    train(cfg, str(folder), tmp_path / "a", init_from=str(tiny_run), progress=False)
    train(cfg, str(folder), tmp_path / "b", init_from=str(tiny_run), progress=False, on_step=lambda d: d >= 3)
    train(cfg, str(folder), tmp_path / "b", progress=False, resume=True)
    la = [json.loads(x) for x in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    lb = [json.loads(x) for x in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert la[0]["loss"] == pytest.approx(math.log(2), abs=1e-6) and la[0]["ref_kl"] == pytest.approx(0.0, abs=1e-6)
    assert [r["loss"] for r in la] == [r["loss"] for r in lb]
    assert "val_pair_acc" in la[1] and la[-1]["ref_kl"] != 0.0
    ca, cb = load_checkpoint(tmp_path / "a"), load_checkpoint(tmp_path / "b")
    for k in ca.model_state:
        assert torch.equal(ca.model_state[k], cb.model_state[k]), k


def test_eval_preference_smoke_scores_every_model_on_the_same_meshes(tmp_path):
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    out = tmp_path / "ep.json"
    r = subprocess.run([sys.executable, str(repo / "bench" / "eval_preference.py"), "--smoke", "--json", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.with_name("eval_preference_smoke.json").read_text())
    a, b = res["models"]
    assert res["meshes"] == 2 and [m["asset_id"] for m in a["per_mesh"]] == [m["asset_id"] for m in b["per_mesh"]]
    for m in a["per_mesh"]:
        assert m["valid"] and m["cost"] == pytest.approx(m["distortion"] + 0.01 * m["charts"] + 0.02 * m["seam"])
    assert a["median_cost"] == pytest.approx(float(np.median([m["cost"] for m in a["per_mesh"]])))
    assert "median_cost_ratio" in b and "median_cost_ratio" not in a
