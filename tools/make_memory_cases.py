"""Write legal archives whose blocks are too large to decode whole, for benchmarks/decode_memory.py.

    python tools/make_memory_cases.py OUTDIR

Writes OUTDIR/NAME.ssk, NAME.expected.f32 (the positions of one frame, float32 [N, 3], computed
here from the known content, not by a decoder) and OUTDIR/cases.json ({name: {"file", "frame",
"tau", "description"}}, ``tau`` the tolerance tau_f of spec section 10 for that frame):

- ``fblk-1gib``: one FBLK block of 4096 bones x 65536 frames whose translation-x plane has
  width 4 (2^30 decompressed bytes), the other planes width 0; Predictor 1 and a few nonzero
  residuals, so a vertex bound to bone 7, 2048 or 4095 moves;
- ``rblk-1gib``: 16384 vertices x 16384 frames in one block, an RBLK whose x plane has width 4
  (2^30 bytes), Predictor 1 and Spatial 1, a few nonzero residuals (each carried to every later
  vertex and frame by the two running sums);
- ``frames-2e28``: F = 2^28 frames (``dt``) in 4096 blocks of 65536, every plane width 0;
- ``ancillary-512mib``: one frame and a 512 MiB ancillary chunk before SEND (the only large file).

The bytes are put together here from the payload helpers (spec sections 2-9, 15): Version_Minor
2, every zstd frame with its content size and checksum, written by the archive writer's zstd
settings (level 19: windows of at most 2^23 bytes). The large zstd frames are compressed as a
stream, so this takes about 2^30 bytes of zstd work per large case and little memory.
"""
from __future__ import annotations

import argparse
import json
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import msgpack
import numpy as np

from stretchskin.container import layout
from stretchskin.container.chunks import assemble, zstd_compressor
from stretchskin.encoder.bindpose import encode_bind_pose
from stretchskin.encoder.payloads import bone_payload, rsdl_payload, skin_payload
from stretchskin.model import Rig

ROW_BYTES = 1 << 20                     # bytes handed to the compressor at a time
TRANSLATION_STEP = 0.01
ROTATION_STEP = 1e-3
ANCILLARY = b"zpad"                     # an ancillary type (lower-case first letter, spec section 3)


@dataclass(frozen=True)
class Case:
    name: str
    data: bytes                         # the file, or all of it but the bytes `tail` writes
    rest: np.ndarray                    # float32 [N, 3]: the decoded rest positions
    frame: int
    expected: np.ndarray                # float64 [N, 3] positions of `frame`
    translations: float                 # T_f: the largest |t_j - A_j p_j| of `frame`
    description: str
    tail: tuple = ()                    # (offset in data, chunk type, payload length): a zero payload spliced in


def zstd_frame(size: int, pieces) -> bytes:
    """One zstd frame of ``size`` bytes from the byte strings ``pieces``, compressed as a stream."""
    co = zstd_compressor().compressobj(size=size)
    out, total = [], 0
    for piece in pieces:
        total += len(piece)
        out.append(co.compress(piece))
    out.append(co.flush())
    if total != size:
        raise AssertionError(f"{total} bytes given for a frame of {size}")
    return b"".join(out)


