"""The error type every package's command raises for its user; defined at the bottom layer so
that `pipeline`, `train` and `infer` take it from below instead of from the `seamgpt` CLI that
imports them (`seamgpt.cli.main` prints it as one line, exit status 2, no traceback)."""

from __future__ import annotations


class CLIError(Exception):
    """An error meant for the user: printed as one line, exit status 2, no traceback."""
