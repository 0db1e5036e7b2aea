"""The encoder's public entry points: particle frames in, a stretch-skinned archive out.

``encode(positions, faces, path=None, **options)`` takes arrays; :func:`encode_source` takes an
:class:`~stretchskin.ingest.Source` (what the CLI reads from a file) and streams it. Both run the
same stages, each a pure function of the previous stage's frozen result:

1. :func:`prepare_rest` - frame 0 is the rest pose; it is Draco-encoded once and every later
   stage fits against the *decoded* positions, so the bind-pose error does not add up;
2. :func:`build_rig` - skeleton (:mod:`.skeleton`), skinning weights (:mod:`.weights`), the
   optional refit of weights against a sample of frames alternating with the bone transforms
   (Dem Bones style); the weights are quantized to 8 bits first, as the archive stores them;
3. :func:`plan_stretch` - the stretching model (:mod:`.stretch`); the physical model needs one
   cheap pass over all frames (joints only: length and curvature of the skeleton);
4. :func:`fit_chunk` - per chunk of frames: weighted Kabsch per bone (:mod:`.transforms`),
   then least-squares sweeps of the blended skin;
5. the archive writer (:class:`stretchskin.encoder.writer.ArchiveWriter`) quantizes the motion
   in closed loop; rate control turns ``max_error`` (scene units) or ``max_error_rel`` (fraction of
   the first frame's bbox diagonal) into quantization steps (spec section 11).

Output goes through the writer's atomic file replacement: an interrupted or failed encode leaves
no file behind. The encoder is deterministic (no randomness; same input and options, same bytes).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import metrics
from ..container import layout
from ..container.atomic import atomic_output
from ..decode.groups import repeated_id
from ..errors import InputError
from ..geometry import quat_to_matrix
from ..ingest import Source, check_group, from_arrays
from ..model import Motion, Rig
from . import groups as grp
from . import quantize as qz
from . import skeleton as sk
from . import stretch as st
from . import transforms as tf
from . import weights as wt
from .bindpose import encode_bind_pose
from .outliers import Cleaner
from .writer import ArchiveWriter



SCALE_SCAN_FRAMES = 4096          # frames per pass when the largest physical scale is looked for


@dataclass(frozen=True)
class EncodeOptions:
    """Every option of the encoder (see ``stretchskin encode --help`` for the same in words)."""
    bones: int = 30
    skeleton: str = "auto"                 # auto | chain | clusters
    stretch: str = "physical"              # none | physical | fitted
    refine_weights: bool | None = None     # None: on for clusters, off for a chain
    influences: int | None = None         # None: 2 for a chain (the paper's), 4 for clusters
    weight_power: float = 2.0              # inverse geodesic distance exponent
    min_weight: float = 0.02               # influences below this are dropped (after the fit)
    max_error: float | None = None         # scene units: with a residual, the bound on every coordinate
    max_error_rel: float | None = None     # fraction of the first frame's bbox diagonal
    residual: bool = True                  # code the residual: every coordinate within max_error
    skin_error: float | None = None        # the skin's quantization budget (scene units); None: rate control
    block_frames: int | None = None        # None: 128 with a residual layer, 32 without (see docs/encoder.md)
    weight_bits: int = 8
    bind_bits: int | None = None           # Draco position bits; None: from max_error
    scene_unit: float | None = None        # metres per scene unit; None: from the input, else 1
    up: tuple | None = None                # up direction; None: from the input, else estimated
    E: float = st.TABLE1["E_pa"]
    density: float = st.DENSITY
    g: float = st.G
    calibrate: bool = True
    calibration_frames: int = 32
    chunk_frames: int = 64
    sample_frames: int = 64
    refine_iterations: int = 5
    bone_sweeps: int | None = None         # None: 0 for a chain (no gain with its 2 influences), 2 for clusters
    groups: bool = True                    # keep the input's particle groups (interior, liquid, boundary)
    group_max_error: dict | None = None    # group name -> its bound in scene units (default: max_error)
    group_max_error_rel: dict | None = None  # group name -> its bound as a fraction of the bbox diagonal
    group_weighting: str = "surface"       # surface | bone (encoder.groups.WEIGHTINGS; docs/groups.md)

    def check(self) -> "EncodeOptions":
        def bad(what, value):
            raise InputError(f"option {what}: {value!r}")
        if not isinstance(self.bones, (int, np.integer)) or not 1 <= self.bones <= 1024:
            bad("bones (expected an integer 1..1024)", self.bones)
        if self.skeleton not in ("auto", "chain", "clusters"):
            bad("skeleton (expected auto, chain or clusters)", self.skeleton)
        if self.stretch not in st.MODES:
            bad("stretch (expected none, physical or fitted)", self.stretch)
        if self.influences is not None and (not isinstance(self.influences, (int, np.integer))
                                            or not 1 <= self.influences <= 8):
            bad("influences (expected an integer 1..8)", self.influences)
        if self.max_error is not None and self.max_error_rel is not None:
            bad("max_error and max_error_rel (give one)", (self.max_error, self.max_error_rel))
        for name in ("max_error", "max_error_rel", "scene_unit", "skin_error"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(f"{name} (expected a number > 0)", v)
        max_block = layout.HARD_LIMITS.max_block_frames
        if self.block_frames is not None and (not isinstance(self.block_frames, (int, np.integer))
                                              or not 1 <= self.block_frames <= max_block):
            bad(f"block_frames (expected an integer 1..{max_block})", self.block_frames)
        if self.up is not None and (np.shape(self.up) != (3,) or np.linalg.norm(self.up) == 0):
            bad("up (expected 3 numbers, not all zero)", self.up)
        for name in ("group_max_error", "group_max_error_rel"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, dict) and all(
                    isinstance(k, str) and isinstance(e, (int, float)) and math.isfinite(e) and e > 0
                    for k, e in v.items())):
                bad(f"{name} (expected a map of group names to numbers > 0)", v)
        if self.group_weighting not in grp.WEIGHTINGS:
            bad(f"group_weighting (expected {' or '.join(grp.WEIGHTINGS)})", self.group_weighting)
        return self


@dataclass(frozen=True)
class RestPose:
    """Stage 1: the bind pose as the archive stores it."""
    vertices: np.ndarray          # float32 [N, 3] decoded Draco positions, input order
    faces: np.ndarray             # input faces [M, 3]
    bind: object                  # encode.bindpose.EncodedBindPose
    max_error: float              # the archive's bound (with a residual) or quantization budget
    bbox_diagonal: float
    skin_error: float             # the skin's quantization budget (== max_error without a residual)
    source: np.ndarray            # float32 [N, 3] the input's first frame, before Draco


@dataclass(frozen=True)
class RigBuild:
    """Stage 2: the rig and what built it."""
    rig: Rig
    skeleton: sk.Skeleton
    weights: wt.Weights
    up: np.ndarray
    refined: bool
    seconds: float


@dataclass(frozen=True)
class StretchPlan:
    """Stage 3: how scales are made. ``mode`` none | physical | fitted; for physical the model
    and per-frame curvature and length; ``max_scale`` bounds the stored scales."""
    mode: str
    model: st.PhysicalModel | None = None
    kappa: np.ndarray | None = None
    length: np.ndarray | None = None
    max_scale: float | None = None
    note: str = ""

    def scales(self, first: int, count: int) -> np.ndarray | None:
        if self.mode != "physical":
            return None
        return st.physical_scales(self.model, self.kappa[first:first + count], np.arange(first, first + count))


@dataclass
class EncodeResult:
    """What :func:`encode_source` made: the bytes (or the path written) and a report."""
    data: bytes | None
    path: Path | None
    rig: Rig
    report: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------------- stages
def resolve_max_error(opts: EncodeOptions, first_frame) -> tuple[float, float]:
    """The maximum error (scene units) and the bbox diagonal of the first frame."""
    return qz.max_error_for(first_frame, opts.max_error, opts.max_error_rel), metrics.bbox_diagonal(first_frame)


def prepare_rest(first_frame, faces, opts: EncodeOptions) -> RestPose:
    """Draco-encode the rest pose; bits from the bind share of ``max_error`` unless given."""
    max_error, diag = resolve_max_error(opts, first_frame)
    skin_error = qz.skin_error_for(max_error, diag, opts.residual, opts.skin_error)
    bind_error = qz.bind_error_for(max_error, diag, opts.residual, opts.skin_error)
    bits = opts.bind_bits if opts.bind_bits is not None else qz.bind_bits(first_frame, bind_error)
    bind = encode_bind_pose(first_frame, faces, int(bits))
    return RestPose(np.asarray(bind.vertices, dtype=np.float32), np.asarray(faces), bind, max_error, diag,
                    skin_error, np.asarray(first_frame, dtype=np.float32))


def _quantized(w: wt.Weights, min_weight: float, weight_bits: int) -> wt.Weights:
    """Drop influences below ``min_weight``, then round as the archive does (sums exactly 1)."""
    val = np.where(w.values >= min_weight, w.values, 0.0)
    val[:, 0] = np.where(val.sum(1) > 0, val[:, 0], 1.0)
    val = val / val.sum(1, keepdims=True)
    size = weight_bits // 8
    idx, q = qz.quantize_weights(w.indices, val, size)
    wmax = layout.WEIGHT_MAX[size]
    return wt.Weights(idx.astype(np.int32), q / wmax, w.bone_count, w.distances)


def _fit(rest, frames, weights: wt.Weights, skel: sk.Skeleton, mode: str, scales, sweeps: int,
         max_scale=None) -> tf.BoneFit:
    w = weights.matrix()
    m = tf.rest_moments(rest, w)
    scale_mode = {"none": "none", "physical": "given", "fitted": "fitted"}[mode]
    fit = tf.fit_transforms(m, frames, skel.pivots, skel.orientations, scale_mode=scale_mode, scales=scales)
    for _ in range(sweeps):
        fit = tf.update_bones(rest, frames, w, fit, skel.pivots, skel.orientations, scale_mode=scale_mode,
                              scales=scales)
    if fit.scales is not None and max_scale is not None and mode == "fitted":
        lo, hi = 1.0 / max_scale, max_scale
        if fit.scales.min() < lo or fit.scales.max() > hi:
            clipped = np.clip(fit.scales, lo, hi)
            fit = tf.fit_transforms(m, frames, skel.pivots, skel.orientations, scale_mode="given", scales=clipped)
    return fit


def build_rig(rest: RestPose, sample, opts: EncodeOptions, up=None, skeleton: sk.Skeleton | None = None) -> RigBuild:
    """Skeleton (unless given), weights and (optionally) their refit against ``sample`` frames [S, N, 3].

    They are made from the input's first frame, not from the bind pose Draco gives back: the
    weights' refit would otherwise learn Draco's rounding, and at loose bounds (few Draco bits)
    noisy weights cost more in SKIN than the coarser bind pose saves (horse-gallop, 12 frames,
    skin only, 3e-2 of the diagonal: 29.5 KB of weights against 15.4 KB at 1e-5), so that a looser
    bound gave a bigger file. The rig then skins the decoded bind pose, as a decoder does."""
    t0 = time.perf_counter()
    v = rest.source.astype(np.float64)
    x = np.asarray(sample, dtype=np.float64)
    if up is None:
        up = sk.estimate_up(x)
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    n = len(v)
    bones = int(min(opts.bones, max(1, n // 3)))
    skel = skeleton if skeleton is not None else sk.build_skeleton(v, rest.faces, x[:: max(1, len(x) // 24)],
                                                                  bones=bones, kind=opts.skeleton, up=up)
    k = opts.influences or (2 if skel.kind == "chain" else 4)
    weights = wt.geodesic_weights(v, rest.faces, skel, influences=k, power=opts.weight_power)
    refine = opts.refine_weights if opts.refine_weights is not None else skel.kind == "clusters"
    mode = opts.stretch if skel.kind == "chain" or opts.stretch != "physical" else "none"
    if refine:
        qw = _quantized(weights, opts.min_weight, opts.weight_bits)
        fit = _fit(v, x, qw, skel, "none" if mode == "physical" else mode, None, 1)
        for it in range(opts.refine_iterations):
            weights = wt.refine_weights(v, x, fit.linear, fit.translations, skel.pivots, weights,
                                        influences=k)
            qw = _quantized(weights, opts.min_weight, opts.weight_bits)
            fit = tf.update_bones(v, x, qw.matrix(), fit, skel.pivots, skel.orientations,
                                  scale_mode="fitted" if mode == "fitted" else "none")
    weights = _quantized(weights, opts.min_weight, opts.weight_bits)
    rig = Rig(vertices=rest.bind.vertices, faces=rest.bind.faces, parents=skel.parents, pivots=skel.pivots,
              orientations=skel.orientations, weight_indices=weights.indices, weight_values=weights.values)
    return RigBuild(rig, skel, weights, up, bool(refine), time.perf_counter() - t0)


def plan_stretch(source: Source, rb: RigBuild, opts: EncodeOptions, scene_unit: float, sample=None,
                 progress=None) -> StretchPlan:
    """The stretching model. ``physical`` reads all frames once (joints only) for Psi and
    calibrates E on frames 1..calibration_frames."""
    mode = opts.stretch
    if mode == "none":
        return StretchPlan("none")
    skel = rb.skeleton
    if mode == "physical" and skel.kind != "chain":
        return StretchPlan("none", note="the physical model needs a chain skeleton; rigid skinning used")
    if mode == "fitted":
        # bound for the stored scales (the writer's error bound): from the sample, with a margin
        fit = _fit(rb.rig.vertices.astype(np.float64), sample, rb.weights, skel, "fitted", None, 0)
        smax = float(np.max(np.maximum(fit.scales, 1.0 / fit.scales))) * 1.05
        return StretchPlan("fitted", max_scale=min(max(smax, 1.01), tf.SCALE_LIMITS[1]))
    kappa, length = [], []
    measured_up = None
    v = rb.rig.vertices.astype(np.float64)
    ncal = int(min(opts.calibration_frames, source.frame_count - 1))
    for first, block in source.chunks(opts.chunk_frames):
        joints = sk.track_joints(skel, block)
        L, k = sk.chain_measures(joints)
        kappa.append(k)
        length.append(L)
        if opts.calibrate and first <= ncal and measured_up is None:
            cal = block[1:1 + ncal] if first == 0 else None
            if cal is not None and len(cal):
                m = tf.rest_moments(v, rb.weights.matrix())
                fit = tf.fit_transforms(m, cal, skel.pivots, skel.orientations, scale_mode="fitted")
                measured_up = fit.scales[..., 2]
        if progress is not None:
            progress.update(len(block))
    # the per-frame curvature is stored (float16, metadata "stretch"/"kappa_f16le"), and the scales
    # are computed from the stored values, so a reader reproduces them exactly
    kappa = np.concatenate(kappa).astype("<f2").astype(np.float64)
    length = np.concatenate(length)
    model = st.physical_model(skel, kappa, length, scene_unit_m=scene_unit, E_pa=opts.E, density=opts.density,
                              g=opts.g, calibrate=opts.calibrate, measured_up=measured_up,
                              calibration_frames=0 if measured_up is None else len(measured_up))
    plan = StretchPlan("physical", model, kappa, length)
    smax = 1.0
    for s0 in range(0, source.frame_count, SCALE_SCAN_FRAMES):
        s = plan.scales(s0, min(SCALE_SCAN_FRAMES, source.frame_count - s0))
        smax = max(smax, float(np.max(np.maximum(s, 1.0 / s))))
    return replace(plan, max_scale=smax)


def fit_chunk(rb: RigBuild, plan: StretchPlan, first: int, block, times, opts: EncodeOptions) -> Motion:
    """Bone transforms of one chunk of frames as a :class:`Motion`."""
    v = rb.rig.vertices.astype(np.float64)
    x = np.asarray(block, dtype=np.float64)
    scales = plan.scales(first, len(x))
    sweeps = opts.bone_sweeps if opts.bone_sweeps is not None else (0 if rb.skeleton.kind == "chain" else 2)
    fit = _fit(v, x, rb.weights, rb.skeleton, plan.mode, scales, sweeps, plan.max_scale)
    return Motion(fit.rotations, fit.translations, fit.scales, times)


def middle_bone(skel: sk.Skeleton) -> int:
    """The bone nearest the middle of the chain that has at least 3 vertices of its own (a chain
    laid on a body that folds back, like chickenCrossing's, can leave middle bones empty)."""
    counts = np.bincount(skel.labels, minlength=skel.bone_count)
    live = np.nonzero(counts >= 3)[0]
    if not len(live):
        live = np.nonzero(counts)[0]
    return int(live[np.argmin(np.abs(live - skel.bone_count // 2))])


def body_measures(rb: RigBuild, block, motion: Motion) -> dict:
    """Measured mid-body width and height per frame (the extent of the middle segment's vertices
    across and along up in the bone's current frame, 5-95 percentile) and skeleton length."""
    skel = rb.skeleton
    j = middle_bone(skel)
    sel = skel.labels == j
    x = np.asarray(block, dtype=np.float64)[:, sel]
    axes = quat_to_matrix(motion.rotations[:, j]) @ quat_to_matrix(skel.orientations[j])      # F, 3, 3
    local = np.einsum("fni,fik->fnk", x - x.mean(1, keepdims=True), axes)
    ext = np.percentile(local, 95, axis=1) - np.percentile(local, 5, axis=1)
    out = {"width": ext[:, 1], "height": ext[:, 2]}
    if skel.kind == "chain":
        out["length"] = sk.chain_measures(sk.track_joints(skel, block))[0]
    return out


# --------------------------------------------------------------------------------------------- driver
def source_id_metadata(ids) -> dict:
    """The producer's index of every vertex: ``source_ids`` (a list), or, when shorter,
    ``source_id_runs`` = [start_0, count_0, start_1, count_1, ...] (runs of consecutive indices;
    vertex order is the concatenation of the runs)."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if len(ids) == 0:
        return {"source_ids": []}
    breaks = np.flatnonzero(np.diff(ids) != 1) + 1
    starts = np.r_[0, breaks]
    counts = np.diff(np.r_[starts, len(ids)])
    if 2 * len(starts) < len(ids) // 2:
        return {"source_id_runs": [int(x) for pair in zip(ids[starts], counts) for x in pair]}
    return {"source_ids": [int(i) for i in ids]}


def _same(a, b) -> bool:
    try:
        return bool(np.array_equal(a, b)) if isinstance(a, (tuple, list, np.ndarray)) else a == b
    except (TypeError, ValueError):
        return False


def _metadata(source: Source, opts: EncodeOptions, rb: RigBuild, plan: StretchPlan, rest: RestPose,
              scene_unit: float, extra: dict | None) -> dict:
    meta = {k: v for k, v in source.metadata.items() if k not in ("dt", "t0", "times")}
    meta["unit_m"] = float(scene_unit)
    meta["up"] = [float(x) for x in rb.up]
    if "gravity" not in meta:
        meta["gravity"] = [float(-9.81 * x) for x in rb.up]
    # the options that differ from this version's defaults (``producer`` names the version), and
    # what they resolved to: enough to reproduce the bytes, without 400 bytes of defaults in every file
    defaults = asdict(EncodeOptions())
    enc = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(opts).items()
           if v is not None and not _same(v, defaults.get(k))}
    enc.update(skeleton_used=rb.skeleton.kind, bones_used=rb.rig.bone_count, refined_weights=rb.refined,
               max_error_used=rest.max_error, bind_bits=rest.bind.quantization_bits, stretch_used=plan.mode)
    meta["encoder"] = enc
    if plan.mode == "physical":
        meta["stretch"] = plan.model.metadata()
        meta["stretch"]["kappa_f16le"] = plan.kappa.astype("<f2").tobytes()
    else:
        meta["stretch"] = {"model": plan.mode, **({"note": plan.note} if plan.note else {})}
    if source.source_ids is not None:
        meta.update(source_id_metadata(source.source_ids))
    if extra:
        meta.update(extra)
    return meta


def _frame_times(source: Source, times) -> np.ndarray:
    """The time of every frame: ``times``, the source's, or ``t0 + dt f`` from its metadata."""
    t = source.times if times is None else np.asarray(times, dtype=np.float64)
    if t is not None and len(t) != source.frame_count:
        raise InputError(f"times: expected {source.frame_count} frame times, found {len(t)}")
    if t is None:
        dt = float(source.metadata.get("dt", 1.0))
        t = float(source.metadata.get("t0", 0.0)) + dt * np.arange(source.frame_count)
    if source.frame_count > 1 and np.any(np.diff(t) <= 0):
        f = int(np.argmax(np.diff(t) <= 0)) + 1
        raise InputError(f"{source.name}: frame {f} has time {t[f]} after {t[f - 1]}", frame=f)
    return t


class _Progress:
    """One bar over the passes the encode makes over the frames: the curvature pass of the
    physical model (when it runs) and the fitting pass; the rig set-up before them is named."""

    def __init__(self, enabled: bool, frames: int):
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=frames, unit="frame", desc="encode: building the rig", leave=False)
        self.frames = frames

    def passes(self, count: int, name: str):
        if self.bar is not None:
            self.bar.total = self.frames * count
            self.bar.set_description(f"encode: {name}")
            self.bar.refresh()

    def stage(self, name: str):
        if self.bar is not None:
            self.bar.set_description(f"encode: {name}")

    def update(self, n: int):
        if self.bar is not None:
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class _Measure:
    """Errors of the decoded and of the unquantized skin against the input, and (chain
    skeletons) the body's measured and predicted width, height and length per frame."""

    def __init__(self, rb: RigBuild, plan: StretchPlan):
        from ..decode.skinning import Skinner
        self.rb, self.plan = rb, plan
        self.skinner = Skinner(rb.rig.vertices, rb.rig.weight_indices, rb.rig.weight_values, rb.rig.bone_count)
        self.decoded, self.fit = metrics.ErrorAccumulator(), metrics.ErrorAccumulator()
        self.measures = {"width": [], "height": [], "length": []}
        self.predicted_scales = []

    def __getstate__(self):              # sent back from a worker: the skinner stays there
        return {**self.__dict__, "skinner": None}

    def merge(self, other: "_Measure") -> None:
        """Add the measures of the frames after this one's (a later range of the same input)."""
        self.decoded.merge(other.decoded)
        self.fit.merge(other.fit)
        for k in self.measures:
            self.measures[k] += other.measures[k]
        self.predicted_scales += other.predicted_scales

    def skin(self, motion: Motion) -> np.ndarray:
        from ..model import bone_matrices
        return self.skinner.positions(bone_matrices(self.rb.rig.pivots, self.rb.rig.orientations, motion))

    def add(self, first: int, block, motion: Motion, decoded: Motion):
        rb, plan = self.rb, self.plan
        self.decoded.add(block, self.skin(decoded))
        self.fit.add(block, self.skin(motion))
        if rb.skeleton.kind == "chain":
            bm = body_measures(rb, block, motion)
            for k in self.measures:
                self.measures[k].append(bm[k])
            if plan.mode == "physical":
                self.predicted_scales.append(plan.scales(first, len(block))[:, middle_bone(rb.skeleton)])

    def report(self, diagonal: float) -> dict:
        acc, fit = self.decoded, self.fit
        out = dict(rmse=acc.rmse, max_error=acc.max_error, kg=acc.kg, fit_rmse=fit.rmse, fit_kg=fit.kg,
                   rmse_rel=acc.rmse / diagonal, max_error_rel=acc.max_error / diagonal,
                   skin_rmse=acc.rmse, skin_kg=acc.kg, skin_max_error=acc.max_error)
        if self.measures["width"]:
            out["measured"] = {k: np.concatenate(v) for k, v in self.measures.items() if v}
        if self.predicted_scales:
            ps = np.concatenate(self.predicted_scales)
            m0, model = out["measured"], self.plan.model
            out["predicted"] = {"length": model.length_factor(self.plan.kappa) * model.rest_length,
                                "width": m0["width"][0] * ps[:, 1], "height": m0["height"][0] * ps[:, 2]}
        return out


def _report(source: Source, rb: RigBuild, plan: StretchPlan, rest: RestPose, size: int, seconds: dict) -> dict:
    raw = source.frame_count * source.vertex_count * 12
    fit = seconds["fit"]
    report = {"frames": source.frame_count, "vertices": source.vertex_count, "bones": rb.rig.bone_count,
              "skeleton": rb.skeleton.kind, "stretch": plan.mode, "archive_bytes": size, "raw_bytes": raw,
              "ratio": raw / size, "bits_per_frame_vertex": 8 * size / (source.frame_count * source.vertex_count),
              "max_error_setting": rest.max_error, "bind_bits": rest.bind.quantization_bits,
              "seconds": seconds["total"], "rig_seconds": rb.seconds, "setup_seconds": seconds["setup"],
              "fit_fps": source.frame_count / fit if fit > 0 else float("inf"),
              "bbox_diagonal": rest.bbox_diagonal}
    if plan.mode == "physical":
        report["physical"] = {"E": plan.model.E_pa, "psi": plan.model.psi, "r2": plan.model.r2,
                              "mid_compression": float(plan.model.compression[rb.skeleton.bone_count // 2])}
    return report


def _residual_report(coder, rest: RestPose, measured: bool, outliers: list[int]) -> dict:
    """The bound and what the archive decodes to; the skin's own errors move to ``skin_*``."""
    st = coder.stats
    out = {"residual": True, "bound": coder.max_error, "bound_rel": coder.max_error / rest.bbox_diagonal,
           "skin_error_setting": rest.skin_error, "residual_bytes": st.bytes,
           "skin_max_abs_error": st.max_abs_residual, "outlier_vertices": outliers,
           "residual_modes": {f"{p}/{s}": n for (p, s), n in sorted(st.modes.items())},
           "residual_packings": {str(b): n for b, n in sorted(st.packings.items())}}
    if measured:
        acc = coder.measure
        out.update(rmse=acc.rmse, max_error=acc.max_error, max_abs_error=acc.max_abs, kg=acc.kg,
                   rmse_rel=acc.rmse / rest.bbox_diagonal, max_error_rel=acc.max_error / rest.bbox_diagonal,
                   max_abs_error_rel=acc.max_abs / rest.bbox_diagonal)
    return out


def _groups_report(prep: Prepared, writer: ArchiveWriter, size: int, frame_count: int) -> list[dict]:
    """Per group: kind, count, bound, bytes (a group's PGRP and PBLK chunks; the surface's, the
    rest of the file) and bits per particle per frame; a moving group's measured error."""
    out, coders = [], iter(writer.group_coders)
    for g in prep.groups:
        row = {"name": g.name, "kind": layout.KINDS[g.kind], "count": g.count, "bound": g.max_error,
               "bytes": len(g.payload) + layout.CHUNK_OVERHEAD}
        if g.moving:
            coder = next(coders)
            row["bytes"] += coder.stats.bytes + layout.CHUNK_OVERHEAD * len(writer._group_residuals)
            if coder.measure is not None:
                row["max_abs_error"] = coder.measure.max_abs
        out.append(row)
    out[0]["bytes"] = size - sum(r["bytes"] for r in out[1:])
    for row in out:
        row["bits_per_particle_frame"] = 8 * row["bytes"] / (row["count"] * frame_count)
    return out


#: Frames of the trial encodes that choose between skins (the first ones of the input; see
#: :func:`choose_influences` for why 48).
TRIAL_FRAMES = 48


def _trial_size(rb: RigBuild, rest: RestPose, clean, raw, times, opts: EncodeOptions, frame_count: int) -> float:
    """The archive's size with this rig, estimated from encoding ``raw`` (its first frames; the
    fit sees ``clean``): the static chunks once, the blocks scaled to ``frame_count`` frames."""
    steps = qz.steps_for_error(rb.rig, rest.skin_error, None)
    writer = ArchiveWriter(rb.rig, steps, has_scale=False, block_frames=len(raw), weight_bits=opts.weight_bits,
                           bind_pose=rest.bind, max_error=rest.max_error)
    writer.add(fit_chunk(rb, StretchPlan("none"), 0, clean, times, opts), positions=raw)
    total, static = len(writer.finish()), writer.static_bytes
    return static + (total - static) * frame_count / len(raw)


def _rigid(rb: RigBuild) -> RigBuild:
    """The rig with each vertex on its strongest bone alone (1 influence, weight 1)."""
    w = rb.weights
    weights = wt.Weights(np.ascontiguousarray(w.indices[:, :1]), np.ones((len(w.indices), 1)), w.bone_count, w.distances)
    rig = replace(rb.rig, weight_indices=weights.indices, weight_values=weights.values)
    return RigBuild(rig, rb.skeleton, weights, rb.up, rb.refined, 0.0)


def choose_influences(rb: RigBuild, rest: RestPose, cleaner: Cleaner, source: Source, sample, times,
                      opts: EncodeOptions, up) -> tuple[RigBuild, dict]:
    """Rate control of the skin with a residual layer: rigid (1 influence) or blended weights,
    whichever makes the smaller archive on a trial encode of the first :data:`TRIAL_FRAMES`
    frames. Measured on the shared data: 1 influence wins on a horse at 1e-2 to 1e-3 of the
    diagonal and on chickenCrossing at every bound, blended weights on pcow at 1e-2 and 1e-3, so
    the choice is made per input. The rigid candidate is the blended rig with each vertex on its
    strongest bone (refitting a rigid rig cost 2-3 s on the horse and was no smaller). 48 trial
    frames, not 16: the horse gallop repeats every 24 frames, which the residual's coder exploits
    and a shorter trial cannot see (it chose 54 KB over 47 KB at 3e-3). For cluster skeletons
    whose influences were not given (a chain keeps the paper's 2: the physical stretch needs them)."""
    if not opts.residual or opts.influences is not None or rb.skeleton.kind != "clusters" or rb.rig.influences == 1:
        return rb, {}
    n = min(TRIAL_FRAMES, source.frame_count)
    raw = source.frames(0, n)
    clean = cleaner(raw)[0]
    candidates = {rb.rig.influences: rb, 1: _rigid(rb)}
    sizes = {k: _trial_size(c, rest, clean, raw, times[:n], opts, source.frame_count) for k, c in candidates.items()}
    best = min(sizes, key=lambda k: (sizes[k], -k))
    return candidates[best], {"influences_trial_bytes": {str(k): round(v) for k, v in sizes.items()}}


def _cleaned(source: Source, cleaner: Cleaner) -> Source:
    """``source`` with its outliers replaced (:mod:`.outliers`), for the fitting stages."""
    reader = source.reader
    iterator = source.iterator

    def read(a, b):
        return cleaner(reader(a, b))[0]

    def iterate(a, b, size):
        for s0, block in iterator(a, b, size):
            yield s0, cleaner(block)[0]
    return replace(source, reader=read, iterator=None if iterator is None else iterate)


def _up_hint(source: Source, opts: EncodeOptions):
    """The up direction the caller or the input gives (``up``, else minus ``gravity``), or None."""
    up = opts.up if opts.up is not None else source.metadata.get("up")
    if up is None and "gravity" in source.metadata:
        up = -np.asarray(source.metadata["gravity"], dtype=np.float64)
    return up


@dataclass
class Prepared:
    """Stages 1-3 of one input (:func:`prepare`): what every range of its frames is encoded
    with, in this process or on a worker (:func:`encode_range`)."""
    source: Source
    opts: EncodeOptions
    frame_times: np.ndarray
    cleaner: Cleaner
    rest: RestPose
    rb: RigBuild
    plan: StretchPlan
    steps: qz.Steps
    scene_unit: float
    trial: dict
    setup_seconds: float               # the rig (stages 1-2)
    seconds: float                     # stages 1-3
    groups: list = field(default_factory=list)     # encoder.groups.EncodedGroup, in PGRP order
    group_sources: list = field(default_factory=list)   # the GroupSource of each moving group, in order

    @property
    def block_frames(self) -> int:
        return qz.block_frames_for(self.opts.block_frames, self.opts.residual)

    @property
    def range_unit(self) -> int:
        """Ranges of frames start at multiples of this: a block boundary that is also a chunk
        boundary of the fitting, so that a range is fitted and coded in exactly the chunks and
        blocks of a one-process encode."""
        return math.lcm(self.block_frames, max(1, int(self.opts.chunk_frames)))

    def ranges(self, count: int) -> list[tuple[int, int]]:
        """At most ``count`` ranges ``(start, stop)`` of about equal length covering the frames."""
        f, unit = self.source.frame_count, self.range_unit
        units = -(-f // unit)
        per = -(-units // max(1, min(int(count), units)))
        return [(a * unit, min(f, (a + per) * unit)) for a in range(0, units, per)]

    def writer(self, metadata: dict | None = None, first_frame: int = 0) -> ArchiveWriter:
        opts = self.opts
        return ArchiveWriter(self.rb.rig, self.steps, has_scale=self.plan.mode != "none", metadata=metadata,
                             block_frames=self.block_frames, weight_bits=opts.weight_bits, bind_pose=self.rest.bind,
                             max_error=self.rest.max_error if opts.residual else None, first_frame=first_frame,
                             groups=self.groups)


@dataclass
class EncodedRange:
    """Stage 4 and the writer over frames ``start:stop`` (:func:`encode_range`): the blocks, and
    what the report needs from them."""
    start: int
    stop: int
    blocks: object                     # encoder.writer.EncodedBlocks
    residual_stats: object | None      # encoder.residual.ResidualStats
    residual_measure: metrics.ErrorAccumulator | None
    measured: _Measure | None
    flagged: set
    fit_seconds: float
    group_stats: list = field(default_factory=list)    # per moving group: (ResidualStats, ErrorAccumulator)


def prepare(source: Source, options: EncodeOptions | None = None, *, times=None, progress=None) -> Prepared:
    """Stages 1-3: rest pose, rig, stretching model, on frames whose outliers (particles the
    skin cannot follow) are replaced by their neighbours' median: they are the residual's.
    ``progress`` is the bar of :func:`encode_source` (or None)."""
    opts = (options or EncodeOptions()).check()
    t_start = time.perf_counter()
    bar = progress if progress is not None else _Progress(False, source.frame_count)
    frame_times = _frame_times(source, times)
    first = source.frame(0)
    cleaner = Cleaner(first, source.faces)
    fitting = _cleaned(source, cleaner)
    rest = prepare_rest(cleaner(first[None])[0][0], source.faces, opts)
    _, sample = fitting.sample(opts.sample_frames)
    up = _up_hint(source, opts)
    rb = build_rig(rest, sample, opts, up)
    rb, trial = choose_influences(rb, rest, cleaner, source, sample, frame_times, opts, up)
    setup_seconds = time.perf_counter() - t_start
    scene_unit = float(opts.scene_unit or source.metadata.get("unit_m", 1.0))
    curvature_pass = rb.skeleton.kind == "chain" and opts.stretch == "physical"
    bar.passes(2 if curvature_pass else 1, "stretching model" if curvature_pass else "fitting")
    plan = plan_stretch(fitting, rb, opts, scene_unit, sample, bar)
    steps = qz.steps_for_error(rb.rig, rest.skin_error, None if plan.mode == "none" else plan.max_scale)
    groups, moving = prepare_groups(source, rb, rest, opts)
    return Prepared(source, opts, frame_times, cleaner, rest, rb, plan, steps, scene_unit, trial, setup_seconds,
                    time.perf_counter() - t_start, groups, moving)


def group_bound(name: str, rest: RestPose, opts: EncodeOptions) -> float:
    """A group's bound: its own (``group_max_error``, ``group_max_error_rel``) or the archive's."""
    if opts.group_max_error and name in opts.group_max_error:
        return float(opts.group_max_error[name])
    if opts.group_max_error_rel and name in opts.group_max_error_rel:
        return float(opts.group_max_error_rel[name]) * rest.bbox_diagonal
    return rest.max_error


def prepare_groups(source: Source, rb: RigBuild, rest: RestPose, opts: EncodeOptions) -> tuple[list, list]:
    """The PGRP payloads of the input's particle groups (spec section 16), the surface's first,
    and the sources of the moving ones; none without a residual layer or with ``groups`` off."""
    if not (opts.groups and opts.residual and source.groups):
        return [], []
    names = [source.surface_name] + [g.name for g in source.groups]
    unknown = set(opts.group_max_error or {}) | set(opts.group_max_error_rel or {})
    unknown -= set(names)
    if unknown:
        raise InputError(f"{source.name}: no group named {', '.join(sorted(unknown))}; the input has "
                         f"{', '.join(names)}")
    if len(set(names)) != len(names):
        raise InputError(f"{source.name}: group names must differ, found {names}")
    if len(names) > layout.MAX_GROUPS:
        raise InputError(f"{source.name}: {len(names)} groups, at most {layout.MAX_GROUPS}")
    groups = [check_group(g, source.name) for g in source.groups]
    surface_ids = np.arange(source.vertex_count) if source.source_ids is None else np.asarray(source.source_ids)
    if surface_ids.min() < 0 or surface_ids.max() >= 1 << 32:
        raise InputError(f"{source.name}: with particle groups every id is in 0 .. 2^32 - 1; the surface's source "
                         f"ids reach {int(surface_ids.min())} .. {int(surface_ids.max())}")
    same = repeated_id([surface_ids] + [g.ids for g in groups])
    if same is not None:
        raise InputError(f"{source.name}: particle id {same} belongs to two particles (the surface's "
                         "and the groups' ids must all differ)")
    surface_bound = group_bound(source.surface_name, rest, opts)
    if surface_bound != rest.max_error:
        raise InputError(f"{source.name}: the surface's bound is the archive's (max_error), not a group bound")
    encoded = [grp.EncodedGroup(source.surface_name, layout.KIND_SURFACE, 0, rb.rig.vertex_count, rest.max_error,
                                grp.surface_payload(source.surface_name, rb.rig.vertex_count, rest.max_error,
                                                    source.attribute), None, None)]
    moving = []
    for i, gs in enumerate(groups, start=1):
        encoded.append(grp.encode_group(gs, i, rb.rig, group_bound(gs.name, rest, opts),
                                        weighting=opts.group_weighting, weight_size=opts.weight_bits // 8))
        if encoded[-1].moving:
            moving.append(gs)
    return encoded, moving


def encode_range(prep: Prepared, start: int, stop: int, *, measure: bool = True, progress=None) -> EncodedRange:
    """Stage 4 and the writer over frames ``start:stop`` (``start`` a multiple of
    :attr:`Prepared.range_unit`): fit each chunk of frames, quantize it in closed loop, code its
    blocks. A pure function of ``prep`` and the range, so a worker can run it."""
    if start % prep.range_unit or not 0 <= start < stop <= prep.source.frame_count:
        raise InputError(f"frame range {start}:{stop}: expected a start at a multiple of {prep.range_unit} "
                         f"inside 0:{prep.source.frame_count}")
    opts, source, cleaner = prep.opts, prep.source, prep.cleaner
    writer = prep.writer(first_frame=start)
    if measure and writer.residual is not None:
        for coder in [writer.residual] + writer.group_coders:
            coder.measure = metrics.ErrorAccumulator()
    measured = _Measure(prep.rb, prep.plan) if measure else None
    fit_seconds = 0.0
    for s0, block in source.chunks(opts.chunk_frames, start, stop):
        t0 = time.perf_counter()
        motion = fit_chunk(prep.rb, prep.plan, s0, cleaner(block)[0], prep.frame_times[s0:s0 + len(block)], opts)
        fit_seconds += time.perf_counter() - t0
        group_x = [g.frames(s0, s0 + len(block)) for g in prep.group_sources]
        decoded = writer.add(motion, positions=block if opts.residual else None, groups=group_x)
        if measured is not None:
            measured.add(s0, block, motion, decoded)
        if progress is not None:
            progress.update(len(block))
    coder = writer.residual
    return EncodedRange(start, stop, writer.take_blocks(), None if coder is None else coder.stats,
                        None if coder is None else coder.measure, measured, set(cleaner.flagged), fit_seconds,
                        [(c.stats, c.measure) for c in writer.group_coders])


def _collect(writer: ArchiveWriter, parts: list[EncodedRange]) -> tuple[_Measure | None, set, float]:
    """Append the ranges' blocks to the archive's writer in frame order, and merge what the
    report needs: residual statistics into the writer's coder, the measures, the outliers."""
    parts = sorted(parts, key=lambda p: p.start)
    measured, flagged, fit_seconds = None, set(), 0.0
    coder = writer.residual
    for part in parts:
        writer.add_blocks(part.blocks)
        flagged |= part.flagged
        fit_seconds += part.fit_seconds
        if part.measured is not None:
            if measured is None:
                measured = part.measured
            else:
                measured.merge(part.measured)
        if coder is not None:
            for c, (stats, measure) in zip([coder] + writer.group_coders,
                                           [(part.residual_stats, part.residual_measure)] + part.group_stats):
                c.stats.merge(stats)
                if measure is not None:
                    if c.measure is None:
                        c.measure = metrics.ErrorAccumulator()
                    c.measure.merge(measure)
    return measured, flagged, fit_seconds


def encode_source(source: Source, path=None, options: EncodeOptions | None = None, *, progress: bool = False,
                  metadata: dict | None = None, times=None, measure: bool = True, client=None) -> EncodeResult:
    """Encode every frame of ``source``; write ``path`` atomically if given, else return bytes.

    With ``client`` (a ``dask.distributed.Client``) the rig is built here once (stages 1-3) and
    ranges of frames (whole blocks) are fitted and coded on the cluster's workers, then
    assembled in order: the bytes are those of the one-process encode. The workers read
    ``source`` themselves (a file-backed source sends its file name; an in-memory one sends its
    arrays to each worker once)."""
    opts = (options or EncodeOptions()).check()
    t_start = time.perf_counter()
    if path is not None:
        out_dir = Path(path).parent if str(Path(path).parent) else Path(".")
        if not out_dir.is_dir():
            raise InputError(f"{path}: output directory {out_dir} does not exist")
    bar = _Progress(progress, source.frame_count)
    try:
        prep = prepare(source, opts, times=times, progress=bar)
        bar.stage("fitting")
        writer = prep.writer(_metadata(source, opts, prep.rb, prep.plan, prep.rest, prep.scene_unit, metadata))
        if client is None:
            parts = [encode_range(prep, 0, source.frame_count, measure=measure, progress=bar)]
        else:
            from .parallel import map_ranges
            parts = map_ranges(client, prep, measure=measure, progress=bar)
        measured, flagged, fit_seconds = _collect(writer, parts)
        data = writer.finish()
        if path is not None:
            with atomic_output(path) as fh:
                fh.write(data)
    finally:
        bar.close()
    rest, rb, plan = prep.rest, prep.rb, prep.plan
    seconds = {"total": time.perf_counter() - t_start, "setup": prep.setup_seconds, "fit": fit_seconds}
    report = _report(source, rb, plan, rest, len(data), seconds)
    report.update(prep.trial, influences=rb.rig.influences)
    report["prepare_seconds"] = prep.seconds
    if client is not None:
        report["ranges"] = len(parts)
    if measured is not None:
        report.update(measured.report(rest.bbox_diagonal))
    if writer.residual is not None:
        report.update(_residual_report(writer.residual, rest, measured is not None, sorted(flagged)))
    if prep.groups:
        report["groups"] = _groups_report(prep, writer, len(data), source.frame_count)
        raw = sum(12 * g["count"] * (1 if g["kind"] == "static" else source.frame_count) for g in report["groups"])
        report["ratio_all_particles"] = raw / len(data)
    return EncodeResult(None if path is not None else data, Path(path) if path is not None else None, rb.rig, report)


def encode(positions, faces, path=None, *, times=None, metadata=None, progress: bool = False,
           source_ids=None, client=None, groups=None, attribute=None, surface_name: str = "surface", **options):
    """Encode frames ``positions`` [F, N, 3] with triangles ``faces`` [M, 3] into an archive.

    Returns the archive's bytes, or the :class:`~pathlib.Path` written when ``path`` is given.
    With ``client`` (a ``dask.distributed.Client``) ranges of blocks are coded on its workers,
    to the same bytes (:func:`encode_source`). ``groups``: the simulation's other particles as
    particle groups (spec section 16), dicts ``{"name": "liquid", "kind": "carried", "positions":
    [F, G, 3], "ids": [G], "attribute": [G]}`` (kind ``interior``, ``carried`` or ``static``, whose
    positions are [G, 3]; ids by default the integers after the surface's); ``attribute`` [N] and
    ``surface_name`` name the surface's. Options are the fields of :class:`EncodeOptions` (``bones=30, skeleton="auto",
    stretch="physical", refine_weights=None, influences=4, max_error=None, max_error_rel=None,
    block_frames=None, scene_unit=None, up=None, ...``).

    Examples
    --------
    A tube bending over 4 frames (run from the repository, ``examples/worm-slice.npz`` is a real
    one):

    >>> import numpy as np, trimesh, stretchskin
    >>> tube = trimesh.creation.cylinder(radius=1.0, height=10.0, sections=12)
    >>> tube = tube.subdivide().subdivide()
    >>> v = np.asarray(tube.vertices)
    >>> bend = np.stack([v + np.outer(0.05 * f * v[:, 2] ** 2, [1.0, 0.0, 0.0]) for f in range(4)])
    >>> data = stretchskin.encode(bend.astype(np.float32), tube.faces, bones=6)
    >>> archive = stretchskin.open(data)
    >>> archive.frames().shape == (4, len(v), 3)
    True
    """
    unknown = set(options) - set(EncodeOptions.__dataclass_fields__)
    if unknown:
        raise InputError(f"unknown encode option(s): {', '.join(sorted(unknown))}")
    source = from_arrays(positions, faces, times=times, metadata=metadata, source_ids=source_ids, groups=groups,
                         attribute=attribute, surface_name=surface_name)
    result = encode_source(source, path, EncodeOptions(**options), progress=progress, measure=False, client=client)
    return result.path if path is not None else result.data
