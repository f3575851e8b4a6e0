"""The add-on's bpy-free half: a Blender mesh's arrays -> OBJ -> `seamgpt infer` (out of process)
-> per-loop UVs and seam edges back. Blender's Python needs no torch, numpy only (it ships it).

    python -m seamgpt.blender_addon.bridge      # CPU smoke run without Blender: a grid of quads, xatlas seams

A Blender polygon of n corners is written as the fan (0, i, i+1), i = 1..n-2, in polygon order,
so the unwrapped OBJ (faces kept in input order) gives every loop its UV: the first triangle
that uses that corner. A seam is an edge whose two polygons disagree on the UV of either
endpoint (the glossary's "seam edge"); cuts the back end makes along a fan diagonal are inside
a polygon and have no Blender edge.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SOURCES = {"ARTIST": "artist", "MODEL": "model", "BASELINE": "xatlas"}  # operator enum -> --seams


@dataclass
class Unwrapped:
    loop_uv: np.ndarray  # (L, 2) float32, one UV per Blender loop
    seams: np.ndarray  # (E,) bool over the Blender edges
    report: dict  # OUT.json of `seamgpt infer`


def fan(loop_start: np.ndarray, loop_total: np.ndarray) -> np.ndarray:
    """(T, 3) int64 loop indices of the fan triangles of every polygon, in polygon order."""
    tris = []
    for s, n in zip(np.asarray(loop_start).tolist(), np.asarray(loop_total).tolist()):
        if n < 3:
            raise ValueError(f"polygon with {n} corners")
        tris.extend((s, s + i, s + i + 1) for i in range(1, n - 1))
    return np.asarray(tris, np.int64).reshape(-1, 3)


def write_obj(path: str | Path, co: np.ndarray, loop_vert: np.ndarray, tri_loops: np.ndarray, loop_uv: np.ndarray | None) -> None:
    """co (V, 3) float; loop_vert (L,) int; tri_loops (T, 3) loop ids; loop_uv (L, 2) or None."""
    lines = ["# seamgpt Blender add-on export"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(co, np.float64).tolist()]
    v = np.asarray(loop_vert, np.int64)[tri_loops] + 1
    if loop_uv is not None:
        lines += [f"vt {u!r} {w!r}" for u, w in np.asarray(loop_uv, np.float64).tolist()]
        t = tri_loops + 1
        lines += [f"f {a}/{d} {b}/{e} {c}/{f}" for (a, b, c), (d, e, f) in zip(v.tolist(), t.tolist())]
    else:
        lines += [f"f {a} {b} {c}" for a, b, c in v.tolist()]
    Path(path).write_text("\n".join(lines) + "\n")


def read_obj_uv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The unwrapped OBJ of `seamgpt infer` (v, vt one per vertex, f a/a b/b c/c): (T, 3, 3) corner
    positions and (T, 3, 2) corner UVs, faces in file order."""
    v, vt, f = [], [], []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            v.append([float(x) for x in parts[1:4]])
        elif parts[0] == "vt":
            vt.append([float(x) for x in parts[1:3]])
        elif parts[0] == "f":
            f.append([[int(i) - 1 for i in c.split("/")[:2]] for c in parts[1:4]])
    fa = np.asarray(f, np.int64).reshape(-1, 3, 2)
    return np.asarray(v, np.float64)[fa[..., 0]], np.asarray(vt, np.float64)[fa[..., 1]]


def loop_uvs(tri_loops: np.ndarray, corner_uv: np.ndarray, n_loops: int) -> np.ndarray:
    """(L, 2) float32: each loop's UV from the first fan triangle that uses it."""
    out = np.full((n_loops, 2), np.nan, np.float64)
    loops, first = np.unique(tri_loops.reshape(-1), return_index=True)  # first occurrence: the first triangle
    out[loops] = corner_uv.reshape(-1, 2)[first]
    if np.isnan(out).any():
        raise ValueError("a loop is in no triangle")
    return out.astype(np.float32)


