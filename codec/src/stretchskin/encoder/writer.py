"""Writing archives of a :class:`Rig` and a :class:`Motion` (spec sections 2-11).

``encode_archive(rig, motion, ...)`` returns the bytes, ``write_archive(path, ...)`` writes them
atomically (:mod:`stretchskin.container.atomic`). ``ArchiveWriter`` takes the motion in chunks of
frames so that memory does not grow with the archive's length (only compressed blocks are kept).
Blocks are independent (spec section 9): a writer started at ``first_frame`` (a multiple of
``block_frames``) codes a range of frames elsewhere (:meth:`ArchiveWriter.take_blocks`), and the
archive's writer appends them in order (:meth:`ArchiveWriter.add_blocks`), byte for byte as if it
had coded them itself: nothing but the frame numbers carries from one block to the next.
Given a bound ``max_error`` and the input positions with each chunk, it also writes the residual
layer (:mod:`stretchskin.encoder.residual`, spec section 15) against the float64 prediction that
the reference decoder computes, with that decoder's own code.
Rate control is :func:`stretchskin.encoder.quantize.plan`; the payloads are
:mod:`stretchskin.encoder.payloads`; the framing is :mod:`stretchskin.container.chunks`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.chain import linear_parts
from ..container import layout
from ..container.atomic import atomic_output
from ..container.chunks import assemble
from ..decode.bones import parse_bones
from ..decode.motion import affine
from ..decode.skin import parse_skin
from ..decode.skinning import ResidualPrediction
from ..errors import InputError
from ..geometry import quat_to_matrix
from ..model import Motion, Rig
from . import payloads
from .bindpose import EncodedBindPose, encode_bind_pose
from .groups import pblk_coder
from .quantize import DEFAULT_BIND_BITS, ChainQuantizer, Steps, plan
from .residual import ResidualCoder

DEFAULT_BLOCK_FRAMES = 32


def _quantizer(bone: bytes, bone_count: int, steps: Steps, has_scale: bool) -> ChainQuantizer:
    parents, pivots, ori = parse_bones(memoryview(bone), 0, bone_count)      # as a decoder sees them
    return ChainQuantizer(parents, pivots, quat_to_matrix(ori), steps, has_scale)


class ArchiveWriter:
    """Incremental writer: ``add(motion_chunk)`` as many times as needed, then ``finish()``.

    Only the compressed blocks are kept in memory. ``decoded`` motions are returned by ``add``
    so a caller can measure the quantized result without decoding the file.
    """

    def __init__(self, rig: Rig, steps: Steps, *, has_scale: bool, metadata: dict | None = None,
                 block_frames: int = DEFAULT_BLOCK_FRAMES, weight_bits: int = 8,
                 bind_pose: EncodedBindPose | None = None, bind_bits: int = DEFAULT_BIND_BITS,
                 max_error: float | None = None, first_frame: int = 0, groups: list | None = None):
        max_block = layout.HARD_LIMITS.max_block_frames
        if not isinstance(block_frames, int) or not 1 <= block_frames <= max_block:
            raise InputError(f"block_frames must be an integer in 1..{max_block}, got {block_frames!r}")
        if weight_bits not in (8, 16):
            raise InputError(f"weight_bits must be 8 or 16, got {weight_bits!r}")
        if has_scale and steps.scale <= 0:
            raise InputError("scale_step must be > 0 for a motion with scales")
        if bind_pose is None:
            bind_pose = encode_bind_pose(rig.vertices, rig.faces, bind_bits)
        vertices = bind_pose.vertices if not np.array_equal(bind_pose.vertices, rig.vertices) else rig.vertices
        rig = Rig(vertices, bind_pose.faces, rig.parents, rig.pivots, rig.orientations,
                  rig.weight_indices, rig.weight_values)
        self.rig, self.steps, self.has_scale = rig, steps, has_scale
        self.metadata, self.block_frames = metadata, block_frames
        self._bind = bind_pose
        self._bone = payloads.bone_payload(rig)
        self._skin = payloads.skin_payload(rig, bind_pose.storage_order, weight_bits // 8)
        self._quantize = _quantizer(self._bone, rig.bone_count, steps, has_scale)
        self._blocks: list[tuple[int, int, bytes]] = []
        self._residuals: list[bytes] = []
        self.groups = list(groups or [])        # encoder.groups.EncodedGroup, in PGRP order (spec 16)
        self._group_residuals: list[list] = []  # per block, its PBLK payloads
        self.group_coders = []
        if self.groups and max_error is None:
            raise InputError("particle groups need a residual layer (a bound)")
        self._pending = None
        self._times = []
        self.first_frame = int(first_frame)     # the number of the first frame added
        self.frame_count = 0                    # frames added
        self.residual = None
        if max_error is not None:
            self._init_residual(float(max_error))

    def _init_residual(self, max_error: float):
        """The prediction as the reference decoder makes it: rest positions, bones and the
        quantized weights parsed back from this writer's own payloads."""
        n = self.rig.vertex_count
        idx, wq, wmax = parse_skin(memoryview(self._skin), 0, n, self.rig.bone_count, self._bind.storage_order,
                                   layout.HARD_LIMITS, layout.VERSION_MINOR)
        self._pivots, self._orient = self._quantize.pivots, self._quantize.orient      # parsed from BONE
        self._prediction = ResidualPrediction(self.rig.vertices, idx, wq.astype(np.float64) / wmax,
                                              self.rig.bone_count, self._bind.storage_order)
        rest = float(np.abs(self.rig.vertices.astype(np.float64)).max())
        self.residual = ResidualCoder(max_error, self._prediction, rest)
        self.group_coders = [pblk_coder(g, self.rig.bone_count) for g in self.groups if g.moving]

    @property
    def static_bytes(self) -> int:
        """Payload bytes stored once whatever the frame count: bind pose, bones, weights."""
        return len(self._bind.payload) + len(self._bone) + len(self._skin)

    def add(self, motion: Motion, positions=None, groups=None) -> Motion:
        """Quantize and store frames; returns their decoded motion. With a residual layer,
        ``positions`` [n, N, 3] are the input frames the motion was fitted to, and ``groups``
        the frames [n, G, 3] of each moving particle group, in PGRP order."""
        if motion.bone_count != self.rig.bone_count:
            raise InputError(f"motion has {motion.bone_count} bones, the rig {self.rig.bone_count}")
        if (motion.scales is not None) != self.has_scale:
            raise InputError("every motion chunk must have scales, or none may")
        steps = np.diff(motion.times, prepend=self._times[-1][-1] if self._times else -np.inf)
        if (steps <= 0).any():                   # META's times must strictly increase (spec section 4)
            f = int(np.argmax(steps <= 0))
            raise InputError(f"times must strictly increase: frame {self.frame_count + f} has {motion.times[f]} after "
                             f"{motion.times[f - 1] if f else self._times[-1][-1]}", frame=self.frame_count + f)
        if (positions is None) != (self.residual is None):
            raise InputError("positions are needed with each chunk exactly when the archive has a residual layer")
        if positions is not None and np.shape(positions) != (motion.frame_count, self.rig.vertex_count, 3):
            raise InputError(f"positions: expected [{motion.frame_count}, {self.rig.vertex_count}, 3], "
                             f"found {list(np.shape(positions))}", frame=self.frame_count)
        groups = list(groups or [])
        if len(groups) != len(self.group_coders):
            raise InputError(f"expected the frames of {len(self.group_coders)} moving groups, found {len(groups)}")
        for coder, gx in zip(self.group_coders, groups):
            if np.shape(gx) != (motion.frame_count, len(coder.sigma), 3):
                raise InputError(f"group frames: expected [{motion.frame_count}, {len(coder.sigma)}, 3], found "
                                 f"{list(np.shape(gx))}", frame=self.frame_count)
        q, decoded = self._quantize(motion, self.first_frame + self.frame_count)
        self._times.append(np.asarray(motion.times))
        parts = [q] if positions is None else [q, decoded.rotations, decoded.translations,
                                               decoded.scales, np.asarray(positions, dtype=np.float32)]
        parts += [np.asarray(gx, dtype=np.float32) for gx in groups]
        if self._pending is not None:
            parts = [p if p is None else np.concatenate([old, p]) for old, p in zip(self._pending, parts)]
        start, total = 0, len(q) + (0 if self._pending is None else len(self._pending[0]))
        while total - start >= self.block_frames:
            self._emit([p if p is None else p[start:start + self.block_frames] for p in parts])
            start += self.block_frames
        self._pending = [p if p is None else p[start:] for p in parts] if start < total else None
        self.frame_count += motion.frame_count
        if self.frame_count > layout.HARD_LIMITS.max_frames:
            raise InputError(f"more than {layout.HARD_LIMITS.max_frames} frames")
        return decoded

    def _emit(self, parts):
        q = parts[0]
        first = self.first_frame + sum(count for _, count, _ in self._blocks)
        self._blocks.append((first, len(q), payloads.block_payload(q, first)))
        if self.residual is not None:
            _, g, t, s, x, *group_x = parts
            m = affine(linear_parts(g, s, self._orient), t, self._pivots, first)
            prediction = self._prediction.predict(m, first)
            translation = float(np.abs(m[..., 3]).max())
            payload, _ = self.residual.block(x, prediction, first, translation)
            self._residuals.append(payload)
            if self.groups:
                self._group_residuals.append([coder.block(gx, coder.prediction.predict(m, first), first,
                                                          translation)[0]
                                              for coder, gx in zip(self.group_coders, group_x)])

    def take_blocks(self) -> "EncodedBlocks":
        """The blocks coded so far (the last one possibly short) and their frame times; for
        :meth:`add_blocks` of the archive's writer."""
        self._flush()
        self._settle()
        return EncodedBlocks(self.first_frame, self._blocks, self._residuals,
                             np.concatenate(self._times) if self._times else np.zeros(0), self._group_residuals)

    def add_blocks(self, part: "EncodedBlocks") -> None:
        """Append blocks that a writer with the same rig, steps and options coded from frame
        ``part.first_frame``, which must be this writer's next frame, at a block boundary."""
        if self._pending is not None:
            raise InputError(f"blocks can only be appended at a block boundary; {len(self._pending[0])} frames "
                             "are waiting for a block")
        if part.first_frame != self.first_frame + self.frame_count:
            raise InputError(f"blocks from frame {part.first_frame}, expected frame {self.first_frame + self.frame_count}")
        if (self.residual is None) != (not part.residuals) or (part.residuals and len(part.residuals) != len(part.blocks)):
            raise InputError("appended blocks must have a residual block each exactly when the archive has a residual layer")
        if len(part.times) and self._times and part.times[0] <= self._times[-1][-1]:
            raise InputError(f"times must increase across chunks: {part.times[0]} after {self._times[-1][-1]}",
                             frame=part.first_frame)
        if len(part.group_residuals) != (len(part.blocks) if self.groups else 0):
            raise InputError("appended blocks must have the PBLK payloads of this archive's groups")
        self._blocks.extend(part.blocks)
        self._residuals.extend(part.residuals)
        self._group_residuals.extend(part.group_residuals)
        if len(part.times):
            self._times.append(np.asarray(part.times))
        self.frame_count += len(part.times)

    def _flush(self):
        if self._pending is not None:
            self._emit(self._pending)
            self._pending = None

    def _settle(self):
        """Wait for the residual blocks still being compressed (see ResidualCoder.block)."""
        if self.residual is not None:
            self._residuals = self.residual.settle(self._residuals)
            self.residual.close()
            for j, coder in enumerate(self.group_coders):
                for per, payload in zip(self._group_residuals, coder.settle([p[j] for p in self._group_residuals])):
                    per[j] = payload
                coder.close()

    def finish(self) -> bytes:
        """The whole archive."""
        self._flush()
        self._settle()
        if self.first_frame != 0:
            raise InputError(f"a writer that starts at frame {self.first_frame} gives blocks (take_blocks), not an archive")
        if not self._blocks:
            raise InputError("an archive needs at least 1 frame")
        times = np.concatenate(self._times)
        fixed = [(layout.META, payloads.meta_payload(self.rig, self.frame_count, times, self.metadata)),
                 (layout.BIND, self._bind.payload), (layout.BONE, self._bone), (layout.SKIN, self._skin)]
        head = payloads.strm_head(self.frame_count, len(self._blocks), self.steps, self.has_scale)
        if self.residual is None:
            return assemble(fixed, head, self._blocks)
        groups = ([g.payload for g in self.groups], self._group_residuals) if self.groups else None
        return assemble(fixed, head, self._blocks, residual=(payloads.rsdl_payload(self.residual.max_error),
                                                             self._residuals), groups=groups,
                        packed_groups=any(g.packed for g in self.groups))


