"""`seamgpt tokens`: the seam token sequence of one mesh and its round trip.

    seamgpt tokens ../shared/meshes/fam/common3d/spot.obj
    seamgpt tokens MESH --json --show 20
"""

from __future__ import annotations

import json

import numpy as np


def _tokens(args) -> int:
    from seamgpt.seam_extract.limits import resource_limits

    with resource_limits(args.mesh, args.timeout, args.memory_mb):  # main reports LimitExceeded
        return _tokens_body(args)


def _tokens_body(args) -> int:
    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.seam_extract.seams import seam_segments
    from seamgpt.tokenizer.tokens import dequantize, detokenize, fit_normalization, tokenize_segments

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
    from seamgpt.seam_extract.limits import add_limit_args

    p = sub.add_parser("tokens", help="seam token sequence of a mesh and its round trip")
    p.add_argument("mesh")
    p.add_argument("--json", action="store_true")
    p.add_argument("--show", type=int, default=0, metavar="N", help="print the first N tokens")
    add_limit_args(p)
    p.set_defaults(func=_tokens)
