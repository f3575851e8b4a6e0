"""Outputs that do not overwrite each other by surprise (issue 26), and `seamgpt infer FOLDER`.

The rule (README "Where outputs go"): with no -o a command writes under seamgpt_out/, and
infer's default name carries the seam source (seamgpt_out/spot.artist.glb); a rerun on the same
mesh file and source replaces its own files, anything else that exists is refused without
--overwrite; a path given with -o / --out is used as given and never replaced without it."""

from __future__ import annotations

import csv
import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from seamgpt.infer.inference import output_paths
from seamgpt.seam_extract.procedural import uv_cylinder, uv_torus
from seamgpt.cli import main
from test_infer_cli import write_obj_with_uv

REPO = Path(__file__).resolve().parents[1]
FAST = ["--no-previews", "--no-html", "--flattener", "lscm", "--max-distortion", "0"]


def test_output_names_keep_every_dot_of_the_stem(tmp_path):
    # -o spot.v2.glb wrote spot.obj and spot.json beside it (Path.with_suffix cut at the last dot)
    p = output_paths(tmp_path / "spot.artist.glb")
    assert {k: v.name for k, v in p.items()} == {
        "mesh": "spot.artist.glb", "mesh_other": "spot.artist.obj", "seams": "spot.artist_seams.ply",
        "report": "spot.artist.json", "uv_png": "spot.artist_uv.png", "views_png": "spot.artist_views.png",
        "html": "spot.artist.html"}