@dataclass
class EncodedBlocks:
    """Blocks of consecutive frames from ``first_frame``: ``blocks`` [(First_Frame, Block_Frames,
    FBLK payload)], ``residuals`` (an RBLK payload per block, or empty) and the frame ``times``."""
    first_frame: int
    blocks: list
    residuals: list
    times: np.ndarray
    group_residuals: list = field(default_factory=list)     # per block, its PBLK payloads


def _plan(rig: Rig, motion: Motion, quantization: dict) -> tuple[Steps, int, bool]:
    has_scale = motion.scales is not None
    smax = float(motion.scales.max()) if has_scale else None
    steps, bits = plan(rig, smax, max_error=quantization.get("max_error"),
                       rotation_step=quantization.get("rotation_step"),
                       translation_step=quantization.get("translation_step"),
                       scale_step=quantization.get("scale_step"), bind_bits_given=quantization.get("bind_bits"),
                       bind_pose_given=quantization.get("bind_pose") is not None)
    return steps, bits, has_scale


def encode_archive(rig: Rig, motion: Motion, metadata: dict | None = None, *, max_error: float | None = None,
                   rotation_step: float | None = None, translation_step: float | None = None,
                   scale_step: float | None = None, block_frames: int = DEFAULT_BLOCK_FRAMES,
                   weight_bits: int = 8, bind_pose: EncodedBindPose | None = None,
                   bind_bits: int | None = None, positions=None, bound: float | None = None) -> bytes:
    """Quantize ``motion`` for ``rig`` and return the archive's bytes.

    Quantization: either ``max_error`` (scene units; the most that quantization may add to any
    vertex, split as in spec section 11; default 2e-3 of the rest pose's bbox diagonal), or
    explicit ``rotation_step`` (rad), ``translation_step`` (scene units) and ``scale_step`` (log).

    With ``positions`` [F, N, 3] (the frames the motion stands for) and ``bound`` (scene units),
    the archive has a residual layer: every decoded coordinate is within ``bound`` of
    ``positions`` (spec sections 11 and 15); ``max_error`` then only sets the skin's steps.
    """
    if not isinstance(rig, Rig) or not isinstance(motion, Motion):
        raise InputError("expected a Rig and a Motion")
    if motion.bone_count != rig.bone_count:
        raise InputError(f"motion has {motion.bone_count} bones, the rig {rig.bone_count}")
    steps, bits, has_scale = _plan(rig, motion, dict(max_error=max_error, rotation_step=rotation_step,
                                                      translation_step=translation_step, scale_step=scale_step,
                                                      bind_bits=bind_bits, bind_pose=bind_pose))
    if (positions is None) != (bound is None):
        raise InputError("give positions and bound together (a residual layer needs both)")
    w = ArchiveWriter(rig, steps, has_scale=has_scale, metadata=metadata, block_frames=block_frames,
                      weight_bits=weight_bits, bind_pose=bind_pose, bind_bits=bits, max_error=bound)
    w.add(motion, positions=positions)
    return w.finish()


def quantize_motion(rig: Rig, motion: Motion, **quantization) -> Motion:
    """The motion exactly as an archive written with these options decodes it."""
    steps, _, has_scale = _plan(rig, motion, quantization)
    return _quantizer(payloads.bone_payload(rig), rig.bone_count, steps, has_scale)(motion, 0)[1]


def write_archive(path, rig: Rig, motion: Motion, metadata: dict | None = None, **quantization) -> Path:
    """Encode and write atomically; returns the path. Options as :func:`encode_archive`.

    The temporary file exists from the start of the encode, so that an interruption at any point
    (an exception in a stage, a full disk, Ctrl-C, SIGTERM) is cleaned up the same way."""
    with atomic_output(path) as f:
        f.write(encode_archive(rig, motion, metadata, **quantization))
    return Path(path)
