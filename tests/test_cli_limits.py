"""The one-mesh commands' time and memory limits, and clear one-line errors where a new user
used to get a traceback or a wrong hint (issue 11)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from seamgpt.seam_extract.limits import DEFAULT_MEMORY_MB, DEFAULT_TIMEOUT_S, LimitExceeded, resource_limits
from seamgpt.seam_extract.procedural import uv_cube
from seamgpt.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_defaults_are_the_data_engines():
    from seamgpt.pipeline.spec import BuildConfig

    assert (DEFAULT_TIMEOUT_S, DEFAULT_MEMORY_MB) == (BuildConfig().asset_timeout_s, BuildConfig().asset_memory_mb)


def test_time_limit_interrupts_python_work():
    t0 = time.monotonic()
    with pytest.raises(LimitExceeded, match=r"job: over the 0.5 s time limit"):
        with resource_limits("job", timeout_s=0.5, memory_mb=0):
            time.sleep(300)
    assert time.monotonic() - t0 < 120  # the watchdog's own start-up is slow on a loaded machine
    with resource_limits("job", timeout_s=5, memory_mb=0):  # a quick body is left alone
        pass
    time.sleep(0.2)


def _limits_child(body: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run `body` (indented under resource_limits, as L) in a fresh interpreter; the module is
    loaded by path so the child starts fast on a busy machine."""
    code = ("import ctypes, importlib.util, signal, time\n"
            f"spec = importlib.util.spec_from_file_location('limits', {str(REPO / 'seam_extract' / 'limits.py')!r})\n"
            "L = importlib.util.module_from_spec(spec)\nspec.loader.exec_module(L)\n" + body)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout,
                          env={"PATH": "/usr/bin:/bin"})


def test_time_limit_stops_native_code_that_does_not_return():
    # SIGUSR2 blocked stands for native code that never gives Python a chance to raise; it lets
    # other threads run (time.sleep releases the interpreter lock), so the limit's own thread ends
    # the process: the line, with its newline, and exit status 2 (was SIGKILL, 137, from outside)
    r = _limits_child("with L.resource_limits('stuck.glb', timeout_s=0.5, memory_mb=0, grace_s=0.5):\n"
                      "    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR2})\n    time.sleep(600)\n")
    assert r.returncode == 2, r.stderr
    assert r.stderr == "seamgpt: error: stuck.glb: over the 0.5 s time limit (--timeout); stopped\n"


def test_time_limit_ends_native_code_that_holds_the_interpreter_lock():
    # a ctypes.PyDLL call keeps the lock (as libigl's SLIM does): no thread of the process runs;
    # faulthandler's C timer ends it (exit status 1, was SIGKILL) and the watchdog prints the line
    r = _limits_child("with L.resource_limits('stuck.glb', timeout_s=0.5, memory_mb=0, grace_s=0.5):\n"
                      "    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR2})\n"
                      "    ctypes.PyDLL(None).sleep(600)\n")
    assert r.returncode == 1, r.stderr
    assert r.stderr == "seamgpt: error: stuck.glb: over the 0.5 s time limit (--timeout); stopped\n"


def test_rss_mode_stops_a_body_that_fills_memory():
    """The host-side cap kept on CUDA: a thread watches the resident set."""
    r = _limits_child("import numpy as np\n"
                      "try:\n"
                      "    with L.resource_limits('m.glb', timeout_s=0, memory_mb=200, memory_mode='rss'):\n"
                      "        blocks = []\n"
                      "        for _ in range(400):\n"
                      "            blocks.append(np.ones(1 << 20)); time.sleep(0.005)\n"
                      "    print('finished')\n"
                      "except L.LimitExceeded as e:\n"
                      "    print('stopped:', e)\n")
    assert r.stdout.strip() == "stopped: m.glb: out of memory: over the 200 MB cap (--memory-mb)", r.stdout + r.stderr


