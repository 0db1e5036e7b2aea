"""stretchskin: a codec and file format for archives of particle-based soft-body simulations.

The public API::

    import stretchskin
    data = stretchskin.encode(positions, faces)            # particle frames -> .ssk bytes
    archive = stretchskin.open("worm.ssk")                 # bytes, path or URL (https://, s3://)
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
    """Open an archive (a path, bytes, a binary file object or a URL read by range requests).
    See :func:`stretchskin.decode.archive.open_archive`."""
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


def encode_many(inputs, out_dir, *, client=None, workers=None, **options):
    """Encode many inputs, one task each, on dask.distributed (``client``, or ``workers`` local
    processes) or in this process; returns one outcome per input. See
    :func:`stretchskin.encoder.parallel.encode_many`."""
    from .encoder.parallel import encode_many as _encode_many
    return _encode_many(inputs, out_dir, client=client, workers=workers, **options)


__all__ = ["__version__", "open", "write", "encode", "encode_many", "Rig", "Motion", "StretchSkinError", "NotAnArchiveError",
           "UnsupportedVersionError", "ReservedValueError", "TruncatedError", "ChecksumError",
           "CorruptError", "LimitError", "UnknownCriticalChunkError", "ChunkOrderError",
           "BindPoseError", "InputError"]
