"""CLI subcommands: each module defines ``register(subparsers)``; cli.py loads them all.

Shared here: the help formatter, :class:`UsageError` (a bad argument found after parsing), the
checks that turn a missing or unreadable input into a clear ``OSError``, the ``-f/--force``
option and the ``--frames`` range.
"""
from __future__ import annotations

import argparse
import errno
import os
from pathlib import Path


class UsageError(Exception):
    """An argument value that is wrong for this input (exit status 64, as a usage error)."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the line breaks of descriptions and epilogs (they are written as they should look)."""

    def __init__(self, prog):
        super().__init__(prog, max_help_position=30, width=100)


ARCHIVE = "an .ssk archive"
FRAMES_INPUT = "an .npz file, a Sibernetic output folder, or a folder or glob of .obj/.ply frames"


def check_input_file(path, what: str = ARCHIVE) -> Path:
    """``path`` as a Path if it is a file that exists; else the ``OSError`` naming it."""
    p = Path(os.fspath(path))
    if p.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"cannot read: is a folder; expected {what}", str(p))
    if not p.exists():
        raise FileNotFoundError(errno.ENOENT, f"cannot read: no such file; expected {what}", str(p))
    return p


def check_frames_input(path) -> None:
    """An encoder input must exist, unless it is a glob pattern (the reader then says what it
    matched)."""
    text = os.fspath(path)
    if any(c in text for c in "*?[") and not Path(text).exists():
        return
    if not Path(text).exists():
        raise FileNotFoundError(errno.ENOENT, f"cannot read: no such file or folder; expected {FRAMES_INPUT}",
                                text)


def open_archive(path):
    """Open the archive a command reads (a missing file or a folder is a clear ``OSError``); a
    URL (``https://``, ``s3://``) is read by range requests (the scale extra)."""
    import stretchskin
    from ..container.reader import is_url
    if is_url(os.fspath(path)):
        return stretchskin.open(os.fspath(path))
    return stretchskin.open(check_input_file(path))


def add_force(parser) -> None:
    parser.add_argument("-f", "--force", action="store_true",
                        help="overwrite an existing output (default: refuse, exit status 73)")


def frame_range(text, frame_count: int) -> tuple[int, int]:
    """``--frames`` as a checked ``(start, stop)``; a range outside the archive is a usage error."""
    from ..errors import InputError
    from ..gltf.export import parse_frames
    try:
        return parse_frames(text, frame_count, label="--frames")
    except InputError as exc:
        raise UsageError(exc.message) from None


FRAMES_HELP = ("frames A:B of the archive, A included, B excluded; either may be left out, negatives "
               "count from the end (write --frames=-10: then); a single N is frame N (default: all)")
