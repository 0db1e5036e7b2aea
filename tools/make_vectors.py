"""Write the conformance vectors in tests/vectors/ (the only program that does).

    python tools/make_vectors.py --update     # (re)write every vector, expected output and manifest
    python tools/make_vectors.py --check      # exit 1 if what it would write differs from the files

Valid vectors come with NAME.expected.f32: the reference decoder's float64 positions, rounded to
float32, of the frames listed in the manifest's `frames` column, concatenated (raw little-endian,
frame-major, [frames, N, 3]); the `tau` column gives each listed frame's float32 tolerance. Invalid vectors are valid files with exactly one fault each.
Every vector's sha256 is in the manifest. Reads ../shared/data for the real rigs.
"""
from __future__ import annotations

import argparse
import hashlib
import struct
import sys
from pathlib import Path

import msgpack
import numpy as np
import zstandard

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from openworm_rig import load_motion, load_rig  # noqa: E402

import stretchskin  # noqa: E402
from stretchskin import Motion, Rig  # noqa: E402
from stretchskin.container import layout  # noqa: E402
from stretchskin.container.chunks import chunk, zstd_compressor  # noqa: E402
from stretchskin.encoder.writer import encode_archive  # noqa: E402
from stretchskin.decode.skinning import positions_exact  # noqa: E402
from stretchskin.geometry import rotvec_to_quat  # noqa: E402

VECTORS = ROOT / "tests" / "vectors"
SHARED = ROOT.parent / "shared" / "data"
CODES = {cls.name: cls.code for cls in stretchskin.errors.ALL_ERRORS}


# --------------------------------------------------------------------------------------------
# valid vectors


def minimal() -> bytes:
    rig = Rig(vertices=[[0, 0, 0], [1, 0, 0], [0, 2, 0]], faces=[[0, 1, 2]], parents=[-1],
              pivots=[[0.25, 0.5, 0]], orientations=[[1, 0, 0, 0]],
              weight_indices=[[0], [0], [0]], weight_values=[[1.0], [1.0], [1.0]])
    motion = Motion(rotations=rotvec_to_quat(np.array([[[0.0, 0.0, 0.5]]])), translations=[[[1.0, 2.0, 3.0]]],
                    scales=[[[1.5, 1.0, 0.8]]], times=[0.0])
    return encode_archive(rig, motion, {"unit": "m", "producer": "make_vectors minimal"},
                          rotation_step=1e-3, translation_step=1e-3, scale_step=1e-3, bind_bits=14)


def worm_100() -> bytes:
    rig = load_rig()
    motion = load_motion(slice(0, 4000, 40))
    return encode_archive(rig, motion, {"unit": "sibernetic", "producer": "make_vectors worm-100",
                                        "gravity": [0.0, 0.0, 1.0]}, max_error=0.05, block_frames=32)


def worm_scaled() -> bytes:
    rig = load_rig()
    motion = load_motion(slice(1000, 1024), scales=True)
    times = np.cumsum(np.linspace(0.01, 0.03, 24))
    motion = Motion(motion.rotations, motion.translations, motion.scales, times)
    return encode_archive(rig, motion, {"producer": "make_vectors worm-scaled"}, max_error=0.02,
                          block_frames=5, weight_bits=16)


def sibernetic_split() -> bytes:
    """The Sibernetic cuticle mesh (Draco splits 4 of its vertices) plus one loose vertex;
    three unparented bones along the body; three frames."""
    d = np.load(SHARED / "sibernetic" / "worm-alone-halfres.npz")
    v = d["positions"][0].astype(np.float32)
    faces = d["faces"]
    v = np.concatenate([v, [[50.0, 20.0, 90.0]]]).astype(np.float32)     # a loose vertex
    z = v[:, 2].astype(np.float64)
    centers = np.array([40.0, 90.0, 140.0])
    w = 1.0 / (np.abs(z[:, None] - centers[None, :]) + 5.0) ** 2
    w /= w.sum(1, keepdims=True)
    rig = Rig(vertices=v, faces=faces, parents=[-1, -1, -1],
              pivots=[[50.0, 6.0, c] for c in centers],
              orientations=np.tile([1.0, 0, 0, 0], (3, 1)),
              weight_indices=np.tile(np.arange(3), (len(v), 1)), weight_values=w)
    f = np.arange(3)[:, None, None]
    rv = np.zeros((3, 3, 3))
    rv[..., 1] = 0.1 * f[..., 0] * np.array([1, -1, 0.5])
    t = np.array(rig.pivots)[None] + f * np.array([0.5, 0.0, 1.0])
    return encode_archive(rig, Motion(rotvec_to_quat(rv), t, None, times=[0.0, 0.016, 0.032]),
                          {"unit": "sibernetic", "unit_m": 7.4e-6}, max_error=0.02, block_frames=2)


def large_translation() -> bytes:
    """The tolerance reproducer: a mesh of extent 10 about 4e3 from the origin, two root bones
    with pivots at x = +-9e4 that turn it half round (about z) while their pivots stay, each
    vertex half on each: the matrix columns t_j - A_j p_j are +-1.8e5, the positions about 4e3
    (T_f >> X_f), so float32 blending of the columns loses digits that 1e-6 X_f does not allow."""
    v = np.array([[4000, 0, 0], [4010, 0, 0], [4000, 10, 0], [4000, 0, 10]], dtype=np.float32)
    rig = Rig(vertices=v, faces=[[0, 1, 2], [0, 2, 3]], parents=[-1, -1],
              pivots=[[9e4, 0, 0], [-9e4, 0, 0]], orientations=[[1, 0, 0, 0]] * 2,
              weight_indices=[[0, 1]] * 4, weight_values=[[0.5, 0.5]] * 4)
    angles = np.pi - np.array([0.0, 0.1, 0.2])
    rv = np.zeros((3, 2, 3))
    rv[..., 2] = angles[:, None]
    motion = Motion(rotvec_to_quat(rv), np.tile([[9e4, 0, 0], [-9e4, 0, 0]], (3, 1, 1)), None, times=[0.0, 0.5, 1.0])
    return encode_archive(rig, motion, {"producer": "make_vectors large-translation"},
                          rotation_step=1e-6, translation_step=1e-3, bind_bits=20)


def two_frames() -> bytes:
    """The minimal rig with two frames (for the frame-time vectors)."""
    a = stretchskin.open(minimal())
    rig = Rig(a.rig.vertices, a.rig.faces, a.rig.parents, a.rig.pivots, a.rig.orientations,
              a.rig.weight_indices, a.rig.weight_values)
    motion = Motion(rotvec_to_quat(np.array([[[0.0, 0.0, 0.5]], [[0.0, 0.0, 0.6]]])), [[[1.0, 2.0, 3.0]]] * 2,
                    times=[0.0, 1.0])
    return encode_archive(rig, motion, {"producer": "make_vectors two-frames"}, rotation_step=1e-3,
                          translation_step=1e-3, bind_bits=14)


