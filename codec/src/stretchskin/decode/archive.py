"""Opening an archive: the reference decoder's public object (spec sections 2-10).

``open_archive`` scans the chunk table, decodes everything before the first block and checks
it; frame blocks are read, CRC-checked and decoded only when a frame in them is asked for. A URL
is read by range (:func:`stretchskin.container.reader.scan_indexed`): the chunks before block 0,
the SEND chunk, then each block when it is first used, located by the STRM block index.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..container import layout
from ..container.reader import (DEFAULT_CACHE_BYTES, ChunkRef, ChunkTable, RangeSource, Source, check_crc, is_url,
                                open_url, read_payload, scan, scan_in_full, scan_indexed)
from ..errors import CorruptError, StretchSkinError
from ..geometry import quat_to_matrix
from ..model import Motion, Rig
from .bindpose import decode_bind_pose
from .bones import parse_bones
from .groups import Group, parse_groups, parse_pblk, stream_pblk
from .meta import frame_times, parse_meta, source_ids
from .motion import affine, reconstruct
from .residual import parse_rblk, parse_rsdl, stream_rblk
from .skin import parse_skin
from .skinning import ResidualPrediction, Skinner
from .stream import parse_block, parse_strm, stream_block

#: Bytes above which a block is decoded in slices (its payload, or what decoding it whole would
#: hold: values, motion, residual integers); below it a block is decoded whole and kept.
STREAM_BYTES = 16 << 20
#: Float64 numbers of motion per bone and frame that the whole-block path keeps: g, t, s, A.
_MOTION_NUMBERS = 4 + 3 + 3 + 9


@dataclass(frozen=True)
class SectionSizes:
    """Bytes per section, chunk overhead included."""

    header: int
    meta: int
    bind: int
    bones: int
    skin: int
    stream_index: int
    blocks: int
    other: int
    total: int
    residual: int = 0      # RSDL and the RBLK chunks (spec section 15)
    groups: int = 0        # the PGRP and PBLK chunks (spec section 16)


class Archive:
    """A decoded stretchskin archive. Use :func:`stretchskin.open`.

    Attributes: ``rig`` (:class:`Rig`), ``metadata`` (dict), ``frame_count``, ``times``,
    ``version`` ((major, minor)), ``chunks`` (chunk table), ``bytes_read`` (so far),
    ``max_error`` (the bound every decoded coordinate meets, spec section 15; None for an archive
    without a residual layer, whose error is what the skin leaves), ``groups`` (the particle
    groups, spec section 16: the surface first, then the others; a file without PGRP chunks has
    the surface alone).
    """

    def __init__(self, src: Source, limits: layout.Limits, verify: bool):
        self._src = src
        self.limits = limits
        if not isinstance(src, RangeSource):
            self._open(scan(src, limits), limits, verify)
            return
        try:
            self._open(scan_indexed(src, limits), limits, verify)
        except StretchSkinError:
            # spec section 3, random-access rule 3: a check before block 0 failed, so the error
            # is the one a decoder of the whole file reports (its steps 1-6 come first)
            self._open(scan_in_full(src, limits), limits, verify)

    def _open(self, table: ChunkTable, limits: layout.Limits, verify: bool):
        src = self._src
        self.version = (layout.VERSION_MAJOR, table.minor)
        self.chunks = table.chunks
        self._table = table
        c = table.critical

        def payload(t):
            return table.payloads[t]

        self.metadata = parse_meta(payload(layout.META), c[layout.META].payload_offset, limits)
        n, m = self.metadata["vertex_count"], self.metadata["face_count"]
        b, f = self.metadata["bone_count"], self.metadata["frame_count"]
        bp = decode_bind_pose(payload(layout.BIND), c[layout.BIND].payload_offset, n, m)
        parents, pivots, ori = parse_bones(payload(layout.BONE), c[layout.BONE].payload_offset, b)
        idx, wq, wmax = parse_skin(payload(layout.SKIN), c[layout.SKIN].payload_offset, n, b, bp.storage_order, limits,
                                    table.minor)
        self.header = parse_strm(payload(layout.STRM), c[layout.STRM].payload_offset, f, limits)
        blocks = table.blocks
        if len(blocks) != self.header.block_count:
            raise CorruptError(f"STRM lists {self.header.block_count} blocks, the file has {len(blocks)} FBLK chunks",
                               offset=c[layout.STRM].payload_offset + 4)
        for i, at in enumerate(table.block_offsets):       # a remote table: checked as each block is used
            if at != self.header.block_offsets[i]:
                raise CorruptError(f"STRM: Block_Offset of block {i} is {self.header.block_offsets[i]}, "
                                   f"the FBLK chunk is at {at}", offset=c[layout.STRM].payload_offset + layout.strm_entry_offset(i))
        self.bind_pose = bp
        self.quantized_weights = wq
        self.weight_max = wmax
        self.rig = Rig(vertices=bp.vertices, faces=bp.faces, parents=parents, pivots=pivots, orientations=ori,
                       weight_indices=idx, weight_values=wq.astype(np.float64) / wmax)
        self._pivots = pivots
        self._orient = quat_to_matrix(ori)
        self.max_error = None
        self._prediction = None
        self._residual_cache: dict = {}              # None (RBLK) or a group index -> (block, Step and q)
        if table.has_residual:
            self.max_error = parse_rsdl(payload(layout.RSDL), c[layout.RSDL].payload_offset)
            self._prediction = ResidualPrediction(bp.vertices, idx, wq.astype(np.float64) / wmax, b, bp.storage_order)
        else:
            self._skinner = Skinner(bp.vertices, idx, wq.astype(np.float64) / wmax, b)
        surface_ids = source_ids(self.metadata)
        surface_ids = np.arange(n, dtype=np.int64) if surface_ids is None else surface_ids
        self.groups: list[Group] = parse_groups(table.groups, n, b, surface_ids, self.max_error, limits, table.minor)
        self._moving = {g.index: j for j, g in enumerate(g for g in self.groups if g.moving)}
        self._group_predictions: dict = {}
        self.frame_count = f
        self.times = frame_times(self.metadata)
        self._cache = (None, None)
        self._crc_checked: set[int] = set()          # file offsets of streamed chunks whose CRC was checked
        if verify:
            for i in range(self.header.block_count):
                self._block_values(i, 0, 0)
                if self.has_residual:
                    self._block_residual(i, 0, 0)
                for g in self.groups:
                    if g.moving:
                        self._group_residual(i, g, 0, 0)

    # -- blocks ---------------------------------------------------------------------------
    # A block whose payload, or what the whole-block path makes of it, exceeds STREAM_BYTES is
    # decoded in slices each time it is used, keeping only the frames asked for (stream.py,
    # residual.py); a smaller one is decoded whole and its motion or residual kept for the next call.
    def _streamed(self, ref: ChunkRef, whole_bytes: int) -> bool:
        streamed = max(ref.length, whole_bytes) > STREAM_BYTES
        if streamed and ref.offset not in self._crc_checked:
            check_crc(self._src, ref)
            self._crc_checked.add(ref.offset)
        return streamed

    def _fblk_streamed(self, i: int) -> bool:
        ref, h = self._table.blocks[i], self.header
        # the whole path holds the int64 values and, for motion(), their float64 g, t, s and A
        return self._streamed(ref, int(h.block_frames[i]) * self.rig.bone_count * 8 * (h.plane_count + _MOTION_NUMBERS))

    def _block_values(self, i: int, lo: int = 0, hi: int | None = None) -> np.ndarray:
        """Quantized values int64 [hi - lo, B, C] of frames ``lo:hi`` of block ``i``."""
        ref, h = self._table.blocks[i], self.header
        b = self.rig.bone_count
        hi = int(h.block_frames[i]) if hi is None else hi
        if self._fblk_streamed(i):
            return stream_block(self._src, ref.payload_offset, ref.length, h, i, b, self.limits, self.version[1],
                                lo, hi)
        return parse_block(read_payload(self._src, ref), ref.payload_offset, h, i, b, self.limits,
                           self.version[1])[lo:hi]

    @property
    def has_residual(self) -> bool:
        return self.max_error is not None

    def _block_residual(self, i: int, lo: int = 0, hi: int | None = None) -> tuple[float, np.ndarray]:
        """(Step, q int32 or int64 [hi - lo, 3, N]) of frames ``lo:hi`` of block ``i`` (storage order)."""
        ref, h = self._table.residuals[i], self.header
        first, n, nv = int(h.first_frames[i]), int(h.block_frames[i]), self.rig.vertex_count
        return self._kept_residual(
            None, i, ref, nv, lo, hi,
            lambda p: parse_rblk(p, ref.payload_offset, first, n, nv, self.max_error, self.limits, self.version[1]),
            lambda a, b: stream_rblk(self._src, ref.payload_offset, ref.length, first, n, nv, self.max_error,
                                     self.limits, self.version[1], a, b))

    def _group_residual(self, i: int, g: Group, lo: int = 0, hi: int | None = None) -> tuple[float, np.ndarray]:
        """(Step, q [hi - lo, 3, G]) of moving group ``g`` in block ``i`` (its PBLK, spec 16.2)."""
        ref, h = self._table.group_blocks[i][self._moving[g.index]], self.header
        first, n = int(h.first_frames[i]), int(h.block_frames[i])
        return self._kept_residual(
            g.index, i, ref, g.count, lo, hi,
            lambda p: parse_pblk(p, ref.payload_offset, g, first, n, self.limits, self.version[1]),
            lambda a, b: stream_pblk(self._src, ref.payload_offset, ref.length, g, first, n, self.limits,
                                     self.version[1], a, b))

    def _kept_residual(self, key, i: int, ref: ChunkRef, count: int, lo: int, hi: int | None, whole, sliced):
        """Frames ``lo:hi`` of the residual integers of block ``i`` for ``count`` points (RBLK: key
        None; a group's PBLK: its group index): ``sliced(lo, hi)`` for a block streamed in slices,
        else ``whole(payload)``, the last block kept per key."""
        n = int(self.header.block_frames[i])
        hi = n if hi is None else hi
        if self._streamed(ref, n * 3 * count * 8):
            return sliced(lo, hi)
        kept = self._residual_cache.get(key)
        if kept is None or kept[0] != i:
            kept = (i, whole(read_payload(self._src, ref)))
            self._residual_cache[key] = kept
        step, q = kept[1]
        return step, q[lo:hi]

    def group(self, group) -> Group:
        """The group named ``group`` (a str) or at place ``group`` (an int) of :attr:`groups`."""
        if isinstance(group, str):
            for g in self.groups:
                if g.name == group:
                    return g
            raise KeyError(f"no group named {group!r}; the archive has {', '.join(g.name for g in self.groups)}")
        if not isinstance(group, (int, np.integer)) or not 0 <= group < len(self.groups):
            raise IndexError(f"group {group!r} is not one of 0..{len(self.groups) - 1}")
        return self.groups[int(group)]

    def _group_frames(self, g: Group, start: int, stop: int, residual: bool) -> np.ndarray:
        """Frames ``start:stop`` of a group other than the surface (spec 16.3), float32 [n, G, 3]."""
        if g.kind == layout.KIND_STATIC:
            return np.broadcast_to(g.positions, (stop - start, g.count, 3)).copy()
        pred = self._group_predictions.get(g.index)
        if pred is None:
            pred = ResidualPrediction(g.positions, g.weights[0], g.weights[1], self.rig.bone_count,
                                      np.arange(g.count))
            self._group_predictions[g.index] = pred
        out = np.empty((stop - start, g.count, 3), dtype=np.float32)
        for i, lo, hi, first in self._blocks_in(start, stop):
            _, t, _, a = self._block_motion(i, lo, hi)
            p = pred.predict(affine(a, t, self._pivots, first), first)
            if residual:
                step, q = self._group_residual(i, g, lo, hi)
                p += step * q
            pred.output(p, out[first - start:first - start + hi - lo])
        return out

    def _reconstruct(self, q: np.ndarray):
        h = self.header
        return reconstruct(q, self.rig.parents, self._pivots, self._orient, h.rotation_step, h.translation_step,
                           h.scale_step, h.scale_mode == layout.SCALE_AXIS)

    def _block_motion(self, i: int, lo: int, hi: int):
        """(g, t, s, a) of frames ``lo:hi`` of block ``i``: a streamed block's for those frames
        alone, a small block's from its whole-block motion (kept)."""
        if self._fblk_streamed(i):
            return self._reconstruct(self._block_values(i, lo, hi))
        if self._cache[0] != i:
            self._cache = (i, self._reconstruct(self._block_values(i)))
        g, t, s, a = self._cache[1]
        return g[lo:hi], t[lo:hi], None if s is None else s[lo:hi], a[lo:hi]

    def _range(self, start, stop):
        if stop is None:
            stop = self.frame_count
        if not (isinstance(start, (int, np.integer)) and isinstance(stop, (int, np.integer))):
            raise TypeError("frame indices must be integers")
        if not 0 <= start <= stop <= self.frame_count:
            raise IndexError(f"frame range {start}:{stop} is outside 0:{self.frame_count}")
        return int(start), int(stop)

    def _blocks_in(self, start, stop):
        h = self.header
        if start == stop:
            return
        for i in range(h.block_of(start), h.block_of(stop - 1) + 1):
            b0 = int(h.first_frames[i])
            lo, hi = max(start, b0), min(stop, b0 + int(h.block_frames[i]))
            yield i, lo - b0, hi - b0, lo

    # -- public ---------------------------------------------------------------------------
    def motion(self, start: int = 0, stop: int | None = None) -> Motion:
        """Decoded (dequantized) bone transforms of frames ``start:stop``."""
        start, stop = self._range(start, stop)
        if start == stop:
            raise IndexError("an empty frame range has no motion")
        parts = [[], [], []]
        for i, lo, hi, first in self._blocks_in(start, stop):
            g, t, s, a = self._block_motion(i, lo, hi)
            affine(a, t, self._pivots, first)          # the bound check of spec 10
            parts[0].append(g)
            parts[1].append(t)
            parts[2].append(s)
        scales = np.concatenate(parts[2]) if self.header.scale_mode == layout.SCALE_AXIS else None
        return Motion(np.concatenate(parts[0]), np.concatenate(parts[1]), scales, self.times[start:stop])

    def bone_matrices(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Affine bone matrices float64 [n, B, 3, 4] (``v' = sum_k w_k M_j [v; 1]``)."""
        start, stop = self._range(start, stop)
        out = []
        for i, lo, hi, first in self._blocks_in(start, stop):
            g, t, s, a = self._block_motion(i, lo, hi)
            out.append(affine(a, t, self._pivots, first))
        return np.concatenate(out) if out else np.zeros((0, self.rig.bone_count, 3, 4))

    def frames(self, start: int = 0, stop: int | None = None, *, residual: bool = True, group=0) -> np.ndarray:
        """Decoded vertex positions, float32 [stop - start, N, 3], in the input's vertex order.

        With a residual layer every coordinate is within :attr:`max_error` of the original;
        ``residual=False`` gives the skinned prediction alone (what GPU skinning shows).
        ``group`` (a name or a place in :attr:`groups`; default the surface) gives that particle
        group's positions instead, [stop - start, G, 3] in the group's order (its ``ids``), each
        within the group's ``max_error``."""
        start, stop = self._range(start, stop)
        g = self.group(group)
        if g is not self.groups[0]:
            return self._group_frames(g, start, stop, residual)
        out = np.empty((stop - start, self.rig.vertex_count, 3), dtype=np.float32)
        batch, at = [], start
        for part in self._blocks_in(start, stop):
            i, lo, hi, first = part
            batch.append(part)
            # reconstruction is per frame, so blocks are batched into one product of <= 256 frames
            if sum(p[2] - p[1] for p in batch) >= 256 or first + (hi - lo) == stop:
                q = np.concatenate([self._block_values(*p[:3]) for p in batch])
                _, t, _, a = self._reconstruct(q)
                m = affine(a, t, self._pivots, at)
                rows = out[at - start:at - start + len(q)]
                if self.has_residual:
                    self._predict_and_correct(m, batch, at, rows, residual)
                else:
                    self._skinner.positions(m, out=rows, first=at)
                at += len(q)
                batch = []
        return out

    def _predict_and_correct(self, m, batch, at, rows, residual: bool):
        """Spec 15.2: the float64 prediction (spec 10) plus Step q of each block, rounded once
        to float32 into ``rows``."""
        p = self._prediction.predict(m, at)                               # n, 3, N float64, storage order
        if residual:
            k = 0
            for i, lo, hi, _ in batch:
                step, q = self._block_residual(i, lo, hi)
                p[k:k + hi - lo] += step * q
                k += hi - lo
        self._prediction.output(p, rows)

    def residuals(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """The decoded residual ``Step q`` float32 [stop - start, N, 3] in the input's vertex order
        (zeros for an archive without a residual layer), e.g. for a colour map."""
        start, stop = self._range(start, stop)
        out = np.zeros((stop - start, self.rig.vertex_count, 3), dtype=np.float32)
        if self.has_residual:
            for i, lo, hi, first in self._blocks_in(start, stop):
                step, q = self._block_residual(i, lo, hi)
                self._prediction.output(step * q, out[first - start:first - start + hi - lo])
        return out

    def frame(self, i: int, *, group=0) -> np.ndarray:
        """Decoded positions of frame ``i``, float32 [N, 3] (a group's: [G, 3])."""
        if not isinstance(i, (int, np.integer)):
            raise TypeError("frame index must be an integer")
        if i < 0:
            i += self.frame_count
        return self.frames(i, i + 1, group=group)[0]

    def iter_blocks(self):
        """Yield (first_frame, positions [n, N, 3]) block by block."""
        for i in range(self.header.block_count):
            first = int(self.header.first_frames[i])
            yield first, self.frames(first, first + int(self.header.block_frames[i]))

    @property
    def source_ids(self):
        """Per-vertex index in the simulation (metadata ``source_ids``/``source_id_runs``), or None."""
        return source_ids(self.metadata)

    @property
    def bytes_read(self) -> int:
        return self._src.bytes_read

    @property
    def file_size(self) -> int:
        return self._src.size

    def section_sizes(self) -> SectionSizes:
        size = {t: 0 for t in (layout.META, layout.BIND, layout.BONE, layout.SKIN, layout.STRM, layout.FBLK,
                               layout.RSDL, layout.RBLK, layout.PGRP, layout.PBLK)}
        other = 0
        for ref in self.chunks:
            n = layout.CHUNK_OVERHEAD + ref.length
            if ref.type in size:
                size[ref.type] += n
            else:
                other += n
        return SectionSizes(layout.HEADER_SIZE, size[layout.META], size[layout.BIND], size[layout.BONE],
                            size[layout.SKIN], size[layout.STRM], size[layout.FBLK], other, self._src.size,
                            size[layout.RSDL] + size[layout.RBLK], size[layout.PGRP] + size[layout.PBLK])

    def close(self):
        self._src.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __len__(self):
        return self.frame_count

    def __repr__(self):
        return (f"<stretchskin.Archive {self.frame_count} frames, {self.rig.vertex_count} vertices, "
                f"{self.rig.bone_count} bones, {self._src.size} bytes>")


def open_archive(source, *, limits: layout.Limits | None = None, verify: bool = False,
                 storage_options: dict | None = None, cache_bytes: int = DEFAULT_CACHE_BYTES) -> Archive:
    """Open an archive from bytes, a path, a seekable binary file or a URL.

    Parameters
    ----------
    source : bytes, str, os.PathLike, binary file or URL
        A string with a scheme (``https://...``, ``s3://bucket/key``, ``gs://...``) is read
        through fsspec by range requests (the ``scale`` extra; ``s3://`` needs s3fs, ``gs://``
        gcsfs): opening fetches everything before block 0 and the last 12 bytes (SEND), and
        ``frames(a, b)`` fetches the blocks it needs, one request each.
    limits : Limits, optional
        Lower limits than the format's hard ones (spec section 12).
    verify : bool
        Also read and check every frame block now (otherwise blocks are checked when used).
    storage_options : dict, optional
        For a URL: options of the fsspec file system (e.g. ``{"anon": True}`` for public S3).
    cache_bytes : int
        For a URL: the bytes of fetched blocks kept, least recently used dropped first.

    Raises
    ------
    StretchSkinError
        A subclass with the stable code of spec section 13 (the same for a URL as for the
        same bytes in a local file).
    """
    src = open_url(source, storage_options=storage_options, cache_bytes=cache_bytes) if is_url(source) else Source(source)
    try:
        return Archive(src, limits or layout.HARD_LIMITS, verify)
    except BaseException:
        src.close()
        raise
