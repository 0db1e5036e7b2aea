"""``stretchskin`` command line. Each subcommand lives in :mod:`stretchskin.commands`."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import commands
from .errors import StretchSkinError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stretchskin", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except StretchSkinError as exc:
        print(f"stretchskin: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stretchskin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