def _bulge(rig, motion, amplitude: float, outlier: float = 0.0) -> np.ndarray:
    """Frames the skin cannot follow: the motion skinned, plus a travelling bulge along the body
    and, optionally, one particle thrown ``outlier`` units off in the middle frames."""
    from stretchskin.model import bone_matrices
    v = np.asarray(rig.vertices, dtype=np.float64)
    x = positions_exact(v, rig.weight_indices, rig.weight_values,
                        bone_matrices(rig.pivots, rig.orientations, motion))
    f = np.arange(motion.frame_count)[:, None]
    s = (v[:, 1] - v[:, 1].min()) / max(np.ptp(v[:, 1]), 1e-9)
    x[..., 2] += amplitude * np.sin(6.0 * s[None, :] - 0.7 * f)
    x[..., 0] += 0.3 * amplitude * np.cos(11.0 * s[None, :] + 0.4 * f)
    if outlier:
        mid = slice(motion.frame_count // 3, 2 * motion.frame_count // 3 + 1)
        x[mid, len(v) // 2] += outlier
    return x.astype(np.float32)


def residual_inputs() -> dict:
    """name -> (rig, motion, positions, bound, writer options) of the residual vectors."""
    out = {}
    # the Sibernetic cuticle rig of sibernetic_split (a loose vertex, split vertices), its three
    # synthetic bone frames, and as the positions the first three real Sibernetic frames: the
    # residual carries all the real motion; bound about 1e-2 of the diagonal
    d = np.load(SHARED / "sibernetic" / "worm-alone-halfres.npz")
    a = stretchskin.open(sibernetic_split())
    x = np.concatenate([d["positions"][:3], np.tile([[[50.0, 20.0, 90.0]]], (3, 1, 1))], axis=1).astype(np.float32)
    rig = Rig(a.rig.vertices, a.rig.faces, a.rig.parents, a.rig.pivots, a.rig.orientations,
              a.rig.weight_indices, a.rig.weight_values)
    out["residual-split"] = (rig, a.motion(0, 3), x, 1.5, dict(max_error=0.02, block_frames=2))
    # OpenWorm rig with scale, 10 frames in blocks of 4, positions off the skin by a bulge of 0.5;
    # bound about 1e-4 of the diagonal
    rig = load_rig()
    motion = load_motion(slice(1000, 1010), scales=True)
    out["residual-scaled"] = (rig, motion, _bulge(rig, motion, 0.5), 0.03, dict(max_error=0.5, block_frames=4))
    # OpenWorm rig without scale, 9 frames in blocks of 3, a bulge of 0.2 and one particle thrown
    # 40 units off in frames 3-6 (4-byte planes); bound about 1e-5 of the diagonal
    motion = load_motion(slice(0, 360, 40))
    out["residual-outlier"] = (rig, motion, _bulge(rig, motion, 0.2, outlier=40.0), 0.003,
                               dict(max_error=0.5, block_frames=3))
    return out


def residual_vector(name: str, inputs: dict | None = None) -> bytes:
    rig, motion, x, bound, options = (inputs or residual_inputs())[name]
    return encode_archive(rig, motion, {"producer": f"make_vectors {name}"}, positions=x, bound=bound, **options)


# --------------------------------------------------------------------------------------------
# editing helpers for invalid vectors


def chunks_of(data: bytes):
    """[(type, offset, length)] of a valid file."""
    out, off = [], layout.HEADER_SIZE
    while off < len(data):
        t, n = layout.CHUNK_HEAD.unpack_from(data, off)
        out.append((t, off, n))
        off += layout.CHUNK_OVERHEAD + n
    return out


def find(data: bytes, ctype: bytes, nth: int = 0):
    return [c for c in chunks_of(data) if c[0] == ctype][nth]


def payload_of(data: bytes, ctype: bytes, nth: int = 0) -> bytes:
    _, off, n = find(data, ctype, nth)
    return data[off + 8:off + 8 + n]


def replace_payload(data: bytes, ctype: bytes, payload: bytes, nth: int = 0, *, fix_index=True) -> bytes:
    """Swap a chunk's payload (CRC recomputed) and keep the block index right."""
    _, off, n = find(data, ctype, nth)
    out = data[:off] + chunk(ctype, payload) + data[off + 12 + n:]
    return reindex(out) if fix_index else out


def reindex(data: bytes) -> bytes:
    """Recompute STRM's Block_Offset fields after an edit that moved the blocks."""
    cs = chunks_of(data)
    if len(cs) and cs[-1][1] + 12 + cs[-1][2] != len(data):
        return data
    strm = [c for c in cs if c[0] == layout.STRM]
    if not strm:
        return data
    blocks = [c for c in cs if c[0] == layout.FBLK]
    p = bytearray(payload_of(data, layout.STRM))
    for i, (_, off, _) in enumerate(blocks):
        struct.pack_into("<Q", p, layout.STRM_HEAD.size + 16 * i, off)
    _, off, n = strm[0]
    return data[:off] + chunk(layout.STRM, bytes(p)) + data[off + 12 + n:]


def insert_chunk(data: bytes, before: bytes, ctype: bytes, payload: bytes) -> bytes:
    _, off, _ = find(data, before)
    return reindex(data[:off] + chunk(ctype, payload) + data[off:])


def remove_chunk(data: bytes, ctype: bytes) -> bytes:
    _, off, n = find(data, ctype)
    return data[:off] + data[off + 12 + n:]


def edit_meta(data: bytes, **changes) -> bytes:
    meta = msgpack.unpackb(payload_of(data, layout.META), raw=False)
    for k, v in changes.items():
        if v is KeyError:
            meta.pop(k)
        else:
            meta[k] = v
    return replace_payload(data, layout.META, msgpack.packb(meta, use_bin_type=True))


def meta_with_raw(data: bytes, key, raw: bytes, **changes) -> bytes:
    """META with the raw msgpack bytes ``raw`` as the value of top-level ``key`` (for values
    msgpack-python will not write: malformed timestamps), plus ``changes``."""
    sentinel = "\x00raw-value-placeholder\x00"
    meta = msgpack.unpackb(payload_of(data, layout.META), raw=False)
    meta.update(changes)
    meta[key] = sentinel
    packed = msgpack.packb(meta, use_bin_type=True)
    placeholder = msgpack.packb(sentinel)
    assert packed.count(placeholder) == 1
    return replace_payload(data, layout.META, packed.replace(placeholder, raw))


def timestamp(length: int, seconds: int, nanoseconds: int = 0) -> bytes:
    """A msgpack timestamp extension (type -1) of 4, 8 or 12 data bytes, or of another length
    (then ``length`` zero bytes), written as given, in range or not (spec section 4)."""
    if length == 4:
        return b"\xd6\xff" + struct.pack(">I", seconds)
    if length == 8:
        return b"\xd7\xff" + struct.pack(">Q", nanoseconds << 34 | seconds)
    if length == 12:
        return b"\xc7\x0c\xff" + struct.pack(">Iq", nanoseconds, seconds)
    return b"\xc7" + bytes([length]) + b"\xff" + bytes(length)


def set_bytes(data: bytes, offset: int, new: bytes) -> bytes:
    return data[:offset] + new + data[offset + len(new):]


def flip_crc(data: bytes, ctype: bytes) -> bytes:
    _, off, n = find(data, ctype)
    at = off + 8 + n
    return set_bytes(data, at, bytes([data[at] ^ 0x01]))


def zstd(raw: bytes) -> bytes:
    """A zstd frame as the writer makes it (content size and checksum)."""
    return zstd_compressor().compress(raw)


def zstd_frame(raw: bytes, *, window_log: int | None = None, dict_id: int = 0, checksum: bool = True,
               reserved: bool = False) -> bytes:
    """The writer's zstd frame of ``raw`` with its header rewritten (RFC 8878 3.1.1): an 8-byte
    Frame_Content_Size, a window of 2^window_log (then not single-segment), Dictionary_ID
    ``dict_id`` (4 bytes), the checksum dropped, or the reserved bit set. The blocks are kept:
    they are valid under any window at least the content's size."""
    frame = zstd(raw)
    body = frame[zstandard.frame_header_size(frame):]
    if not checksum:
        body = body[:-4]
    single = window_log is None
    fhd = 3 << 6 | single << 5 | reserved << 3 | checksum << 2 | (3 if dict_id else 0)
    head = b"\x28\xb5\x2f\xfd" + bytes([fhd]) + (b"" if single else bytes([(window_log - 10) << 3]))
    return head + (struct.pack("<I", dict_id) if dict_id else b"") + struct.pack("<Q", len(raw)) + body


def without_checksum(frame: bytes) -> bytes:
    """``frame`` with its content checksum removed: what a decoder that ignores the checksum reads."""
    h = zstandard.frame_header_size(frame)
    return frame[:4] + bytes([frame[4] & ~0x04]) + frame[5:h] + frame[h:-4]


def damage_under_checksum(frame: bytes) -> bytes:
    """``frame`` with one byte of its blocks changed so that it still decompresses, to other bytes
    of the same size, when the checksum is ignored: damage only the content checksum catches."""
    dctx = zstandard.ZstdDecompressor()
    good = dctx.decompress(frame)
    for at in range(len(frame) - 5, zstandard.frame_header_size(frame) + 3, -1):     # from the last literal
        for mask in (0x01, 0x20, 0x5A):
            bad = frame[:at] + bytes([frame[at] ^ mask]) + frame[at + 1:]
            try:
                out = dctx.decompress(without_checksum(bad))
            except zstandard.ZstdError:
                continue
            if len(out) == len(good) and out != good:
                return bad
    raise AssertionError("no byte of the frame decodes to other content when changed")


def edit_skin(data: bytes, fn) -> bytes:
    p = payload_of(data, layout.SKIN)
    raw = bytearray(zstandard.ZstdDecompressor().decompress(p[4:]))
    fn(raw, p[:4])
    return replace_payload(data, layout.SKIN, p[:4] + zstd(bytes(raw)))


def edit_rblk(data: bytes, fn, nth: int = 0) -> bytes:
    p = bytearray(payload_of(data, layout.RBLK, nth))
    fn(p)
    return replace_payload(data, layout.RBLK, bytes(p), nth)


def rblk_with(data: bytes, values: np.ndarray, *, predictor=0, spatial=0, width=4, step=None, nth=0) -> bytes:
    """An RBLK whose plane 0 holds ``values`` (zigzag-coded, the given width); planes 1-2 zero."""
    p = payload_of(data, layout.RBLK, nth)
    first, n, old_step, *_ = layout.RBLK_HEAD.unpack_from(p)
    from stretchskin.common.packing import byte_planes
    u = (values.astype(np.int64) << 1) ^ (values.astype(np.int64) >> 63)
    head = layout.RBLK_HEAD.pack(first, n, old_step if step is None else step, predictor, spatial,
                                 bytes([width, 0, 0]), b"\0\0\0")
    return replace_payload(data, layout.RBLK, head + zstd(byte_planes(u, width)), nth)


def rblk_values(p: bytes, vertex_count: int) -> tuple[int, list[np.ndarray]]:
    """(Block_Frames, the zigzagged values u of each plane, element order) of an RBLK payload."""
    from stretchskin.common.packing import field_bytes, from_byte_planes, unpack_fields
    _, n, _, _, _, widths, packing = layout.RBLK_HEAD.unpack_from(p)
    escapes, at = (0, 0, 0), layout.RBLK_HEAD.size
    if any(packing):
        escapes, at = layout.RBLK_ESCAPES.unpack_from(p, at), at + layout.RBLK_ESCAPES.size
    data = np.frombuffer(zstandard.ZstdDecompressor().decompress(p[at:]), np.uint8)
    count = vertex_count * n
    main = [w * count if not b else field_bytes(b, count) for w, b in zip(widths, packing)]
    pos, lists, out = 0, sum(main), []          # the main parts, then the escape lists (spec 15.2)
    for w, b, m, size in zip(widths, packing, escapes, main):
        if not b:
            out.append(from_byte_planes(data[pos:], w, count))
        else:
            u = unpack_fields(data[pos:pos + size], b, count).astype(np.int64)
            u[u == (1 << b) - 1] += from_byte_planes(data[lists:], w, m)
            out.append(u)
            lists += w * m
        pos += size
    return n, out


def packed_rblk(p: bytes, vertex_count: int, packing, *, values=None, escapes_delta=(0, 0, 0), extra=b"",
                padding_bit=False) -> bytes:
    """The RBLK payload ``p`` with its planes (or ``values``) recoded under ``packing`` (spec 15.2);
    for faults: Escapes off by ``escapes_delta`` with ``extra`` bytes after the planes, and a padding
    bit set in plane 0."""
    from stretchskin.encoder.residual import plane_bytes, planes_data
    first, n, step, predictor, spatial, *_ = layout.RBLK_HEAD.unpack_from(p)
    planes = values if values is not None else rblk_values(p, vertex_count)[1]
    parts = []
    for c, (u, b) in enumerate(zip(planes, packing)):
        w, m, main, lst = plane_bytes(np.asarray(u, dtype=np.uint64), b)
        if padding_bit and c == 0:
            used = (b * len(u)) % 8
            assert b and used, "no padding bits in plane 0"
            main = bytearray(main)
            main[(b * len(u)) // 8] |= 0x80
            main = bytes(main)
        parts.append((w, m + escapes_delta[c], main, lst))
    widths, escapes, data = planes_data(parts)
    head = layout.RBLK_HEAD.pack(first, n, step, predictor, spatial, bytes(widths), bytes(packing))
    if any(packing):
        head += layout.RBLK_ESCAPES.pack(*escapes)
    return head + zstd(data + extra)


def repacked(data: bytes, packings, minor: int) -> bytes:
    """``data`` with its n-th RBLK recoded under ``packings[n]`` and Version_Minor ``minor``."""
    nv = stretchskin.open(data).rig.vertex_count
    for nth, packing in enumerate(packings):
        data = replace_payload(data, layout.RBLK, packed_rblk(payload_of(data, layout.RBLK, nth), nv, packing), nth)
    return set_bytes(data, 9, bytes([minor]))


def packed_vector(scaled: bytes) -> bytes:
    """residual-scaled with its three RBLKs recoded under chosen packings, and in the last block
    plane 2 clipped to 0..3 under Packing 2, so that its escapes hold no bytes (Width 0)."""
    data = repacked(scaled, [(1, 2, 4), (4, 0, 2), (2, 1, 2)], layout.VERSION_MINOR_PACKED)
    nv = stretchskin.open(data).rig.vertex_count
    p2 = payload_of(data, layout.RBLK, 2)
    _, u = rblk_values(p2, nv)
    u[2] = np.minimum(u[2], 3)
    return replace_payload(data, layout.RBLK, packed_rblk(p2, nv, (2, 1, 2), values=u), 2)


def packed_invalid(packed: bytes):
    """Faults of packed planes (spec 15.2, 1.4), on the residual-packed vector."""
    nv = stretchskin.open(packed).rig.vertex_count
    p0 = payload_of(packed, layout.RBLK, 0)
    n, u = rblk_values(p0, nv)
    packing = tuple(layout.RBLK_HEAD.unpack_from(p0)[6])
    width_of = lambda c: layout.RBLK_HEAD.unpack_from(p0)[5][c]  # noqa: E731
    over = [v.copy() for v in u]
    over[0][np.flatnonzero(over[0] >= 1)[:1]] = 0xFFFFFFFF + (1 << packing[0]) - 1      # escape x = 2^32 - 1
    rblk = lambda **kw: replace_payload(packed, layout.RBLK, packed_rblk(p0, nv, packing, **kw))  # noqa: E731
    edit = lambda fn: edit_rblk(packed, fn)  # noqa: E731
    return [
        ("rblk-packing", "RESERVED", "RBLK plane 0 Packing = 3", edit(lambda p: p.__setitem__(21, 3))),
        ("rblk-escapes-short", "CORRUPT", "packed RBLK payload of 30 bytes (Escapes cut)",
         replace_payload(packed, layout.RBLK, p0[:30])),
        ("rblk-escapes-unpacked", "CORRUPT", "RBLK Escapes of a plane with Packing 0 is 1",
         replace_payload(packed, layout.RBLK, packed_rblk(p0, nv, (packing[0], packing[1], 0), escapes_delta=(0, 0, 1),
                                                          extra=b""))),
        ("rblk-escapes-too-many", "CORRUPT", "RBLK Escapes of plane 0 is N n + 1",
         edit(lambda p: p.__setitem__(slice(24, 28), struct.pack("<I", nv * n + 1)))),
        ("rblk-escape-count", "CORRUPT", "RBLK Escapes of plane 0 is one more than its escape fields (sizes agree)",
         rblk(escapes_delta=(1, 0, 0), extra=bytes(width_of(0)))),
        ("rblk-padding", "CORRUPT", "RBLK plane 0: a bit after the last field is 1", rblk(padding_bit=True)),
        ("rblk-escape-overflow", "CORRUPT", "RBLK plane 0: an escape gives a value of 2^32 or more",
         rblk(values=over)),
    ]


def residual_invalid(res: bytes):
    """Faults of the residual layer, on the residual-split vector (2 blocks)."""
    rsdl = payload_of(res, layout.RSDL)
    rblk = payload_of(res, layout.RBLK)
    n_vertices = stretchskin.open(res).rig.vertex_count
    first, n, step, *_ = layout.RBLK_HEAD.unpack_from(rblk)
    _, off1, len1 = find(res, layout.RBLK, 1)
    _, offs, lens = find(res, layout.RSDL)
    sum_over = np.zeros(n_vertices * n, dtype=np.int64)
    sum_over[::n][:3] = (1 << 30)                 # the running sum over vertices reaches 2^31
    q_over = np.zeros(n_vertices * n, dtype=np.int64)
    q_over[1] = (1 << 28) + 1 - 0                 # previous predictor: q[1] = x[0] + x[1]
    return [
        ("crc-RSDL", "CHECKSUM", "one bit of RSDL's CRC flipped", flip_crc(res, layout.RSDL)),
        ("crc-RBLK", "CHECKSUM", "one bit of the first RBLK's CRC flipped", flip_crc(res, layout.RBLK)),
        ("rsdl-length", "CORRUPT", "RSDL payload of 15 bytes", replace_payload(res, layout.RSDL, rsdl[:15])),
        ("rsdl-max-error-zero", "CORRUPT", "RSDL Max_Error = 0",
         replace_payload(res, layout.RSDL, struct.pack("<d", 0.0) + rsdl[8:])),
        ("rsdl-max-error-nan", "CORRUPT", "RSDL Max_Error = NaN",
         replace_payload(res, layout.RSDL, struct.pack("<d", float("nan")) + rsdl[8:])),
        ("rsdl-max-error-huge", "CORRUPT", "RSDL Max_Error = 2^49 (decoded positions could overflow float32)",
         replace_payload(res, layout.RSDL, struct.pack("<d", 2.0 ** 49) + rsdl[8:])),
        ("rsdl-reserved", "RESERVED", "RSDL Reserved byte = 1", replace_payload(res, layout.RSDL, rsdl[:15] + b"\x01")),
        ("rsdl-missing", "CHUNK_ORDER", "RBLK chunks without RSDL",
         reindex(res[:offs] + res[offs + 12 + lens:])),
        ("rblk-missing", "CHUNK_ORDER", "the second FBLK is not followed by its RBLK",
         reindex(res[:off1] + res[off1 + 12 + len1:])),
        ("rblk-after-ancillary", "CHUNK_ORDER", "an ancillary chunk between the second FBLK and its RBLK",
         reindex(res[:off1] + chunk(b"teXt", b"x") + res[off1:])),
        ("rsdl-after-fblk", "CHUNK_ORDER", "RSDL after the first FBLK",
         reindex(insert_chunk(res[:offs] + res[offs + 12 + lens:], layout.RBLK, layout.RSDL, rsdl))),
        ("rblk-short", "CORRUPT", "RBLK payload of 20 bytes", replace_payload(res, layout.RBLK, rblk[:20])),
        ("rblk-first-frame", "CORRUPT", "the second RBLK's First_Frame differs from its FBLK's",
         edit_rblk(res, lambda p: p.__setitem__(0, 7), nth=1)),
        ("rblk-frame-count", "CORRUPT", "RBLK Block_Frames differs from its FBLK's",
         edit_rblk(res, lambda p: p.__setitem__(4, n + 1))),
        ("rblk-step-zero", "CORRUPT", "RBLK Step = 0", edit_rblk(res, lambda p: p.__setitem__(slice(8, 16), struct.pack("<d", 0.0)))),
        ("rblk-step-large", "CORRUPT", "RBLK Step = 2 Max_Error x 1.01 (its half is beyond the bound)",
         edit_rblk(res, lambda p: p.__setitem__(slice(8, 16), struct.pack("<d", 2.02 * struct.unpack("<d", rsdl[:8])[0])))),
        ("rblk-predictor", "RESERVED", "RBLK Predictor = 3", edit_rblk(res, lambda p: p.__setitem__(16, 3))),
        ("rblk-spatial", "RESERVED", "RBLK Spatial = 2", edit_rblk(res, lambda p: p.__setitem__(17, 2))),
        ("rblk-width", "CORRUPT", "RBLK plane 0 Width = 3", edit_rblk(res, lambda p: p.__setitem__(18, 3))),
        ("rblk-zstd-size", "CORRUPT", "RBLK zstd frame declares one byte more than its planes",
         replace_payload(res, layout.RBLK, rblk[:layout.RBLK_HEAD.size]
                         + zstd(zstandard.ZstdDecompressor().decompress(rblk[layout.RBLK_HEAD.size:]) + b"\0"))),
        ("rblk-sum-overflow", "CORRUPT", "RBLK Spatial 1: the running sum over vertices passes 2^30",
         rblk_with(res, sum_over, spatial=1)),
        ("rblk-qmax", "CORRUPT", "RBLK Predictor 1: a residual integer of 2^28 + 1",
         rblk_with(res, q_over, predictor=1)),
    ]


def edit_block(data: bytes, fn, nth: int = 0) -> bytes:
    p = bytearray(payload_of(data, layout.FBLK, nth))
    fn(p)
    return replace_payload(data, layout.FBLK, bytes(p), nth)


def bind_draco(data: bytes, source_index: np.ndarray, *, sequential=False, extra_point=False) -> bytes:
    """The minimal vector's Draco mesh re-encoded with a given GENERIC attribute: by edgebreaker,
    or by Draco's order-keeping sequential coder, with the last vertex once more as a point that
    no triangle uses if ``extra_point``."""
    import DracoPy
    a = stretchskin.open(data)
    v, f = a.rig.vertices, a.rig.faces
    if extra_point:
        v = np.vstack([v, v[-1:]])
    return DracoPy.encode(v, f.astype(np.uint32), quantization_bits=14, compression_level=10,
                          preserve_order=sequential, generic_attributes={1: source_index.astype(np.uint32)[:, None]})


def with_draco(data: bytes, draco: bytes) -> bytes:
    return replace_payload(data, layout.BIND, struct.pack("<I", len(draco)) + draco + struct.pack("<I", 0))


def bind_with(data: bytes, source_index: np.ndarray, **kw) -> bytes:
    return with_draco(data, bind_draco(data, source_index, **kw))


def draco_byte(draco: bytes, at: int, was: int, new: int) -> bytes:
    """``draco`` with byte ``at`` (which must hold ``was``) set to ``new``."""
    assert draco[at] == was, f"Draco byte {at} is {draco[at]:#x}, expected {was:#x}"
    return draco[:at] + bytes([new]) + draco[at + 1:]


def draco_versions(base: bytes):
    """The inputs on which Draco 1.5.5 and 1.5.7 differ (spec section 5)."""
    eb = payload_of(base, layout.BIND)[4:-4]
    seq = bind_draco(base, np.arange(3), sequential=True)
    return [
        ("bind-draco-prediction-method", "BIND_POSE", "Draco byte 47, the POSITION attribute's prediction method, "
         "0x01 -> 0x81: Draco 1.5.5 decodes it, 1.5.7 refuses it", with_draco(base, draco_byte(eb, 47, 1, 0x81))),
        ("bind-sequential-prediction-method", "BIND_POSE", "a sequential Draco mesh whose second attribute's "
         "prediction method (byte 54) is 0x81", with_draco(base, draco_byte(seq, 54, 0, 0x81))),
        ("bind-unreferenced-point", "BIND_POSE", "a sequential Draco mesh of 4 points and 1 triangle: point 3 is a "
         "corner of no triangle (rule 6; Draco 1.5.5 refuses more than 3 F points, 1.5.7 decodes them)",
         bind_with(base, np.array([0, 1, 2, 2]), sequential=True, extra_point=True)),
    ]


def invalid_vectors(base: bytes, multi: bytes):
    """(name, code name, description, bytes). ``base`` = minimal, ``multi`` = sibernetic-split."""
    strm_at = find(base, layout.STRM)[1] + 8
    out = [
        ("empty", "TRUNCATED", "zero bytes", b""),
        ("bad-signature", "NOT_ARCHIVE", "first signature byte 0x89 -> 0x88", set_bytes(base, 0, b"\x88")),
        ("text-mode", "NOT_ARCHIVE", "CRLF of the signature turned into LF (text-mode transfer)",
         base[:4] + base[5:]),
        ("png-signature", "NOT_ARCHIVE", "a PNG file's signature", b"\x89PNG\r\n\x1a\n" + base[8:]),
        ("version-2", "UNSUPPORTED_VERSION", "Version_Major 2", set_bytes(base, 8, b"\x02")),
        ("flags-nonzero", "RESERVED", "Flags = 0x0001", set_bytes(base, 10, b"\x01\x00")),
    ]
    for t in (layout.META, layout.BIND, layout.BONE, layout.SKIN, layout.STRM, layout.FBLK, layout.SEND):
        out.append((f"crc-{t.decode()}", "CHECKSUM", f"one bit of {t.decode()}'s CRC flipped", flip_crc(base, t)))
    _, off, n = find(base, layout.META)
    out += [
        ("length-huge", "LIMIT", "META Length = 0xFFFFFFFF", set_bytes(base, off + 4, struct.pack("<I", 0xFFFFFFFF))),
        ("length-past-end", "TRUNCATED", "SKIN Length larger than the bytes left",
         set_bytes(base, find(base, layout.SKIN)[1] + 4, struct.pack("<I", len(base)))),
        ("length-short", "CHECKSUM", "BONE Length 4 bytes shorter than its payload (CRC no longer matches)",
         set_bytes(base, find(base, layout.BONE)[1] + 4, struct.pack("<I", find(base, layout.BONE)[2] - 4))),
        ("bind-draco-size", "CORRUPT", "BIND Draco_Size larger than the payload",
         replace_payload(base, layout.BIND, struct.pack("<I", 10 ** 6) + payload_of(base, layout.BIND)[4:])),
        ("bind-draco-garbage", "BIND_POSE", "BIND's Draco bytes replaced by garbage of the same length",
         replace_payload(base, layout.BIND, payload_of(base, layout.BIND)[:4]
                         + bytes((i * 37 + 11) % 256 for i in range(len(payload_of(base, layout.BIND)) - 8))
                         + struct.pack("<I", 0))),
        ("bind-source-range", "BIND_POSE", "a Draco source index equal to vertex_count",
         bind_with(base, np.array([0, 1, 3]))),
        ("bind-missing-vertex", "BIND_POSE", "two Draco points name vertex 0, none names vertex 2",
         bind_with(base, np.array([0, 1, 0]))),
        ("bind-face-count", "BIND_POSE", "META face_count 2, the Draco mesh has 1 face", edit_meta(base, face_count=2)),
        ("meta-nan-count", "CORRUPT", "META vertex_count is the float NaN", edit_meta(base, vertex_count=float("nan"))),
        ("meta-negative-count", "CORRUPT", "META frame_count = -1", edit_meta(base, frame_count=-1)),
        ("meta-bool-count", "CORRUPT", "META bone_count = true", edit_meta(base, bone_count=True)),
        ("meta-missing-count", "CORRUPT", "META without bone_count", edit_meta(base, bone_count=KeyError)),
        ("meta-huge-count", "LIMIT", "META vertex_count = 2^30", edit_meta(base, vertex_count=1 << 30)),
        ("meta-dt-and-times", "CORRUPT", "META has both dt and times", edit_meta(base, times=[0.0])),
        ("meta-times-order", "CORRUPT", "META times not increasing",
         edit_meta(multi, dt=KeyError, t0=KeyError, times=[0.0, 0.5, 0.5])),
        ("meta-dt-vanishing", "CORRUPT", "META dt = 1e-3 with t0 = 2^49: frame times not distinct",
         edit_meta(multi, t0=float(2 ** 49), dt=1e-3)),
        ("meta-source-runs", "CORRUPT", "META source_id_runs counts sum to N + 1",
         edit_meta(base, source_id_runs=[10, 2, 40, 2])),
        ("meta-not-map", "CORRUPT", "META payload is a msgpack array",
         replace_payload(base, layout.META, msgpack.packb([1, 2, 3]))),
        ("meta-trailing", "CORRUPT", "META payload has a byte after the map",
         replace_payload(base, layout.META, payload_of(base, layout.META) + b"\xc0")),
        ("bone-parent-forward", "CORRUPT", "bone 0 has parent 0",
         replace_payload(base, layout.BONE, payload_of(base, layout.BONE)[:4] + struct.pack("<i", 0)
                         + payload_of(base, layout.BONE)[8:])),
        ("bone-orientation-norm", "CORRUPT", "bone 0 orientation (2, 0, 0, 0)",
         replace_payload(base, layout.BONE, payload_of(base, layout.BONE)[:20] + struct.pack("<4f", 2, 0, 0, 0))),
        ("bone-count", "CORRUPT", "BONE Bone_Count 2 with META bone_count 1",
         replace_payload(base, layout.BONE, struct.pack("<I", 2) + payload_of(base, layout.BONE)[4:])),
        ("skin-weights-sum", "CORRUPT", "vertex weights sum to 254",
         edit_skin(base, lambda raw, h: raw.__setitem__(len(raw) - 1, raw[-1] - 1))),
        ("skin-index-range", "CORRUPT", "a bone index equal to bone_count",
         edit_skin(base, lambda raw, h: raw.__setitem__(0, 1))),
        ("skin-reserved", "RESERVED", "SKIN Reserved byte = 1",
         replace_payload(base, layout.SKIN, payload_of(base, layout.SKIN)[:3] + b"\x01" + payload_of(base, layout.SKIN)[4:])),
        ("skin-influences-9", "CORRUPT", "SKIN Influences = 9",
         replace_payload(base, layout.SKIN, b"\x09" + payload_of(base, layout.SKIN)[1:])),
        ("skin-zstd-size", "CORRUPT", "SKIN zstd frame declares one byte more than N K (Index_Size + Weight_Size)",
         replace_payload(base, layout.SKIN, payload_of(base, layout.SKIN)[:4]
                         + zstd(zstandard.ZstdDecompressor().decompress(payload_of(base, layout.SKIN)[4:]) + b"\0"))),
        ("strm-scale-mode", "RESERVED", "STRM Scale_Mode = 2", set_crc_fixed(base, layout.STRM, 8, b"\x02")),
        ("strm-reserved", "RESERVED", "STRM Reserved byte = 1", set_crc_fixed(base, layout.STRM, 9, b"\x01")),
        ("strm-step-zero", "CORRUPT", "STRM Rotation_Step = 0", set_crc_fixed(base, layout.STRM, 12, struct.pack("<d", 0))),
        ("strm-step-nan", "CORRUPT", "STRM Translation_Step = NaN",
         set_crc_fixed(base, layout.STRM, 20, struct.pack("<d", float("nan")))),
        ("strm-scale-overflow", "CORRUPT", "STRM Scale_Step = 1e300: the decoded scale is not finite",
         set_crc_fixed(base, layout.STRM, 28, struct.pack("<d", 1e300))),
        ("strm-scale-underflow", "CORRUPT", "STRM Scale_Step = 1: |log-scale| beyond 64",
         set_crc_fixed(base, layout.STRM, 28, struct.pack("<d", 1.0))),
        ("strm-block-offset", "CORRUPT", "STRM Block_Offset of block 0 off by one",
         set_crc_fixed(base, layout.STRM, 36, struct.pack("<Q", struct.unpack_from("<Q", base, strm_at + 36)[0] + 1))),
        ("strm-frame-count", "CORRUPT", "STRM Frame_Count 2 with META frame_count 1",
         set_crc_fixed(base, layout.STRM, 0, struct.pack("<I", 2))),
        ("strm-block-tiling", "CORRUPT", "block 1's First_Frame does not follow block 0",
         set_crc_fixed(multi, layout.STRM, 36 + 16 + 8, struct.pack("<I", 1))),
        ("fblk-predictor", "RESERVED", "FBLK Predictor = 3", edit_block(base, lambda p: p.__setitem__(8, 3))),
        ("fblk-width", "CORRUPT", "FBLK plane 0 Width = 3", edit_block(base, lambda p: p.__setitem__(10, 3))),
        ("fblk-first-frame", "CORRUPT", "FBLK First_Frame differs from the index",
         edit_block(multi, lambda p: p.__setitem__(0, 5), nth=1)),
        ("fblk-qmax", "CORRUPT", "a quantized value of 2^28 + 1", fblk_qmax(base)),
        ("fblk-zstd-garbage", "CORRUPT", "FBLK zstd frame bytes damaged (CRC fixed)", fblk_garbage(base)),
        ("unknown-critical", "UNKNOWN_CRITICAL", "a critical chunk XTRA before SEND",
         insert_chunk(base, layout.SEND, b"XTRA", b"hello")),
        ("chunk-bad-type", "CORRUPT", "a chunk type with a digit", insert_chunk(base, layout.SEND, b"X1RA", b"")),
        ("missing-skin", "CHUNK_ORDER", "no SKIN chunk", reindex(remove_chunk(base, layout.SKIN))),
        ("swapped-bone-skin", "CHUNK_ORDER", "SKIN before BONE", swap(base, layout.BONE, layout.SKIN)),
        ("duplicate-meta", "CHUNK_ORDER", "META twice",
         insert_chunk(base, layout.BIND, layout.META, payload_of(base, layout.META))),
        ("no-blocks", "CHUNK_ORDER", "SEND right after STRM", remove_chunk(base, layout.FBLK)),
        ("ancillary-first", "CHUNK_ORDER", "an ancillary chunk before META",
         reindex(base[:12] + chunk(b"teXt", b"x") + base[12:])),
        ("send-nonempty", "CORRUPT", "SEND with a 1-byte payload", replace_payload(base, layout.SEND, b"\0")),
        ("trailing-bytes", "CORRUPT", "one byte after SEND", base + b"\0"),
    ]
    return out


def set_crc_fixed(data: bytes, ctype: bytes, at: int, new: bytes) -> bytes:
    p = payload_of(data, ctype)
    return replace_payload(data, ctype, p[:at] + new + p[at + len(new):], fix_index=False)


def swap(data: bytes, a: bytes, b: bytes) -> bytes:
    _, oa, na = find(data, a)
    _, ob, nb = find(data, b)
    ca, cb = data[oa:oa + 12 + na], data[ob:ob + 12 + nb]
    assert oa + 12 + na == ob
    return reindex(data[:oa] + cb + ca + data[ob + 12 + nb:])


def fblk_qmax(base: bytes) -> bytes:
    p = payload_of(base, layout.FBLK)
    first, n, _, c = layout.FBLK_HEAD.unpack_from(p)
    a = stretchskin.open(base)
    b = a.rig.bone_count
    widths = [4] + [0] * (c - 1)
    value = (1 << 28) + 1
    raw = np.array([value << 1], dtype="<u4").repeat(b * n).tobytes()
    return replace_payload(base, layout.FBLK, layout.FBLK_HEAD.pack(first, n, 0, c) + bytes(widths) + zstd(raw))


def edit_fblk_frame(data: bytes, fn, nth: int = 0) -> bytes:
    """The FBLK's zstd frame replaced by ``fn(frame, raw)`` (``raw`` its content), CRC recomputed."""
    p = payload_of(data, layout.FBLK, nth)
    at = layout.FBLK_HEAD.size + p[9]
    frame = p[at:]
    return replace_payload(data, layout.FBLK, p[:at] + fn(frame, zstandard.ZstdDecompressor().decompress(frame)), nth)


def zstd_invalid(base: bytes):
    """Faults of the zstd frames of spec section 1 (1.2), on the minimal vector."""
    skin = payload_of(base, layout.SKIN)
    return [
        ("fblk-zstd-checksum-damage", "CORRUPT", "FBLK zstd frame: one byte of its blocks changed so that it "
         "still decompresses (to other values) when its checksum is ignored; CRC recomputed: only the zstd "
         "checksum catches it", edit_fblk_frame(base, lambda f, raw: damage_under_checksum(f))),
        ("skin-zstd-checksum-damage", "CORRUPT", "SKIN zstd frame: one byte of its blocks changed so that it "
         "still decompresses (to other weights) when its checksum is ignored; CRC recomputed",
         replace_payload(base, layout.SKIN, skin[:4] + damage_under_checksum(skin[4:]))),
        ("fblk-zstd-checksum-flipped", "CORRUPT", "FBLK zstd frame: one bit of its 4 checksum bytes flipped "
         "(CRC recomputed)", edit_fblk_frame(base, lambda f, raw: f[:-1] + bytes([f[-1] ^ 0x01]))),
        ("fblk-zstd-no-checksum", "CORRUPT", "a 1.2 file whose FBLK zstd frame has no content checksum",
         edit_fblk_frame(base, lambda f, raw: zstd_frame(raw, checksum=False))),
        ("fblk-zstd-window", "LIMIT", "FBLK zstd frame header declares Window_Size 2^24 (not single-segment)",
         edit_fblk_frame(base, lambda f, raw: zstd_frame(raw, window_log=24))),
        ("fblk-zstd-dictionary", "CORRUPT", "FBLK zstd frame header names Dictionary_ID 1",
         edit_fblk_frame(base, lambda f, raw: zstd_frame(raw, dict_id=1))),
        ("fblk-zstd-reserved", "CORRUPT", "FBLK zstd frame header has the reserved bit of its "
         "Frame_Header_Descriptor set", edit_fblk_frame(base, lambda f, raw: zstd_frame(raw, reserved=True))),
    ]


#: an extension value of the reserved type code -66 with no data (ext 8), which msgpack-python's
#: ExtType cannot write
EXT_NEGATIVE = b"\xc7\x00\xbe"


def meta_invalid(base: bytes):
    """Map keys of types spec section 4 forbids, at depth 2, and malformed timestamps."""
    out = [(f"meta-key-{name}", "CORRUPT", f"META: a nested map (under an unknown key) has a {name} key",
            edit_meta(base, extra={key: 1})) for name, key in
           (("float", 1.5), ("bool", True), ("bin", b"k"), ("ext", msgpack.ExtType(5, b"x")), ("array", (1, 2)))]
    return out + [
        ("meta-timestamp-8-nanoseconds", "CORRUPT", "META: a timestamp of 8 bytes with nanoseconds 10^9",
         meta_with_raw(base, "created", timestamp(8, 5, 10 ** 9))),
        ("meta-timestamp-12-nanoseconds", "CORRUPT", "META: a timestamp of 12 bytes with nanoseconds 10^9",
         meta_with_raw(base, "created", timestamp(12, 5, 10 ** 9))),
        ("meta-timestamp-length", "CORRUPT", "META: a timestamp extension of 5 bytes",
         meta_with_raw(base, "created", timestamp(5, 0))),
        ("meta-key-ext-negative", "CORRUPT", "META: a nested map (under an unknown key) has a key that is an "
         "extension of the reserved type code -66", meta_with_raw(base, "extra", b"\x81" + EXT_NEGATIVE + b"\x01")),
    ]


def meta_valid(base: bytes, two: bytes):
    """(name, bytes, description) of the valid META vectors."""
    stamps = b"\x93" + timestamp(4, 1 << 31) + timestamp(8, (1 << 34) - 1, 999_999_999) + timestamp(12, -5, 1)
    return [
        ("meta-nested-keys", edit_meta(base, encoder={1: "one", -2: "minus two", None: "nil", "s": {3: [None]}}),
         "META: integer and nil keys in nested maps (under encoder)"),
        ("meta-proto", edit_meta(base, **{"__proto__": {"polluted": True}}), "META: an unknown key __proto__"),
        ("meta-times-2p53", edit_meta(two, dt=KeyError, t0=KeyError, times=[1 << 53, (1 << 53) + 1]),
         "META: times [2^53, 2^53 + 1] as two integers: strictly increasing compared exactly (equal in float64)"),
        ("meta-timestamps", meta_with_raw(base, "created", stamps),
         "META: timestamps of 4, 8 (nanoseconds 999,999,999) and 12 bytes (negative seconds) under an unknown key"),
        ("meta-extensions", meta_with_raw(base, "extra", b"\x93" + EXT_NEGATIVE + b"\xd4\x80\x00" + b"\xc7\x03\x05abc"),
         "META: extension values of the reserved type codes -66 (ext 8, no data) and -128 (fixext 1) and of "
         "type 5, under an unknown key: values like any other"),
    ]


def fblk_garbage(base: bytes) -> bytes:
    p = bytearray(payload_of(base, layout.FBLK))
    c = p[9]
    start = 10 + c + 6            # past the zstd frame header
    for i in range(start, len(p)):
        p[i] ^= 0x5A
    return replace_payload(base, layout.FBLK, bytes(p))


# --------------------------------------------------------------------------------------------
# particle groups (spec section 16)


def groups_inputs(surface_record: bool = True):
    """The residual-split rig and frames as the surface (Sibernetic particle ids), with groups:
    40 interior particles, 30 liquid ones (a looser bound) and 50 boundary particles (static),
    real Sibernetic data; or, without ``surface_record``, only the liquid group."""
    from stretchskin.encoder import groups as grp
    from stretchskin.ingest import GroupSource, open_input
    d = np.load(SHARED / "sibernetic" / "worm-alone-halfres.npz")
    rig, motion, x, bound, options = residual_inputs()["residual-split"]
    surface_ids = np.concatenate([d["particle_ids"], [99999]])
    types = d["all_particle_types"]
    interior = np.setdiff1d(np.arange(2290), d["particle_ids"])[::20][:40]
    raw = open_input(SHARED / "sibernetic" / "raw-sample")
    boundary = raw.groups[2]
    sources = [GroupSource("liquid", "carried", 2290 + np.arange(30), lambda a, b: d["liquid_positions"][a:b, :30])]
    if surface_record:
        sources = [GroupSource("interior", "interior", interior, lambda a, b: d["all_positions"][a:b][:, interior],
                               types[interior])] + sources + [
            GroupSource("boundary", "static", boundary.ids[:50], lambda a, b: boundary.reader(a, b)[:, :50],
                        boundary.attribute[:50])]
    bounds = {"interior": bound, "liquid": 2 * bound, "boundary": bound}
    encoded = []
    if surface_record:
        encoded.append(grp.EncodedGroup("cuticle", layout.KIND_SURFACE, 0, rig.vertex_count, bound,
                                        grp.surface_payload("cuticle", rig.vertex_count, bound,
                                                            np.concatenate([d["particle_types"], [2.3]])), None, None))
    for s in sources:
        encoded.append(grp.encode_group(s, len(encoded), rig, bounds[s.name]))
    moving = [s.frames(0, motion.frame_count) for s, e in zip(sources, encoded[len(encoded) - len(sources):])
              if e.moving]
    return rig, motion, x, bound, options, surface_ids, encoded, moving


def groups_vector(surface_record: bool = True) -> bytes:
    from stretchskin.encoder.writer import ArchiveWriter, _plan
    rig, motion, x, bound, options, surface_ids, encoded, moving = groups_inputs(surface_record)
    steps, bits, has_scale = _plan(rig, motion, dict(max_error=options["max_error"]))
    meta = {"producer": "make_vectors groups", "unit": "sibernetic", "source_ids": surface_ids.tolist()}
    w = ArchiveWriter(rig, steps, has_scale=has_scale, metadata=meta, block_frames=options["block_frames"],
                      bind_bits=bits, max_error=bound, groups=encoded)
    w.add(motion, positions=x, groups=moving)
    return w.finish()


def group_sidecars(data: bytes, frames: list[int]) -> tuple[bytes, bytes]:
    """NAME.groups.json (every group's name, kind, count, bound, ids, attribute; the surface
    first) and NAME.groups.f32 (the listed frames of every group after the surface, each
    [G, 3], float64 results rounded to float32: the prediction of spec 16.3 plus Step q)."""
    import json
    from stretchskin.decode.groups import parse_pblk
    a = stretchskin.open(data)
    desc = [{"name": g.name, "kind": g.kind, "count": g.count, "max_error": g.max_error, "ids": g.ids.tolist(),
             "attribute": None if g.attribute is None else [float(v) for v in g.attribute]} for g in a.groups]
    out = []
    for f in frames:
        m = a.bone_matrices(f, f + 1)
        i = a.header.block_of(f)
        k = f - int(a.header.first_frames[i])
        for g in a.groups[1:]:
            if not g.moving:
                out.append(g.positions.astype("<f4"))
                continue
            p = positions_exact(g.positions, g.weights[0], g.weights[1], m)[0]
            ref = a._table.group_blocks[i][a._moving[g.index]]
            step, q = parse_pblk(bytes(a._src.read(ref.payload_offset, ref.length)), ref.payload_offset, g,
                                 int(a.header.first_frames[i]), int(a.header.block_frames[i]), layout.HARD_LIMITS,
                                 a.version[1])
            out.append((p + step * q[k].T).astype("<f4"))
    return (json.dumps({"groups": desc}, indent=1) + "\n").encode(), b"".join(o.tobytes() for o in out)


def pgrp_edit(data: bytes, nth: int, fn) -> bytes:
    p = bytearray(payload_of(data, layout.PGRP, nth))
    fn(p)
    return replace_payload(data, layout.PGRP, bytes(p), nth)


def pgrp_fields(p: bytes):
    """[(offset of the Size, Size)] of the four fields of a PGRP payload."""
    at, out = layout.PGRP_HEAD.size + p[1], []
    for _ in range(4):
        (size,) = layout.FIELD_SIZE.unpack_from(p, at)
        out.append((at, size))
        at += 4 + size
    return out


def pgrp_with_field(data: bytes, nth: int, field_no: int, new: bytes) -> bytes:
    p = payload_of(data, layout.PGRP, nth)
    at, size = pgrp_fields(p)[field_no]
    return replace_payload(data, layout.PGRP, p[:at] + layout.FIELD_SIZE.pack(len(new)) + new + p[at + 4 + size:],
                           nth)


def pgrp_with_name(data: bytes, nth: int, name: bytes) -> bytes:
    p = payload_of(data, layout.PGRP, nth)
    h = layout.PGRP_HEAD.size
    return replace_payload(data, layout.PGRP, p[:1] + bytes([len(name)]) + p[2:h] + name + p[h + p[1]:], nth)


def move_chunk(data: bytes, ctype: bytes, nth: int, before: bytes) -> bytes:
    """The ``nth`` chunk of ``ctype`` moved to just before the (first) chunk ``before``."""
    _, off, n = find(data, ctype, nth)
    moved = data[off:off + 12 + n]
    rest = data[:off] + data[off + 12 + n:]
    _, at, _ = find(rest, before)
    return reindex(rest[:at] + moved + rest[at:])


def groups_invalid(base: bytes, implied: bytes):
    """Faults of the particle groups, one each, on the groups vector (PGRP 0 cuticle, 1 interior,
    2 liquid, 3 boundary; 2 blocks, each FBLK RBLK PBLK PBLK) and on groups-implied-surface."""
    z = zstd_compressor()
    ids1 = stretchskin.open(base).groups[1].ids.copy()
    out = [
        ("pgrp-without-rsdl", "CHUNK_ORDER", "the RSDL chunk removed: a PGRP in a file without a residual layer",
         remove_chunk(base, layout.RSDL)),
        ("pgrp-after-fblk", "CHUNK_ORDER", "the boundary's PGRP moved after the blocks, before SEND",
         move_chunk(base, layout.PGRP, 3, layout.SEND)),
        ("pblk-missing", "CHUNK_ORDER", "block 0's first PBLK removed (one PBLK fewer than moving groups)",
         reindex(remove_chunk(base, layout.PBLK))),
        ("pblk-ancillary-between", "CHUNK_ORDER", "an ancillary chunk between block 0's RBLK and its first PBLK",
         insert_chunk(base, layout.PBLK, b"teXt", b"not here")),
        ("pgrp-kind-count", "CHUNK_ORDER", "the interior group made a valid static one (Kind 3, its Weights "
         "removed): the blocks then hold one PBLK more than the moving groups",
         pgrp_edit(pgrp_with_field(base, 1, 3, b""), 1, lambda p: p.__setitem__(0, 3))),
        ("pgrp-kind-reserved", "RESERVED", "the boundary group's Kind set to 9",
         pgrp_edit(base, 3, lambda p: p.__setitem__(0, 9))),
        ("pgrp-reserved", "RESERVED", "a PGRP Reserved byte set",
         pgrp_edit(base, 3, lambda p: p.__setitem__(2, 1))),
        ("pgrp-name-size-0", "CORRUPT", "Name_Size 0", pgrp_with_name(base, 3, b"")),
        ("pgrp-name-control", "CORRUPT", "a group name with a tab", pgrp_with_name(base, 3, b"box\tes")),
        ("pgrp-name-utf8", "CORRUPT", "a group name that is not UTF-8", pgrp_with_name(base, 3, b"box\xff")),
        ("pgrp-name-duplicate", "CORRUPT", "the boundary group named interior", pgrp_with_name(base, 3, b"interior")),
        ("pgrp-name-surface", "CORRUPT", "a file without a Kind 0 PGRP whose group is named surface",
         pgrp_with_name(implied, 0, b"surface")),
        ("pgrp-count-zero", "CORRUPT", "the boundary group's Count 0",
         pgrp_edit(base, 3, lambda p: struct.pack_into("<I", p, 4, 0))),
        ("pgrp-count-limit", "LIMIT", "the boundary group's Count 2^24 + 1",
         pgrp_edit(base, 3, lambda p: struct.pack_into("<I", p, 4, (1 << 24) + 1))),
        ("pgrp-surface-count", "CORRUPT", "the surface group's Count N + 1",
         pgrp_edit(base, 0, lambda p: struct.pack_into("<I", p, 4, struct.unpack_from("<I", p, 4)[0] + 1))),
        ("pgrp-surface-max-error", "CORRUPT", "the surface group's Max_Error differs from RSDL's",
         pgrp_edit(base, 0, lambda p: struct.pack_into("<d", p, 8, 1.25))),
        ("pgrp-surface-second", "CORRUPT", "a second Kind 0 PGRP (named skin, otherwise valid) after the interior "
         "group's", insert_after(base, layout.PGRP, 1, chunk(layout.PGRP, surface_record(base, "skin")))),
        ("pgrp-max-error-nan", "CORRUPT", "the liquid group's Max_Error NaN",
         pgrp_edit(base, 2, lambda p: struct.pack_into("<d", p, 8, float("nan")))),
        ("pgrp-field-overrun", "CORRUPT", "the boundary group's Ids Size one byte beyond the payload",
         pgrp_edit(base, 3, lambda p: struct.pack_into("<I", p, pgrp_fields(p)[0][0], len(p)))),
        ("pgrp-trailing", "CORRUPT", "one byte after the boundary group's Weights field",
         replace_payload(base, layout.PGRP, payload_of(base, layout.PGRP, 3) + b"\0", 3)),
        ("pgrp-ids-duplicate", "CORRUPT", "an interior particle with the id of a surface particle",
         pgrp_with_field(base, 1, 0, z.compress(id_differences(np.concatenate([[0], ids1[1:]]))))),
        ("pgrp-ids-size", "CORRUPT", "the interior group's Ids decompress to 4 bytes fewer than 4 Count",
         pgrp_with_field(base, 1, 0, z.compress(id_differences(ids1[:-1])))),
        ("pgrp-attribute-nan", "CORRUPT", "a NaN in the boundary group's Attribute",
         pgrp_with_field(base, 3, 1, z.compress(np.concatenate([[np.nan], np.ones(49)]).astype("<f4").tobytes()))),
        ("pgrp-surface-ids", "CORRUPT", "a surface group with an Ids field",
         pgrp_with_field(base, 0, 0, z.compress(bytes(4 * 1422)))),
        ("pgrp-static-weights", "CORRUPT", "a static group with a Weights field",
         pgrp_with_field(base, 3, 3, pgrp_fields_data(base, 1, 3))),
        ("pgrp-positions-frames", "CORRUPT", "the boundary group's Positions declare Block_Frames 2",
         pgrp_edit(base, 3, lambda p: struct.pack_into("<I", p, pgrp_fields(p)[2][0] + 8, 2))),
        ("pgrp-positions-magnitude", "CORRUPT", "the interior group's Max_Error and Positions Step 2^47: "
         "coordinates beyond 2^48", pgrp_edit(base, 1, lambda p: (struct.pack_into("<d", p, 8, 2.0 ** 47),
                                                                 struct.pack_into("<d", p, pgrp_fields(p)[2][0] + 12,
                                                                                  2.0 ** 47)))),
        ("pgrp-weights-bone", "CORRUPT", "an interior particle's weight names bone B",
         pgrp_with_field(base, 1, 3, skin_with_bone(pgrp_fields_data(base, 1, 3), 3))),
        ("pblk-group", "CORRUPT", "block 0's first PBLK names group 2",
         replace_payload(base, layout.PBLK, struct.pack("<I", 2) + payload_of(base, layout.PBLK)[4:])),
        ("pblk-step", "CORRUPT", "block 1's liquid PBLK Step above 2 Max_Error",
         replace_payload(base, layout.PBLK, (lambda p: p[:12] + struct.pack("<d", 6.5) + p[20:])(
             payload_of(base, layout.PBLK, 3)), 3)),
        ("pblk-frames", "CORRUPT", "block 1's interior PBLK declares First_Frame 0",
         replace_payload(base, layout.PBLK, (lambda p: p[:4] + struct.pack("<I", 0) + p[8:])(
             payload_of(base, layout.PBLK, 2)), 2)),
        ("crc-PGRP", "CHECKSUM", "one bit of the interior group's PGRP CRC flipped", flip_crc_nth(base, layout.PGRP, 1)),
        ("crc-PBLK", "CHECKSUM", "one bit of block 1's last PBLK CRC flipped", flip_crc_nth(base, layout.PBLK, 3)),
        ("pgrp-256", "LIMIT", "256 PGRP chunks (253 one-particle static groups added)", many_groups(base, 253)),
        ("pgrp-surface-id-range", "CORRUPT", "META's source id of the surface's last vertex 2^32 (a file with "
         "particle groups has u32 ids)", edit_meta(base, source_ids=meta_ids(base)[:-1] + [1 << 32])),
    ]
    return out


def id_differences(ids) -> bytes:
    from stretchskin.encoder.groups import id_differences as diff
    return diff(ids)


def surface_record(data: bytes, name: str) -> bytes:
    from stretchskin.encoder import groups as grp
    a = stretchskin.open(data)
    return grp.surface_payload(name, a.rig.vertex_count, a.max_error, None)


def insert_after(data: bytes, ctype: bytes, nth: int, raw: bytes) -> bytes:
    _, off, n = find(data, ctype, nth)
    return reindex(data[:off + 12 + n] + raw + data[off + 12 + n:])


def meta_ids(data: bytes) -> list:
    return msgpack.unpackb(payload_of(data, layout.META), raw=False)["source_ids"]


def pgrp_fields_data(data: bytes, nth: int, field_no: int) -> bytes:
    p = payload_of(data, layout.PGRP, nth)
    at, size = pgrp_fields(p)[field_no]
    return p[at + 4:at + 4 + size]


def skin_with_bone(skin: bytes, bone: int) -> bytes:
    """A SKIN payload whose first index is ``bone``."""
    raw = bytearray(zstandard.ZstdDecompressor().decompress(skin[4:]))
    raw[0] = bone
    return skin[:4] + zstd_compressor().compress(bytes(raw))


def flip_crc_nth(data: bytes, ctype: bytes, nth: int) -> bytes:
    _, off, n = find(data, ctype, nth)
    at = off + 8 + n
    return data[:at] + bytes([data[at] ^ 1]) + data[at + 1:]


def many_groups(base: bytes, extra: int) -> bytes:
    """``base`` with ``extra`` one-particle static groups after its last PGRP."""
    from stretchskin.encoder import groups as grp
    from stretchskin.ingest import GroupSource
    a = stretchskin.open(base)
    chunks = b"".join(chunk(layout.PGRP, grp.encode_group(
        GroupSource(f"g{i}", "static", [100000 + i], lambda a_, b_: np.zeros((b_ - a_, 1, 3), np.float32)),
        len(a.groups) + i, a.rig, 1.0).payload) for i in range(extra))
    _, at, _ = find(base, layout.FBLK)
    return reindex(base[:at] + chunks + base[at:])


# --------------------------------------------------------------------------------------------


def exact_frames(data: bytes, frames: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The reference decoder's float64 result of ``frames``: the skin (spec 10), plus ``Step q``
    of the residual layer in float64 when the file has one (spec 15); and each frame's float32
    tolerance ``tau_f = 1e-5 D + 1e-6 (X_f + T_f)`` (spec 10)."""
    a = stretchskin.open(data)
    m = np.concatenate([a.bone_matrices(f, f + 1) for f in frames])
    p = positions_exact(a.rig.vertices, a.rig.weight_indices, a.rig.weight_values, m)
    if a.has_residual:
        sigma = a.bind_pose.storage_order
        for k, f in enumerate(frames):
            i = a.header.block_of(f)
            step, q = a._block_residual(i)
            p[k][sigma] += step * q[f - int(a.header.first_frames[i])].T        # q: [n, 3, N]
    rest = a.rig.vertices.astype(np.float64)
    d = float(np.linalg.norm(rest.max(0) - rest.min(0)))
    x = np.abs(p).reshape(len(frames), -1).max(1)
    t = np.abs(m[..., 3]).reshape(len(frames), -1).max(1)            # the columns t_j - A_j p_j
    return p, 1e-5 * d + 1e-6 * (x + t)


def build():
    """{relative path: bytes} and the manifest rows."""
    files, rows = {}, []
    minimal_b = minimal()
    res_in = residual_inputs()
    valid = [
        ("minimal", minimal_b, "all", "1 bone, 1 frame, 1 triangle, with scale"),
        ("worm-100", worm_100(), "0,1,31,32,33,63,64,95,96,99",
         "OpenWorm worm rig (5,695 vertices, 30 bones, 2 influences), 100 frames of its real rotation stream, "
         "no scale, 4 blocks"),
        ("worm-scaled", worm_scaled(), "0,4,5,9,10,14,15,19,20,23", "OpenWorm rig, 24 frames with scale, explicit frame times, "
         "16-bit weights, 5 blocks"),
        ("sibernetic-split", sibernetic_split(), "all", "Sibernetic cuticle: Draco splits 4 vertices; one loose "
         "vertex; 3 root bones; 3 frames in 2 blocks"),
        ("ancillary", insert_chunk(minimal_b, layout.SEND, b"teXt", b"an ancillary chunk a decoder skips"),
         "all", "minimal with an unknown ancillary chunk"),
        ("minor-version", set_bytes(minimal_b, 9, b"\x07"), "all", "minimal with Version_Minor 7"),
        ("residual-split", residual_vector("residual-split", res_in), "all", "1.1 residual layer, bound 1.5 (about 1e-2 of the diagonal): "
         "the Sibernetic cuticle rig (split and loose vertices) with the first 3 real Sibernetic frames, "
         "no scale, 2 blocks"),
        ("residual-scaled", residual_vector("residual-scaled", res_in), "0,3,4,7,8,9", "1.1 residual layer, bound 0.03 (about 1e-4 of the "
         "diagonal): OpenWorm rig with scale, 10 frames in 3 blocks, a bulge the skin cannot follow"),
        ("residual-outlier", residual_vector("residual-outlier", res_in), "0,2,3,5,6,8", "1.1 residual layer, bound 0.003 (about 1e-5 of "
         "the diagonal): OpenWorm rig, no scale, 9 frames in 3 blocks, one particle 40 units off the skin"),
        ("residual-packed", packed_vector(residual_vector("residual-scaled", res_in)), "0,3,4,7,8,9",
         "1.4 packed residual planes: residual-scaled with Packing (1, 2, 4), (4, 0, 2) and (2, 1, 2) in its 3 "
         "blocks, escapes of 1 to 4 bytes, and in the last block a plane whose escapes hold no bytes (Width 0)"),
        ("residual-unpacked", repacked(residual_vector("residual-outlier", res_in), [(0, 0, 0)] * 3,
                                       layout.VERSION_MINOR), "0,2,3,5,6,8",
         "1.2 byte planes only: residual-outlier with every plane as byte planes (4-byte values)"),
        ("bind-sequential", bind_with(minimal_b, np.arange(3), sequential=True), "all", "minimal with its bind pose "
         "coded by Draco's sequential mesh coder (one attributes decoder for both attributes)"),
        ("large-translation", large_translation(), "all", "the tolerance reproducer: 4 vertices about 4e3 from the "
         "origin turned half round by 2 bones with pivots at +-9e4 (matrix columns t_j - A_j p_j of 1.8e5: "
         "T_f >> X_f), 3 frames"),
    ]
    valid += [(name, data, "all", desc) for name, data, desc in meta_valid(minimal_b, two_frames())]
    groups_b, implied_b = groups_vector(), groups_vector(surface_record=False)
    valid += [("groups", groups_b, "all", "1.3 particle groups: the residual-split surface (named cuticle, with "
               "Sibernetic type codes and ids) plus 40 interior particles, 30 liquid particles (bound 3.0, no "
               "attribute) and 50 static boundary particles, real Sibernetic data, 3 frames in 2 blocks"),
              ("groups-implied-surface", implied_b, "all", "1.3 particle groups without a Kind 0 PGRP: the surface "
               "is named surface; one carried group (30 liquid particles)")]
    for name, data, frames, desc in valid:
        a = stretchskin.open(data)
        flist = list(range(a.frame_count)) if frames == "all" else [int(x) for x in frames.split(",")]
        files[f"valid/{name}.ssk"] = data
        exact, tau = exact_frames(data, flist)
        files[f"valid/{name}.expected.f32"] = exact.astype("<f4").tobytes()
        if a._table.groups:                # a file with PGRP chunks (spec 16)
            files[f"valid/{name}.groups.json"], files[f"valid/{name}.groups.f32"] = group_sidecars(data, flist)
        rows.append((f"valid/{name}.ssk", "ok", 0, "-", ",".join(map(str, flist)), ",".join(map(repr, tau.tolist())),
                     hashlib.sha256(data).hexdigest(), desc))
    multi = dict((n, d) for n, d, _, _ in valid)["sibernetic-split"]
    residual = dict((n, d) for n, d, _, _ in valid)["residual-split"]
    residual = repacked(residual, [(0, 0, 0)] * stretchskin.open(residual).header.block_count, layout.VERSION_MINOR)
    packed = dict((n, d) for n, d, _, _ in valid)["residual-packed"]
    invalid = (invalid_vectors(minimal_b, multi) + residual_invalid(residual) + packed_invalid(packed)
               + zstd_invalid(minimal_b)
               + draco_versions(minimal_b) + groups_invalid(groups_b, implied_b))
    for name, code, desc, data in invalid + meta_invalid(minimal_b):
        files[f"invalid/{name}.ssk"] = data
        rows.append((f"invalid/{name}.ssk", "error", CODES[code], code, "-", "-", hashlib.sha256(data).hexdigest(), desc))
    header = "path\texpect\tcode\terror\tframes\ttau\tsha256\tdescription\n"
    files["manifest.tsv"] = (header + "".join("\t".join(map(str, r)) + "\n" for r in rows)).encode()
    return files


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--update", action="store_true", help="write the vectors")
    g.add_argument("--check", action="store_true", help="compare with the files on disk")
    args = ap.parse_args(argv)
    files = build()
    if args.check:
        bad = [p for p, d in files.items() if not (VECTORS / p).exists() or (VECTORS / p).read_bytes() != d]
        for p in bad:
            print(f"differs: tests/vectors/{p}")
        return 1 if bad else 0
    for sub in ("valid", "invalid"):
        (VECTORS / sub).mkdir(parents=True, exist_ok=True)
        for old in (VECTORS / sub).iterdir():
            if f"{sub}/{old.name}" not in files:
                old.unlink()
    for p, d in files.items():
        (VECTORS / p).write_bytes(d)
    print(f"wrote {len(files)} files to {VECTORS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
