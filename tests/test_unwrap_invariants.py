"""The unwrap's product invariants are raised, not asserted: they hold under `python -O` too
(issue 11)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

_BREAK = {
    # the packer mirrors every chart: every face flips
    "flip": "import seamgpt.infer.backend.unwrap as U\nreal = U.pack_charts\n"
            "def bad(*a, **k):\n    packed, name = real(*a, **k)\n    return [p * [-1.0, 1.0] for p in packed], name\n"
            "U.pack_charts = bad\n",
    # a chart is duplicated between the disk step and the flattener (its faces twice)
    "lost": "import seamgpt.infer.backend.unwrap as U\nreal = U.ensure_disks\n"
            "def bad(charts, v, **k):\n    charts, more = real(charts, v, **k)\n    return charts + charts[:1], more\n"
            "U.ensure_disks = bad\n",
    "nan": "import seamgpt.infer.backend.unwrap as U, numpy as np\nreal = U.pack_charts\n"
           "def bad(*a, **k):\n    packed, name = real(*a, **k)\n    packed[0] = packed[0] * np.nan\n    return packed, name\n"
           "U.pack_charts = bad\n",
}


@pytest.mark.parametrize("kind,message", [("flip", "flipped"), ("lost", "lost or duplicated a face"), ("nan", "NaN UVs")])
def test_broken_unwrap_raises_under_python_O(kind, message):
    code = _BREAK[kind] + (
        "from seamgpt.seam_extract.procedural import uv_cube\nfrom seamgpt.seam_extract.seams import seam_edge_mask\n"
        "m = uv_cube(n=2)\ntry:\n    U.unwrap(m, seam_edge_mask(m), U.UnwrapConfig(pack=U.PackConfig(packer='shelf')))\n"
        "except U.UnwrapError as e:\n    print('RAISED', e)\nelse:\n    print('PASSED SILENTLY')\n")
    r = subprocess.run([sys.executable, "-O", "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120,
                       env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-2000:]
    assert "RAISED" in r.stdout and message in r.stdout, r.stdout


def test_clean_unwrap_passes_its_checks():
    from seamgpt.infer.backend.pack import PackConfig
    from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap
    from seamgpt.seam_extract.procedural import uv_cube
    from seamgpt.seam_extract.seams import seam_edge_mask

    m = uv_cube(n=2)
    assert unwrap(m, seam_edge_mask(m), UnwrapConfig(pack=PackConfig(packer="shelf"))).n_charts >= 1