def test_default_names_carry_the_seam_source(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    write_obj_with_uv(tmp_path / "torus.obj", uv_torus())
    assert main(["infer", "torus.obj", *FAST]) == 0
    assert main(["infer", "torus.obj", "--seams", "auto", *FAST]) == 0
    out = tmp_path / "seamgpt_out"
    a, b = (json.loads((out / f"torus.{s}.json").read_text()) for s in ("artist", "auto"))
    assert (a["seams"], b["seams"]) == ("artist", "auto")
    assert (out / "torus.artist.glb").is_file() and (out / "torus.auto.glb").is_file()
    # a rerun of the same mesh and source replaces its own files
    before = (out / "torus.artist.json").stat().st_mtime_ns
    assert main(["infer", "torus.obj", *FAST]) == 0
    assert (out / "torus.artist.json").stat().st_mtime_ns > before
    # another file of the same name would replace them: refused, until --overwrite
    (tmp_path / "other").mkdir()
    write_obj_with_uv(tmp_path / "other" / "torus.obj", uv_cylinder())
    capsys.readouterr()
    assert main(["infer", "other/torus.obj", *FAST]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "seamgpt_out/torus.artist.glb: already there" in err
    assert "written for torus.obj" in err and "--overwrite" in err
    assert json.loads((out / "torus.artist.json").read_text())["input"] == "torus.obj"
    assert main(["infer", "other/torus.obj", "--overwrite", *FAST]) == 0
    assert json.loads((out / "torus.artist.json").read_text())["input"] == "other/torus.obj"


def test_an_explicit_output_is_never_replaced_without_overwrite(tmp_path, capsys):
    src = tmp_path / "torus.obj"
    write_obj_with_uv(src, uv_torus())
    out = tmp_path / "res" / "t.glb"
    assert main(["infer", str(src), "-o", str(out), "--flattener", "lscm", "--max-distortion", "0"]) == 0
    assert out.with_suffix(".html").is_file() and (out.parent / "t_uv.png").is_file()
    stamp = out.stat().st_mtime_ns
    capsys.readouterr()
    assert main(["infer", str(src), "-o", str(out), *FAST]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and f"{out}: already there" in err and "--overwrite" in err
    assert out.stat().st_mtime_ns == stamp
    # --overwrite replaces the set, and removes the earlier run's files this one does not write
    assert main(["infer", str(src), "-o", str(out), "--overwrite", *FAST]) == 0
    assert out.stat().st_mtime_ns > stamp
    assert not out.with_suffix(".html").exists() and not (out.parent / "t_uv.png").exists()
    rep = json.loads(out.with_suffix(".json").read_text())
    assert sorted(Path(p).name for p in rep["outputs"].values()) == sorted(p.name for p in out.parent.iterdir())


def test_seams_and_partseg_outputs_are_not_replaced_without_overwrite(tmp_path, capsys):
    src = tmp_path / "torus.obj"
    write_obj_with_uv(src, uv_torus())
    ply = tmp_path / "seams.ply"
    assert main(["seams", str(src), "--out", str(ply)]) == 0
    assert main(["seams", str(src), "--out", str(ply)]) == 2
    assert f"{ply}: already there" in capsys.readouterr().err
    assert main(["seams", str(src), "--out", str(ply), "--overwrite"]) == 0
    np.save(tmp_path / "labels.npy", np.zeros(uv_torus().n_faces, np.int64))
    parts = tmp_path / "parts.ply"
    argv = ["partseg", str(src), "--labels", str(tmp_path / "labels.npy"), "-o", str(parts)]
    assert main(argv) == 0
    assert main(argv) == 2
    assert f"{parts}: already there" in capsys.readouterr().err
    assert main(argv + ["--overwrite"]) == 0


def _folder(tmp_path: Path) -> Path:
    d = tmp_path / "meshes"
    (d / "sub").mkdir(parents=True)
    write_obj_with_uv(d / "torus.obj", uv_torus())
    write_obj_with_uv(d / "sub" / "cyl.obj", uv_cylinder())
    (d / "sub" / "broken.obj").write_text("v 0 0 0\nv 1 0 0\n")  # no faces: an error row
    m = uv_cylinder()  # the same stem twice in one folder: both keep their suffix
    (d / "sub" / "cyl.off").write_text(f"OFF\n{m.n_vertices} {m.n_faces} 0\n"
                                       + "".join(f"{x} {y} {z}\n" for x, y, z in m.vertices)
                                       + "".join(f"3 {a} {b} {c}\n" for a, b, c in m.faces))
    return d


def test_infer_folder_unwraps_every_mesh_and_goes_on_after_a_failure(tmp_path, monkeypatch, capsys):
    d = _folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["infer", "meshes", *FAST]) == 1  # one mesh failed
    cap = capsys.readouterr()
    out = tmp_path / "seamgpt_out" / "meshes"
    assert (out / "torus.artist.glb").is_file()
    assert (out / "sub" / "cyl_obj.artist.glb").is_file() and (out / "sub" / "cyl_off.auto.glb").is_file()
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["mesh"] for r in rows] == ["sub/broken.obj", "sub/cyl.obj", "sub/cyl.off", "torus.obj"]
    by = {r["mesh"]: r for r in rows}
    assert by["sub/broken.obj"]["error"] and not by["torus.obj"]["error"]
    assert by["sub/cyl.off"]["seams"] == "auto"  # no UVs: each mesh gets its own default source
    rep = json.loads((out / "torus.artist.json").read_text())
    assert int(by["torus.obj"]["charts"]) == rep["charts"]
    assert float(by["torus.obj"]["distortion"]) == pytest.approx(rep["distortion"]["mean"], abs=1e-4)
    # the table: a header, then one line per mesh; the failed one carries its error on that line
    lines = cap.out.strip().splitlines()
    assert lines[0].split()[:5] == ["mesh", "seams", "faces", "charts", "distortion"] and len(lines) == 2 + len(rows)
    broken = [ln for ln in lines if ln.startswith("sub/broken.obj")]
    assert len(broken) == 1 and "error:" in broken[0] and "no triangle faces" in broken[0]
    assert re.search(r"^torus\.obj\s+artist\s+\d+\s+\d+\s+0\.\d{4}\s+0\.\d{3}\s+\d+\.\d$", cap.out, re.M), cap.out
    assert "sub/broken.obj: error:" in cap.err and "3 of 4 meshes unwrapped" in cap.err
    # rerun: each default name is this mesh's own, so it is replaced; an explicit folder is not
    assert main(["infer", "meshes", *FAST]) == 1
    assert main(["infer", "meshes", "-o", "seamgpt_out/meshes", *FAST]) == 1
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert all("already there" in r["error"] for r in rows if r["mesh"] != "sub/broken.obj")
    assert main(["infer", "meshes", "-o", "seamgpt_out/meshes", "--overwrite", *FAST]) == 1


def _readme_commands() -> list[list[str]]:
    text = (REPO / "README.md").read_text()
    cmds = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #")[0].split(" # ")[0].strip()
            for part in re.split(r"&&|;", line):
                try:
                    words = shlex.split(part)
                except ValueError:
                    continue
                if words[:1] == ["seamgpt"] or words[:2] == ["python", "bench"] or (words[:1] == ["python"] and words[1:2] and words[1].startswith("bench/")):
                    cmds.append(words)
    return cmds


def test_every_readme_command_writes_under_seamgpt_out():
    # a relative output path is used as given, so the README's own paths put it under
    # seamgpt_out/; the real corpora go to a data disk (/data, /shared), written absolute
    cmds = _readme_commands()
    assert len(cmds) > 40
    bad = []
    for words in cmds:
        for flag, value in zip(words, words[1:]):
            if flag in ("-o", "--out", "--output") and value not in ("OUT", "ZIP", "DIR"):
                if not (value.startswith("seamgpt_out/") or value.startswith(("/data/", "/shared/"))):
                    bad.append(" ".join(words))
    assert not bad, bad
