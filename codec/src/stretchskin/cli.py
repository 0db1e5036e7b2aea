"""The ``stretchskin`` command line: one module of :mod:`stretchskin.commands` per subcommand,
each with ``register(subparsers)``; this module maps errors to exit statuses (the table in
:data:`EPILOG`, also in codec/README.md)."""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

from . import commands
from . import __version__
from .commands import HelpFormatter, UsageError
from .errors import (EXIT_BROKEN_PIPE, EXIT_EXISTS, EXIT_INTERRUPTED, EXIT_IO, EXIT_MISSING_DEPENDENCY, EXIT_USAGE,
                     StretchSkinError, os_error_message)

DESCRIPTION = """\
Compress the frames of a particle-based soft-body simulation (or any animated mesh with fixed
connectivity) into a small stretch-skinned .ssk archive, and read archives back: decode to
frames, export an animated glTF, inspect, verify against the original."""

EPILOG = f"""\
exit status:
  0       success
  1-10    the archive does not decode; the spec's error code (format-spec/spec.md section 13):
          1 NOT_ARCHIVE, 2 UNSUPPORTED_VERSION, 3 RESERVED, 4 TRUNCATED, 5 CHECKSUM,
          6 CORRUPT, 7 LIMIT, 8 UNKNOWN_CRITICAL, 9 CHUNK_ORDER, 10 BIND_POSE
  20      BAD_INPUT: the encoder's input is invalid (the message names the file, frame and
          vertex), or an output folder does not exist
  {EXIT_USAGE}      usage: an unknown option, a missing or malformed argument, a --frames range
          outside the archive
  {EXIT_EXISTS}      the output exists and -f/--force was not given (it is left untouched)
  {EXIT_IO}      an input cannot be read (missing, a folder, no permission) or an output cannot be
          written (read-only folder, disk full, the path is a folder)
  {EXIT_MISSING_DEPENDENCY}      a package stretchskin needs is not installed (a broken installation, or an
          optional extra such as scale for --workers and URLs; the message names it)
  {EXIT_INTERRUPTED}     interrupted (Ctrl-C, SIGTERM); no partial output is left
  {EXIT_BROKEN_PIPE}     standard output was closed early (e.g. piped into head); nothing is printed

Run "stretchskin COMMAND --help" for the options of each command."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the usage-error status of the other stretchskin tools (64, not 2)."""

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="stretchskin", description=DESCRIPTION, epilog=EPILOG,
                            formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"stretchskin {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                title="commands", parser_class=ArgumentParser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    for p in sub.choices.values():
        p.formatter_class = HelpFormatter
    return parser


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the final flush raises nothing."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def main(argv=None) -> int:
    """Run one command; return its exit status (see :data:`EPILOG`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"stretchskin {args.command}"
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE
    except UsageError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except StretchSkinError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exc.code
    except FileExistsError as exc:
        print(f"{prog}: error: {exc.filename}: already exists; not overwritten (use -f/--force)",
              file=sys.stderr)
        return EXIT_EXISTS
    except OSError as exc:
        print(f"{prog}: error: {os_error_message(exc)}", file=sys.stderr)
        return EXIT_IO
    except ModuleNotFoundError as exc:
        if getattr(exc, "install", None):          # an optional extra: the message says which
            print(f"{prog}: error: {exc}", file=sys.stderr)
        else:
            print(f"{prog}: error: the package {exc.name!r} that stretchskin needs is not installed "
                  f"({exc}); reinstall stretchskin (pip install stretchskin) in this environment", file=sys.stderr)
        return EXIT_MISSING_DEPENDENCY
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
