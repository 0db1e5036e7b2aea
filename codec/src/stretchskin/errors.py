"""Typed errors with stable codes (format-spec/spec.md, section "Errors").

Every error raised by the library derives from :class:`StretchSkinError` and carries a
stable integer ``code``; the C and TypeScript decoders use the same numbers (negated in C).
Messages say what was expected, what was found, and where (byte offset, frame, bone).
"""
from __future__ import annotations


class StretchSkinError(Exception):
    """Base class of every stretchskin error.

    Attributes
    ----------
    code : int
        Stable error code (spec section 13).
    offset : int or None
        Byte offset in the file where the problem was found, when it concerns a file.
    """

    code = 0
    name = "ERROR"

    def __init__(self, message: str, *, offset: int | None = None,
                 frame: int | None = None, bone: int | None = None, vertex: int | None = None):
        where = []
        if offset is not None:
            where.append(f"byte offset {offset}")
        if frame is not None:
            where.append(f"frame {frame}")
        if bone is not None:
            where.append(f"bone {bone}")
        if vertex is not None:
            where.append(f"vertex {vertex}")
        text = f"[{self.name}] {message}"
        if where:
            text += " (at " + ", ".join(where) + ")"
        super().__init__(text)
        self.message = message
        self.offset = offset
        self.frame = frame
        self.bone = bone
        self.vertex = vertex

    def __reduce__(self):
        """Pickled with its message and place, so that it crosses process boundaries (a dask
        worker's error) unchanged."""
        return _rebuild, (type(self), self.message, self.offset, self.frame, self.bone, self.vertex)


def _rebuild(cls, message, offset, frame, bone, vertex):
    return cls(message, offset=offset, frame=frame, bone=bone, vertex=vertex)


class NotAnArchiveError(StretchSkinError):
    """The input does not start with the stretchskin signature."""
    code = 1
    name = "NOT_ARCHIVE"


class UnsupportedVersionError(StretchSkinError):
    """The major format version is not one this decoder implements."""
    code = 2
    name = "UNSUPPORTED_VERSION"


class ReservedValueError(StretchSkinError):
    """A reserved bit or field is not zero, or an enumerated field has an unassigned value."""
    code = 3
    name = "RESERVED"


class TruncatedError(StretchSkinError):
    """The input ends before a structure is complete."""
    code = 4
    name = "TRUNCATED"


class ChecksumError(StretchSkinError):
    """A chunk's CRC-32 does not match its type and payload."""
    code = 5
    name = "CHECKSUM"


class CorruptError(StretchSkinError):
    """A value violates a constraint of the format (inconsistent counts, bad index, ...)."""
    code = 6
    name = "CORRUPT"


class LimitError(StretchSkinError):
    """A count or length exceeds a hard limit of the format or a limit set by the caller."""
    code = 7
    name = "LIMIT"


class UnknownCriticalChunkError(StretchSkinError):
    """A chunk this decoder does not know is marked critical."""
    code = 8
    name = "UNKNOWN_CRITICAL"


class ChunkOrderError(StretchSkinError):
    """A required chunk is missing, repeated or out of order."""
    code = 9
    name = "CHUNK_ORDER"


class BindPoseError(StretchSkinError):
    """The Draco bind pose cannot be decoded or does not match the archive."""
    code = 10
    name = "BIND_POSE"


class InputError(StretchSkinError, ValueError):
    """Bad input to the encoder or writer (never raised while decoding a file)."""
    code = 20
    name = "BAD_INPUT"


ALL_ERRORS = (NotAnArchiveError, UnsupportedVersionError, ReservedValueError, TruncatedError,
              ChecksumError, CorruptError, LimitError, UnknownCriticalChunkError,
              ChunkOrderError, BindPoseError, InputError)
CODES = {cls.code: cls for cls in ALL_ERRORS}


# Exit statuses of the command line besides the codes above (one place for the command line and
# the outcomes of stretchskin.encode_many, which report the status an input would have had).
EXIT_USAGE = 64          # as the C and TypeScript ssk-decode (sysexits EX_USAGE)
EXIT_MISSING_DEPENDENCY = 69   # sysexits EX_UNAVAILABLE: the installation lacks a required package
EXIT_SOFTWARE = 70       # sysexits EX_SOFTWARE: an error of stretchskin itself
EXIT_EXISTS = 73         # sysexits EX_CANTCREAT
EXIT_IO = 74             # as the C ssk-decode (sysexits EX_IOERR)
EXIT_INTERRUPTED = 130   # 128 + SIGINT
EXIT_BROKEN_PIPE = 141   # 128 + SIGPIPE, what a tool killed by SIGPIPE reports


def os_error_message(exc: OSError) -> str:
    """``FILE: reason`` of an operating-system error, as the command line prints it."""
    reason = exc.strerror or str(exc)
    return f"{exc.filename}: {reason}" if exc.filename else reason