def sparse_rows(rows: int, row_bytes: int, dtype: str, values: dict[tuple[int, int], int]):
    """``rows`` rows of ``row_bytes`` bytes of little-endian ``dtype`` zeros, with ``values``
    {(row, element): value} set, several rows a piece."""
    per = max(1, ROW_BYTES // row_bytes)
    width = np.dtype(dtype).itemsize
    for r0 in range(0, rows, per):
        block = np.zeros((min(per, rows - r0), row_bytes // width), dtype=dtype)
        for (r, e), v in values.items():
            if r0 <= r < r0 + len(block):
                block[r - r0, e] = v
        yield block.tobytes()


def zigzag(x: int) -> int:
    return (x << 1) ^ (x >> 63) if x >= 0 else ((-x) << 1) - 1


def meta(rig: Rig, frame_count: int, dt: float) -> bytes:
    """META (spec 4) with ``dt``, written here: the encoder's helper takes every frame time."""
    return msgpack.packb({"bone_count": rig.bone_count, "dt": dt, "face_count": rig.face_count,
                          "frame_count": frame_count, "producer": "make_memory_cases", "t0": 0.0,
                          "vertex_count": rig.vertex_count}, use_bin_type=True)


def rig_of(vertices, faces, bones: int, bone_of_vertex) -> tuple[Rig, object]:
    """A rig of root bones at the origin, each vertex bound to one bone; and its bind pose
    (the decoded rest positions and storage order of its BIND payload)."""
    bind = encode_bind_pose(np.asarray(vertices, np.float32), np.asarray(faces), 14)
    rig = Rig(vertices=bind.vertices, faces=faces, parents=[-1] * bones, pivots=np.zeros((bones, 3)),
              orientations=np.tile([1.0, 0, 0, 0], (bones, 1)), weight_indices=np.asarray(bone_of_vertex)[:, None],
              weight_values=np.ones((len(bind.vertices), 1)))
    return rig, bind


def before_strm(rig: Rig, bind, frame_count: int, dt: float) -> list[tuple[bytes, bytes]]:
    return [(layout.META, meta(rig, frame_count, dt)), (layout.BIND, bind.payload), (layout.BONE, bone_payload(rig)),
            (layout.SKIN, skin_payload(rig, bind.storage_order, 1))]


def strm_head(frame_count: int, block_count: int) -> bytes:
    return layout.STRM_HEAD.pack(frame_count, block_count, layout.SCALE_NONE, b"\0\0\0", ROTATION_STEP,
                                 TRANSLATION_STEP, 0.0)


def fblk(first: int, frames: int, predictor: int, widths, data: bytes) -> bytes:
    return layout.FBLK_HEAD.pack(first, frames, predictor, len(widths)) + bytes(widths) + data


def triangle(bones: tuple[int, int, int]):
    return rig_of([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], max(bones) + 1, list(bones))


def fblk_case(bones: int = 4096, frames: int = 65536) -> Case:
    """Plane 3 (translation x) of width 4, Predictor 1: x = 5 at frame 3 of bone 7, -3 at frame
    ``frames - 5536`` of the last bone, 2 at frame 0 and 1 at the last frame of the middle bone."""
    marked = (7, bones - 1, bones // 2)
    rig, bind = triangle(marked)
    late = frames - 5536 if frames > 5536 else frames // 2
    x = {(7, 3): 5, (bones - 1, late): -3, (bones // 2, 0): 2, (bones // 2, frames - 1): 1}
    widths = [0, 0, 0, 4, 0, 0]
    data = zstd_frame(4 * bones * frames, sparse_rows(bones, 4 * frames, "<u4",
                                                      {k: zigzag(v) for k, v in x.items()}))
    frame = late + 1
    q = {j: sum(v for (b, f), v in x.items() if b == j and f <= frame) for j in marked}
    expected = bind.vertices.astype(np.float64).copy()
    for i, j in enumerate(marked):
        expected[i, 0] += TRANSLATION_STEP * q[j]
    archive = assemble(before_strm(rig, bind, frames, 1.0 / 30), strm_head(frames, 1),
                       [(0, frames, fblk(0, frames, layout.PREDICTOR_PREVIOUS, widths, data))])
    return Case("fblk-1gib" if bones * frames == 1 << 28 else f"fblk-{bones}x{frames}", archive, bind.vertices,
                frame, expected,
                TRANSLATION_STEP * max(abs(v) for v in q.values()),
                f"one FBLK block of {bones} bones x {frames} frames, translation-x plane width 4 "
                f"({4 * bones * frames} decompressed bytes), Predictor 1")


def grid(side: int):
    """A square grid mesh of ``side`` x ``side`` vertices, two triangles a cell."""
    u, v = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    vertices = np.stack([u.ravel(), v.ravel(), np.zeros(side * side)], 1) / (side - 1)
    i = (u[:-1, :-1] * side + v[:-1, :-1]).ravel()
    faces = np.concatenate([np.stack([i, i + side, i + 1], 1), np.stack([i + 1, i + side, i + side + 1], 1)])
    return vertices, faces


def rblk_case(side: int = 128, frames: int = 16384) -> Case:
    """Plane 0 (x) of width 4, Predictor 1, Spatial 1, Step 1e-3: residuals 7 at (element 5,
    frame 100), -2 at (element N - 6384 or N / 2, frame frames / 2), 1 at the last element and frame."""
    vertices, faces = grid(side)
    n_vertices = side * side
    rig, bind = rig_of(vertices, faces, 1, np.zeros(side * side, dtype=np.int64))
    step, max_error = 1e-3, 0.5
    mid = n_vertices - 6384 if n_vertices > 6384 else n_vertices // 2
    x = {(5, 100 % frames): 7, (mid, frames // 2): -2, (n_vertices - 1, frames - 1): 1}
    # byte plane k holds byte k of every element e n + f; the values here fit byte 0
    planes = [sparse_rows(n_vertices, frames, "u1", {k: zigzag(v) for k, v in x.items()})] + [
        sparse_rows(n_vertices, frames, "u1", {}) for _ in range(3)]
    data = zstd_frame(4 * n_vertices * frames, (piece for plane in planes for piece in plane))
    rblk = layout.RBLK_HEAD.pack(0, frames, step, layout.PREDICTOR_PREVIOUS, layout.SPATIAL_PREVIOUS,
                                 bytes([4, 0, 0]), b"\0\0\0") + data
    frame = frames // 2 + 1
    q = np.zeros(n_vertices)                                 # q[e] of `frame`: both running sums
    for (e, f), v in x.items():
        if f <= frame:
            q[e:] += v
    expected = bind.vertices.astype(np.float64).copy()
    expected[bind.storage_order, 0] += step * q
    archive = assemble(before_strm(rig, bind, frames, 1.0 / 30), strm_head(frames, 1),
                       [(0, frames, fblk(0, frames, layout.PREDICTOR_NONE, [0] * 6,
                                         zstd_compressor().compress(b"")))],
                       (rsdl_payload(max_error), [rblk]))
    return Case("rblk-1gib" if n_vertices * frames == 1 << 28 else f"rblk-{n_vertices}x{frames}", archive,
                bind.vertices, frame, expected, 0.0, f"{n_vertices} vertices x {frames} frames in one block, an RBLK x plane of width 4 "
                f"({4 * n_vertices * frames} decompressed bytes), Predictor 1, Spatial 1")


def many_frames_case(frames: int = 1 << 28, block: int = 65536) -> Case:
    rig, bind = triangle((0, 0, 0))
    empty = zstd_compressor().compress(b"")
    blocks = [(f, min(block, frames - f), fblk(f, min(block, frames - f), 0, [0] * 6, empty))
              for f in range(0, frames, block)]
    archive = assemble(before_strm(rig, bind, frames, 1e-3), strm_head(frames, len(blocks)), blocks)
    return Case("frames-2e28", archive, bind.vertices, frames - 1, bind.vertices.astype(np.float64), 0.0,
                f"F = {frames} frames (dt) in {len(blocks)} blocks of {block}, every plane width 0")


def ancillary_case(size: int = 512 << 20) -> Case:
    rig, bind = triangle((0, 0, 0))
    archive = assemble(before_strm(rig, bind, 1, 1.0), strm_head(1, 1),
                       [(0, 1, fblk(0, 1, 0, [0] * 6, zstd_compressor().compress(b"")))])
    send = len(archive) - layout.CHUNK_OVERHEAD           # the ancillary chunk goes before SEND
    return Case("ancillary-512mib", archive, bind.vertices, 0, bind.vertices.astype(np.float64), 0.0,
                f"one frame and a {size}-byte ancillary chunk before SEND", (send, ANCILLARY, size))


def write(case: Case, path: Path) -> None:
    """The file; a ``tail`` chunk of zero bytes is written a slice at a time, its CRC computed so."""
    with open(path, "wb") as out:
        if not case.tail:
            out.write(case.data)
            return
        at, ctype, size = case.tail
        out.write(case.data[:at])
        out.write(layout.CHUNK_HEAD.pack(ctype, size))
        crc = layout.crc32(ctype, b"")
        zeros = bytes(ROW_BYTES)
        for left in range(size, 0, -ROW_BYTES):
            piece = zeros[:min(left, ROW_BYTES)]
            crc = zlib.crc32(piece, crc)
            out.write(piece)
        out.write(layout.CHUNK_CRC.pack(crc & 0xFFFFFFFF))
        out.write(case.data[at:])


def frame_tau(case: Case) -> float:
    """tau_f = 1e-5 D + 1e-6 (X_f + T_f) of spec section 10 for the case's frame."""
    d = float(np.linalg.norm(case.rest.max(0) - case.rest.min(0)))
    return 1e-5 * d + 1e-6 * (float(np.abs(case.expected).max()) + case.translations)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("outdir", type=Path)
    ap.add_argument("--only", nargs="*", help="case names to write (default: all)")
    args = ap.parse_args(argv)
    args.outdir.mkdir(parents=True, exist_ok=True)
    makers = {"fblk-1gib": fblk_case, "rblk-1gib": rblk_case, "frames-2e28": many_frames_case,
              "ancillary-512mib": ancillary_case}
    index = {}
    for name, make in makers.items():
        if args.only and name not in args.only:
            continue
        case = make()
        path = args.outdir / f"{name}.ssk"
        write(case, path)
        case.expected.astype("<f4").tofile(args.outdir / f"{name}.expected.f32")
        index[name] = {"file": path.name, "frame": case.frame, "tau": frame_tau(case),
                       "description": case.description}
        print(f"{name}: {path.stat().st_size} bytes, frame {case.frame}")
    (args.outdir / "cases.json").write_text(json.dumps(index, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
