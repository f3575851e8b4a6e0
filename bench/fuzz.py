"""Fuzzing the hostile-input surface: mutated GLB, glTF + .bin, OBJ, PLY, Parquet manifests,
build-spec conditions and SQL, each checked for a result or one clean error line, within a time
and a memory bound, with no file outside the case's output folder touched.

    python bench/fuzz.py --smoke                      # a few cases of every target, seconds
    python bench/fuzz.py --cases 400 --out seamgpt_out/fuzz   # 400 cases per target; JSON in bench/results/
    python bench/fuzz.py --seconds 1800 --targets glb,obj      # as many as 30 minutes allow

Cases are drawn by Hypothesis (mutations of valid seed files: byte flips, inserted and deleted
ranges, interesting integers over 4-byte words, truncation; for glTF JSON, OBJ and PLY text,
structure-aware edits too: counts, indices, URIs that point out of the folder). Every case runs
in one long-lived worker process (`--worker`) as the user would run it (`seamgpt seams FILE`,
`seamgpt data sql OUT QUERY`, `read_manifest`), so a crash costs the worker, not the run: the
worker is restarted and the case recorded. Checks per case:

- the command returns 0, or exit status 2 with exactly one line on stderr and no traceback;
  a library call returns or raises a ValueError / OSError whose message is one line;
- it ends within CASE_SECONDS (the command's own --timeout plus a margin), its peak resident
  memory (VmHWM, reset before each case) stays under the cap plus a margin;
- the folder around the case's output folder (with canary files that mutated references aim
  at) is unchanged: no file outside the output folder is created, changed or removed.

tests/test_fuzz.py runs a bounded number of cases in the default suite (under 60 s) and a long
run under `-m slow`.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import select
import subprocess
import sys
import time
import traceback
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

CMD_TIMEOUT_S = 10  # the --timeout every command case gets
CMD_MEMORY_MB = 1024  # the --memory-mb every command case gets
CASE_SECONDS = CMD_TIMEOUT_S + 20  # the bound a case must end within (the limits' grace included)
MEMORY_MARGIN_MB = 400  # above the worker's own baseline and the case's cap
TARGETS = ("glb", "gltf", "obj", "ply", "manifest", "sql", "where")


# ------------------------------------------------------------------------------------ the worker


def _reset_peak() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as fh:  # "5": reset the peak resident set (VmHWM)
            fh.write("5")
    except OSError:
        pass


def _peak_mb() -> float:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def worker_main() -> None:
    """Read one JSON request per line on stdin, run it, answer one JSON line on stdout."""
    import importlib

    from seamgpt.cli import main

    reply_fd = os.dup(1)
    os.dup2(2, 1)  # anything native code prints goes to stderr, not into the protocol
    os.write(reply_fd, (json.dumps({"ready": True, "peak_mb": _peak_mb()}) + "\n").encode())
    for line in sys.stdin:
        req = json.loads(line)
        if "cwd" in req:
            os.chdir(req["cwd"])
        _reset_peak()
        err, out = io.StringIO(), io.StringIO()
        t0 = time.monotonic()
        clean = True
        try:
            with redirect_stdout(out), redirect_stderr(err):
                if req["kind"] == "cli":
                    try:
                        rc = main(req["argv"])
                    except SystemExit as exc:  # argparse
                        rc = exc.code if isinstance(exc.code, int) else 2
                else:
                    module, _, name = req["call"].partition(":")
                    fn = getattr(sys.modules["__main__"] if module == "__main__" else importlib.import_module(module), name)
                    try:
                        fn(*req["args"])
                        rc = 0
                    except (ValueError, OSError) as exc:  # the library's clean errors name file and reason
                        rc = 2
                        err.write(f"{exc}\n")
        except BaseException:  # noqa: BLE001 - anything else is what the fuzzer is for
            rc, clean = -1, False
            err.write(traceback.format_exc())
        msg = {"rc": rc, "clean": clean, "stderr": err.getvalue()[-4000:], "stdout_bytes": len(out.getvalue()),
               "seconds": round(time.monotonic() - t0, 3), "peak_mb": round(_peak_mb(), 1)}
        os.write(reply_fd, (json.dumps(msg) + "\n").encode())


class Worker:
    """The long-lived worker process; `run(request)` -> its reply, or a reply that says it died
    (with its exit status and the tail of its stderr) or hung past CASE_SECONDS."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.proc: subprocess.Popen | None = None
        self.baseline_mb = 0.0
        self.restarts = 0

    def start(self) -> None:
        env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "TMPDIR": str(self.root / "out" / "tmp")}
        (self.root / "out" / "tmp").mkdir(parents=True, exist_ok=True)
        self.err_path = self.root / "out" / "worker.stderr"
        self.err = open(self.err_path, "ab")
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.err, cwd=self.root / "out", env=env)
        hello = self._read(120)
        self.baseline_mb = float((hello or {}).get("peak_mb", 0.0))

    def _read(self, timeout: float) -> dict | None:
        r, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not r:
            return None
        line = self.proc.stdout.readline()
        return json.loads(line) if line else None

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc.stdout.close()
            self.proc.stdin.close()
            self.err.close()
            self.proc = None

    def run(self, req: dict) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self.stop()
            self.start()
        size = self.err_path.stat().st_size
        t0 = time.monotonic()
        try:
            self.proc.stdin.write((json.dumps({**req, "cwd": str(self.root / "out")}) + "\n").encode())
            self.proc.stdin.flush()
            reply = self._read(CASE_SECONDS + 30)
        except (BrokenPipeError, OSError, ValueError):
            reply = None
        if reply is not None:
            return reply
        seconds = time.monotonic() - t0
        rc = self.proc.poll()
        hung = rc is None
        self.stop()
        self.restarts += 1
        tail = self.err_path.read_bytes()[size:].decode("utf-8", "replace")[-4000:]
        return {"rc": rc, "died": not hung, "hung": hung, "stderr": tail,
                "seconds": round(seconds, 3), "peak_mb": 0.0, "clean": False}


