"""The back end as a judge of seams: what an atlas costs a user, and the best of several seam sets.

    cost = w_distortion * mean distortion + w_charts * charts + w_seam * seam length / sqrt(area)

(defaults 1, 0.01, 0.02: ten charts weigh as much as 0.1 of distortion; a seam as long as the
side of a square of the mesh's area, 0.02); an atlas with a folded face, or a non-finite
distortion, or seams the back end could not unwrap, costs FAIL_COST more than any valid one.
The same cost scores the preference pairs (`infer.pairs`, issue 25) and picks one of several
model seam sets at inference (`--samples N`: `choose`). Nothing in it reads a reference: it is
what the unwrap of the mesh alone says.

    python -c "from seamgpt.infer.judge import choose; from seamgpt.infer.backend.unwrap import UnwrapConfig; \
from seamgpt.infer.backend.bound import BoundConfig; from seamgpt.seam_extract.procedural import uv_cylinder; \
from seamgpt.seam_extract.seams import seam_edge_mask; import numpy as np; m = uv_cylinder(); \
print(choose(m, [np.zeros(len(m.topology.edges), bool), seam_edge_mask(m)], UnwrapConfig(bound=BoundConfig(0.0)))[2])"
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

FAIL_COST = 10.0  # added to the cost of seams the back end could not unwrap flip-free


@dataclass(frozen=True)
class AtlasCost:
    w_distortion: float = 1.0
    w_charts: float = 0.01
    w_seam: float = 0.02

    def __post_init__(self) -> None:
        if not all(np.isfinite(w) and w >= 0 for w in (self.w_distortion, self.w_charts, self.w_seam)):
            raise ValueError(f"the cost weights must be finite and >= 0, got {self}")

    def score(self, area: float, result) -> dict:
        """The cost of one atlas (an `infer.backend.unwrap.UnwrapResult`, or None for an unwrap
        that failed) of a mesh of 3D surface `area`: {distortion, charts, seam, valid, cost}."""
        if result is None:
            return {"distortion": float("nan"), "charts": 0, "seam": 0.0, "valid": False, "cost": FAIL_COST}
        d = float(result.distortion.mean)
        charts = int(result.n_charts)
        seam = float(result.seam_length) / max(np.sqrt(area), 1e-12)
        valid = bool(np.isfinite(d) and float(result.metrics["folded_frac"]) == 0.0)
        cost = self.w_distortion * (d if np.isfinite(d) else 0.0) + self.w_charts * charts + self.w_seam * seam
        return {"distortion": d, "charts": charts, "seam": seam, "valid": valid, "cost": float(cost + (0.0 if valid else FAIL_COST))}


UNWRAP_ERRORS = (ValueError, RuntimeError, FloatingPointError, np.linalg.LinAlgError)


def choose(mesh, cuts: list[np.ndarray], config, given: list[np.ndarray | None] | None = None,
           cost: AtlasCost = AtlasCost()) -> tuple[int, list, list[dict]]:
    """Unwrap `mesh` along each cut (E,) bool of `cuts` with the back end's `config` (an
    UnwrapConfig; `given[i]` the seams the bound keeps of cut i, None: all of it) and keep the
    cheapest: (index of the best, the UnwrapResults (None where one failed), the scores, each
    with its "error" or None). Ties go to the earlier cut, so the first is kept unless another
    is strictly cheaper."""
    from seamgpt.infer.backend.unwrap import unwrap

    if not cuts:
        raise ValueError(f"{mesh.source or 'mesh'}: no seam sets to choose from")
    area = float(mesh.face_areas.sum())
    results, scores = [], []
    for i, cut in enumerate(cuts):
        try:
            r = unwrap(mesh, cut, config, given=None if given is None else given[i])
            error = None
        except UNWRAP_ERRORS as exc:
            r, error = None, f"{type(exc).__name__}: {exc}"
        results.append(r)
        scores.append({**cost.score(area, r), "error": error})
    best = int(np.argmin([s["cost"] for s in scores]))
    return best, results, scores


@dataclass
class Candidates:
    """The model's seam sets for one mesh: `sets` (S_i, 2, 3) segments in the mesh's frame,
    `judge` the mesh they are judged on (the mesh itself, or over `remesh_faces` the decimated
    copy the model read), `snaps` their SnapResults on `judge` (None where the snapper refused
    one, `errors[i]` says why), `info` the sampler's."""

    sets: list
    judge: object
    snaps: list
    errors: dict
    info: dict
    min_chart_area: float = 0.0  # the specks joined to a neighbour in every snap (`snap_model_segments`)


