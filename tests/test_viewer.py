"""The web viewer (`infer.viewer`): one self-contained page per `seamgpt infer` output, its
figures equal to the report's, and a real headless Chromium that draws it (skipped without one)."""

import base64
import hashlib
import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from seamgpt.cli import main
from seam_extract.procedural import uv_torus
from test_infer_cli import write_obj_with_uv

from infer.viewer import THREE_DIR, THREE_FILES


def _page_data(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="seamgpt-data">(.*?)</script>', html, re.S)
    assert m, "no embedded data"
    return json.loads(m.group(1))


def _decode(s, dtype):
    return np.frombuffer(base64.b64decode(s), dtype)


@pytest.fixture(scope="module")
def torus_out(tmp_path_factory):
    d = tmp_path_factory.mktemp("viewer")
    src = d / "torus.obj"
    write_obj_with_uv(src, uv_torus())
    out = d / "out" / "torus.glb"
    assert main(["infer", str(src), "--seams", "artist", "--compare", "xatlas", "-o", str(out), "--no-previews"]) == 0
    return out


def test_html_beside_output_self_contained(torus_out):
    page = torus_out.with_suffix(".html")
    rep = json.loads(torus_out.with_suffix(".json").read_text())
    assert rep["outputs"]["html"] == str(page)
    html = page.read_text()
    # no server, no network: nothing is fetched by a tag
    assert not re.search(r"<(script|link|img|iframe)[^>]*\s(src|href)=", html, re.I)
    # three.js embedded as its unmodified release files
    for name in THREE_FILES.values():
        assert (THREE_DIR / name).read_text() in html
    src = json.loads((THREE_DIR / "SOURCE.json").read_text())
    for name, meta in src["files"].items():
        assert hashlib.sha256((THREE_DIR / name).read_bytes()).hexdigest() == meta["sha256"], name
    assert (THREE_DIR / "LICENSE").read_text().startswith("The MIT License")


def test_viewer_figures_are_the_reports(torus_out):
    rep = json.loads(torus_out.with_suffix(".json").read_text())
    data = _page_data(torus_out.with_suffix(".html").read_text())
    names = [v["name"] for v in data["variants"]]
    assert names == ["artist", "xatlas", "input UVs"]
    n_faces = len(_decode(data["faces"], np.uint32)) // 3
    assert n_faces == rep["faces"]
    for v, want in ((data["variants"][0], rep["distortion"]), (data["variants"][1], rep["compare"]["xatlas"]["distortion"])):
        stretch = _decode(v["stretch"], np.float32)
        assert len(stretch) == n_faces
        assert np.nanmean(stretch) == pytest.approx(want["mean"], rel=1e-5)
        assert v["distortion"]["mean"] == pytest.approx(want["mean"], rel=1e-9)
        chart = _decode(v["chart"], np.uint32)
        assert v["n_charts"] == int(chart.max()) + 1
    assert data["variants"][0]["n_charts"] == rep["charts"]
    seams = _decode(data["variants"][0]["seams"], np.uint32)
    assert len(seams) == 2 * rep["seam_edges"]


def test_no_html(tmp_path):
    src = tmp_path / "torus.obj"
    write_obj_with_uv(src, uv_torus())
    out = tmp_path / "t.glb"
    assert main(["infer", str(src), "-o", str(out), "--no-html", "--no-previews"]) == 0
    assert not out.with_suffix(".html").exists()
    assert "html" not in json.loads(out.with_suffix(".json").read_text())["outputs"]


def _chromium():
    for name in (os.environ.get("SEAMGPT_CHROMIUM"), "chromium", "chromium-browser"):
        if name and shutil.which(name):
            return shutil.which(name)
    pytest.skip("no Chromium (apt-get install chromium; or set SEAMGPT_CHROMIUM)")


def _run_chromium(exe, tmp_path, url, *extra):
    cmd = [exe, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
           "--window-size=1200,700", "--hide-scrollbars", "--virtual-time-budget=15000",
           f"--user-data-dir={tmp_path / 'profile'}", *extra, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _checker_score(png):
    """(non-background fraction, checker fraction) of the 3D panel: the checker is many short
    runs of dark between light pixels along rows; a shaded grey surface has almost none."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"), np.float64)
    h, w, _ = img.shape
    panel = img[80: h - 60, 10: int(w * 0.5)]  # the 3D canvas: left of the UV layout, below the bar
    bg = np.array([0xE9, 0xED, 0xF2])
    fg = np.abs(panel - bg).sum(-1) > 30
    lum = panel @ np.array([0.299, 0.587, 0.114])
    dark, light = (lum < 90) & fg, (lum > 170) & fg
    # a dark->light change within 6 pixels along a row, inside the mesh
    trans = (dark[:, :-6] & light[:, 6:]) | (light[:, :-6] & dark[:, 6:])
    return float(fg.mean()), float(trans.sum() / max(fg.sum(), 1))


def test_chromium_draws_checker(torus_out, tmp_path):
    exe = _chromium()
    url = torus_out.with_suffix(".html").resolve().as_uri()
    dom = _run_chromium(exe, tmp_path, url, "--dump-dom")
    assert dom.returncode == 0, dom.stderr[-2000:]
    head = dom.stdout[:400]
    assert 'data-ready="1"' in head and "data-error" not in head, head
    shots = {}
    for mode in ("checker", "plain"):
        png = tmp_path / f"{mode}.png"
        r = _run_chromium(exe, tmp_path, f"{url}#mode={mode}", f"--screenshot={png}")
        assert r.returncode == 0 and png.is_file(), r.stderr[-2000:]
        shots[mode] = _checker_score(png)
    fg, checker = shots["checker"]
    assert fg > 0.05, f"canvas blank: {fg:.3f} of the 3D panel differs from the background"
    # the control: the same page, no texture, must not look like a checker
    assert checker > 0.02 and checker > 5 * shots["plain"][1], shots
