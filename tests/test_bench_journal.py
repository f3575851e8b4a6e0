"""bench/journal.py: a long benchmark's finished rows survive the run dying, and --resume keeps them."""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))


def test_rows_are_on_disk_as_they_finish_and_a_torn_line_is_skipped(tmp_path):
    from journal import Journal

    out = tmp_path / "run.json"
    j = Journal(out)
    j.add("a", {"x": 1})
    j.add("b", {"x": 2.5})
    with j.path.open("a") as fh:  # the write a crash cut short
        fh.write('{"key": "c", "rec')
    assert j.path == tmp_path / "run.partial.jsonl"
    again = Journal(out, resume=True)
    assert again.get("a") == {"x": 1} and again.get("b") == {"x": 2.5} and again.get("c") is None
    assert Journal(out).get("a") is None and not (tmp_path / "run.partial.jsonl").exists()  # no --resume: afresh
    assert Journal(None).add("k", {"y": 0}) == {"y": 0}  # no journal: in memory only


def test_bench_bound_resumes_without_running_the_kept_meshes(tmp_path):
    import bench_bound
    from journal import Journal

    args = argparse.Namespace(
        partial_shrink=None, merge_rounds=None, partial_merge=True, pack=False, no_artist=True, ckpt=None,
        no_process=True, repeat=1)
    j = Journal(tmp_path / "b.json")
    kept = {"mesh": "gone.obj", "faces": 12, "auto": {"charts": 3}}
    j.add("artist|0.175|gone.obj", kept)
    lines = []
    # the mesh file does not exist: were it run, its row would be an error, not the kept one
    res = bench_bound.run_set([("gone.obj", tmp_path / "gone.obj")], 0.175, args, tmp_path,
                              log=lines.append, journal=Journal(tmp_path / "b.json", resume=True), label="artist")
    assert res["rows"] == [kept] and "kept from the journal" in lines[0]
    assert json.loads(j.path.read_text().splitlines()[0])["record"] == kept
