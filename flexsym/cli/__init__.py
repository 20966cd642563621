"""The `flexsym` command line: a thin layer over the library.

Each command group lives in its own module with a `register(subparsers)` function; the
handlers call library functions and return a JSON-able dict. Errors in user input are one
line on stderr and exit status 2; `--json` prints the result as one JSON object on stdout.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from flexsym.cli.common import CliError, emit, flag_message
from flexsym.errors import InputError, SolverError

COMMAND_MODULES = ("flexsym.cli.plan", "flexsym.cli.codegen", "flexsym.cli.simulate", "flexsym.cli.identify",
                   "flexsym.cli.compare", "flexsym.cli.diagnose", "flexsym.cli.joint")
COMMAND_MODULES += ("flexsym.cli.robustness", "flexsym.cli.calibrate")


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad flag in one line (and exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise CliError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="flexsym", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        result = args.handler(args)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except InputError as exc:
        print(f"error: {flag_message(exc)}", file=sys.stderr)
        return 2
    except SolverError as exc:  # not bad input: the solver found no optimum (its status is in the message)
        print(f"error: {exc}", file=sys.stderr)
        return 1
    try:
        emit(result, args)
        sys.stdout.flush()
    except BrokenPipeError:  # the reader stopped early (`| head`): as Python's docs advise, no traceback, status 1
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    return 0