def test_memory_cap_refuses_and_is_lifted_after():
    with pytest.raises(LimitExceeded, match=r"big.obj: out of memory: over the 256 MB cap"):
        with resource_limits("big.obj", timeout_s=0, memory_mb=256):
            np.ones(1 << 30)  # 8 GB
    a = np.empty(1 << 28)  # 2 GB of address space once the cap is gone
    assert a.nbytes == 2 << 30


def _cube_glb(tmp_path):
    from gltf_fixtures import gltf_document, write_glb

    m = uv_cube(n=1)
    key = np.concatenate([m.vertices[m.faces].reshape(-1, 3), m.corner_uv.reshape(-1, 2)], 1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    return write_glb(tmp_path / "cube.glb", *gltf_document(uniq[:, :3], inv.reshape(-1, 3), uniq[:, 3:]))


@pytest.mark.parametrize("cmd", ["seams", "tokens", "infer"])
def test_commands_report_their_limits_in_one_line(tmp_path, monkeypatch, capsys, cmd):
    import seamgpt.seam_extract.io

    path = _cube_glb(tmp_path)
    extra = ["-o", str(tmp_path / "o.glb"), "--no-previews"] if cmd == "infer" else []

    def slow(*a, **k):
        time.sleep(300)

    monkeypatch.setattr(seamgpt.seam_extract.io, "load_mesh", slow)
    assert main([cmd, str(path), "--timeout", "0.5", *extra]) == 2
    err = capsys.readouterr().err
    assert "cube.glb: over the 0.5 s time limit (--timeout)" in err and "Traceback" not in err

    def greedy(*a, **k):
        return np.ones(1 << 31)

    monkeypatch.setattr(seamgpt.seam_extract.io, "load_mesh", greedy)
    assert main([cmd, str(path), "--memory-mb", "128", *extra]) == 2
    assert "cube.glb: out of memory: over the 128 MB cap (--memory-mb)" in capsys.readouterr().err


def _manifest(tmp_path, name, path_col):
    base = {"asset_id": ["a" * 64], "source": ["s"], "source_uid": ["u"], "file_type": ["obj"]}
    p = tmp_path / f"{name}.parquet"
    pq.write_table(pa.table({**base, "path": path_col}), p)
    return p


@pytest.mark.parametrize("name,col,reason", [
    ("null", pa.array([None], pa.string()), r"column 'path' has 1 NULL value\(s\) \(first in row 0\)"),
    ("int", pa.array([5]), "column 'path' must hold strings, not int64"),
    ("list", pa.array([["a", "b"]]), r"column .path. must hold strings, not list<\w+: string>"),
])
def test_manifest_with_a_bad_path_column(tmp_path, capsys, name, col, reason):
    import re

    m = _manifest(tmp_path, name, col)
    assert main(["data", "build", str(m), "-o", str(tmp_path / "out"), "--no-ray", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert re.search(reason, err) and str(m) in err and "Traceback" not in err


def test_new_user_mistakes_get_a_pointed_message(tmp_path, capsys):
    folder = tmp_path / "meshes"
    folder.mkdir()
    afile = tmp_path / "afile"
    afile.write_text("x")
    cube = _cube_glb(tmp_path)
    cases = [
        (["data", "build", str(_manifest(tmp_path, "ok", pa.array(["x.obj"]))), "-o", str(afile)], "exists and is not a folder"),
        (["data", "build", str(folder), "-o", str(tmp_path / "o")], f"seamgpt data manifest folder {folder} -o manifest.parquet"),
        (["infer", str(folder), "-o", str(tmp_path / "o.glb")], "is a folder, so -o is an output folder"),
        (["infer", str(folder), "-o", str(tmp_path / "o")], "no mesh files under it"),
        (["eval", str(cube), "--out", str(tmp_path / "ev")], "is a file; eval takes a benchmark folder"),
        (["eval", str(folder), "--out", str(tmp_path / "ev"), "--methods", "xatlas,seams"], "--methods seams needs --seams-dir"),
        (["eval", str(folder), "--out", str(tmp_path / "ev"), "--seams-dir", str(tmp_path / "nope")], "seams folder not found"),
    ]
    for argv, msg in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err and "Errno" not in err, (argv, err)
    assert not (tmp_path / "ev").exists()
