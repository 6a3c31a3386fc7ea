"""The ``pilefit`` console command.

Each subcommand lives in its own module under :mod:`pilefit.commands` and exposes
``register(subparsers)``, which adds an ``argparse`` sub-parser whose ``func`` default
takes the parsed arguments and returns an exit code. Subcommands are thin layers over
the library: they parse, call, print.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import __version__, commands

__all__ = ["main", "build_parser"]


def build_parser():
    parser = argparse.ArgumentParser(
        prog="pilefit",
        description="Fit, inspect, render and brush the pile-fabric SVBRDF of Velinov & Hullin 2016.",
    )
    parser.add_argument("--version", action="version", version=f"pilefit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        importlib.import_module(f"{commands.__name__}.{info.name}").register(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as exc:  # library errors name the file and the problem
        print(f"pilefit {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
