"""RSDL and RBLK chunks: the residual layer (spec section 15).

``parse_rsdl`` gives the bound the file promises; ``parse_rblk`` gives one block's step and its
integers ``q`` [n, 3, N] (frame, coordinate, vertex in storage order: the layout the decoder adds
to its prediction) from its planes (byte planes, or packed fields with escapes: version 1.4),
after undoing the spatial and the temporal prediction with
:mod:`stretchskin.common.predict`; ``stream_rblk`` gives the same integers for a range of frames
of a block too large to decompress whole, reading its zstd frame in slices.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..common.packing import field_bytes, from_byte_planes, padding_bits, unpack_fields
from ..common.predict import unpredict, unpredict_frames, unspatial_frames, unzigzag
from ..container import layout
from ..errors import CorruptError, ReservedValueError
from . import stream
from .zstd import decompress_exact
from .zstd_stream import FrameReader, check_frame


def parse_rsdl(payload, offset: int) -> float:
    """Max_Error of spec 15.1, checked."""
    if len(payload) != layout.RSDL_PAYLOAD.size:
        raise CorruptError(f"RSDL: expected {layout.RSDL_PAYLOAD.size} bytes, found {len(payload)}", offset=offset)
    max_error, reserved = layout.RSDL_PAYLOAD.unpack(payload)
    # "Max_Error: finite, > 0 and at most 2^48"
    if not (math.isfinite(max_error) and 0 < max_error <= layout.MAX_MAGNITUDE):
        raise CorruptError(f"RSDL: Max_Error must be finite, > 0 and at most 2^48, found {max_error!r}", offset=offset)
    if reserved != bytes(len(reserved)):
        raise ReservedValueError(f"RSDL: Reserved bytes must be 0, found {reserved.hex()}", offset=offset + 8)
    return max_error


@dataclass(frozen=True)
class ResidualHead:
    """The fields of an RBLK payload before its zstd frame (spec 15.2)."""

    first: int
    frames: int
    step: float
    predictor: int
    spatial: int
    widths: tuple[int, int, int]
    packing: tuple[int, int, int] = (0, 0, 0)
    escapes: tuple[int, int, int] = (0, 0, 0)

    @property
    def dtype(self):
        """int32 holds every partial sum that the checks of steps 2 and 3 can meet when values
        have at most 2 bytes, or 2 bytes plus a field's escape (see common.predict); 4-byte
        values take int64."""
        return np.int32 if max(self.widths) <= 2 else np.int64

    @property
    def data_at(self) -> int:
        """Where the zstd frame starts: after Escapes when some plane is packed."""
        return layout.RBLK_HEAD.size + (layout.RBLK_ESCAPES.size if any(self.packing) else 0)

    def parts(self, vertex_count: int) -> tuple[list[int], list[int], int]:
        """(where each plane's main part starts in Data, where its escape list starts, Data's
        size): the main parts in plane order, then the escape lists (spec 15.2)."""
        per_plane = vertex_count * self.frames
        main = [w * per_plane if not b else field_bytes(b, per_plane) for w, b in zip(self.widths, self.packing)]
        lists = [w * m if b else 0 for w, b, m in zip(self.widths, self.packing, self.escapes)]
        main_at = [sum(main[:c]) for c in range(3)]
        list_at = [sum(main) + sum(lists[:c]) for c in range(3)]
        return main_at, list_at, sum(main) + sum(lists)


def _rblk_head(head, length: int, offset: int, first_frame: int, frame_count: int, max_error: float,
               vertex_count: int) -> ResidualHead:
    """Check the fields before the zstd frame (``head``: at least the payload's first 36 bytes,
    or all of it; ``length``: the payload's length)."""
    h = layout.RBLK_HEAD
    if length < h.size:
        raise CorruptError(f"RBLK: expected at least {h.size} bytes, found {length}", offset=offset)
    first, n, step, predictor, spatial, widths, packing = h.unpack(head[:h.size])
    # "First_Frame MUST equal that of the FBLK it follows", "Block_Frames ... MUST equal"
    if first != first_frame or n != frame_count:
        raise CorruptError(f"RBLK: declares frames {first}+{n}, its FBLK {first_frame}+{frame_count}",
                           offset=offset, frame=first_frame)
    # "Step: finite, > 0, and Step / 2 <= Max_Error"
    if not (math.isfinite(step) and step > 0 and step / 2 <= max_error):
        raise CorruptError(f"RBLK: Step must be finite, > 0 and at most 2 Max_Error = {2 * max_error!r}, "
                           f"found {step!r}", offset=offset + 8, frame=first)
    if predictor not in layout.PREDICTORS:
        raise ReservedValueError(f"RBLK: Predictor {predictor} is not assigned", offset=offset + 16, frame=first)
    if spatial not in layout.SPATIALS:
        raise ReservedValueError(f"RBLK: Spatial {spatial} is not assigned", offset=offset + 17, frame=first)
    for c, w in enumerate(widths):
        if w not in layout.PLANE_WIDTHS:
            raise CorruptError(f"RBLK: plane {c} has Width {w}, expected 0, 1, 2 or 4", offset=offset + 18 + c,
                               frame=first)
    for c, b in enumerate(packing):
        if b not in layout.PACKINGS:
            raise ReservedValueError(f"RBLK: plane {c} has Packing {b}, expected 0, 1, 2 or 4", offset=offset + 21 + c,
                                     frame=first)
    escapes = (0, 0, 0)
    if any(packing):
        e = layout.RBLK_ESCAPES
        if length < h.size + e.size:
            raise CorruptError(f"RBLK: a packed plane needs Escapes: expected at least {h.size + e.size} bytes, "
                               f"found {length}", offset=offset, frame=first)
        escapes = e.unpack(head[h.size:h.size + e.size])
        for c, (b, m) in enumerate(zip(packing, escapes)):
            # "M[c] ... MUST be 0 when Packing[c] is 0, and at most N n"
            if (m and not b) or m > vertex_count * n:
                raise CorruptError(f"RBLK: plane {c} (Packing {b}) declares {m} escapes, expected "
                                   f"{'0' if not b else f'at most N n = {vertex_count * n}'}",
                                   offset=offset + h.size + 4 * c, frame=first)
    return ResidualHead(first, n, step, predictor, spatial, tuple(widths), tuple(packing), tuple(escapes))


def _unescape(s: np.ndarray, x: np.ndarray | None, bits: int, expected: int, offset: int, first: int,
              c: int) -> np.ndarray:
    """u (uint16 or uint32, the narrower that holds them) from the fields ``s`` and their
    escapes' values ``x`` (``None``: Width 0, all 0):
    "a field s[k] = cap is an escape and gives u = cap + x" (spec 15.2). ``expected``: the
    escapes ``s`` must hold (CORRUPT otherwise)."""
    cap = (1 << bits) - 1
    esc = s == cap
    m = int(np.count_nonzero(esc))
    if m != expected:
        raise CorruptError(f"RBLK: plane {c} holds {m} escape fields, Escapes says {expected}", offset=offset,
                           frame=first)
    top = int(x.max()) if m and x is not None else 0
    # "every cap + x MUST be below 2^32"
    if top > 0xFFFFFFFF - cap:
        raise CorruptError(f"RBLK: plane {c}: an escape gives {cap + top}, not below 2^32", offset=offset,
                           frame=first)
    # the narrowest unsigned type that holds cap + x (zigzag^-1 then works in it, as for byte planes)
    utype = np.uint16 if top <= 0xFFFF - cap else np.uint32
    u = s if s.dtype == utype else s.astype(utype)
    if top:
        u[esc] += x.astype(u.dtype)
    return u


def _packed_plane(data, at: int, list_at: int, bits: int, width: int, escapes: int, count: int, offset: int,
                  first: int, c: int) -> np.ndarray:
    """u (``count`` elements, see :func:`_unescape`) of a packed plane whose fields start at ``at``
    of ``data`` and its escape list at ``list_at``."""
    nf = field_bytes(bits, count)
    fields = np.frombuffer(data, dtype=np.uint8, count=nf, offset=at)
    # "the bits after the last field, up to the end of its byte, MUST be 0"
    if padding_bits(fields, bits, count):
        raise CorruptError(f"RBLK: plane {c}: the bits after the last field are not 0", offset=offset, frame=first)
    x = None
    if width:
        x = from_byte_planes(np.frombuffer(data, dtype=np.uint8, count=width * escapes, offset=list_at), width, escapes)
    return _unescape(unpack_fields(fields, bits, count, np.uint16), x, bits, escapes, offset, first, c)


def parse_rblk(payload, offset: int, first_frame: int, frame_count: int, vertex_count: int, max_error: float,
               limits: layout.Limits, minor: int) -> tuple[float, np.ndarray]:
    """(Step, q int32 or int64 [n, 3, N]) of one RBLK payload (spec 15.2) of a file of
    Version_Minor ``minor``, every constraint checked."""
    head = _rblk_head(payload, len(payload), offset, first_frame, frame_count, max_error, vertex_count)
    n, widths, first = head.frames, head.widths, head.first
    per_plane = vertex_count * n
    at = head.data_at
    main_at, list_at, size = head.parts(vertex_count)
    data = decompress_exact(payload[at:], size, offset + at, f"RBLK at frame {first}", limits, minor)
    dtype = head.dtype
    stored = [bool(w or b) for w, b in zip(widths, head.packing)]       # a plane of Width 0 is all 0
    y = (np.empty if all(stored) else np.zeros)((n, 3, vertex_count), dtype=dtype)
    for c, (w, b) in enumerate(zip(widths, head.packing)):    # y: frame-major, storage order
        at = main_at[c]
        if b:
            u = _packed_plane(data, at, list_at[c], b, w, head.escapes[c], per_plane, offset, first, c)
            # zigzag^-1 in u's own width, as for byte planes
            y[:, c, :] = ((u >> 1) ^ (0 - (u & 1)).astype(u.dtype)).view(f"i{u.itemsize}").reshape(vertex_count, n).T
        elif w:
            # "Width[c] byte planes of N n bytes each: byte plane k holds byte k of every element",
            # element e n + f; a plane is decoded vertex-major and written frame-major into y
            planes = np.frombuffer(data, dtype=np.uint8, count=w * per_plane, offset=at).reshape(w, vertex_count, n)
            if w <= 2:
                # zigzag^-1 in the values' own width: (u >> 1) XOR -(u AND 1) wraps to the signed value
                utype = np.uint8 if w == 1 else np.uint16
                u = planes[0] if w == 1 else planes[0].astype(utype) | (planes[1].astype(utype) << 8)
                y[:, c, :] = ((u >> 1) ^ (0 - (u & 1)).astype(utype)).view(f"i{w}").T
            else:
                u = planes[0].T.astype(dtype)
                for k in range(1, w):
                    u |= planes[k].T.astype(dtype) << (8 * k)
                y[:, c, :] = unzigzag(u, dtype)
    predictor = head.predictor
    return head.step, unpredict_frames(unspatial_frames(y, head.spatial, offset, first, predictor), predictor, offset,
                                       first)


def stream_rblk(src, offset: int, length: int, first_frame: int, frame_count: int, vertex_count: int,
                max_error: float, limits: layout.Limits, minor: int, lo: int, hi: int) -> tuple[float, np.ndarray]:
    """(Step, frames ``lo:hi`` of :func:`parse_rblk`'s q, bit for bit) for the payload of ``length``
    bytes at file offset ``offset`` of ``src`` (its CRC already checked), decoded in
    slices of whole vertices, about :data:`stream.SLICE_VALUES` values each: every value is checked as
    :func:`parse_rblk` checks it, only frames ``lo:hi`` are kept. The byte planes of a plane lie
    ``N n`` bytes apart in the frame, so each has its own decompressor, advanced to its start
    and read in lockstep with the others (a packed plane: one for its fields, one per byte plane
    of its escape list, read as far as the slice's escapes go); Spatial 1 carries the previous
    vertex's row of ``n`` values from one slice to the next."""
    e_size = layout.RBLK_HEAD.size + layout.RBLK_ESCAPES.size
    head = _rblk_head(bytes(src.read(offset, min(length, e_size))), length, offset, first_frame, frame_count,
                      max_error, vertex_count)
    at = head.data_at
    n, first = head.frames, head.first
    per_plane = vertex_count * n
    main_at, list_at, expected = head.parts(vertex_count)
    where = f"RBLK at frame {first}"
    check_frame(src, offset + at, length - at, expected, where, limits, minor)

    def reader(skip):
        r = FrameReader(src, offset + at, length - at, expected, where)
        r.skip(skip)
        return r

    out = np.zeros((hi - lo, 3, vertex_count), dtype=head.dtype)
    rows = max(8, (stream.SLICE_VALUES // n) // 8 * 8)     # a multiple of 8: packed slices end on a byte
    ends = []                                  # readers that end a part, for the frame's end
    for c, (w, bits) in enumerate(zip(head.widths, head.packing)):
        if not (w or bits):
            continue
        if bits:
            fields = reader(main_at[c])
            escapes = [reader(list_at[c] + k * head.escapes[c]) for k in range(w)]
            cap, seen = (1 << bits) - 1, 0
        else:
            readers = [reader(main_at[c] + k * per_plane) for k in range(w)]
        carry = np.zeros(n, dtype=np.int64)        # y of the previous vertex (spatial running sum)
        for e in range(0, vertex_count, rows):
            k = min(rows, vertex_count - e)
            if bits:
                count = k * n
                raw = np.frombuffer(fields.read(field_bytes(bits, count)), dtype=np.uint8)
                if e + k == vertex_count and padding_bits(raw, bits, count):
                    raise CorruptError(f"RBLK: plane {c}: the bits after the last field are not 0", offset=offset,
                                       frame=first)
                s = unpack_fields(raw, bits, count)
                m = int(np.count_nonzero(s == cap))
                if seen + m > head.escapes[c]:
                    raise CorruptError(f"RBLK: plane {c} holds more than {head.escapes[c]} escape fields, "
                                       "the number Escapes says", offset=offset, frame=first)
                x = None
                if w:
                    x = np.zeros(m, dtype=np.int64)
                    for b, r in enumerate(escapes):
                        x |= np.frombuffer(r.read(m), dtype=np.uint8).astype(np.int64) << (8 * b)
                u = _unescape(s, x, bits, m, offset, first, c).reshape(k, n)
                seen += m
            else:
                u = np.zeros((k, n), dtype=np.int64)
                for b, r in enumerate(readers):
                    u |= np.frombuffer(r.read(k * n), dtype=np.uint8).reshape(k, n).astype(np.int64) << (8 * b)
            y = unzigzag(u)
            if head.spatial == layout.SPATIAL_PREVIOUS:
                y[0] += carry
                np.cumsum(y, axis=0, out=y)
                carry = y[-1].copy()
                # step 2's bound; with Predictor 0 the values are q, whose own check covers it
                if head.predictor != layout.PREDICTOR_NONE and np.abs(y).max() > layout.RESIDUAL_SUM_MAX:
                    v, f = np.unravel_index(int(np.argmax(np.abs(y) > layout.RESIDUAL_SUM_MAX)), y.shape)
                    raise CorruptError(f"RBLK: plane {c}: a running sum over the vertices reaches {int(y[v, f])}, "
                                       "beyond 2^30", offset=offset, frame=first + int(f))
            q = unpredict(y[None], head.predictor, offset, first, "RBLK", plane=c, element=e)[0]
            out[:, c, e:e + k] = q[:, lo:hi].T
        if bits and seen != head.escapes[c]:
            raise CorruptError(f"RBLK: plane {c} holds {seen} escape fields, Escapes says {head.escapes[c]}",
                               offset=offset, frame=first)
        ends += [fields] + escapes[-1:] if bits else readers[-1:]
    # the reader that ended at the frame's end (the last escape list's, else the last main part's)
    last = next((r for r in ends if r.left == 0), None) or reader(0)
    last.finish()
    return head.step, out