def model_candidates(mesh, ckpt, options, *, snap=None, remesh_faces: int = 20000, name: str | None = None,
                     **extra) -> Candidates:
    """The model's `options.n_samples` seam sets for `mesh` (`infer.sources.model_seam_sets`;
    `options` an `infer.sources.ModelOptions`, `extra` for the sampler: a preloaded `model`,
    `threads`), each snapped onto the mesh they are judged on: `mesh`, or when it is over
    `remesh_faces` the decimated copy the model read (a set is then unwrapped on the full mesh
    only once it is kept). A set the snapper refuses is kept out of any choice."""
    from seamgpt.infer.backend.snap import SnapConfig, snap_model_segments
    from seamgpt.infer.sources import model_mesh, model_seam_sets

    snap = snap or SnapConfig()
    label = name or mesh.source or "mesh"
    t = time.perf_counter()
    work, info = model_mesh(mesh, remesh_faces)
    sets, gen_info = model_seam_sets(work, ckpt, **options.kwargs(), **extra)
    info.update(gen_info, judged_on_faces=int(work.n_faces))
    info["seconds_source"] = time.perf_counter() - t
    t = time.perf_counter()
    snaps, errors = [], {}
    for i, seg in enumerate(sets):
        try:
            snaps.append(snap_model_segments(work, seg, snap, name=f"{label}: model seams, set {i}",
                                             min_chart_area=options.min_chart_area))
        except UNWRAP_ERRORS as exc:
            snaps.append(None)
            errors[i] = f"{type(exc).__name__}: {exc}"
    info["seconds_snap"] = time.perf_counter() - t
    return Candidates(sets, work, snaps, errors, info, options.min_chart_area)


def _on_mesh(mesh, cands: Candidates, i: int, snap=None):
    """Set i's SnapResult on `mesh` itself (the one made when it was judged there)."""
    if cands.judge is mesh:
        return cands.snaps[i]
    from seamgpt.infer.backend.snap import SnapConfig, snap_model_segments

    return snap_model_segments(mesh, cands.sets[i], snap or SnapConfig(), name=f"{mesh.source or 'mesh'}: model seams, set {i}",
                               min_chart_area=cands.min_chart_area)


def _chosen_info(cands: Candidates, best: int, **more) -> dict:
    from seamgpt.train.generate import chosen_info

    return chosen_info(cands.info, best, source="model", chosen=best, **more)


def keep_cheapest(mesh, cands: Candidates, unwrap_config, cost: AtlasCost = AtlasCost(), name: str | None = None,
                  snap=None):
    """Of `cands`, the set whose atlas under `unwrap_config` costs least on the mesh they are
    judged on: (its SeamInput on `mesh`, whose info["selection"] lists every set's score and
    ["chosen"] names the kept one, and its UnwrapResult on `mesh`). A kept set that `mesh` itself
    cannot take gives way to the next cheapest. Raises ValueError when no set unwraps."""
    from seamgpt.infer.backend.unwrap import unwrap
    from seamgpt.infer.sources import SeamInput

    t = time.perf_counter()
    n = len(cands.sets)
    judge = cands.judge
    ok = [i for i, sn in enumerate(cands.snaps) if sn is not None]
    area = float(judge.face_areas.sum())
    results, scores = [None] * n, [{**cost.score(area, None), "error": cands.errors.get(i)} for i in range(n)]
    if ok:
        _, got, sc = choose(judge, [cands.snaps[i].cut for i in ok], unwrap_config, cost=cost)
        for k, i in enumerate(ok):
            results[i], scores[i] = got[k], sc[k]
    for sc, smp in zip(scores, cands.info["samples"]):
        sc.update(n_segments=smp["n_segments"], n_tokens=smp["n_tokens"])
    label = name or mesh.source or "mesh"
    for best in np.argsort([sc["cost"] for sc in scores], kind="stable").tolist():
        if results[best] is None:
            break  # the rest failed too (their cost is FAIL_COST, after every valid one)
        if judge is mesh:
            kept, result = cands.snaps[best], results[best]
        else:
            try:
                kept = _on_mesh(mesh, cands, best, snap)
                result = unwrap(mesh, kept.cut, unwrap_config)
            except UNWRAP_ERRORS as exc:
                scores[best]["error"] = f"on the full mesh: {type(exc).__name__}: {exc}"
                continue
        info = _chosen_info(cands, best, select="atlas", selection=scores, seconds_select=time.perf_counter() - t)
        return SeamInput(cands.sets[best], kept, info), result
    raise ValueError(f"{label}: none of the model's {n} seam sets unwraps: "
                     f"{next((sc['error'] for sc in scores if sc['error']), 'no valid atlas')}")


def keep_nearest_r(mesh, cands: Candidates, name: str | None = None, snap=None):
    """Of `cands`, the set whose length (segments / vertices) is closest to the R asked for
    (`--select r`): its SeamInput on `mesh`, nothing unwrapped. Raises ValueError when none
    could be snapped."""
    from seamgpt.infer.sources import SeamInput

    from seamgpt.train.generate import nearest_r

    ok = [i for i, sn in enumerate(cands.snaps) if sn is not None]
    if not ok:
        raise ValueError(f"{name or mesh.source or 'mesh'}: none of the model's {len(cands.sets)} seam sets could be snapped: "
                         f"{next(iter(cands.errors.values()), '')}")
    best = nearest_r(cands.info, ok)
    return SeamInput(cands.sets[best], _on_mesh(mesh, cands, best, snap), _chosen_info(cands, best, select="r", sample=best))


def best_model_seams(mesh, ckpt, unwrap_config, options, *, snap=None, remesh_faces: int = 20000,
                     cost: AtlasCost = AtlasCost(), name: str | None = None, **extra):
    """`model_candidates`, then `keep_cheapest` under `unwrap_config`: what `seamgpt infer --seams
    model --samples N` does (N > 1, `--select atlas`)."""
    cands = model_candidates(mesh, ckpt, options, snap=snap, remesh_faces=remesh_faces, name=name, **extra)
    return keep_cheapest(mesh, cands, unwrap_config, cost=cost, name=name, snap=snap)
