"""stretchskin: a codec and file format for archives of particle-based soft-body simulations.

The public API::

    import stretchskin
    data = stretchskin.encode(positions, faces)            # particle frames -> .ssk bytes
    archive = stretchskin.open("worm.ssk")                 # bytes or path
    archive.frames(0, 10)                                  # float32 [10, N, 3]
    stretchskin.write("out.ssk", rig, motion)              # a Rig and a Motion you made

The decoder (``open``) never imports the encoder.
"""
from .errors import (StretchSkinError, NotAnArchiveError, UnsupportedVersionError,
                     ReservedValueError, TruncatedError, ChecksumError, CorruptError, LimitError,
                     UnknownCriticalChunkError, ChunkOrderError, BindPoseError, InputError)
from .model import Rig, Motion

from ._version import __version__


def open(source, **kwargs):  # noqa: A001 - mirrors the builtin on purpose
    """Open an archive (a path, bytes or a binary file object). See :mod:`stretchskin.decode.archive`."""
    from .decode.archive import open_archive
    return open_archive(source, **kwargs)


def write(path, rig, motion, metadata=None, **quantization):
    """Write ``rig`` and ``motion`` to ``path`` atomically. See :mod:`stretchskin.encoder.writer`."""
    from .encoder.writer import write_archive
    return write_archive(path, rig, motion, metadata=metadata, **quantization)


def encode(positions, faces, path=None, **options):
    """Encode particle frames into an archive. See :mod:`stretchskin.encoder.api`."""
    from .encoder.api import encode as _encode
    return _encode(positions, faces, path, **options)


__all__ = ["__version__", "open", "write", "encode", "Rig", "Motion", "StretchSkinError", "NotAnArchiveError",
           "UnsupportedVersionError", "ReservedValueError", "TruncatedError", "ChecksumError",
           "CorruptError", "LimitError", "UnknownCriticalChunkError", "ChunkOrderError",
           "BindPoseError", "InputError"]
