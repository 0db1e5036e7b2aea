"""Atomic output: a file appears at its path complete, or not at all (no half-written archive).

``atomic_output(path)`` yields a binary file object. The bytes go to a temporary file beside the
target, ``.NAME.XXXXXXXX.part``; on success it is flushed, fsynced and renamed over ``path``; on
any failure (an exception, Ctrl-C, SIGTERM) it is removed and an existing ``path`` keeps its bytes.

* Mode: a new file gets ``0666 & ~umask``, as ``open()`` would give it (the temporary is created
  0600); a replaced file keeps its mode.
* ``overwrite=False`` refuses an existing ``path`` (``FileExistsError``): checked before anything
  is written and again, atomically, when the file is put in place (a hard link, not a rename).
* Leftovers: while it is written the temporary file is held under an exclusive ``flock``. A
  writer killed with SIGKILL cannot clean up, so every ``atomic_output`` first removes the
  ``.NAME.*.part`` files of its target whose lock it can take; a file that a running writer
  holds is never removed.
* Errors: the operating system's, as ``OSError`` subclasses whose ``filename`` is the target and
  whose ``strerror`` starts with "cannot write"; a missing output folder is an
  :class:`~stretchskin.errors.InputError`.
"""
from __future__ import annotations

import errno
import os
import re
import signal
import stat
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

try:
    import fcntl
except ImportError:                 # not a POSIX system: no locks, no removal of leftovers
    fcntl = None

from ..errors import InputError

TEMP_SUFFIX = ".part"
_RANDOM = r"[a-z0-9_]{8}"           # tempfile.mkstemp's random part
_umask_lock = threading.Lock()

# errors of a write that name no file (the disk is full, a quota, the file is too large)
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def temp_name_pattern(name: str) -> re.Pattern:
    """The names of the temporary files of target ``name``: ``.NAME.XXXXXXXX.part``."""
    return re.compile(re.escape(f".{name}.") + _RANDOM + re.escape(TEMP_SUFFIX))


def current_umask() -> int:
    """The process's umask (read from /proc where it can be, else set and restored)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _umask_lock:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def remove_stale_temporaries(path) -> list[str]:
    """Remove the temporary files that dead writers left for target ``path`` (those whose lock
    can be taken without waiting); return the names removed."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if fcntl is None:
        return []
    pattern = temp_name_pattern(path.name)
    try:
        names = [n for n in os.listdir(directory) if pattern.fullmatch(n)]
    except OSError:
        return []
    removed = []
    for name in names:
        p = directory / name
        try:
            fd = os.open(p, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
        except OSError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue                              # a running writer holds it
            held, now = os.fstat(fd), os.stat(p, follow_symlinks=False)
            if (held.st_dev, held.st_ino) == (now.st_dev, now.st_ino):
                os.unlink(p)
                removed.append(name)
        except OSError:
            pass
        finally:
            os.close(fd)
    return removed


def _cannot_write(exc: OSError, path: Path) -> OSError:
    """The same kind of error, naming the target."""
    reason = exc.strerror or str(exc)
    return type(exc)(exc.errno or errno.EIO, f"cannot write: {reason}", str(path))


def _create_locked(directory: Path, name: str) -> tuple[int, str]:
    """mkstemp, then an exclusive lock; made again if another process's clean-up removed the file
    between the two (it can only do so before the lock is taken)."""
    for _ in range(16):
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}.", suffix=TEMP_SUFFIX)
        if fcntl is None:
            return fd, tmp
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held, now = os.fstat(fd), os.stat(tmp, follow_symlinks=False)
            if (held.st_dev, held.st_ino) == (now.st_dev, now.st_ino):
                return fd, tmp
        except OSError:
            pass
        os.close(fd)
    raise OSError(errno.EAGAIN, "cannot write: could not lock a temporary file", str(directory / name))


def _put_in_place(tmp: str, path: Path, overwrite: bool) -> None:
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)                            # fails if path exists, atomically
    except FileExistsError:
        raise FileExistsError(errno.EEXIST, "already exists", str(path)) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV, errno.EMLINK,
                             errno.ENOSYS):
            raise
        if os.path.lexists(path):                     # no hard links here: check, then rename
            raise FileExistsError(errno.EEXIST, "already exists", str(path)) from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)


def _fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_output(path, *, overwrite: bool = True):
    """Yield a binary file; on success it replaces ``path``, on any failure it disappears.

    SIGTERM is turned into an exception while the block runs (main thread only), so that a
    terminated encode cleans up like an interrupted one. ``overwrite=False``: an existing
    ``path`` is an error (``FileExistsError``), before and after the block.
    """
    path = Path(os.fspath(path))
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise InputError(f"{path}: output directory {directory} does not exist")
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "cannot write: is a folder; expected a file name", str(path))
    if not overwrite and os.path.lexists(path):
        raise FileExistsError(errno.EEXIST, "already exists", str(path))
    remove_stale_temporaries(path)
    try:
        fd, tmp = _create_locked(directory, path.name)
    except OSError as exc:
        raise _cannot_write(exc, path) from None
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode) if overwrite and path.is_file() else 0o666 & ~current_umask()
    except OSError:
        mode = 0o666 & ~current_umask()
    previous = None
    if threading.current_thread() is threading.main_thread():
        def _term(signum, frame):
            raise KeyboardInterrupt(f"signal {signum}")
        previous = signal.signal(signal.SIGTERM, _term)
    try:
        with os.fdopen(fd, "wb") as f:                # closing it releases the lock, after the rename
            try:
                yield f
                f.flush()
                os.fsync(f.fileno())
                os.fchmod(f.fileno(), mode)
                _put_in_place(tmp, path, overwrite)
            except OSError as exc:
                if (exc.filename is None and exc.errno in _WRITE_ERRNOS) or exc.filename == tmp:
                    raise _cannot_write(exc, path) from exc
                raise
        _fsync_directory(directory)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
