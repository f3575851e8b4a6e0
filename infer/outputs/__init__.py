"""What is written for a user: the mesh with its UVs (`export`: GLB, OBJ, the report JSON), the
PNG previews (`preview`: UV layout, four views) and the web viewer (`viewer`: one self-contained
HTML page with three.js embedded). It imports the back end (`infer.backend`) and nothing else of
`infer`.

    python -m seamgpt.infer.outputs.viewer /tmp/torus.html        # CPU smoke run (a second): a procedural torus
"""
