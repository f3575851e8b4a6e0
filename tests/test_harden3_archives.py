"""Hostile archives and manifests (issue 23): a member named to leave its archive, reads bounded
by their limits, a manifest that inflates, an archive opened once for many assets, a killed
child's temporary folder, and `data review` under the build's per-asset limits."""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
import tarfile
import time
import zipfile
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from seamgpt.pipeline.demo import write_obj
from seamgpt.pipeline.manifest.parquet import read_manifest
from seamgpt.pipeline.manifest.schema import ManifestError
from seamgpt.pipeline.manifest.sources import scan
from seamgpt.pipeline.manifest.table import build_manifest
from seamgpt.pipeline.spec import BuildSpec, SourceSpec
from seamgpt.seam_extract.procedural import uv_cube, uv_torus

REPO = Path(__file__).resolve().parents[1]
TRI = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n"


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def _xl_github(root: Path, rows: list[dict]) -> None:
    (root / "github").mkdir(parents=True, exist_ok=True)
    cols = {k: [r.get(k) for r in rows] for k in ("fileIdentifier", "source", "license", "fileType", "sha256", "metadata", "local_path")}
    pq.write_table(pa.table(cols), root / "github" / "github.parquet")


def _row(fid: str, data: bytes, local_path: str | None = None) -> dict:
    return {"fileIdentifier": fid, "source": "github", "license": "MIT", "fileType": "obj", "sha256": _sha(data),
            "metadata": "{}", "local_path": local_path}


def test_archive_member_named_to_leave_the_archive_is_outside_root(tmp_path):
    """A tar member `r/../../../../../outside/secret.obj` listed by local_path: before, the
    manifest's path collapsed to the outside file and the build loaded it."""
    outside = tmp_path / "outside" / "secret.obj"
    outside.parent.mkdir()
    outside.write_bytes(TRI.replace(b"v 0 1 0", b"v 0 0 1"))
    root = tmp_path / "xl"
    tar = root / "github" / "repos" / "o" / "r.tar"
    tar.parent.mkdir(parents=True)
    with tarfile.open(tar, "w") as tf:
        for name, data in (("r/../../../../../outside/secret.obj", TRI), ("r/ok/m.obj", TRI + b"# ok\n")):
            ti = tarfile.TarInfo(name)
            ti.size = len(data)
            tf.addfile(ti, io.BytesIO(data))
    _xl_github(root, [_row("https://github.com/o/r/blob/c/x.obj", TRI, "github/repos/o/r.tar/../../../../../outside/secret.obj"),
                      _row("https://github.com/o/r/blob/c/ok/m.obj", TRI + b"# ok\n")])
    cands, missing = scan("objaverse-xl", root)
    table, _ = build_manifest(cands)
    paths = table.column("path").to_pylist()
    assert paths == [f"{tar}/ok/m.obj"]  # the well-named member of the same archive is kept
    assert [(m["cause"], m["file_identifier"]) for m in missing] == [("outside_root", "https://github.com/o/r/blob/c/x.obj")]
    assert "leaves r.tar" in missing[0]["detail"]
    # a hand-made manifest row with such a path is refused by the load stage, nothing read
    from seamgpt.pipeline.stages import LoadStage, Reject

    stage = LoadStage(BuildSpec(name="t", sources=(SourceSpec(kind="demo", n_assets=1),)))
    with pytest.raises(Reject, match="leaves r.tar") as err:
        stage({"path": f"{tar}/../../../../../outside/secret.obj"})
    assert err.value.reason == "load_error"


