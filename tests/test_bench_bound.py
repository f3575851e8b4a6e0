"""bench/bench_bound.py and bench/bench_big.py --smoke: they run offline and write their JSON."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
pytest.importorskip("xatlas")


@pytest.mark.slow
def test_bench_bound_smoke(tmp_path):
    import bench_bound

    out = tmp_path / "b.json"
    assert bench_bound.main(["--smoke", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    s = d["smoke"]["summary"]
    assert s["auto_valid"] == s["meshes"] >= 4
    assert s["auto"]["worst_chart"] <= d["smoke"]["tau"] + 1e-9
    assert "packing" in s and "artist" in s


@pytest.mark.slow
def test_bench_big_smoke(tmp_path):
    import bench_big

    out = tmp_path / "g.json"
    assert bench_big.main(["--smoke", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["failures"] == 0 and len(d["rows"]) >= 8


def test_model_summary_survives_a_mesh_that_auto_leaves_uncut():
    """A mesh auto leaves as one chart without a seam (a tube) must not end the benchmark at its
    summary: the seam ratio there is 1 when the model cut nothing either, left out when it did."""
    import bench_bound

    row = lambda charts, seam, mean: {"charts": charts, "seam_length": seam, "mean": mean, "valid": True, "seconds": 1.0}  # noqa: E731
    rows = [{"auto": row(1, 0.0, 0.0), "xatlas": row(10, 5.0, 0.1), "model": row(5, 2.0, 0.06)},
            {"auto": row(1, 0.0, 0.0), "xatlas": row(10, 5.0, 0.1), "model": row(1, 0.0, 0.0)},
            {"auto": row(4, 2.0, 0.05), "xatlas": row(8, 4.0, 0.1), "model": row(2, 3.0, 0.05)}]
    m = bench_bound.summarise(rows)["model"]
    assert m["meshes"] == 3 and m["valid"] == 3
    assert m["seam_over_auto"] == pytest.approx(1.25)  # median of 1 (both uncut) and 1.5; the first left out
    assert m["charts_over_auto"] == pytest.approx(1.0) and m["fewer_charts_than_auto"] == 1 and m["more_charts_than_auto"] == 1
    assert m["charts_over_xatlas"] == pytest.approx(0.25) and m["lower_than_xatlas"] == 3
