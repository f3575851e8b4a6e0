"""The mesh model, UV islands, ground-truth seams and seam-preserving remesh.

    seamgpt seams ../shared/meshes/fam/common3d/spot.obj --json
"""

from seamgpt.seam_extract.io import MESH_SUFFIXES, MeshLoadError, load_mesh
from seamgpt.seam_extract.mesh import EdgeTopology, Mesh, edge_topology
from seamgpt.seam_extract.seams import SeamStats, seam_chains, seam_edge_mask, seam_segments, seam_stats, uv_islands

__all__ = [
    "MESH_SUFFIXES", "EdgeTopology", "Mesh", "MeshLoadError", "SeamStats", "edge_topology",
    "load_mesh", "seam_chains", "seam_edge_mask", "seam_segments", "seam_stats", "uv_islands",
]