def _zip_bomb_obj(path: Path, inflated: int) -> None:
    """A zip holding m.obj of `inflated` bytes on one line (no newline) and a healthy box.obj."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("m.obj", "w") as fh:
            chunk = b"#" * (1 << 20)
            for _ in range(inflated >> 20):
                fh.write(chunk)
        zf.writestr("box.obj", TRI)


def test_a_zip_bomb_obj_is_one_missing_row_not_a_dead_scan(tmp_path, monkeypatch):
    """`companions` read up to 512 MB of an archived OBJ into memory (ignoring max_bytes) and
    split it: MemoryError for the whole scan. Now the read streams and stops at its limit, and
    that one file becomes an `unreadable_archive` row with the reason."""
    import seamgpt.pipeline.archives as archives

    monkeypatch.setattr(archives, "MAX_SCAN_BYTES", 8 << 20)
    root = tmp_path / "xl"
    z = root / "github" / "repos" / "o" / "r.zip"
    z.parent.mkdir(parents=True)
    _zip_bomb_obj(z, 24 << 20)
    with archives.RepoArchive(z) as ar:
        bomb_sha = ar.sha256("m.obj")
    _xl_github(root, [{**_row("https://github.com/o/r/blob/c/m.obj", b""), "sha256": bomb_sha},
                      _row("https://github.com/o/r/blob/c/box.obj", TRI)])
    cands, missing = scan("objaverse-xl", root)
    assert [c.source_uid for c in cands] == ["https://github.com/o/r/blob/c/box.obj"]
    assert [m["cause"] for m in missing] == ["unreadable_archive"]
    assert "m.obj" in missing[0]["detail"] and "limit" in missing[0]["detail"]


def test_reference_lines_are_streamed_in_bounded_memory():
    """One 64 MB line with no newline, then a real mtllib line: found, in a few MB."""
    import tracemalloc

    from seamgpt.pipeline.archives import ref_lines

    class Stream:
        def __init__(self):
            self.left, self.tail = 64 << 20, b"\nmtllib  a b.mtl \r\nv 1 2 3\n"

        def read(self, n):
            if self.left <= 0:
                tail, self.tail = self.tail, b""
                return tail
            k = min(n, self.left)
            self.left -= k
            return b"x" * k

    tracemalloc.start()
    hits = list(ref_lines(Stream(), ("mtllib",), 1 << 30, "s"))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert hits == [("mtllib", "a b.mtl")]
    assert peak < 8 << 20


def test_an_mtl_that_names_itself_does_not_loop(tmp_path):
    from seamgpt.pipeline.manifest.files import companions_of

    (tmp_path / "m.obj").write_bytes(b"mtllib m.mtl\n" + TRI)
    (tmp_path / "m.mtl").write_text("mtllib m.mtl\nmap_Kd t.png\n")
    (tmp_path / "t.png").write_bytes(b"png")
    got = companions_of(tmp_path / "m.obj")
    assert sorted(Path(p).name for p in got) == ["m.mtl", "t.png"]


def test_a_manifest_that_inflates_is_refused_in_bounded_memory(tmp_path):
    """A 5 KB Parquet whose dictionary-encoded strings read to 1.5 GB: before, read_manifest
    took 3 GB and 2 s to get there. Now it is refused from the dictionaries, one line."""
    path = tmp_path / "bomb.parquet"
    code = (
        "import pyarrow as pa, pyarrow.parquet as pq, sys\n"
        "n = 1500\n"
        "ids = pa.array([f'{i:064d}' for i in range(n)])\n"
        "meta = pa.DictionaryArray.from_arrays(pa.array([0] * n, pa.int32()), pa.array(['x' * 1_000_000]))\n"
        "pq.write_table(pa.table({'asset_id': ids, 'path': pa.array(['/a.glb'] * n), 'metadata': meta}), sys.argv[1], compression='zstd')\n"
    )
    subprocess.run([sys.executable, "-c", code, str(path)], check=True)
    assert path.stat().st_size < 100_000
    probe = (
        "import resource, sys, time\n"
        "from seamgpt.pipeline.manifest.parquet import read_manifest\nfrom seamgpt.pipeline.manifest.schema import ManifestError\n"
        "t = time.time()  # after the imports: a loaded machine's start-up is not the read\n"
        "try:\n    read_manifest(sys.argv[1]); print('read')\n"
        "except ManifestError as e:\n    print('refused:', e)\n"
        "print(time.time() - t, int(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1]) // 1024)\n"
    )
    r = subprocess.run([sys.executable, "-c", probe, str(path)], capture_output=True, text=True, cwd=REPO,
                       env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}, timeout=120)
    out = r.stdout.splitlines()
    assert out[0].startswith(f"refused: {path}") and "once read" in out[0], r.stdout + r.stderr
    seconds, peak_mb = out[1].split()
    assert float(seconds) < 10 and int(peak_mb) < 600


def test_a_healthy_manifest_reads_as_before(tmp_path):
    p = tmp_path / "m.parquet"
    pq.write_table(pa.table({"asset_id": ["b" * 64, "a" * 64], "path": ["/x/b.glb", "/x/a.glb"],
                             "tags": [["t"] * 3, None]}), p, row_group_size=1)
    t = read_manifest(p)
    assert t.column("asset_id").to_pylist() == ["a" * 64, "b" * 64] and t.column("tags").to_pylist() == [None, ["t"] * 3]
    with pytest.raises(ManifestError, match="no such file"):
        read_manifest(tmp_path / "none.parquet")


def test_a_tar_gz_of_many_members_is_opened_once_for_its_assets(tmp_path, monkeypatch):
    """Before, the load stage reopened the archive (decompressing the whole member list) per asset."""
    import seamgpt.pipeline.stages as stages
    from seamgpt.pipeline.archives import RepoArchive

    tgz = tmp_path / "repos" / "o" / "r.tar.gz"
    tgz.parent.mkdir(parents=True)
    mesh = uv_cube(2)
    write_obj(tmp_path / "box.obj", mesh.vertices, mesh.faces, mesh.corner_uv)
    box = (tmp_path / "box.obj").read_bytes()
    with tarfile.open(tgz, "w:gz") as tf:
        for i in range(3000):
            ti = tarfile.TarInfo(f"r/junk/{i}.txt")
            ti.size = 1
            tf.addfile(ti, io.BytesIO(b"j"))
        for i in range(6):
            ti = tarfile.TarInfo(f"r/m{i}.obj")
            ti.size = len(box)
            tf.addfile(ti, io.BytesIO(box))
    opened = []

    class Counting(RepoArchive):
        def __init__(self, path):
            opened.append(path)
            super().__init__(path)

    monkeypatch.setattr(stages, "RepoArchive", Counting)
    stage = stages.LoadStage(BuildSpec(name="t", sources=(SourceSpec(kind="demo", n_assets=1),)))
    for i in range(6):
        assert stage({"path": f"{tgz}/m{i}.obj"})["mesh"].n_faces == mesh.n_faces
    assert len(opened) == 1
    tgz.write_bytes(tgz.read_bytes())  # replaced on disk (a new mtime): opened again
    time.sleep(0.01)
    tgz.touch()
    stage({"path": f"{tgz}/m0.obj"})
    assert len(opened) == 2


def test_a_killed_archive_child_leaves_no_temporary_folder(tmp_path, monkeypatch):
    """A child killed while it loads an extracted archive member (31 MB each, before) leaked
    its seamgpt-archive-* folder; the parent now removes the child's own temporary folder."""
    import tempfile

    from seamgpt.pipeline.isolate import IsolatedRunner

    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmpdir))
    monkeypatch.setattr(tempfile, "tempdir", str(tmpdir))
    m = uv_torus(400, 200)  # 160K faces: its load takes about 1.5 s
    write_obj(tmp_path / "big.obj", m.vertices, m.faces, m.corner_uv)
    z = tmp_path / "r.zip"
    with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(tmp_path / "big.obj", "big.obj")
    spec = BuildSpec(name="t", sources=(SourceSpec(kind="demo", n_assets=1),))
    with IsolatedRunner(spec, timeout_s=0.3) as runner:
        kind, rec, _ = runner.run({"asset_id": "a", "source_uid": "big", "path": f"{z}/big.obj"})
        assert (kind, rec["reason"], rec["stage"]) == ("reject", "timeout", "load")
        assert list(tmpdir.iterdir()) == []
    assert list(tmpdir.iterdir()) == []


