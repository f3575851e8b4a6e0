"""The `seamgpt` command: one console script, subcommands contributed by each package.

    seamgpt seams MESH [--json] [--out seams.ply]     ground-truth seam statistics
    seamgpt tokens MESH                               seam token sequence and round trip
    seamgpt data ...                                  data engine (manifest, build, index, sql, stats)
    seamgpt train ...                                 trainer
    seamgpt infer / eval / partseg ...                unwrap back end and inference

Each package owns a `cli.py` with `register(subparsers)`; a package whose optional
dependencies are missing does not break the others' subcommands.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Packages that contribute subcommands, in help order.
_COMMAND_MODULES = ("seam_extract.cli", "pipeline.cli", "train.cli", "infer.cli")


class CLIError(Exception):
    """An error meant for the user: printed as one line, exit status 2, no traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="seamgpt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            # A package that is not written yet, or an optional dependency missing.
            if exc.name and (exc.name == name or name.startswith(exc.name + ".")):
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except CLIError as exc:
        print(f"seamgpt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        # Library errors that already name the file and the reason (MeshLoadError and friends).
        print(f"seamgpt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    raise SystemExit(main())
