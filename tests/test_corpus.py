"""The public-repository corpus: annotations in the Objaverse-XL GitHub format, licenses read per
model, duplicates by geometry, and val/test held out by repository."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from seamgpt.pipeline.corpus import ANNOTATION_SCHEMA, annotate, read_repositories
from seamgpt.pipeline.dedup import collapse_geometry, geometry_descriptor, same_geometry
from seamgpt.pipeline.demo import glb_bytes, write_obj
from seamgpt.pipeline.licenses import TERMS, license_terms, parse_sketchfab_license, spdx_of_license_text
from seamgpt.pipeline.manifest.objaverse_xl import repository_of
from seamgpt.pipeline.manifest.parquet import read_manifest
from seamgpt.pipeline.manifest.schema import ManifestError
from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.procedural import uv_cylinder, uv_sphere, uv_torus
from seamgpt.cli import main
from tests.gltf_fixtures import gltf_document, write_glb

C1, C2, C3 = "a" * 40, "b" * 40, "c" * 40

SKETCHFAB_TXT = """Model Information:
* title:	Old Chair
* source:	https://sketchfab.com/3d-models/old-chair-0123
* author:	Jane Doe (https://sketchfab.com/janedoe)

Model License:
* license type:	CC-BY-NC-4.0 (http://creativecommons.org/licenses/by-nc/4.0/)
* requirements:	Author must be credited. No commercial use.
"""
MIT_TXT = "MIT License\n\nCopyright (c) 2020 Someone\n\nPermission is hereby granted, free of charge, to any person obtaining a copy..."


def _glb(path: Path, mesh) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(glb_bytes(mesh.vertices, mesh.faces, mesh.corner_uv))
    return path


def _moved(mesh, seed: int = 0) -> Mesh:
    """The same geometry rotated, mirrored, scaled, moved, with its vertices and faces permuted."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    v = (mesh.vertices @ q.T) * 3.7 + np.array([10.0, -2.0, 5.0])
    pv = rng.permutation(len(v))
    inv = np.argsort(pv)
    pf = rng.permutation(len(mesh.faces))
    return Mesh(vertices=v[pv], faces=inv[mesh.faces][pf], corner_uv=mesh.corner_uv[pf])


def make_corpus(root: Path) -> Path:
    """ROOT/github/repos/<org>/<repo>/... with three repositories and a repositories TOML."""
    base = root / "github" / "repos"
    torus, sphere = uv_torus(24, 12), uv_sphere(16, 10)
    # repo1: MIT repository; a Sketchfab download with its NC license.txt; a test folder excluded by rule
    r1 = base / "orgA" / "repo1"
    (r1 / "LICENSE").parent.mkdir(parents=True, exist_ok=True)
    (r1 / "LICENSE").write_text(MIT_TXT)
    _glb(r1 / "models" / "torus.glb", torus)
    _glb(r1 / "public" / "chair" / "scene.glb", uv_cylinder(20, 4))
    (r1 / "public" / "chair" / "license.txt").write_text(SKETCHFAB_TXT)
    _glb(r1 / "tests" / "prim.glb", uv_sphere(6, 4))
    # repo2: the same torus again, as an OBJ, moved and rescaled (a geometry duplicate), and a sphere
    r2 = base / "orgB" / "repo2"
    r2.mkdir(parents=True)
    m = _moved(torus, 1)
    write_obj(r2 / "copy_of_torus.obj", m.vertices, m.faces, m.corner_uv)
    _glb(r2 / "sphere.glb", sphere)
    # repo3: a per-path rule gives one file CC0 and an author; a Draco GLB of repo2's sphere whose
    # exporter wrote its licence into asset.extras (as Sketchfab's does)
    r3 = base / "orgC" / "repo3"
    _glb(r3 / "art" / "ball.glb", uv_sphere(12, 8))
    doc, blob = gltf_document(sphere.vertices, sphere.faces, None, draco=True)
    doc["asset"]["extras"] = {"author": "Extra Author (https://sketchfab.com/x)", "license": "CC-BY-4.0 (http://creativecommons.org/licenses/by/4.0/)",
                              "title": "Ball"}
    (r3 / "downloads").mkdir(parents=True)
    write_glb(r3 / "downloads" / "sphere_draco.glb", doc, blob)
    repos = root / "repositories.toml"
    repos.write_text(f"""
[[repository]]
repository = "orgA/repo1"
commit = "{C1}"
license = "MIT"
license_file = "LICENSE"
[[repository.paths]]
glob = "tests/*"
exclude = true

[[repository]]
repository = "orgB/repo2"
commit = "{C2}"
license = "NOASSERTION"

[[repository]]
repository = "orgC/repo3"
commit = "{C3}"
license = "GPL-3.0"
[[repository.paths]]
glob = "art/*"
license = "CC0-1.0"
author = "A. Artist"
source = "README.md"
""")
    return repos


def test_license_terms_and_license_texts():
    assert [license_terms(x) for x in ("CC0-1.0", "CC-BY-4.0", "MIT", "GPL-3.0", "CC-BY-NC-4.0", "CC-BY-NC-SA-4.0",
                                        "CC-BY-ND-4.0", "CC-BY-NC-ND-4.0", "Sketchfab-Standard", None, "NOASSERTION", "weird")] == [
        "open", "open", "open", "open", "non_commercial", "non_commercial", "no_derivatives", "no_derivatives",
        "restricted", "unknown", "unknown", "unknown"]
    assert set(TERMS) == {"open", "non_commercial", "no_derivatives", "restricted", "unknown"}
    assert spdx_of_license_text(MIT_TXT) == "MIT"
    assert spdx_of_license_text("Apache License\nVersion 2.0, January 2004\n...") == "Apache-2.0"
    assert spdx_of_license_text("Creative Commons Legal Code\nCC0 1.0 Universal") == "CC0-1.0"
    assert spdx_of_license_text("licensed under https://creativecommons.org/licenses/by-sa/4.0/ ...") == "CC-BY-SA-4.0"
    assert spdx_of_license_text("All of it is mine.") is None
    sk = parse_sketchfab_license(SKETCHFAB_TXT)
    assert sk == {"license": "CC-BY-NC-4.0", "author": "Jane Doe", "title": "Old Chair", "source_url": "https://sketchfab.com/3d-models/old-chair-0123"}
    assert parse_sketchfab_license(SKETCHFAB_TXT.replace("CC-BY-NC-4.0 (http://creativecommons.org/licenses/by-nc/4.0/)", "Standard"))["license"] == "Sketchfab-Standard"
    assert parse_sketchfab_license(MIT_TXT) is None


def test_annotations_have_the_xl_columns_and_licenses_by_precedence(tmp_path):
    repos = make_corpus(tmp_path)
    table, counts = annotate(tmp_path, read_repositories(repos), log=lambda *a: None)
    assert table.schema.equals(ANNOTATION_SCHEMA)
    assert counts["repositories"] == 3 and counts["excluded"] == 1 and counts["files"] == 6
    rows = {r["path"]: r for r in table.to_pylist()}
    assert "tests/prim.glb" not in rows
    base = tmp_path / "github" / "repos"
    for r in rows.values():
        org, repo = r["repository"].split("/")
        assert r["fileIdentifier"] == f"https://github.com/{org}/{repo}/blob/{r['commit']}/{r['path']}"
        assert r["sha256"] == hashlib.sha256((base / org / repo / r["path"]).read_bytes()).hexdigest()
        assert r["source"] == "github" and r["fileType"] == Path(r["path"]).suffix[1:]
        assert json.loads(r["metadata"])["repository"] == r["repository"]
    # a per-model license file beats the repository's; a per-path rule beats both
    assert (rows["models/torus.glb"]["license"], rows["models/torus.glb"]["license_source"]) == ("MIT", "repository:LICENSE")
    chair = rows["public/chair/scene.glb"]
    assert (chair["license"], chair["license_terms"], chair["author"], chair["license_source"]) == (
        "CC-BY-NC-4.0", "non_commercial", "Jane Doe", "file:public/chair/license.txt")
    assert (rows["art/ball.glb"]["license"], rows["art/ball.glb"]["author"], rows["art/ball.glb"]["license_source"]) == ("CC0-1.0", "A. Artist", "rule:art/*")
    assert (rows["sphere.glb"]["license"], rows["sphere.glb"]["license_terms"]) == (None, "unknown")
    dr = rows["downloads/sphere_draco.glb"]
    assert (dr["license"], dr["author"], dr["title"], dr["license_source"]) == ("CC-BY-4.0", "Extra Author", "Ball", "file:downloads/sphere_draco.glb")


def test_repositories_file_errors_name_the_entry(tmp_path):
    p = tmp_path / "r.toml"
    p.write_text(f'[[repository]]\nrepository = "playcanvas/engine"\ncommit = "{C1}"\n')
    with pytest.raises(ManifestError, match="reserved for evaluation"):
        read_repositories(p)
    p.write_text('[[repository]]\nrepository = "a/b"\ncommit = "main"\n')
    with pytest.raises(ManifestError, match=r"r.toml: repository entry 0 \(a/b\): .*40-hex"):
        read_repositories(p)
    p.write_text(f'[[repository]]\nrepository = "a/b"\ncommit = "{C1}"\nstars = 5\n')
    with pytest.raises(ManifestError, match="unknown key"):
        read_repositories(p)


def test_geometry_descriptor_is_invariant_and_discriminates():
    t = uv_torus(24, 12)
    d0 = geometry_descriptor(t)
    for seed in range(3):
        assert same_geometry(d0, geometry_descriptor(_moved(t, seed)))
    # float32 storage and Draco-like quantisation (14 bits over the bbox) keep it
    lo, hi = t.vertices.min(0), t.vertices.max(0)
    q = np.round((t.vertices - lo) / (hi - lo).max() * (2**14 - 1)) / (2**14 - 1) * (hi - lo).max() + lo
    assert same_geometry(d0, geometry_descriptor(Mesh(vertices=q, faces=t.faces, corner_uv=t.corner_uv)))
    # the same counts, another shape: a torus of another tube radius
    fat = uv_torus(24, 12, minor=0.45)
    assert geometry_descriptor(fat)["key"] == d0["key"] and not same_geometry(d0, geometry_descriptor(fat))
    # another mesh, other counts
    assert not same_geometry(d0, geometry_descriptor(uv_sphere(16, 10)))


def test_collapse_keeps_the_open_license_then_the_more_complete_copy():
    import pyarrow as pa

    from seamgpt.pipeline.manifest.schema import MANIFEST_SCHEMA

    t = uv_torus(24, 12)
    d = geometry_descriptor(t)
    no_uv = dict(d, uv_frac=0.0)
    other = geometry_descriptor(uv_sphere(8, 6))

    def row(aid, lic, uid):
        r = {f.name: None for f in MANIFEST_SCHEMA}
        r.update(asset_id=aid, source="s", source_uid=uid, path=f"/x/{uid}", file_type="glb", license=lic,
                 licenses=[lic] if lic else [], duplicates=[], companions=[])
        return r

    table = pa.Table.from_pylist([row("a1", "CC-BY-NC-4.0", "nc"), row("a2", "MIT", "mit_no_uv"), row("a3", "MIT", "mit"),
                                  row("a4", None, "other")], schema=MANIFEST_SCHEMA)
    out, n = collapse_geometry(table, [d, no_uv, d, other])
    rows = {r["source_uid"]: r for r in out.to_pylist()}
    assert n == 2 and set(rows) == {"mit", "other"}
    assert sorted(rows["mit"]["duplicates"]) == ["s:mit_no_uv", "s:nc"]
    assert rows["mit"]["licenses"] == ["CC-BY-NC-4.0", "MIT"]
    assert rows["mit"]["geometry"].startswith(d["key"] + ":") and rows["other"]["geometry"] is not None


def test_corpus_through_the_xl_reader_dedup_and_repository_splits(tmp_path, capsys):
    from seamgpt.pipeline.build import run_build
    from seamgpt.pipeline.index import build_index, connect_ro, holdout_split, stats_text
    from seamgpt.pipeline.spec import SplitConfig, load_spec

    repos = make_corpus(tmp_path / "dl")
    ann = tmp_path / "github.parquet"
    assert main(["data", "corpus", str(tmp_path / "dl"), "--repos", str(repos), "-o", str(ann)]) == 0
    assert "6 files from 3 repositories (1 excluded by rule" in capsys.readouterr().out
    assert pq.read_schema(ann).names[:6] == ["fileIdentifier", "source", "license", "fileType", "sha256", "metadata"]
    # the XL reader, the download layout unchanged, the annotations given beside it
    m = tmp_path / "m.parquet"
    assert main(["data", "manifest", "objaverse-xl", str(tmp_path / "dl"), "--annotations", str(ann), "-o", str(m)]) == 0
    out = capsys.readouterr().out
    assert "4 assets from 6 files found (2 duplicates collapsed: 0 same file, 2 same geometry)" in out
    t = read_manifest(m).to_pylist()
    dups = {r["source_uid"].rsplit("/", 1)[1]: r for r in t if r["duplicates"]}
    # MIT beats the copy with no license; the Draco copy with its CC-BY extras beats the unlicensed GLB
    assert set(dups) == {"torus.glb", "sphere_draco.glb"}
    assert dups["torus.glb"]["duplicates"] == [f"objaverse-xl:https://github.com/orgB/repo2/blob/{C2}/copy_of_torus.obj"]
    assert dups["sphere_draco.glb"]["duplicates"] == [f"objaverse-xl:https://github.com/orgB/repo2/blob/{C2}/sphere.glb"]
    assert {r["repository"] for r in t} == {"orgA/repo1", "orgC/repo3"}  # both of repo2's files are copies
    assert all(r["geometry"] for r in t)
    assert repository_of(t[0]["source_uid"]) == t[0]["repository"]
    chair = next(r for r in t if r["source_uid"].endswith("chair/scene.glb"))
    assert chair["license_terms"] == "non_commercial" and json.loads(chair["metadata"])["metadata"]["author"] == "Jane Doe"
    with pytest.raises(ManifestError, match="annotations file not found"):
        from seamgpt.pipeline.manifest.sources import scan

        scan("objaverse-xl", tmp_path / "dl", annotations=tmp_path / "nope.parquet")

    # a spec: the license rule, geometry dedup, val/test by repository
    spec_path = tmp_path / "corpus.toml"
    spec_path.write_text(f"""name = "corpus"
where = "license_terms = 'open'"
dedup = "geometry"
[[sources]]
kind = "objaverse-xl"
root = "{tmp_path / 'dl'}"
annotations = "{ann}"
[filters]
min_faces = 4
[build]
shard_rows = 8
row_group_rows = 8
[splits]
val_fraction = 0.34
test_fraction = 0.33
holdout_by = "repository"
salt = "t"
""")
    spec = load_spec(spec_path)
    assert spec.to_dict()["dedup"] == "geometry" and spec.to_dict()["splits"]["holdout_by"] == "repository"
    build = tmp_path / "out"
    run_build(spec, build, use_ray=False, progress=False, log=lambda *a: None)
    build_index(build, log=lambda *a: None)
    con = connect_ro(build)
    try:
        assets = con.execute("SELECT repository, license_terms FROM assets ORDER BY repository").fetchall()
        split_rows = con.execute("SELECT a.repository, sp.split FROM splits sp JOIN assets a USING (asset_id) "
                                 "WHERE sp.split IN ('pretrain', 'val', 'test')").fetchall()
    finally:
        con.close()
    # the NC chair is left out by the spec's rule; the rest are open
    assert sorted(set(assets)) == [("orgA/repo1", "open"), ("orgC/repo3", "open")] and len(assets) == 3
    cfg = SplitConfig(val_fraction=0.34, test_fraction=0.33, holdout_by="repository", salt="t")
    for repo, split in split_rows:
        assert split == (holdout_split("whatever", cfg, repository=repo) or "pretrain")
    # the same build re-split with a share cap: repo1 holds 1 of the 2 accepted assets (over 40%) and always trains
    spec_json = json.loads((build / "spec.json").read_text())
    spec_json["spec"]["splits"]["holdout_max_share"] = 0.4
    (build / "spec.json").write_text(json.dumps(spec_json))
    build_index(build, log=lambda *a: None)
    con = connect_ro(build)
    try:
        capped = dict(con.execute("SELECT a.repository, any_value(sp.split) FROM splits sp JOIN assets a USING (asset_id) "
                                  "WHERE sp.split IN ('pretrain', 'val', 'test') GROUP BY 1").fetchall())
    finally:
        con.close()
    assert capped.get("orgA/repo1") == "pretrain"
    from seamgpt.pipeline.index import attribution_rows

    cols, rows = attribution_rows(build, ["pretrain", "val", "test"])
    assert cols[:4] == ["repository", "path", "commit", "license"] and {r[0] for r in rows} <= {"orgA/repo1", "orgC/repo3"}
    ball = [r for r in rows if r[1] == "art/ball.glb"]
    assert ball and ball[0][3] == "CC0-1.0" and ball[0][5] == "A. Artist" and ball[0][2] == C3
    text = stats_text(build)
    assert "per repository" in text and "orgC/repo3" in text and "per license" in text and "CC0-1.0" in text


def test_holdout_by_repository_keeps_a_repository_together():
    from seamgpt.pipeline.index import holdout_split
    from seamgpt.pipeline.spec import SplitConfig

    cfg = SplitConfig(val_fraction=0.3, test_fraction=0.3, holdout_by="repository")
    for repo in ("a/b", "c/d", "e/f", "g/h"):
        assert len({holdout_split(f"asset{i}", cfg, repository=repo) for i in range(20)}) == 1
    by_asset = SplitConfig(val_fraction=0.3, test_fraction=0.3)
    assert len({holdout_split(f"asset{i}", by_asset, repository="a/b") for i in range(40)}) == 3
    with pytest.raises(ValueError, match="holdout_by"):
        SplitConfig(holdout_by="author")


def test_a_giant_repository_always_trains():
    from seamgpt.pipeline.index import holdout_split
    from seamgpt.pipeline.spec import SplitConfig

    cfg = SplitConfig(val_fraction=0.5, test_fraction=0.49, holdout_by="repository", holdout_max_share=0.05)
    held = [r for r in (f"org/r{i}" for i in range(50)) if holdout_split("x", cfg, repository=r)]
    assert held  # the hash holds out most repositories at these fractions ...
    assert all(holdout_split("x", cfg, repository=r, share=0.3) is None for r in held)  # ... never one with 30%
    with pytest.raises(ValueError, match="holdout_max_share"):
        SplitConfig(holdout_max_share=0.0)
