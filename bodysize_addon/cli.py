"""Command line: ``python -m bodysize_addon <command> ...``.

Each command lives in the module that does the work; that module exposes
``register_cli(subparsers)`` which adds its sub-parser and sets ``func``.
Bad input is reported as one line on stderr with exit status 2; anything
else as one "internal error" line with exit status 1 (``--debug``, anywhere on
the command line, prints the traceback too).  A closed stdout (``| head``)
ends the command quietly.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

from .errors import BodysizeError

# Modules (relative to this package) that contribute sub-commands, in help order.
COMMAND_MODULES = [
    ".template",
    ".measure",
    ".population",
    ".recovery",
    ".regions",
    ".train",
    ".generate",
    ".evaluate",
    ".bench",
    ".joints",
    ".rig",
]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2), like every other bad input."""

    def error(self, message):
        from .files import log_text

        self.exit(2, f"{self.prog}: error: {log_text(message, 300)} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="python -m bodysize_addon",
        description="Personalised human bodies from body measurements (block optimization method).",
    )
    parser.add_argument("--debug", action="store_true",
                        help="on an internal error, print the traceback (may be given anywhere)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name, __package__).register_cli(sub)
    return parser


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass  # stdout is not a real file (captured in tests)


def main(argv: list[str] | None = None) -> int:
    from .files import log_text

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = ["--debug"] * debug + [a for a in argv if a != "--debug"]
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handlers, not at interpreter exit
        return code
    except BodysizeError as exc:
        if debug:
            traceback.print_exc()
        print(f"error: {log_text(exc, 2000)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        _quiet_stdout()
        return 1
    except SystemExit:
        raise
    except Exception as exc:  # a bug, not bad input: one line, the traceback on request
        if debug:
            traceback.print_exc()
        print(f"internal error: {type(exc).__name__}: {log_text(exc, 300)} (rerun with --debug for the traceback)",
              file=sys.stderr)
        return 1
