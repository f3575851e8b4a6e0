"""`seamgpt seams` and `seamgpt tokens` end to end on a generated file."""

from __future__ import annotations

import json

import numpy as np

from gltf_fixtures import gltf_document, write_glb
from seamgpt.seam_extract.procedural import uv_cylinder
from seamgpt.seam_extract.segments import read_segments, write_segments_ply
from seamgpt.cli import main


def _cylinder_glb(tmp_path):
    cyl = uv_cylinder()
    key = np.concatenate([cyl.vertices[cyl.faces].reshape(-1, 3), cyl.corner_uv.reshape(-1, 2)], 1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    return write_glb(tmp_path / "cyl.glb", *gltf_document(uniq[:, :3], inv.reshape(-1, 3), uniq[:, 3:]))


def test_seams_json_and_ply(tmp_path, capsys):
    path = _cylinder_glb(tmp_path)
    out = tmp_path / "s.ply"
    assert main(["seams", str(path), "--json", "--out", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("vertices", "faces", "islands", "seam_edges", "seam_length", "R"):
        assert key in info
    assert info["islands"] == 3 and info["seam_edges"] == 4 + 32
    seg = read_segments(out)
    assert seg.shape == (36, 2, 3)
    assert np.isclose(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).sum(), info["seam_length"])


def test_tokens_reports_exact_round_trip(tmp_path, capsys):
    assert main(["tokens", str(_cylinder_glb(tmp_path)), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["roundtrip_exact"] and info["tokens"] == 6 * info["segments"] + 2
    assert info["max_error_normalised"] <= info["bin_size"]


def test_missing_file_is_one_line_error(tmp_path, capsys):
    assert main(["seams", str(tmp_path / "nope.glb")]) == 2
    err = capsys.readouterr().err.strip()
    assert "nope.glb" in err and "no such file" in err and len(err.splitlines()) == 1


def test_segment_files_round_trip_and_reject_garbage(tmp_path):
    seg = np.random.default_rng(0).normal(size=(20, 2, 3))
    write_segments_ply(tmp_path / "a.ply", seg)
    assert np.array_equal(read_segments(tmp_path / "a.ply"), seg)
    obj = tmp_path / "a.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nl 1 2 3\n")
    assert read_segments(obj).shape == (2, 2, 3)
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n0 0\n")
    import pytest

    with pytest.raises(ValueError, match="bad.ply"):
        read_segments(tmp_path / "bad.ply")
