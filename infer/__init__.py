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
charts), `disk` (disk guarantee), `flatten` (SLIM / LSCM / ARAP / Blender per chart),
`pack` (xatlas packer of given charts), `unwrap` (the whole back end), `sources` (where seams
come from), `export`, `preview`, `evaluate`, `partseg`, `cli`.
"""
