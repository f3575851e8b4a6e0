"""`seamgpt eval` on a tiny benchmark folder built from procedural meshes."""

import csv

import numpy as np
import pytest

from seamgpt.infer.evaluate import COLUMNS, benchmark_meshes
from seamgpt.cli import main
from seamgpt.seam_extract.procedural import uv_cylinder, uv_torus
from test_infer_cli import write_obj_with_uv


@pytest.fixture
def bench(tmp_path):
    d = tmp_path / "bench"
    d.mkdir()
    write_obj_with_uv(d / "torus.obj", uv_torus())
    write_obj_with_uv(d / "cyl.obj", uv_cylinder())
    return d


def test_eval_writes_rows_and_table(bench, tmp_path, capsys):
    out = tmp_path / "ev"
    assert main(["eval", str(bench), "--out", str(out), "--methods", "xatlas,artist,disk-only"]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert tuple(rows[0].keys())[: len(COLUMNS) - 1] == COLUMNS[:-1]
    assert {(r["mesh"], r["method"]) for r in rows} == {
        (m, k) for m in ("cyl.obj", "torus.obj") for k in ("xatlas", "artist", "disk-only")
    }
    for r in rows:
        assert np.isfinite(float(r["mean"])) and float(r["median"]) <= float(r["p95"]) + 1e-9
        assert int(r["charts"]) >= 1 and float(r["seconds"]) >= 0
        if r["method"] != "xatlas":
            assert float(r["flipped_frac"]) == 0
    by = {(r["mesh"], r["method"]): r for r in rows}
    assert int(by[("cyl.obj", "artist")]["charts"]) == 3
    assert int(by[("torus.obj", "disk-only")]["charts"]) == 1
    table = (out / "table.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| method"))
    assert header == "| method | cyl.obj | torus.obj | Average |"


def test_fam_mapping_names_meshes(bench):
    (bench / "FAM_MAPPING.csv").write_text("benchmark_name,primary_file,alternates,notes\nTorus,torus.obj,,\n")
    assert [(n, p.name) for n, p in benchmark_meshes(bench)] == [("Torus", "torus.obj")]
    (bench / "FAM_MAPPING.csv").write_text("benchmark_name,primary_file,alternates,notes\nEvil,../../etc/passwd,,\n")
    with pytest.raises(ValueError, match="escapes"):
        benchmark_meshes(bench)


def test_eval_bad_arguments(tmp_path, capsys):
    assert main(["eval", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    assert "nowhere" in capsys.readouterr().err
    assert main(["eval", str(tmp_path), "--out", str(tmp_path / "o"), "--methods", "magic"]) == 2
    assert "magic" in capsys.readouterr().err


def test_eval_reads_a_mesh_list(bench, tmp_path, capsys):
    lst = tmp_path / "list.csv"
    lst.write_text(f"mesh,path\norgA/repo/torus.obj,{bench / 'torus.obj'}\ncyl,bench/cyl.obj\n")
    assert [(n, p.name) for n, p in benchmark_meshes(lst)] == [("orgA/repo/torus.obj", "torus.obj"), ("cyl", "cyl.obj")]
    out = tmp_path / "ev"
    assert main(["eval", str(lst), "--out", str(out), "--methods", "disk-only", "--no-html"]) == 0
    assert {r["mesh"] for r in csv.DictReader((out / "results.csv").open())} == {"orgA/repo/torus.obj", "cyl"}
    (tmp_path / "bad.csv").write_text("name,file\na,b\n")
    assert main(["eval", str(tmp_path / "bad.csv"), "--out", str(out)]) == 2
    assert "columns mesh and path" in capsys.readouterr().err
    (tmp_path / "twice.csv").write_text(f"mesh,path\na,{bench / 'torus.obj'}\na,{bench / 'cyl.obj'}\n")
    with pytest.raises(ValueError, match="listed twice"):
        benchmark_meshes(tmp_path / "twice.csv")


def test_eval_scores_seams_against_the_artist_seams(bench, tmp_path):
    out = tmp_path / "ev"
    assert main(["eval", str(bench), "--out", str(out), "--methods", "artist,disk-only", "--max-distortion", "0", "--no-html"]) == 0
    rows = {(r["mesh"], r["method"]): r for r in csv.DictReader((out / "results.csv").open())}
    # the artist's own seams, cut and flattened without the bound, are the artist's seams
    assert float(rows[("cyl.obj", "artist")]["seam_f1"]) == 1.0
    assert float(rows[("cyl.obj", "disk-only")]["seam_f1"]) < 1.0
    assert "Seam F1" in (out / "table.md").read_text()