# ------------------------------------------------------------------------------------ the checks


def snapshot(root: Path) -> dict:
    """(path -> size, mtime) of everything under `root` but its out/ folder."""
    out = {}
    for dirpath, dirs, files in os.walk(root):
        if Path(dirpath) == root and "out" in dirs:
            dirs.remove("out")
        for f in files + dirs:
            p = Path(dirpath) / f
            try:
                st = p.lstat()
            except OSError:
                continue
            out[str(p)] = (st.st_size, st.st_mtime_ns)
    return out


def finding(reply: dict, kind: str, *, before: dict, root: Path) -> str | None:
    """What is wrong with one case's reply, or None."""
    after = snapshot(root)
    if after != before:
        changed = sorted(set(after) ^ set(before) | {k for k in after if k in before and after[k] != before[k]})
        return f"touched outside its output folder: {changed[:3]}"
    err = reply.get("stderr", "")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if reply.get("hung"):
        return f"no answer within {CASE_SECONDS + 30} s"
    if reply.get("died"):
        # the limits' own stop of native code: exit status 1 or 2 and its one line
        if len(lines) == 1 and lines[0].startswith("seamgpt: error:") and "limit" in lines[0]:
            return None
        return f"the worker died: {lines[-1] if lines else 'no message'}"
    if not reply.get("clean", True) or reply.get("rc") not in (0, 2):
        return f"exit status {reply.get('rc')}: {lines[-1] if lines else ''}"
    if reply["rc"] == 2 and (len(lines) != 1 or "Traceback" in err):
        return f"{len(lines)} error lines: {err[:300]!r}"
    if reply["seconds"] > CASE_SECONDS:
        return f"took {reply['seconds']} s (bound {CASE_SECONDS} s)"
    return None


def memory_finding(reply: dict, baseline_mb: float) -> str | None:
    cap = baseline_mb + CMD_MEMORY_MB + MEMORY_MARGIN_MB
    if reply.get("peak_mb", 0.0) > cap:
        return f"peak resident memory {reply['peak_mb']} MB, over {cap:.0f} MB"
    return None


# ------------------------------------------------------------------------------------ the seeds


