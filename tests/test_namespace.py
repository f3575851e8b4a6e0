"""One import namespace (issue 26): the code imports as seamgpt.*, so files named train.py,
infer.py, pipeline.py, tokenizer.py, filters.py or seam_extract.py in the working folder break
nothing: not the console script, not `python -m seamgpt`, not the torchrun line, not the API.

Each command runs in a fresh interpreter in a folder holding those six files (each one
`raise SystemExit("shadowed")`), twice: as installed (no PYTHONPATH; skipped where this
environment's seamgpt is not this checkout) and from the checkout (PYTHONPATH=the repository,
as the other tests' children run). Before issue 26 every one of them but the console script
ended with "shadowed".
"""

from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHADOWS = ("train", "infer", "pipeline", "tokenizer", "filters", "seam_extract")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("shadowed")
    for name in SHADOWS:
        (d / f"{name}.py").write_text('raise SystemExit("shadowed")\n')
    return d


def _env(mode: str) -> dict[str, str]:
    # PYTHONSAFEPATH would keep the working folder off sys.path and make the test vacuous
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSAFEPATH", "PYTHONSTARTUP")}
    env["OMP_NUM_THREADS"] = "1"
    if mode == "checkout":
        env["PYTHONPATH"] = str(REPO)
    return env


def _run(cmd: list[str], cwd: Path, mode: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=_env(mode), capture_output=True, text=True, timeout=timeout)


@functools.cache
def _installed_here(workdir: Path) -> bool:
    r = _run([sys.executable, "-c", "import seamgpt; print(seamgpt.__file__)"], workdir, "installed")
    return r.returncode == 0 and Path(r.stdout.strip()).resolve() == REPO / "seamgpt" / "__init__.py"


@pytest.fixture(scope="module", params=["installed", "checkout"])
def mode(request, workdir) -> str:
    if request.param == "installed" and not _installed_here(workdir):
        pytest.skip("this environment's seamgpt is not installed from this checkout (pip install -e .)")
    return request.param


def test_the_folder_does_shadow_the_old_names(workdir):
    code = ("import importlib\nout = []\nfor n in %r:\n    try:\n        importlib.import_module(n)\n"
            "    except SystemExit as e:\n        out.append(str(e))\nprint(out)\n" % (SHADOWS,))
    r = _run([sys.executable, "-c", code], workdir, "checkout")
    assert r.returncode == 0 and r.stdout.strip() == str(["shadowed"] * len(SHADOWS)), r.stdout + r.stderr


def test_python_m_seamgpt_help(workdir, mode):
    r = _run([sys.executable, "-m", "seamgpt", "--help"], workdir, mode)
    assert r.returncode == 0, r.stderr[-2000:]
    # a command module that fails to import is left out of the help silently: all of them are there
    for command in ("seams", "tokens", "data", "train", "infer", "eval", "blender-addon"):
        assert re.search(rf"^    {command}(\s|$)", r.stdout, re.M), (command, r.stdout)


def test_python_m_seamgpt_train_help(workdir, mode):
    r = _run([sys.executable, "-m", "seamgpt", "train", "--help"], workdir, mode)
    assert r.returncode == 0 and r.stdout.startswith("usage: seamgpt train"), r.stdout[:500] + r.stderr[-2000:]


def test_console_script_help(workdir):
    script = Path(sys.executable).with_name("seamgpt")
    if not script.is_file() or not _installed_here(workdir):
        pytest.skip("no seamgpt console script installed from this checkout beside this python")
    r = _run([str(script), "--help"], workdir, "installed")
    assert r.returncode == 0 and "    train " in r.stdout, r.stdout[:500] + r.stderr[-2000:]


def test_torchrun_line(workdir):
    """README: torchrun --standalone --nproc-per-node 2 -m seamgpt train ... (one worker here)."""
    pytest.importorskip("torch.distributed")
    mode = "installed" if _installed_here(workdir) else "checkout"
    r = _run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "1",
              "-m", "seamgpt", "train", "--help"], workdir, mode, timeout=240)
    assert r.returncode == 0 and "usage: seamgpt train" in r.stdout, r.stdout[-1000:] + r.stderr[-2000:]


def test_python_api(workdir, mode):
    """seamgpt.unwrap with the model's seams (seamgpt.train.generate, the shipped weights; a few
    tokens), once: the other mode imports the sampler and unwraps with the artist's seams."""
    seams = "model" if mode == "installed" or not _installed_here(workdir) else "artist"
    code = (
        "import sys, seamgpt\n"
        "import seamgpt.train.generate\n"
        "from seamgpt.seam_extract.procedural import uv_torus\n"
        f"atlas = seamgpt.unwrap(uv_torus(), seams={seams!r}, max_tokens=13, flattener='lscm', max_distortion=0.0)\n"
        "assert atlas.metrics['folded_frac'] == 0, atlas\n"
        f"old = sorted(n for n in {SHADOWS!r} if n in sys.modules)\n"
        "assert not old, old\n"
        "print(seamgpt.__file__)\nprint(seamgpt.train.generate.__file__)\n"
    )
    r = _run([sys.executable, "-c", code], workdir, mode, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    init, generate = (Path(p).resolve() for p in r.stdout.split())
    assert (init, generate) == (REPO / "seamgpt" / "__init__.py", REPO / "train" / "generate.py")


def test_pyproject_maps_every_package_folder():
    """Every package folder at the root is installed as seamgpt.<folder>, every subpackage listed
    (find cannot discover them through package-dir), and their package data under the new names."""
    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = sorted(p.name for p in REPO.iterdir() if (p / "__init__.py").is_file() and p.name != "seamgpt")
    assert tool["package-dir"] == {f"seamgpt.{f}": f for f in folders}
    want = set()
    for top in ["seamgpt", *folders]:
        for init in (REPO / top).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO).parts
            want.add(".".join(rel) if top == "seamgpt" else ".".join(("seamgpt", *rel)))
    assert sorted(tool["packages"]) == sorted(want)
    for key in tool["package-data"]:
        assert key == "*" or key in want, key
