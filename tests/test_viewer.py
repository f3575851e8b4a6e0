"""The web viewer (`infer.outputs.viewer`): one self-contained page per `seamgpt infer` output, its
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
from seamgpt.seam_extract.procedural import uv_torus
from test_infer_cli import write_obj_with_uv

from seamgpt.infer.outputs.viewer import THREE_DIR, THREE_FILES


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


class Browser:
    """Headless Chromium driven over the DevTools protocol on a pipe (--remote-debugging-pipe:
    it reads commands on fd 3 and answers on fd 4, NUL-terminated JSON); no extra package."""

    def __init__(self, exe, profile, width=1200, height=700):
        import fcntl

        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()
        # move the child's ends above fd 4 first, so the dup2 onto 3 and 4 cannot clobber them
        self._child = [fcntl.fcntl(to_r, fcntl.F_DUPFD, 10), fcntl.fcntl(from_w, fcntl.F_DUPFD, 10)]
        os.close(to_r)
        os.close(from_w)
        c_in, c_out = self._child

        def fds():
            os.dup2(c_in, 3)
            os.dup2(c_out, 4)

        self.proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--remote-debugging-pipe", f"--user-data-dir={profile}", "--hide-scrollbars", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=fds, pass_fds=(3, 4))
        for fd in self._child:
            os.close(fd)
        self._w, self._r = to_w, from_r
        self._buf = b""
        self._id = 0
        self.size = (width, height)

    def open(self, url):
        """A new tab on `url` (a tab per page: a file:// page in an about:blank tab swaps renderers)."""
        target = self.send("Target.createTarget", {"url": url, "newWindow": True,
                                                   "width": self.size[0], "height": self.size[1]})["targetId"]
        self.session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": self.size[0], "height": self.size[1], "deviceScaleFactor": 1, "mobile": False}, page=True)

    def send(self, method, params=None, page=False, timeout=120.0):  # generous: CI cores are shared
        import select
        import time

        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if page:
            msg["sessionId"] = self.session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply["result"]
            left = end - time.monotonic()
            if left <= 0 or not select.select([self._r], [], [], left)[0]:
                raise TimeoutError(f"{method}: no answer from Chromium in {timeout} s")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise RuntimeError(f"{method}: Chromium closed the pipe")
            self._buf += chunk

    def eval(self, expr):
        r = self.send("Runtime.evaluate", {"expression": expr, "returnByValue": True, "awaitPromise": True}, page=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait(self, expr, timeout=120.0):
        import time

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                v = self.eval(expr)
            except RuntimeError:  # evaluated while the page is still being replaced: try again
                v = None
            if v:
                return v
            time.sleep(0.2)
        raise TimeoutError(f"{expr}: still false after {timeout} s")

    def mouse(self, kind, x, y):
        p = {"type": kind, "x": x, "y": y, "button": "left" if kind != "mouseMoved" else "none", "clickCount": 1}
        self.send("Input.dispatchMouseEvent", p, page=True)

    def screenshot(self, path):
        path.write_bytes(base64.b64decode(self.send("Page.captureScreenshot", {"format": "png"}, page=True)["data"]))
        return path

    def close(self):
        try:
            self.send("Browser.close", timeout=10)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        os.close(self._w)
        os.close(self._r)


@pytest.fixture
def browser(tmp_path):
    b = Browser(_chromium(), tmp_path / "profile")
    yield b
    b.close()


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


READY = ("document.readyState === 'complete' && (document.documentElement.dataset.ready === '1' "
         "|| document.documentElement.dataset.error || '')")


def test_chromium_draws_checker_and_links_charts(torus_out, tmp_path, browser):
    url = torus_out.with_suffix(".html").resolve().as_uri()
    data = _page_data(torus_out.with_suffix(".html").read_text())
    shots = {}
    for mode in ("checker", "plain"):  # plain: the same page without the texture, the control
        browser.open(f"{url}#mode={mode}")
        assert browser.wait(READY) is True, browser.eval("document.documentElement.dataset.error")
        assert browser.eval("document.documentElement.dataset.mode") == mode
        shots[mode] = _checker_score(browser.screenshot(tmp_path / f"{mode}.png"))
    fg, checker = shots["checker"]
    assert fg > 0.05, f"canvas blank: {fg:.3f} of the 3D panel differs from the background"
    assert checker > 0.02 and checker > 5 * shots["plain"][1], shots

    # hovering a face in the UV layout selects its chart (and highlights its faces on the mesh)
    chart = _decode(data["variants"][0]["chart"], np.uint32)
    f = int(np.flatnonzero(chart == chart.max())[0])
    p = browser.eval(f"seamgptViewer.uvPoint({f})")
    browser.mouse("mouseMoved", p["x"], p["y"])
    assert int(browser.eval("document.documentElement.dataset.selected")) == int(chart[f])
    assert f"chart {int(chart[f])} of" in browser.eval("document.getElementById('pick').textContent")
    # clicking the mesh selects the chart of the face under the cursor
    browser.mouse("mouseMoved", 5, 5)
    q = browser.eval("seamgptViewer.nearestFace()")
    browser.mouse("mousePressed", q["x"], q["y"])
    browser.mouse("mouseReleased", q["x"], q["y"])
    assert int(browser.eval("document.documentElement.dataset.selected")) == int(chart[q["face"]])
    # the toggle: the second source's button shows its figures
    browser.eval("document.querySelectorAll('#sources button')[1].click()")
    assert browser.eval("document.getElementById('label3d').textContent").startswith(data["variants"][1]["name"])
    want = f"{data['variants'][1]['distortion']['mean']:.4f}"
    assert want in browser.eval("document.getElementById('figures').textContent")


def test_eval_report_links_each_cell_to_its_viewer(tmp_path):
    pytest.importorskip("xatlas")
    from seamgpt.infer.evaluate import EvalConfig, run_eval

    bench = tmp_path / "bench"
    bench.mkdir()
    write_obj_with_uv(bench / "torus.obj", uv_torus())
    out = tmp_path / "ev"
    log = []
    rows = run_eval(bench, out, EvalConfig(methods=("xatlas", "artist", "xatlas-seams")), log=log.append)
    assert any(line.startswith("[1/1] torus.obj") for line in log)  # N of M progress
    html = (out / "report.html").read_text()
    links = re.findall(r'<a href="(viewers/[^"#]+)#source=(\d+)">([0-9.]+)</a>', html)
    assert len(links) == len(rows) == 3
    for href, k, text in links:
        data = _page_data((out / href).read_text())
        v = data["variants"][int(k)]
        row = next(r for r in rows if r["method"] == v["name"])
        assert text == f"{row['mean']:.3f}"
        assert v["distortion"]["mean"] == pytest.approx(row["mean"], abs=1e-6)
        assert v["n_charts"] == row["charts"] or v["name"] == "xatlas"  # xatlas counts its own charts
    assert not (tmp_path / "ev2").exists()
    run_eval(bench, tmp_path / "ev2", EvalConfig(methods=("xatlas",), html=False), log=lambda *a: None)
    assert not (tmp_path / "ev2" / "report.html").exists() and not (tmp_path / "ev2" / "viewers").exists()


def test_compare_without_html_still_reported(tmp_path):
    pytest.importorskip("xatlas")
    src = tmp_path / "torus.obj"
    write_obj_with_uv(src, uv_torus())
    out = tmp_path / "t.glb"
    assert main(["infer", str(src), "--compare", "xatlas", "-o", str(out), "--no-html", "--no-previews"]) == 0
    rep = json.loads(out.with_suffix(".json").read_text())
    assert rep["compare"]["xatlas"]["distortion"]["flipped_frac"] == 0 and not out.with_suffix(".html").exists()


# ---- one palette, one camera rule (issue 26) ----------------------------------------------------


def _plate(n: int = 8, stretch=(4.0, 0.25)):
    """A flat n x n quad grid in the xy plane facing +z; UVs scaled by `stretch` (every face the same
    distortion: 2 ln 4 for the default, past the ramp's saturation)."""
    xs = np.linspace(0.0, 1.0, n + 1)
    v = np.array([[x, y, 0.0] for y in xs for x in xs])
    f = []
    for j in range(n):
        for i in range(n):
            a, b, c, d = j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i + 1, (j + 1) * (n + 1) + i
            f += [(a, b, c), (a, c, d)]
    f = np.array(f, np.int64)
    return v, f, v[f][:, :, :2] * np.array(stretch)


def _box(size):
    import trimesh

    m = trimesh.creation.box(extents=size)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def test_view_direction_frames_the_broad_side():
    from seamgpt.infer.outputs.viewer import view_direction

    front = np.array([0.0, np.sin(np.arctan2(0.25, 1.55)), np.cos(np.arctan2(0.25, 1.55))])
    assert np.allclose(view_direction(*_box((1.0, 1.6, 0.5))), front)  # a figure wider than deep: its front
    assert np.allclose(view_direction(*_box((1.0, 1.0, 1.05))), front)  # a tie: glTF's front, +z
    side = view_direction(*_box((0.6, 1.0, 1.8)))  # long along z, as spot (it faces -z): in profile
    assert np.allclose(side, front[[2, 1, 0]])
    top = view_direction(*_box((2.0, 0.1, 2.0)))  # lying flat: from 60 degrees above
    assert top[1] == pytest.approx(np.sin(np.radians(60))) and np.linalg.norm(top) == pytest.approx(1)


@pytest.mark.shared
def test_spot_opens_in_profile_not_from_behind(shared_meshes):
    from seamgpt.infer.outputs.viewer import view_direction
    from seamgpt.seam_extract.io import load_mesh

    spot = load_mesh(shared_meshes / "fam" / "common3d" / "spot.obj")
    v = spot.vertices
    assert v[v[:, 1] > 0.85, 2].mean() < 0  # the horns (the head) are at -z: from +z, the old camera saw its back
    d = view_direction(spot.vertices, spot.faces)
    assert d[0] > 0.95 and abs(d[2]) < 1e-9


def test_page_and_pngs_share_one_palette(tmp_path):
    from PIL import Image

    from seamgpt.infer.outputs.preview import FOLD_RGB, SEAM_RGB, STRETCH_STOPS, mesh_views_png, palette, rgb8, stretch_rgb
    from seamgpt.infer.outputs.viewer import HERE, Variant, viewer_html

    v, f, uv = _plate()
    data = _page_data(viewer_html(v, f, [Variant("plate", uv, np.zeros(len(f), np.int64), np.zeros((0, 2), np.int64))]))
    assert data["palette"] == palette()
    assert np.allclose(stretch_rgb(np.array([0.0, 10.0])), [STRETCH_STOPS[0], STRETCH_STOPS[-1]])
    js = (HERE / "viewer.js").read_text()
    for literal in ("0xe01010", "0.45, 0.0, 0.05", "0.9, 0.0, 0.8"):  # the page's own copies, before
        assert literal not in js
    # seams are SEAM_RGB in the views with and without distortion colouring (grey views had red seams)
    m = uv_torus()
    from seamgpt.seam_extract.seams import seam_segments

    for energy in (None, np.zeros(m.n_faces)):
        png = tmp_path / "v.png"
        mesh_views_png(m.vertices, m.faces, seam_segments(m), png, size=160, energy=energy)
        img = np.asarray(Image.open(png).convert("RGB"), np.int64)
        near = lambda rgb: (np.abs(img - np.array(rgb8(rgb))).sum(-1) < 40).sum()
        assert near(SEAM_RGB) > 50 and near((230 / 255, 20 / 255, 20 / 255)) == 0
    assert rgb8(FOLD_RGB) != rgb8(STRETCH_STOPS[-1])


def test_chromium_shows_the_pngs_colours_and_frames_the_broad_side(tmp_path, browser):
    from seamgpt.infer.outputs.preview import SEAM_RGB, STRETCH_STOPS, stretch_rgb
    from seamgpt.infer.outputs.viewer import Variant, write_viewer

    # a plate facing the camera, every face past the ramp's top: the PNGs' dark red, lit
    v, f, uv = _plate()
    plate = write_viewer(tmp_path / "plate.html", v, f, [Variant("plate", uv, np.zeros(len(f), np.int64),
                                                                 np.array([[0, 1]], np.int64))])
    browser.open(plate.resolve().as_uri() + "#mode=stretch")
    assert browser.wait(READY) is True, browser.eval("document.documentElement.dataset.error")
    # the colour the 3D view is given, read back as sRGB, is the PNGs' (it was taken as linear)
    assert np.allclose(browser.eval("seamgptViewer.shownRGB(0)"), stretch_rgb(np.array([10.0]))[0], atol=2e-3)
    assert np.allclose(browser.eval("seamgptViewer.seamRGB()"), SEAM_RGB, atol=2e-3)
    from PIL import Image

    img = np.asarray(Image.open(browser.screenshot(tmp_path / "plate.png")).convert("RGB"), np.float64)
    h, w, _ = img.shape
    panel = img[100: h - 60, 10: int(w * 0.5)].reshape(-1, 3)
    mesh_px = panel[np.abs(panel - np.array([0xE9, 0xED, 0xF2])).sum(-1) > 60]
    assert len(mesh_px) > 2000
    r, g, b = np.median(mesh_px, axis=0)
    # dark red, as in the PNGs (blue/red 0.11 there), not the raspberry it was drawn as (about 0.36);
    # the fold's magenta is 0.9
    assert r > 60 and g < 0.15 * r and b / r < 0.2, (r, g, b)
    assert STRETCH_STOPS[-1][2] / STRETCH_STOPS[-1][0] < 0.2
    # a mesh long along z (as spot, which faces -z) opens on its side, where the camera was at +z
    bv, bf = _box((0.6, 1.0, 1.8))
    box = write_viewer(tmp_path / "box.html", bv, bf, [Variant("box", np.zeros((len(bf), 3, 2)) + np.eye(3)[:, :2],
                                                               np.zeros(len(bf), np.int64), np.zeros((0, 2), np.int64))])
    browser.open(box.resolve().as_uri())
    assert browser.wait(READY) is True, browser.eval("document.documentElement.dataset.error")
    want = _page_data(box.read_text())["view"]
    assert want[0] > 0.95
    assert np.allclose(browser.eval("seamgptViewer.cameraDirection()"), want, atol=1e-6)