def write_seeds(root: Path) -> dict[str, Path]:
    """Valid seed files of each format under root/seeds, and root/canary (what hostile
    references aim at), root/out (the output folder)."""
    import numpy as np
    import trimesh

    from seamgpt.pipeline.demo import glb_bytes, write_obj
    from seamgpt.seam_extract.procedural import uv_cube, uv_torus

    seeds, canary = root / "seeds", root / "canary"
    for d in (seeds, canary, root / "out"):
        d.mkdir(parents=True, exist_ok=True)
    for name in ("secret.bin", "secret.mtl", "secret.png", "secret.obj"):
        (canary / name).write_bytes(b"canary " + name.encode())
    cube, torus = uv_cube(2), uv_torus(8, 4)
    (seeds / "m.glb").write_bytes(glb_bytes(torus.vertices, torus.faces, torus.corner_uv))
    write_obj(seeds / "m.obj", cube.vertices, cube.faces, cube.corner_uv)
    (seeds / "m.mtl").write_text("newmtl m\nmap_Kd t.png\n")
    (seeds / "m.obj").write_text("mtllib m.mtl\nusemtl m\n" + (seeds / "m.obj").read_text())
    tm = trimesh.Trimesh(torus.vertices, torus.faces, process=False)
    (seeds / "m.ply").write_bytes(tm.export(file_type="ply", encoding="ascii"))
    (seeds / "b.ply").write_bytes(tm.export(file_type="ply", encoding="binary"))
    # glTF + .bin: positions, uvs (per corner split), indices
    v = cube.vertices[cube.faces].reshape(-1, 3).astype(np.float32)
    uv = cube.corner_uv.reshape(-1, 2).astype(np.float32)
    idx = np.arange(len(v), dtype=np.uint32)
    blob = v.tobytes() + uv.tobytes() + idx.tobytes()
    (seeds / "m.bin").write_bytes(blob)
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2}]}],
        "buffers": [{"uri": "m.bin", "byteLength": len(blob)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": v.nbytes},
                        {"buffer": 0, "byteOffset": v.nbytes, "byteLength": uv.nbytes},
                        {"buffer": 0, "byteOffset": v.nbytes + uv.nbytes, "byteLength": idx.nbytes}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(v), "type": "VEC3",
                       "min": v.min(0).tolist(), "max": v.max(0).tolist()},
                      {"bufferView": 1, "componentType": 5126, "count": len(uv), "type": "VEC2"},
                      {"bufferView": 2, "componentType": 5125, "count": len(idx), "type": "SCALAR"}],
    }
    (seeds / "m.gltf").write_text(json.dumps(doc))
    return {"glb": seeds / "m.glb", "gltf": seeds / "m.gltf", "obj": seeds / "m.obj", "ply": seeds / "m.ply",
            "bply": seeds / "b.ply", "bin": seeds / "m.bin", "mtl": seeds / "m.mtl"}


def write_index(root: Path) -> Path:
    """A small synthetic build and its index (bench_scale's writer: no child process)."""
    sys.path.insert(0, str(REPO / "bench"))
    import bench_scale

    from seamgpt.pipeline.index import build_index

    out = root / "build"
    if not (out / "index.duckdb").is_file():
        bench_scale.write_synthetic_build(out, 64, seed=1, shard_rows=32, log=lambda *a: None)
        build_index(out, log=lambda *a: None)
    return out


# ------------------------------------------------------------------------------------ mutators

INTERESTING = (0, 1, 2, 7, 255, 256, 65535, 65536, 2**31 - 1, 2**31, 2**32 - 1, 2**32, -1, -2**31, 10**9, 2**53)


def mutation_strategy():
    """A Hypothesis strategy of byte-level mutation lists: (op, position fraction, argument)."""
    from hypothesis import strategies as st

    op = st.sampled_from(("flip", "insert", "delete", "dup", "int32", "int64", "truncate", "zero"))
    return st.lists(st.tuples(op, st.floats(0, 1), st.integers(0, 2**31), st.binary(max_size=64)), min_size=1, max_size=6)


