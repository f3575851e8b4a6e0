"""seamgpt: learned UV seam cutting (a reproduction of *SeamGPT: Auto-Regressive Surface Cutting*).

Glossary (the one place these words are pinned; the rest of the code uses them as defined here):

seam edge
    An interior mesh edge, after welding coincident positions, whose two faces disagree on the
    UV of either endpoint. On a non-manifold edge, any disagreeing pair of faces makes it a
    seam. Open mesh boundaries are not seams.
island
    A connected set of faces joined across edges where both endpoints agree in position and UV
    (i.e. across non-seam edges). Ground truth comes from the artist's UVs.
chart
    A connected set of faces joined across uncut edges, after cutting along the cut set (the
    snapped seams plus the back end's extra cuts, infer/__init__.py). Every chart handed to a
    flattener is a topological disk: Euler characteristic 1, one boundary loop (`infer.disk`).
segment
    One seam edge written as a 3D line segment; the model's unit of output (6 coordinate tokens).
R
    Number of seam segments divided by number of mesh vertices: the length control.
"""

__version__ = "0.1.0"