def seam_edges(edges: np.ndarray, loop_start: np.ndarray, loop_total: np.ndarray, loop_vert: np.ndarray,
               loop_uv: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """(E,) bool: edges whose polygons disagree on the UV of either endpoint (non-manifold: any pair).

    edges (E, 2) vertex pairs; loop_start/loop_total (P,); loop_vert (L,); loop_uv (L, 2)
    """
    edges = np.sort(np.asarray(edges, np.int64), axis=1)
    n_v = int(max(edges.max(initial=0), np.asarray(loop_vert).max(initial=0))) + 1
    # every polygon side (loop l -> next loop in its polygon)
    start = np.repeat(np.asarray(loop_start, np.int64), loop_total)
    idx = np.arange(len(loop_vert))
    nxt = start + (idx - start + 1) % np.repeat(np.asarray(loop_total, np.int64), loop_total)
    a, b = np.asarray(loop_vert, np.int64)[idx], np.asarray(loop_vert, np.int64)[nxt]
    ua, ub = loop_uv[idx], loop_uv[nxt]
    swap = a > b
    lo, hi = np.where(swap, b, a), np.where(swap, a, b)
    u_lo, u_hi = np.where(swap[:, None], ub, ua), np.where(swap[:, None], ua, ub)
    key = lo * n_v + hi
    order = np.argsort(key, kind="stable")
    key, u_lo, u_hi = key[order], u_lo[order], u_hi[order]
    # compare every side with the first side of its edge: any disagreement is a seam
    first = np.r_[True, key[1:] != key[:-1]]
    head = np.maximum.accumulate(np.where(first, np.arange(len(key)), 0))
    differ = (np.abs(u_lo - u_lo[head]).max(1) > tol) | (np.abs(u_hi - u_hi[head]).max(1) > tol)
    seam_keys = np.unique(key[differ])
    ekey = edges[:, 0] * n_v + edges[:, 1]
    return np.isin(ekey, seam_keys)


def command(seamgpt: str, mesh: Path, out: Path, source: str, ckpt: str | None = None, extra: str = "") -> list[str]:
    """The `seamgpt infer` command line; `seamgpt` may be a path or 'python -m seamgpt'."""
    if source not in SOURCES.values():
        raise ValueError(f"unknown seam source {source!r}; choose from {sorted(SOURCES.values())}")
    cmd = [*shlex.split(seamgpt), "infer", str(mesh), "--seams", source, "-o", str(out), "--no-previews", "--no-html"]
    if source == "model":
        if not ckpt:
            raise ValueError("model seams need a checkpoint path")
        cmd += ["--ckpt", str(ckpt)]
    return cmd + shlex.split(extra)


def unwrap_arrays(co, edges, loop_start, loop_total, loop_vert, loop_uv, source: str, *, seamgpt: str = "seamgpt",
                  ckpt: str | None = None, extra: str = "", timeout: float = 3600, workdir: str | None = None) -> Unwrapped:
    """Run `seamgpt infer` on a Blender mesh given as arrays; its loop UVs and seam edges back.

    co (V, 3); edges (E, 2); loop_start, loop_total (P,); loop_vert (L,); loop_uv (L, 2) or None
    (needed by the artist source).
    """
    if source == "artist" and loop_uv is None:
        raise ValueError("artist seams need a UV map on the mesh (use the baseline or model source)")
    tri_loops = fan(loop_start, loop_total)
    with tempfile.TemporaryDirectory(prefix="seamgpt_blender_", dir=workdir) as d:
        src, out = Path(d) / "mesh.obj", Path(d) / "out.obj"
        write_obj(src, co, loop_vert, tri_loops, loop_uv if source == "artist" else None)
        cmd = command(seamgpt, src, out, source, ckpt, extra)
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=dict(os.environ))
        except FileNotFoundError:
            raise RuntimeError(f"{cmd[0]}: not found; set the seamgpt command in the add-on's preferences "
                               "(a path, or 'python -m seamgpt' with that Python)") from None
        if r.returncode != 0:
            msg = (r.stderr.strip().splitlines() or [f"exit status {r.returncode}"])[-1]
            raise RuntimeError(f"seamgpt infer failed: {msg}")
        pos, corner_uv = read_obj_uv(out)
        report = json.loads(out.with_suffix(".json").read_text())
    want = np.asarray(co, np.float64)[np.asarray(loop_vert, np.int64)[tri_loops]]
    if pos.shape != want.shape or not np.allclose(pos, want, atol=1e-5 * (np.ptp(want) or 1.0)):
        raise RuntimeError(f"seamgpt returned {len(pos)} triangles for {len(want)} (degenerate faces dropped?); "
                           "merge by distance and remove degenerate faces first")
    uv = loop_uvs(tri_loops, corner_uv, len(loop_vert))
    return Unwrapped(uv, seam_edges(edges, loop_start, loop_total, loop_vert, uv), report)


if __name__ == "__main__":
    import sys

    # a 6x4 grid of quads: what the operator would hand over for a plane
    n, m = 6, 4
    co = np.array([[i, j, 0.1 * np.sin(i + j)] for j in range(m + 1) for i in range(n + 1)], float)
    quads = [[j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i + 1, (j + 1) * (n + 1) + i] for j in range(m) for i in range(n)]
    loop_vert = np.array(quads).reshape(-1)
    loop_start, loop_total = np.arange(len(quads)) * 4, np.full(len(quads), 4)
    edges = np.unique(np.sort(np.array([[q[k], q[(k + 1) % 4]] for q in quads for k in range(4)]), axis=1), axis=0)
    res = unwrap_arrays(co, edges, loop_start, loop_total, loop_vert, None, "xatlas",
                        seamgpt=sys.argv[1] if len(sys.argv) > 1 else f"{sys.executable} -m seamgpt")
    print(f"{int(res.seams.sum())} seam edges of {len(edges)}, {res.report['charts']} charts, "
          f"distortion {res.report['distortion']['mean']:.4f}")
