"""The CLI explains itself: described positionals, defaults in --help, --version, a subcommand's
errors with that subcommand's usage, outputs under -o or seamgpt_out/, partseg labels per output."""

import argparse

import numpy as np
import pytest

from seamgpt import __version__
from seamgpt.cli import build_parser, main
from seamgpt.seam_extract.procedural import uv_torus
from test_infer_cli import write_obj_with_uv


def _parsers(parser, path=("seamgpt",)):
    yield path, parser
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield from _parsers(sp, path + (name,))


def test_every_positional_described_and_defaults_shown():
    seen = 0
    for path, p in _parsers(build_parser()):
        text = p.format_help()
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                continue
            if not a.option_strings:
                assert a.help and a.help.strip(), f"{' '.join(path)}: positional {a.dest} has no description"
                seen += 1
            elif a.default not in (None, False, argparse.SUPPRESS) and a.default != []:
                assert f"{a.default}" in text, f"{' '.join(path)} {a.option_strings[0]}: default not in --help"
        if len(path) > 1:
            assert p.description, f"{' '.join(path)}: no description"
    assert seen >= 10


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"seamgpt {__version__}"


@pytest.mark.parametrize("argv, usage", [
    (["infer", "m.obj", "-o", "o.glb", "--bogus"], "usage: seamgpt infer "),
    (["eval", "bench", "--bogus"], "usage: seamgpt eval "),
    (["data", "build", "spec.toml", "-o", "x", "--bogus"], "usage: seamgpt data build "),
    (["data", "sql", "out", "SELECT 1", "--bogus"], "usage: seamgpt data sql "),
    (["seams", "m.obj", "--bogus"], "usage: seamgpt seams "),
])
def test_bad_option_prints_its_subcommands_usage(argv, usage, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert usage in err and "unrecognized arguments: --bogus" in err
    assert "usage: seamgpt [-h]" not in err


def test_command_error_prints_its_usage(tmp_path, capsys):
    assert main(["infer", str(tmp_path / "missing.obj"), "-o", str(tmp_path / "o.glb")]) == 2
    err = capsys.readouterr().err.strip()
    # one line: the error, then the subcommand's short usage
    assert len(err.splitlines()) == 1 and err.startswith("seamgpt infer: error: ") and "missing.obj" in err
    assert "usage: seamgpt infer [options] mesh" in err
    assert main(["data", "sql", str(tmp_path / "nowhere"), "SELECT 1"]) == 2
    assert "usage: seamgpt data sql [options] out query" in capsys.readouterr().err


def test_outputs_default_under_seamgpt_out(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_obj_with_uv(tmp_path / "torus.obj", uv_torus())
    assert main(["infer", "torus.obj", "--no-previews"]) == 0
    np.save(tmp_path / "labels.npy", np.zeros(uv_torus().n_faces, np.int64))
    assert main(["partseg", "torus.obj", "--labels", "labels.npy"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.npy", "seamgpt_out", "torus.obj"]
    out = {p.name for p in (tmp_path / "seamgpt_out").iterdir()}
    assert {"torus.artist.glb", "torus.artist.obj", "torus.artist.json", "torus.artist.html", "torus.artist_seams.ply",
            "torus_parts.ply"} <= out


def test_partseg_ply_and_glb_keep_their_own_labels(tmp_path):
    write_obj_with_uv(tmp_path / "torus.obj", uv_torus())
    n = uv_torus().n_faces
    np.save(tmp_path / "a.npy", np.full(n, 3, np.int64))
    np.save(tmp_path / "b.npy", np.full(n, 7, np.int64))
    assert main(["partseg", str(tmp_path / "torus.obj"), "--labels", str(tmp_path / "a.npy"), "-o", str(tmp_path / "parts.ply")]) == 0
    assert main(["partseg", str(tmp_path / "torus.obj"), "--labels", str(tmp_path / "b.npy"), "-o", str(tmp_path / "parts.glb")]) == 0
    assert (np.load(tmp_path / "parts.ply.labels.npy") == 3).all()
    assert (np.load(tmp_path / "parts.glb.labels.npy") == 7).all()
    assert (np.loadtxt(tmp_path / "parts.ply.labels.txt") == 3).all()
