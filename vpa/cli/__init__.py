"""The ``vpa`` command: one entry point, one module per subcommand.

Each module in this package defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; they are found by name, so adding a command touches one new file.
Library errors (:class:`vpa.errors.VpaError`) become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from types import ModuleType

from vpa import __version__
from vpa.errors import VpaError


def _commands() -> dict[str, ModuleType]:
    out = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        out[mod.NAME] = mod
    return out


def make_parser() -> tuple[argparse.ArgumentParser, dict[str, ModuleType]]:
    """The argument parser of every subcommand."""
    commands = _commands()
    parser = argparse.ArgumentParser(
        prog="vpa", description="Record manipulation data, learn to imagine plans, act, replay.")
    parser.add_argument("--version", action="version", version=f"vpa {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, mod in commands.items():
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
    return parser, commands


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``vpa`` command; returns the exit code."""
    parser, commands = make_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # a command may relaunch itself
    if not args.command:
        parser.print_help()
        return 2
    try:
        return int(commands[args.command].run(args) or 0)
    except VpaError as exc:
        print(f"vpa {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vpa {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `vpa info DIR | head`: the reader left; not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())
