"""Blender baselines and flattener (the optional `seamgpt[blender]` extra, `bpy==5.0.1`).

    pip install 'seamgpt[blender]'
    seamgpt infer MESH --seams artist --flattener blender -o out.glb    # MINIMUM_STRETCH per chart
    seamgpt eval ../shared/meshes/fam --out eval_fam                     # adds the smartuv row
    # smoke: python -c "from seamgpt.infer.backend.blender import smart_uv_project; import numpy as np; \
print(smart_uv_project(np.eye(3), np.array([[0, 1, 2]])))"

Blender runs in a separate Python process (`python -m seamgpt.infer.backend._blender_worker`), one per call,
with the scene reset to factory settings first: a crash, a hang or leftover state in Blender
cannot take the caller down, and a timeout turns a hang into a clear error.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from seamgpt.infer.backend.disk import Chart

TIMEOUT_S = 600


def require_bpy() -> None:
    if importlib.util.find_spec("bpy") is None:
        raise ImportError("Blender is not installed: pip install 'seamgpt[blender]' (bpy==5.0.1)")


def _run(vertices: np.ndarray, faces: np.ndarray, mode: str, timeout: float = TIMEOUT_S) -> np.ndarray:
    """(F, 3, 2) float64 per-corner UVs from Blender (mode: 'smart' or 'min_stretch')."""
    require_bpy()
    with tempfile.TemporaryDirectory(prefix="seamgpt_blender_") as d:
        inp, out = Path(d) / "in.npz", Path(d) / "out.npy"
        np.savez(inp, vertices=np.asarray(vertices, np.float64), faces=np.asarray(faces, np.int64), mode=np.array(mode))
        # run in the folder that holds the seamgpt package (a checkout's root, or site-packages),
        # so `-m seamgpt...` finds this same seamgpt and nothing in the user's working folder
        repo = str(Path(sys.modules[__package__.partition(".")[0]].__file__).resolve().parents[1])
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "seamgpt.infer.backend._blender_worker", str(inp), str(out)],
                cwd=repo, capture_output=True, text=True, timeout=timeout,
            )
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"Blender {mode} unwrap timed out after {timeout:.0f} s") from exc
        if proc.returncode != 0 or not out.is_file():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise RuntimeError(f"Blender {mode} unwrap failed (exit {proc.returncode}): {' | '.join(tail)}")
        uv = np.load(out)
    if uv.shape != (len(faces), 3, 2):
        raise RuntimeError(f"Blender returned UVs of shape {uv.shape}, expected {(len(faces), 3, 2)}")
    return uv


def smart_uv_project(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Blender's Smart UV Project (default angle limit 66 degrees) on the whole mesh.

    vertices : (V, 3) float64; faces : (F, 3) int64 -> corner_uv (F, 3, 2) float64
    """
    return _run(vertices, faces, "smart")


def blender_flatten_charts(vertices: np.ndarray, charts: list[Chart]) -> list[np.ndarray | None]:
    """MINIMUM_STRETCH unwrap of every chart (all charts in one Blender call: they are disjoint
    pieces, so Blender's islands are our charts). Returns (n_i, 2) UVs per chart, scaled to the
    chart's 3D area and counter-clockwise, or None where Blender's result is not usable."""
    from seamgpt.infer.backend.flatten import _orient_and_scale

    offs = np.cumsum([0] + [len(c.parent) for c in charts])
    pos = np.concatenate([vertices[c.parent] for c in charts])
    faces = np.concatenate([c.faces + o for c, o in zip(charts, offs[:-1])])
    corner = _run(pos, faces, "min_stretch")
    out: list[np.ndarray | None] = []
    f0 = 0
    for c, o in zip(charts, offs[:-1]):
        m = len(c.faces)
        cu = corner[f0 : f0 + m]
        f0 += m
        uv = np.full((len(c.parent), 2), np.nan)
        uv[c.faces.reshape(-1)] = cu.reshape(-1, 2)
        # within one chart every corner of a vertex must carry one UV (no seams inside a chart)
        if not np.allclose(uv[c.faces], cu, atol=1e-6) or not np.isfinite(uv).all():
            out.append(None)
            continue
        out.append(_orient_and_scale(uv, vertices[c.parent], c.faces))
    return out
