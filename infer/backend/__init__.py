"""The unwrap back end: seams -> cut -> disk charts -> flatten -> bound -> pack, and its measures.

Seam edge, island, chart, segment and R are the glossary's (seamgpt/__init__.py, the one place
they are defined). The back end adds two terms of its own:

cut set     (E,) bool over `mesh.topology.edges`: the edges the surface is cut open along,
            i.e. the given segments snapped onto the mesh (`infer.backend.snap`) plus the extra cuts.
            Segments come as (S, 2, 3) float64 from a file, from a mesh's own UV islands
            (`artist`), or from the model.
extra cut   a cut the back end adds on top of the given seams so that a chart becomes a
            disk (a closed chart, a chart with genus, several boundary loops, inconsistent
            winding), so that a chart over the distortion bound is split, or so that a chart
            that cannot be flattened without flips is split.
given seam  a seam edge of the cut set the distortion bound must keep (`unwrap(..., given=)`):
            all of a user's, the model's or xatlas's; none of `--seams auto`'s, which are
            proposals the bound may merge away, as it may any extra cut.
chart figure the bound's per-chart metric: the mean per-face |log s1| + |log s2| of a chart
            at its own 3D area (`metrics.chart_distortion`); every chart's is within
            `--max-distortion`.

Modules: `metrics` (distortion), `snap` (segments -> cut set), `cut` (vertex splitting,
charts, sharp edges), `disk` (disk guarantee), `flatten` (SLIM / LSCM / ARAP per chart, batched),
`blender` (+ `_blender_worker`: Smart UV Project and MINIMUM_STRETCH in a separate process),
`bound` (the distortion bound: split what stretches, merge what fits),
`pack` (our skyline packer, the tighter of it and xatlas's by default), `unwrap` (the whole
back end), `seam_match` (a seam set against the artist's). It imports nothing else of `infer`.

    python -m seamgpt.infer.backend.unwrap          # CPU smoke run on the procedural meshes
"""
