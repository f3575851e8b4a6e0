"""Inference: the unwrap back end (`backend/`), what is written for a user (`outputs/`), and the
commands that orchestrate them (here).

`backend/` is seams -> cut -> disk charts -> flatten -> bound -> pack with its measures, and
the back end's own terms (cut set, extra cut, given seam, chart figure); `outputs/` writes the
GLB/OBJ and report, the PNG previews and the web viewer. Here: `sources` (where seams come
from: artist, auto, xatlas, file, model), `inference` (`seamgpt infer`; `Atlas`,
`InferOptions`), `batch` (`seamgpt infer FOLDER`), `evaluate` (`seamgpt eval`; `eval_methods`
the runners, `eval_report` the tables and pages), `pairs` (`seamgpt pairs`), `partseg`
(`seamgpt partseg`), `cli`. The sampler the `model` source calls
(`train.generate.generate_seams`, with the order mask of `train.decoding`) lives beside the
model in train/.

    seamgpt infer ../shared/meshes/fam/common3d/spot.obj --seams artist -o spot_uv.glb
    python -m seamgpt.infer.backend.unwrap          # CPU smoke run on the procedural meshes
"""
