"""Command line: ``python -m bodysize_addon <command> ...``.

Each command lives in the module that does the work; that module exposes
``register_cli(subparsers)`` which adds its sub-parser and sets ``func``.
Bad input is reported as one line on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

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
    ".batch",
    ".evaluate",
    ".bench",
    ".joints",
    ".rig",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m bodysize_addon",
        description="Personalised human bodies from body measurements (block optimization method).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name, __package__).register_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BodysizeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
