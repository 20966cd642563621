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
import warnings

import numpy as np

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


def _line(text: object) -> str:
    """One line, whatever the message holds (stderr carries exactly one line per failure)."""
    return " ".join(str(text).split())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    command = "flexsym"
    try:
        args = parser.parse_args(argv)
        command = f"flexsym {args.command}"
        with warnings.catch_warnings():
            # numpy's floating-point warnings are no message for a user (and lines on stderr besides the one error):
            # what is wrong with an input, the checks and the errors say
            warnings.simplefilter("ignore", RuntimeWarning)
            result = args.handler(args)
    except CliError as exc:
        print(f"error: {_line(exc)}", file=sys.stderr)
        return 2
    except InputError as exc:
        print(f"error: {_line(flag_message(exc))}", file=sys.stderr)
        return 2
    except SolverError as exc:  # not bad input: the solver found no optimum (its status is in the message)
        print(f"error: {_line(exc)}", file=sys.stderr)
        return 1
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError) as exc:
        # a numerical layer failed on input the checks let through: the cause in one line, status 1 (not bad input)
        print(f"error: {command}: a numerical step failed ({type(exc).__name__}: {_line(exc)})", file=sys.stderr)
        return 1
    except MemoryError:
        print(f"error: {command}: out of memory (ask for a shorter or smaller run)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"error: {command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - a bug must not reach a user as a traceback; FLEXSYM_TRACEBACK shows it
        if os.environ.get("FLEXSYM_TRACEBACK"):
            raise
        print(f"error: {command}: internal error ({type(exc).__name__}: {_line(exc)[:300]}); please report it "
              "with the command (FLEXSYM_TRACEBACK=1 shows where)", file=sys.stderr)
        return 1
    try:
        emit(result, args)
        sys.stdout.flush()
    except BrokenPipeError:  # the reader stopped early (`| head`): as Python's docs advise, no traceback, status 1
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    return 0
