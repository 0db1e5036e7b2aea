"""Atomic output: a file appears at its path complete, or not at all (no half-written archive).

``atomic_output(path)`` yields a binary file object; on success its contents replace ``path``
(temporary file beside the target, fsync, rename), on any failure (an exception, Ctrl-C,
SIGTERM) the temporary file is removed.
"""
from __future__ import annotations

import os
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from ..errors import InputError



@contextmanager
def atomic_output(path):
    """Yield a binary file; on success it replaces ``path``, on any failure it disappears.

    SIGTERM is turned into an exception while the block runs (main thread only), so that a
    terminated encode cleans up like an interrupted one.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise InputError(f"output directory {directory} does not exist")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".part")
    previous = None
    if threading.current_thread() is threading.main_thread():
        def _term(signum, frame):
            raise KeyboardInterrupt(f"signal {signum}")
        previous = signal.signal(signal.SIGTERM, _term)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
