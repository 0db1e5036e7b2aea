"""One zstd frame, checked against the size the structure implies (spec section 1)."""
from __future__ import annotations

import zstandard

from ..container import layout
from ..errors import CorruptError, LimitError

_DCTX = zstandard.ZstdDecompressor()


def decompress_exact(data, expected: int, offset: int, where: str, limits: layout.Limits) -> bytes:
    """Decompress one zstd frame that must declare and hold exactly ``expected`` bytes."""
    data = bytes(data)
    if expected > limits.max_decompressed:
        raise LimitError(f"{where}: {expected} decompressed bytes exceed the limit {limits.max_decompressed}",
                         offset=offset)
    try:
        params = zstandard.get_frame_parameters(data)
    except zstandard.ZstdError as exc:
        raise CorruptError(f"{where}: expected a zstd frame header ({exc})", offset=offset) from None
    if params.content_size != expected:
        found = "no size" if params.content_size == zstandard.CONTENTSIZE_UNKNOWN else params.content_size
        raise CorruptError(f"{where}: the zstd frame declares {found} bytes, expected {expected}", offset=offset)
    try:
        dobj = _DCTX.decompressobj()
        out = dobj.decompress(data)
    except zstandard.ZstdError as exc:
        raise CorruptError(f"{where}: the zstd frame does not decompress ({exc})", offset=offset) from None
    if len(out) != expected or not dobj.eof or dobj.unused_data:
        raise CorruptError(f"{where}: expected one zstd frame of {expected} bytes filling the payload, got "
                           f"{len(out)} bytes{' and trailing data' if dobj.unused_data else ''}", offset=offset)
    return out