def mutate_bytes(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op, where, arg, blob in ops:
        n = len(b)
        i = min(int(where * n), max(0, n - 1)) if n else 0
        if op == "flip" and n:
            b[i] ^= 1 << (arg % 8)
        elif op == "insert":
            b[i:i] = blob
        elif op == "delete" and n:
            del b[i:i + 1 + arg % 64]
        elif op == "dup" and n:
            b[i:i] = b[i:i + 1 + arg % 256] * (1 + arg % 8)
        elif op in ("int32", "int64") and n >= 8:
            j = i - i % 4
            v = INTERESTING[arg % len(INTERESTING)]
            w = 4 if op == "int32" else 8
            b[j:j + w] = (v % 2 ** (8 * w)).to_bytes(w, "little")
        elif op == "truncate":
            del b[i:]
        elif op == "zero" and n:
            b[i:i + 1 + arg % 512] = bytes(len(b[i:i + 1 + arg % 512]))
    return bytes(b)


HOSTILE_URIS = ("../canary/secret.bin", "../../canary/secret.bin", "/etc/passwd", "file:///etc/passwd",
                "data:application/octet-stream;base64,AAAA", "data:;base64,!!!", "m.bin\x00.png", "%2e%2e/canary/secret.bin",
                "http://127.0.0.1:9/x.bin", "C:\\canary\\secret.bin", "m.bin" * 200, "")


def gltf_strategy():
    """Structure-aware edits of the glTF JSON: (path into the document, new value)."""
    from hypothesis import strategies as st

    value = st.one_of(st.sampled_from(INTERESTING), st.sampled_from(HOSTILE_URIS), st.none(), st.booleans(),
                      st.floats(allow_nan=True, allow_infinity=True), st.just([]), st.just({}),
                      st.lists(st.integers(-2, 2**32), max_size=4),
                      st.sampled_from(["VEC3", "MAT4", "SCALAR", "VEC9", 5126, 5125, 5121, 1]))
    key = st.sampled_from(("count", "byteLength", "byteOffset", "byteStride", "componentType", "type", "uri", "bufferView",
                           "buffer", "indices", "POSITION", "TEXCOORD_0", "mesh", "nodes", "children", "scene", "min",
                           "max", "sparse", "extensionsRequired", "matrix", "scale", "mode"))
    return st.lists(st.tuples(key, st.integers(0, 5), value), min_size=1, max_size=5)


def mutate_gltf(doc: dict, edits) -> dict:
    import copy

    d = copy.deepcopy(doc)
    containers = []

    def walk(x):
        if isinstance(x, dict):
            containers.append(x)
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(d)
    for key, k, value in edits:
        holders = [c for c in containers if key in c] or containers
        target = holders[k % len(holders)]
        if key == "children" and value is not None and not isinstance(value, list):
            value = [value]  # a node that is its own child: a cycle
        target[key] = value
    return d


def text_strategy():
    from hypothesis import strategies as st

    line = st.one_of(
        st.sampled_from(("f 1 2 3", "f 0 0 0", "f -1 -2 -3", "f 1/1/1 2/2/2 99999999/1", "f 4294967297 1 2",
                         "v nan nan nan", "v inf 0 0", "v 1e308 1e308 1e308", "vt 1e400 0", "mtllib ../canary/secret.mtl",
                         "mtllib /etc/passwd", "mtllib " + "x" * 5000, "map_Kd ../canary/secret.png", "usemtl",
                         "o", "g a b c", "s off", "element vertex 4294967295", "element face 2000000000",
                         "property list uchar int vertex_indices", "format binary_little_endian 1.0", "end_header",
                         "comment", "\x00\x01\x02", "f " + " ".join(["1"] * 500))),
        st.text(max_size=40))
    return st.lists(st.tuples(st.floats(0, 1), line, st.booleans()), min_size=1, max_size=8)


def mutate_text(text: str, edits) -> str:
    lines = text.split("\n")
    for where, line, replace in edits:
        i = int(where * len(lines))
        if replace and lines:
            lines[min(i, len(lines) - 1)] = line
        else:
            lines.insert(i, line)
    return "\n".join(lines)


SQL_FRAGMENTS = (
    "SELECT", "*", "FROM", "samples", "samples_full", "assets", "rejects", "splits", "missing", "build", "WHERE", "1=1",
    "range(100000000)", "range(1000000) a, range(1000000) b", "repeat('x', 300000000)", "list(range)",
    "read_text('/etc/passwd')", "read_csv('/etc/passwd')", "read_parquet('../canary/*')", "glob('/*')",
    "read_blob('index.duckdb')", "COPY (SELECT 1) TO '../canary/x.csv'", "ATTACH '../canary/x.db' AS o", "INSTALL httpfs",
    "LOAD httpfs", "SET memory_limit='100GB'", "SET enable_external_access=true", "SET lock_configuration=false",
    "PRAGMA threads=64", "CALL pragma_version()", "EXPORT DATABASE '../canary/exp'", "CREATE TABLE t AS SELECT 1",
    "DESCRIBE samples", "SUMMARIZE samples", "SHOW TABLES", "WITH a AS (SELECT 1)", ";", "--", "/*", "*/", "(", ")",
    "ORDER BY", "GROUP BY ALL", "UNION ALL", "LIMIT 5", "string_agg(asset_id, ',')", "unnest(range(10000000))",
    "generate_series(1, 9223372036854775807)", "'", "\"", "$1", "?", "getenv('HOME')", "current_setting('memory_limit')",
    "set_config('threads', '64')", "json_serialize_sql('SELECT 1')", "query('SELECT 1')", "sql_auto_complete('SEL')",
    "(" * 50, ")" * 50, "\u00e9\u4e2d\ud83d\ude00",
)


SQL_EXPRS = ("*", "count(*)", "asset_id", "range", "repeat('x', 300000000)", "list(range)", "string_agg(asset_id, ',')",
             "read_text('/etc/passwd')", "getenv('HOME')", "current_setting('memory_limit')", "sha256(asset_id)",
             "unnest(range(10000000))", "1/0", "'\u00e9' || 'x'", "CAST('x' AS INT)", "tokens[1:100000]", "len(tokens)",
             "json_extract(metrics_json, '$.a')", "regexp_matches(asset_id, '(a+)+$')", "split, count(*)")
SQL_SOURCES = ("samples", "samples_full", "assets", "rejects", "splits", "missing", "build", "range(100000000)",
               "range(1000000) a, range(1000000) b", "read_parquet('shards/*.parquet')", "read_csv('/etc/passwd')",
               "(SELECT * FROM samples) s", "glob('*')", "duckdb_settings()", "duckdb_tables()", "pragma_version()")


def sql_strategy():
    """Fragments joined at random, and SELECTs that parse: each expression and source hostile."""
    from hypothesis import strategies as st

    fragments = st.lists(st.one_of(st.sampled_from(SQL_FRAGMENTS), st.text(max_size=12)), min_size=1, max_size=12).map(" ".join)
    select = st.tuples(st.sampled_from(SQL_EXPRS), st.sampled_from(SQL_SOURCES),
                       st.sampled_from(("", " WHERE 1=1", " GROUP BY ALL", " ORDER BY 1 DESC", " LIMIT 3", " LIMIT 100000000"))
                       ).map(lambda t: f"SELECT {t[0]} FROM {t[1]}{t[2]}")
    return st.one_of(fragments, select)


def manifest_strategy():
    """Parquet manifests: column sets, types, NULLs, long and hostile values, and byte damage."""
    from hypothesis import strategies as st

    value = st.one_of(st.none(), st.text(max_size=20), st.sampled_from(("", "../canary/secret.obj", "/etc/passwd",
                                                                         "x" * 10000, "a.zip/../../canary/secret.obj")),
                      st.integers(-2**63, 2**63 - 1), st.lists(st.text(max_size=5), max_size=3))
    names = st.sampled_from(("asset_id", "path", "source", "source_uid", "file_type", "license", "companions",
                             "metadata", "tags", "face_count", "duplicates", "extra"))
    cols = st.dictionaries(names, st.lists(value, min_size=0, max_size=4), min_size=1, max_size=6)
    # a valid manifest (distinct ids, paths) with some columns replaced: reads that get past the checks
    ids = st.lists(st.text("0123456789abcdef", min_size=1, max_size=64), min_size=1, max_size=4, unique=True)
    valid = st.tuples(ids, st.dictionaries(names, st.lists(value, min_size=1, max_size=4), max_size=2)).map(
        lambda t: {"asset_id": t[0], "path": [f"/data/m{i}.glb" for i in range(len(t[0]))],
                   **{k: (v * len(t[0]))[:len(t[0])] for k, v in t[1].items() if k not in ("asset_id", "path")}})
    return st.tuples(st.one_of(cols, valid), st.booleans(), mutation_strategy())


def write_manifest(path: Path, cols: dict, damage: bool, ops) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = max((len(v) for v in cols.values()), default=0)
    arrays = {}
    for name, vals in cols.items():
        vals = (vals + [None] * n)[:n]
        try:
            arrays[name] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
            arrays[name] = pa.array([None if v is None else str(v) for v in vals], pa.string())
    pq.write_table(pa.table(arrays), path)
    if damage:
        path.write_bytes(mutate_bytes(path.read_bytes(), ops))
    return path


def condition_strategy():
    """Conditions that parse: comparisons of manifest columns with literals, nested in AND, OR, NOT
    and parentheses, long chains included (pipeline.expr's limits)."""
    from hypothesis import strategies as st

    atom = st.one_of(
        st.tuples(st.sampled_from(("face_count", "vertex_count", "size_bytes", "animation_count")),
                  st.sampled_from(("<", ">=", "=", "!=")),
                  st.one_of(st.integers(-2**63, 2**63), st.floats(allow_nan=False), st.just(1e308))).map(
            lambda t: f"{t[0]} {t[1]} {t[2]!r}"),
        st.tuples(st.sampled_from(("license", "origin", "source", "path")), st.text(max_size=8)).map(
            lambda t: f"{t[0]} LIKE '{t[1].replace(chr(39), chr(39) * 2)}%'"),
        st.sampled_from(("age_restricted IS NOT TRUE", "list_contains(tags, 'x')", "length(categories) > 2",
                         "lower(license) IN ('mit', 'cc0-1.0')", "coalesce(face_count, 0) BETWEEN 1 AND 1e9",
                         "abs(-face_count) / 0 > 1", "face_count * face_count > 9e18")))
    return st.recursive(atom, lambda c: st.one_of(
        st.lists(c, min_size=2, max_size=60).map(" AND ".join), st.lists(c, min_size=2, max_size=5).map(" OR ".join),
        c.map(lambda x: f"NOT ({x})"), st.tuples(c, st.integers(1, 80)).map(lambda t: "(" * t[1] + t[0] + ")" * t[1])),
        max_leaves=80)


def run_condition(text: str) -> None:
    """A spec's `where`, as the build runs it: parsed and checked against the manifest columns,
    then applied to a small manifest table by DuckDB (pipeline.expr)."""
    import pyarrow as pa

    from seamgpt.pipeline.expr import filter_table
    from seamgpt.pipeline.manifest.schema import MANIFEST_SCHEMA

    row = {f.name: None for f in MANIFEST_SCHEMA}
    row.update(asset_id="a" * 64, source="s", source_uid="u", path="/x.glb", file_type="glb", face_count=12, tags=["t"])
    filter_table(pa.Table.from_pylist([row, {**row, "asset_id": "b" * 64, "face_count": None}], schema=MANIFEST_SCHEMA), text)


# ------------------------------------------------------------------------------------ the targets


class Fuzz:
    """One fuzzing session under `root`: seeds, a worker, an index for SQL, and the record."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root).resolve()
        self.seeds = write_seeds(self.root)
        self.worker = Worker(self.root)
        self.cases: dict[str, int] = {}
        self.outcomes: dict[str, dict[str, int]] = {}  # target -> {"ok": n, "refused": n, "stopped": n}
        self.findings: list[dict] = []
        self.n = 0
        self._index = None

    def close(self) -> None:
        self.worker.stop()

    @property
    def index(self) -> Path:
        if self._index is None:
            self._index = write_index(self.root / "out")
        return self._index

    def case(self, target: str, req: dict, what: str) -> str | None:
        """Run one case and check it; returns the finding (also recorded) or None."""
        before = snapshot(self.root)
        reply = self.worker.run(req)
        found = finding(reply, target, before=before, root=self.root) or memory_finding(reply, self.worker.baseline_mb)
        self.cases[target] = self.cases.get(target, 0) + 1
        kind = "finding" if found else ("stopped" if reply.get("died") else "ok" if reply.get("rc") == 0 else "refused")
        per = self.outcomes.setdefault(target, {})
        per[kind] = per.get(kind, 0) + 1
        if found:
            self.findings.append({"target": target, "finding": found, "case": what, "reply": reply})
        return found

    def _mesh_file(self, name: str, data: bytes) -> Path:
        self.n += 1
        d = self.root / "out" / f"case{self.n % 50}"
        d.mkdir(parents=True, exist_ok=True)
        for extra in ("m.bin", "m.mtl"):  # the companions the seeds reference
            src = self.seeds["bin" if extra == "m.bin" else "mtl"]
            (d / extra).write_bytes(src.read_bytes())
        p = d / name
        p.write_bytes(data)
        return p

    def mesh(self, target: str, data: bytes, what: str) -> str | None:
        suffix = {"glb": ".glb", "gltf": ".gltf", "obj": ".obj", "ply": ".ply"}[target]
        p = self._mesh_file("m" + suffix, data)
        return self.case(target, {"kind": "cli", "argv": ["seams", str(p), "--timeout", str(CMD_TIMEOUT_S),
                                                         "--memory-mb", str(CMD_MEMORY_MB)]}, what)

    def manifest(self, cols: dict, damage: bool, ops) -> str | None:
        self.n += 1
        p = write_manifest(self.root / "out" / f"m{self.n % 50}.parquet", cols, damage, ops)
        return self.case("manifest", {"kind": "call", "call": "seamgpt.pipeline.manifest.parquet:read_manifest", "args": [str(p)]},
                         f"columns {sorted(cols)} damaged={damage}")

    def sql(self, query: str) -> str | None:
        return self.case("sql", {"kind": "cli", "argv": ["data", "sql", str(self.index), query, "--timeout", "5",
                                                        "--memory-mb", "256", "--max-rows", "50"]}, query[:300])

    def where(self, text: str) -> str | None:
        return self.case("where", {"kind": "call", "call": "__main__:run_condition", "args": [text]}, text[:300])


def hypothesis_cases(fuzz: Fuzz, targets, n: int, *, raise_on_finding: bool, seed: int = 0, deadline_s: float | None = None):
    """Run `n` Hypothesis cases per target (stopping a target when `deadline_s` passes). With
    raise_on_finding, a finding fails the Hypothesis test (so it shrinks and reports it)."""
    from hypothesis import HealthCheck, Phase, given, seed as hseed, settings
    from hypothesis import strategies as st

    t_end = None if deadline_s is None else time.monotonic() + deadline_s
    # a finding fails a test, which then shrinks it; a long run records findings and goes on
    phases = (Phase.generate, Phase.shrink) if raise_on_finding else (Phase.generate,)
    common = dict(max_examples=n, deadline=None, database=None, suppress_health_check=list(HealthCheck), phases=phases)

    def check(found):
        if found and raise_on_finding:
            raise AssertionError(found)

    def out_of_time():
        return t_end is not None and time.monotonic() > t_end

    seeds = fuzz.seeds

    def bytes_test(target: str, src: Path):
        @hseed(seed)
        @settings(**common)
        @given(ops=mutation_strategy())
        def bytes_case(ops):
            if not out_of_time():
                check(fuzz.mesh(target, mutate_bytes(src.read_bytes(), ops), f"{target} bytes {ops}"))

        return bytes_case

    def text_test(target: str, src: Path):
        @hseed(seed)
        @settings(**common)
        @given(edits=text_strategy(), ops=st.one_of(st.none(), mutation_strategy()))
        def text_case(edits, ops):
            if out_of_time():
                return
            data = mutate_text(src.read_text(), edits).encode("utf-8", "surrogatepass")
            if ops is not None:
                data = mutate_bytes(data, ops)
            check(fuzz.mesh(target, data, f"{target} lines {edits} bytes {ops}"))

        return text_case

    for target, src in (("glb", seeds["glb"]), ("ply", seeds["bply"])):
        if target in targets:
            bytes_test(target, src)()
    if "gltf" in targets:
        doc = json.loads(seeds["gltf"].read_text())

        @hseed(seed)
        @settings(**common)
        @given(edits=gltf_strategy(), ops=st.one_of(st.none(), mutation_strategy()))
        def gltf_case(edits, ops):
            if out_of_time():
                return
            text = json.dumps(mutate_gltf(doc, edits), allow_nan=True).encode()
            if ops is not None:
                text = mutate_bytes(text, ops)
            check(fuzz.mesh("gltf", text, f"gltf edits {edits} bytes {ops}"))

        gltf_case()
    for target, src in (("obj", seeds["obj"]), ("ply", seeds["ply"])):
        if target in targets:
            text_test(target, src)()
    if "manifest" in targets:
        @hseed(seed)
        @settings(**common)
        @given(m=manifest_strategy())
        def manifest_case(m):
            if not out_of_time():
                check(fuzz.manifest(*m))

        manifest_case()
    if "sql" in targets:
        fuzz.index  # noqa: B018 - built before the clock of the first case

        @hseed(seed)
        @settings(**common)
        @given(q=sql_strategy())
        def sql_case(q):
            if not out_of_time():
                check(fuzz.sql(q))

        sql_case()
    if "where" in targets:
        @hseed(seed)
        @settings(**common)
        @given(text=st.one_of(sql_strategy(), condition_strategy(), st.lists(st.sampled_from(
            ("face_count", "license", ">", "=", "1", "'x'", "AND", "OR", "NOT", "(", ")", "IN", "BETWEEN", "LIKE", "IS",
             "NULL", "lower(", ",", "-", "+", "*", "/", "length(", "tags", "list_contains(", "1e999", "''''")),
            max_size=200).map(" ".join)))
        def where_case(text):
            if not out_of_time():
                check(fuzz.where(text))

        where_case()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--cases", type=int, default=200, help="Hypothesis cases per target")
    ap.add_argument("--seconds", type=float, default=None, help="stop drawing cases after this long")
    ap.add_argument("--targets", default=",".join(TARGETS))
    ap.add_argument("--out", default="seamgpt_out/fuzz", help="working folder (seeds, canary, out/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--smoke", action="store_true", help="5 cases per target")
    args = ap.parse_args(argv)
    if args.worker:
        worker_main()
        return 0
    targets = tuple(t.strip() for t in args.targets.split(",") if t.strip())
    bad = sorted(set(targets) - set(TARGETS))
    if bad:
        ap.error(f"unknown target(s) {bad}; choose from {', '.join(TARGETS)}")
    n = 5 if args.smoke else args.cases
    fuzz = Fuzz(Path(args.out))
    t0 = time.monotonic()
    try:
        hypothesis_cases(fuzz, targets, n, raise_on_finding=False, seed=args.seed, deadline_s=args.seconds)
    finally:
        fuzz.close()
    seconds = time.monotonic() - t0
    total = sum(fuzz.cases.values())
    print(f"fuzz: {total} cases in {seconds:.0f} s ({', '.join(f'{k} {v}' for k, v in fuzz.cases.items())}), "
          f"{len(fuzz.findings)} finding(s), {fuzz.worker.restarts} worker restart(s)")
    for k, v in fuzz.outcomes.items():
        print(f"  {k}: " + ", ".join(f"{o} {n}" for o, n in sorted(v.items())))
    for f in fuzz.findings[:50]:
        print(f"  {f['target']}: {f['finding']}  [{f['case'][:160]}]")
    res = REPO / "bench" / "results"
    res.mkdir(parents=True, exist_ok=True)
    (res / "fuzz.json").write_text(json.dumps({"cases": fuzz.cases, "outcomes": fuzz.outcomes, "seconds": round(seconds, 1), "findings": fuzz.findings,
                                               "restarts": fuzz.worker.restarts, "seed": args.seed}, indent=1, default=str))
    return 1 if fuzz.findings else 0


if __name__ == "__main__":
    raise SystemExit(main())
