"""`seamgpt seams` and `seamgpt tokens`.

    seamgpt seams ../shared/meshes/fam/common3d/spot.obj            # 13 islands
    seamgpt seams MESH --json --out seams.ply
    seamgpt tokens MESH
"""

from __future__ import annotations

import json

import numpy as np


def _seams(args) -> int:
    from seam_extract.limits import resource_limits

    with resource_limits(args.mesh, args.timeout, args.memory_mb):  # main reports LimitExceeded
        return _seams_body(args)


def _seams_body(args) -> int:
    from seam_extract.io import load_mesh
    from seam_extract.seams import seam_edge_mask, seam_stats
    from seam_extract.segments import write_segments_ply

    mesh = load_mesh(args.mesh)
    stats = seam_stats(mesh)
    info = stats.to_dict()
    info["has_uv"] = mesh.has_uv
    info["degenerate_faces"] = int(mesh.stats.get("degenerate_faces", 0))
    info["geometries"] = int(mesh.stats.get("geometries", 1))
    if args.out:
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


def _tokens(args) -> int:
    from seam_extract.limits import resource_limits

    with resource_limits(args.mesh, args.timeout, args.memory_mb):  # main reports LimitExceeded
        return _tokens_body(args)


def _tokens_body(args) -> int:
    from seam_extract.io import load_mesh
    from seam_extract.seams import seam_segments
    from tokenizer.tokens import dequantize, detokenize, fit_normalization, tokenize_segments

    mesh = load_mesh(args.mesh)
    norm = fit_normalization(mesh.vertices)
    seg = seam_segments(mesh)
    ts = tokenize_segments(seg, norm)
    back = detokenize(ts.tokens, norm)
    # round trip of quantised input is exact; against the raw seams the error is the bin size
    q_again = tokenize_segments(back, norm).tokens
    exact = bool(np.array_equal(q_again, ts.tokens))
    raw_err = 0.0
    if len(seg):
        from scipy.spatial import cKDTree

        d, _ = cKDTree(back.reshape(-1, 3)).query(seg.reshape(-1, 3))
        raw_err = float(d.max() / norm.scale)
    info = {
        "mesh": str(args.mesh),
        "segments": ts.n_segments,
        "tokens": ts.n_tokens,
        "dropped_degenerate": ts.n_degenerate,
        "dropped_duplicate": ts.n_duplicate,
        "roundtrip_exact": exact,
        "max_error_normalised": raw_err,
        "bin_size": float(dequantize(1) - dequantize(0)),
    }
    if args.json:
        print(json.dumps(info))
    else:
        print(f"sequence length   {ts.n_tokens} tokens ({ts.n_segments} segments; dropped "
              f"{ts.n_degenerate} degenerate, {ts.n_duplicate} duplicate)")
        print(f"round trip        {'exact' if exact else 'NOT exact'} on quantised seams; max error vs. "
              f"raw seams {raw_err:.2e} (normalised units, bin {info['bin_size']:.2e})")
        if args.show:
            print(" ".join(map(str, ts.tokens[: args.show])))
    return 0


def register(sub) -> None:
    from seam_extract.limits import add_limit_args

    p = sub.add_parser("seams", help="ground-truth seams of a mesh (from its UVs)")
    p.add_argument("mesh")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", help="write the seams as line segments (PLY)")
    add_limit_args(p)
    p.set_defaults(func=_seams)
    p = sub.add_parser("tokens", help="seam token sequence of a mesh and its round trip")
    p.add_argument("mesh")
    p.add_argument("--json", action="store_true")
    p.add_argument("--show", type=int, default=0, metavar="N", help="print the first N tokens")
    add_limit_args(p)
    p.set_defaults(func=_tokens)
