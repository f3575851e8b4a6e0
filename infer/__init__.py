"""Inference and the unwrap back end: seams -> cut -> disk charts -> flatten -> pack.

Glossary (the terms of ../shared/DESIGN.md, made concrete here):

seam edge   an interior mesh edge along which the surface is cut open.
cut set     (E,) bool over `mesh.topology.edges`: the seam edges after snapping seams onto
            the mesh (`infer.snap`), plus the extra cuts the disk guarantee adds.
chart       a connected set of faces joined across uncut edges, after the cut. Every chart
            handed to a flattener is a topological disk (Euler characteristic 1, one
            boundary loop), see `infer.disk`.
segment     a seam piece as a 3D line segment, (S, 2, 3) float64, from a file, from a mesh's
            own UV islands (`artist`), or from the model.
extra cut   a cut the back end adds on top of the given seams so that a chart becomes a
            disk (a closed chart, a chart with genus, several boundary loops, inconsistent
            winding) or so that a chart that cannot be flattened without flips is split.

Modules: `metrics` (distortion), `snap` (segments -> cut set), `cut` (vertex splitting,
charts), `disk` (disk guarantee), `flatten` (SLIM / LSCM / ARAP per chart, batched),
`blender` (+ `_blender_worker`: Smart UV Project and MINIMUM_STRETCH in a separate process),
`pack` (xatlas as a packer of given charts), `unwrap` (the whole back end), `sources` (where
seams come from: artist, file, model), `inference` (`seamgpt infer`), `export`, `preview`,
`evaluate` (`seamgpt eval`), `partseg` (`seamgpt partseg`), `cli`; `generate` / `decoding`
(model sampling) belong to the trainer.

    seamgpt infer ../shared/meshes/fam/common3d/spot.obj --seams artist -o spot_uv.glb
    python -m infer.unwrap          # CPU smoke run on the procedural meshes
"""