@pytest.fixture(scope="module")
def small_build(tmp_path_factory):
    from seamgpt.pipeline.build import run_build
    from seamgpt.pipeline.spec import load_spec

    tmp = tmp_path_factory.mktemp("review")
    spec = tmp / "spec.toml"
    spec.write_text("name = 'rv'\n[[sources]]\nkind = 'demo'\nn_assets = 8\nseed = 3\n"
                    "[build]\nshard_rows = 8\nrow_group_rows = 8\nasset_timeout_s = 5.0\n")
    out = tmp / "out"
    run_build(load_spec(spec), out, use_ray=False, progress=False, log=lambda *a: None)
    return out


def test_review_runs_each_card_under_the_builds_limits(small_build, tmp_path, monkeypatch, capsys):
    """`data review` reran the load, the filters and the overlap render in-process with no
    limit (223 s against the build's 2 s); now each card runs in the isolated child under the
    build's per-asset limits, and an asset over them gets a card that says so."""
    from seamgpt.cli import main

    rows = pq.read_table(small_build / "shards" / "shard-00000.parquet", columns=["source_uid"]).to_pylist()
    victim = sorted(r["source_uid"] for r in rows)[0]
    monkeypatch.setenv("SEAMGPT_TEST_CHILD_HOOK", f"hang:{victim}")
    sheet = tmp_path / "sheet.html"
    t = time.monotonic()
    assert main(["data", "review", str(small_build), "--reason", "accepted", "-o", str(sheet)]) == 0
    assert time.monotonic() - t < 60
    page = sheet.read_text()
    assert page.count("class=card") == len(rows)
    cards = {c.split("</h3>")[0]: c for c in page.split("<div class=card><h3>")[1:]}
    victim_card = next(c for t, c in cards.items() if t.endswith(victim))
    assert "not reviewed: timeout (over 5 s in stage load" in victim_card
    assert any("<img" in c for t, c in cards.items() if not t.endswith(victim))  # the others are drawn
    assert not list(tmp_path.glob(".sheet.html.tmp*"))
