"""python -m seamgpt.infer.outputs.viewer [OUT.html]: a CPU smoke run (a second), the viewer of a procedural torus."""

import sys

from seamgpt.infer.outputs.viewer import variant_from_mask, variant_from_unwrap, write_viewer
from seamgpt.infer.backend.unwrap import unwrap
from seamgpt.seam_extract.procedural import uv_torus
from seamgpt.seam_extract.seams import seam_edge_mask

m = uv_torus()
r = unwrap(m)
out = write_viewer(sys.argv[1] if len(sys.argv) > 1 else "/tmp/torus.html", m.vertices, m.faces,
                   [variant_from_unwrap("disk-only", m, r), variant_from_mask("input UVs", m, m.corner_uv, seam_edge_mask(m))],
                   "procedural torus")
print(out)
