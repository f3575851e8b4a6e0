"""`seamgpt seams`: the ground-truth seams of one mesh (`seamgpt tokens` is tokenizer/cli.py).

    seamgpt seams ../shared/meshes/fam/common3d/spot.obj            # 13 islands
    seamgpt seams MESH --json --out seamgpt_out/seams.ply
"""

from __future__ import annotations

import json


def _seams(args) -> int:
    from seamgpt.seam_extract.limits import resource_limits

    with resource_limits(args.mesh, args.timeout, args.memory_mb):  # main reports LimitExceeded
        return _seams_body(args)


def _seams_body(args) -> int:
    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.seam_extract.seams import seam_edge_mask, seam_stats
    from seamgpt.seam_extract.segments import write_segments_ply

    mesh = load_mesh(args.mesh)
    stats = seam_stats(mesh)
    info = stats.to_dict()
    info["has_uv"] = mesh.has_uv
    info["degenerate_faces"] = int(mesh.stats.get("degenerate_faces", 0))
    info["geometries"] = int(mesh.stats.get("geometries", 1))
    if args.out:
        from pathlib import Path

        from seamgpt.seam_extract.errors import CLIError

        if Path(args.out).exists() and not args.overwrite:
            raise CLIError(f"{args.out}: already there; --overwrite replaces it, or give another --out")
        edges = mesh.topology.edges[seam_edge_mask(mesh)]
        write_segments_ply(args.out, mesh.vertices[edges])
        info["out"] = str(args.out)
    if args.json:
        print(json.dumps({"mesh": str(args.mesh), **info}))
    else:
        if not mesh.has_uv:
            print(f"{args.mesh}: no UVs, so no ground-truth seams")
        print(f"mesh         {args.mesh}")
        print(f"vertices     {info['vertices']}")
        print(f"faces        {info['faces']}  ({info['degenerate_faces']} degenerate dropped)")
        print(f"islands      {info['islands']}")
        print(f"seam edges   {info['seam_edges']}  in {info['chains']} chains")
        print(f"seam length  {info['seam_length']:.6g}")
        print(f"R            {info['R']:.4f}")
        print(f"boundary     {info['boundary_edges']} edges, non-manifold {info['nonmanifold_edges']}")
        if args.out:
            print(f"wrote        {args.out}")
    return 0


def register(sub) -> None:
    from seamgpt.seam_extract.limits import add_limit_args

    p = sub.add_parser("seams", help="ground-truth seams of a mesh (from its UVs)")
    p.add_argument("mesh")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", help="write the seams as line segments (PLY), at this path as given")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file (refused without it)")
    add_limit_args(p)
    p.set_defaults(func=_seams)
