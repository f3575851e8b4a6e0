"""Seam-preserving decimation: reduce a mesh to a face budget while its UV seams survive.

    python -c "from seamgpt.seam_extract.remesh.decimate import decimate; from seamgpt.seam_extract.procedural import uv_sphere; m = uv_sphere(96, 48); print(m.n_faces, decimate(m, 2000).n_faces)"
    python -m pytest tests/test_remesh.py -q

Method: quadric-error half-edge collapses (a vertex b moves onto a neighbour a, so every
surviving corner keeps a position *and* a UV that already existed), under constraints that keep
the seam graph:

- *feature edges* are seam edges, open-boundary edges and non-manifold edges;
- a vertex with no feature edge ("free") may collapse onto any neighbour;
- a vertex with exactly two feature edges ("chain") may only slide along one of them, so a
  seam or boundary polyline is simplified but never crossed or broken;
- every other vertex (seam junctions and ends, non-manifold vertices) is locked;
- a collapse must pass the link condition (stays manifold), flip no 3D normal by more than
  90 degrees, flip or zero no UV triangle, and never delete the last face of an island.

The UV written at a moved corner is a's UV taken from a removed face in the same UV fan around
b (faces around b joined across non-seam edges), so faces on each side of a seam keep their own
island's UVs, and the seam edges of the result are exactly the images of the original seams.
Each output face inherits the island of the input face it came from (`stats["birth_face"]`).

Speed: the bulk runs as numpy rounds, each an independent set of collapses chosen among the
cheapest candidates (a parallel, multiple-choice form of the greedy order); a short greedy
heap pass in Python finishes at the exact face count (`decimate.decimate`).

Two other decimators, for other needs:

- `shape.simplify_shape` (fast-simplification, a core dependency): for meshes with no seams to
  keep (the model source's copy of a big mesh, a scan). Fast, moves vertices, drops UVs; a mesh
  far over the target is vertex-clustered first (1M faces to 20K in about 1 s CPU).
- `decimate(..., RemeshConfig(backend="pymeshlab"))`: MeshLab's texture-aware quadric edge
  collapse (the optional `meshlab` extra, GPL-3.0). It keeps per-corner UVs but guarantees
  nothing about islands; `bench/bench_remesh.py` measures where it loses them.

Stages, one module each: `config` (RemeshConfig, the `[remesh]` table), `decimate` (the entry
points `decimate` and `remesh_if_needed`: rounds, then the heap pass, or the MeshLab back end),
`collapse` (what one collapse b -> a is and may do: feature edges, vertex classes, quadrics,
the admissibility checks), `rounds` (the vectorised rounds), `heap` (the greedy heap pass),
`meshlab` (the pymeshlab back end), `shape` (`simplify_shape`) and `distance` (the sampled
Hausdorff distance the tests and `bench/bench_remesh.py` check the results with).
"""
