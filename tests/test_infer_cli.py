"""`seamgpt infer` end to end on small meshes, and its clear errors on bad input."""

import json

import numpy as np
import pytest

from seamgpt.cli import main
from seamgpt.seam_extract.io import load_mesh
from seamgpt.seam_extract.procedural import uv_cylinder, uv_torus
from seamgpt.seam_extract.seams import seam_segments, uv_islands
from seamgpt.seam_extract.segments import write_segments_ply


def write_obj_with_uv(path, mesh):
    """OBJ with one vt per face corner (keeps the artist seams)."""
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in mesh.vertices]
    uv = mesh.corner_uv.reshape(-1, 2)
    lines += [f"vt {u!r} {v!r}" for u, v in uv.astype(np.float64)]
    for i, (a, b, c) in enumerate(mesh.faces + 1):
        t = 3 * i + 1
        lines.append(f"f {a}/{t} {b}/{t + 1} {c}/{t + 2}")
    path.write_text("\n".join(lines) + "\n")


def _signed(uv, faces):
    t = uv[faces]
    return (t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0])


@pytest.mark.parametrize("make", [uv_cylinder, uv_torus])
def test_infer_artist_writes_everything(tmp_path, make, capsys):
    src = tmp_path / "in.obj"
    write_obj_with_uv(src, make())
    mesh = load_mesh(src)
    out = tmp_path / "res" / "out.glb"
    assert main(["infer", str(src), "--seams", "artist", "-o", str(out), "--max-distortion", "0"]) == 0
    rep = json.loads((tmp_path / "res" / "out.json").read_text())
    for key in ("mesh", "mesh_other", "seams", "report", "uv_png", "views_png"):
        assert (tmp_path / "res" / rep["outputs"][key].split("/")[-1]).stat().st_size > 0
    assert rep["charts"] == int(uv_islands(mesh).max()) + 1 + sum(v["cuts"] for k, v in rep["extra_cuts"].items() if isinstance(v, dict) and k in ("split", "fallback"))
    assert rep["distortion"]["flipped_frac"] == 0
    for stage in ("snap_and_paths", "cut", "disk", "flatten", "pack", "total"):
        assert rep["timings"][stage] >= 0
    # the written meshes read back with the input's faces and flip-free UVs in [0, 1]
    import trimesh

    for path in (out, out.with_suffix(".obj")):
        tm = trimesh.load(path, force="mesh", process=False)
        assert len(tm.faces) == mesh.n_faces
        uv = np.asarray(tm.visual.uv, np.float64)
        assert np.isfinite(uv).all() and uv.min() >= -1e-6 and uv.max() <= 1 + 1e-6
        assert (_signed(uv, np.asarray(tm.faces)) > 0).all()
    back = load_mesh(out.with_suffix(".obj"))
    assert int(uv_islands(back).max()) + 1 == rep["charts"]


def test_infer_seam_file(tmp_path):
    m = uv_torus()
    src = tmp_path / "torus.obj"
    write_obj_with_uv(src, m)
    seams = tmp_path / "seams.ply"
    write_segments_ply(seams, seam_segments(m) + 1e-4)  # slightly off the mesh: snapped back
    out = tmp_path / "t.obj"
    assert main(["infer", str(src), "--seams", str(seams), "-o", str(out), "--no-previews", "--flattener", "lscm",
                 "--max-distortion", "0"]) == 0
    rep = json.loads(out.with_suffix(".json").read_text())
    assert rep["charts"] == 1 and rep["snap"]["n_direct"] == len(seam_segments(m))
    assert rep["extra_cuts"]["genus"]["cuts"] == 0


def _err(capsys):
    return capsys.readouterr().err


def test_error_mesh_without_faces(tmp_path, capsys):
    p = tmp_path / "points.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    assert main(["infer", str(p), "-o", str(tmp_path / "o.glb")]) == 2
    err = _err(capsys)
    assert "points.obj" in err and ("face" in err or "empty" in err)


def test_error_unreadable_file(tmp_path, capsys):
    p = tmp_path / "junk.glb"
    p.write_bytes(b"glTF\x02\x00\x00\x00garbage" * 3)
    assert main(["infer", str(p), "-o", str(tmp_path / "o.glb")]) == 2
    assert "junk.glb" in _err(capsys)
    assert main(["infer", str(tmp_path / "missing.obj"), "-o", str(tmp_path / "o.glb")]) == 2
    assert "missing.obj" in _err(capsys)


def test_error_seam_file_does_not_fit(tmp_path, capsys):
    m = uv_torus()
    src = tmp_path / "torus.obj"
    write_obj_with_uv(src, m)
    far = tmp_path / "far.ply"
    write_segments_ply(far, seam_segments(m) * 3 + 10)
    assert main(["infer", str(src), "--seams", str(far), "-o", str(tmp_path / "o.glb")]) == 2
    err = _err(capsys)
    assert "far.ply" in err and "do not fit" in err
    bad = tmp_path / "bad.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n")
    assert main(["infer", str(src), "--seams", str(bad), "-o", str(tmp_path / "o.glb")]) == 2
    assert "bad.ply" in _err(capsys)
    assert main(["infer", str(src), "--seams", str(tmp_path / "nope.ply"), "-o", str(tmp_path / "o.glb")]) == 2
    assert "nope.ply" in _err(capsys)


def test_error_artist_seams_without_uv(tmp_path, capsys):
    m = uv_torus()
    p = tmp_path / "plain.obj"
    p.write_text("\n".join([f"v {x} {y} {z}" for x, y, z in m.vertices] + [f"f {a} {b} {c}" for a, b, c in m.faces + 1]) + "\n")
    assert main(["infer", str(p), "--seams", "artist", "-o", str(tmp_path / "o.glb")]) == 2
    err = _err(capsys)
    assert "plain.obj" in err and "no UVs" in err


def test_error_bad_output_suffix(tmp_path, capsys):
    src = tmp_path / "in.obj"
    write_obj_with_uv(src, uv_torus())
    assert main(["infer", str(src), "-o", str(tmp_path / "o.fbx")]) == 2
    assert "o.fbx" in _err(capsys)


def test_model_source_needs_ckpt(tmp_path, capsys, monkeypatch):
    """An install without the shipped weights (a build that left the package data out)."""
    import seamgpt.train.shipped

    monkeypatch.setattr(seamgpt.train.shipped, "SHIPPED", tmp_path / "absent.safetensors")
    src = tmp_path / "in.obj"
    write_obj_with_uv(src, uv_torus())
    assert main(["infer", str(src), "--seams", "model", "-o", str(tmp_path / "o.glb")]) == 2
    assert "--ckpt" in _err(capsys)
