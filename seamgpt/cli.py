"""The `seamgpt` command: one console script, subcommands contributed by each package.

    seamgpt --version ; seamgpt COMMAND --help        every option with its default
    seamgpt seams MESH [--json] [--out seamgpt_out/seams.ply]   ground-truth seam statistics
    seamgpt tokens MESH                               seam token sequence and round trip
    seamgpt data ...                                  data engine (manifest, build, index, sql, stats)
    seamgpt train ...                                 trainer
    seamgpt infer / eval / partseg ...                unwrap back end and inference (Python: seamgpt.unwrap)
    seamgpt blender-addon [-o ZIP]                    the Blender add-on's installable zip

Each package owns a `cli.py` with `register(subparsers)`; a package whose optional
dependencies are missing does not break the others' subcommands. Every parser here is a
`Parser`: --help shows defaults, and an error in a subcommand (a bad option, or the command's
own CLIError) prints that subcommand's usage, not the top-level one.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from seamgpt.seam_extract.errors import CLIError  # re-exported: the type every command raises

# Packages that contribute subcommands, in help order.
_COMMAND_MODULES = ("seamgpt.seam_extract.cli", "seamgpt.tokenizer.cli", "seamgpt.pipeline.cli", "seamgpt.train.cli", "seamgpt.infer.cli", "seamgpt.blender_addon.cli")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written (they hold example commands), and every option's default."""

    def _get_help_string(self, action):
        help = action.help or ""
        if "%(default)" in help or action.default in (None, False, argparse.SUPPRESS) or action.default == []:
            return help
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            help += " (default: %(default)s)"
        return help


class Parser(argparse.ArgumentParser):
    """argparse with seamgpt's help format, and errors reported by the (sub)command they belong
    to: argparse hands a subcommand's unknown options up to the top-level parser, which would
    print the top-level usage; here the subcommand that read them refuses them itself."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error("unrecognized arguments: " + " ".join(extras))
        if not hasattr(namespace, "_parser"):  # the innermost subcommand parses first and wins
            namespace._parser = self
        return namespace, extras


# Descriptions of positional arguments, by name, where the subcommand gave none: one wording
# for the same thing in every command.
POSITIONAL_HELP = {
    "mesh": "input mesh: GLB, glTF (+ .bin), OBJ (+ .mtl), PLY, OFF or STL",
    "out": "a build folder (the -o of `seamgpt data build`)",
    "query": "one read-only SQL query over the index: tables samples, assets, missing, rejects, splits, build; "
             "view samples_full (samples with the tokens, vertices and faces arrays, read from the shards)",
    "kind": "which offline layout ROOT holds",
    "dir": "folder to write into",
    "bench_dir": "benchmark folder (the primary files of its FAM_MAPPING.csv, else every mesh file under it), "
                 "or a mesh list .csv with columns mesh and path",
}


def _describe(parser: argparse.ArgumentParser) -> None:
    """Fill in what a subcommand left blank: positional help, and its description from its help line."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sp in action.choices.items():
                if not sp.description and helps.get(name):
                    sp.description = helps[name]
                _describe(sp)
        elif not action.option_strings and action.help is None and action.dest in POSITIONAL_HELP:
            action.help = POSITIONAL_HELP[action.dest]
        elif action.option_strings and action.help is None and action.default not in (None, False, argparse.SUPPRESS):
            action.help = "default: %(default)s"  # an option with no help still shows its default


def short_usage(parser: argparse.ArgumentParser) -> str:
    """'usage: seamgpt infer [options] mesh': the positionals, the options left to --help."""
    pos = [a.metavar or a.dest for a in parser._actions if not a.option_strings
           and not isinstance(a, argparse._SubParsersAction)]
    required = [f"{a.option_strings[0]} {a.metavar or a.dest.upper()}" for a in parser._actions
                if a.option_strings and a.required]
    return " ".join(["usage:", parser.prog, *required, "[options]", *pos])


def build_parser() -> argparse.ArgumentParser:
    from seamgpt import __version__

    parser = Parser(prog="seamgpt", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"seamgpt {__version__}")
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
    _describe(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    own = getattr(args, "_parser", parser)  # the subcommand that parsed the arguments
    from seamgpt.seam_extract.limits import LimitExceeded

    try:
        rc = args.func(args)
    except (CLIError, OSError, ValueError, LimitExceeded) as exc:
        # CLIError, and library errors that already name the file and the reason (MeshLoadError
        # and friends, a command's time or memory limit): one line, no traceback, ending with
        # that subcommand's short usage.
        print(f"{own.prog}: error: {exc} ({short_usage(own)}; {own.prog} --help)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: one line and the shell's status for SIGINT, not a traceback
        print(f"\n{own.prog}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    raise SystemExit(main())
