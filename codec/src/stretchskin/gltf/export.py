"""Export an archive as a skinned, animated glTF 2.0 binary (.glb) (docs/gltf.md).

Takes a decoded archive (:func:`stretchskin.open`; it uses the rig, the quantized weights, the
motion and the frame times of spec sections 4-10); gives one GLB file, written atomically, that
every glTF viewer plays without stretchskin code:

* the bind pose as one skinned triangle primitive: POSITION, NORMAL (rest-pose normals),
  JOINTS_n / WEIGHTS_n (the archive's own integer weights, u8 or u16, exact sums; more than
  four influences use a second set), and the archive's faces as indices;
* one joint node per bone (:mod:`.mapping`), all children of one ``skeleton`` node that turns
  the archive's axes and unit into glTF's (+Y up, metres), and the inverse bind matrices;
* one animation, per joint a translation, rotation and (if the archive has scale) scale
  channel with LINEAR interpolation, sampled at the archive's frame times.

The glTF container (JSON, buffers, GLB chunks) is written by pygltflib.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import mapping
from .quantize import quantize_normals, quantize_positions, quantize_rotations
from .skinweights import joint_weight_sets, rest_normals

GENERATOR = "stretchskin export-gltf"
KHR_DRACO = "KHR_draco_mesh_compression"
KHR_QUANT = "KHR_mesh_quantization"

# glTF component types and buffer targets (glTF 2.0, 3.6.2.2 and 5.11)
BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
_COMPONENT = {np.dtype(np.int8): BYTE, np.dtype(np.uint8): UNSIGNED_BYTE, np.dtype(np.int16): SHORT,
              np.dtype(np.uint16): UNSIGNED_SHORT, np.dtype(np.uint32): UNSIGNED_INT,
              np.dtype(np.float32): FLOAT}
_TYPE = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_gltf` wrote."""

    path: Path
    bytes: int
    frames: tuple[int, int]          # archive frames start:stop
    duration: float                  # seconds of animation
    vertices: int                    # in the glTF primitive (after Draco, if used)
    joints: int
    extensions: tuple[str, ...]
    sections: dict = field(default_factory=dict)   # bytes of the binary chunk per part
    dropped_residual: float | None = None  # the archive's largest residual coordinate: glTF plays the skin alone


def parse_frames(spec, frame_count: int, *, label: str = "frames") -> tuple[int, int]:
    """``None`` (all), ``"A:B"`` (A included, B excluded; either side may be empty, negatives count
    from the end), ``"N"`` or an int (frame N), a slice or a ``(start, stop)`` pair, as a checked
    ``(start, stop)`` with ``0 <= start < stop <= frame_count``. ``label`` names the argument in
    the messages."""
    valid = f"the archive has {frame_count} frames, 0:{frame_count}"
    single = False
    if spec is None:
        return 0, frame_count
    if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
        start, stop, single = int(spec), None, True
    elif isinstance(spec, slice):
        if spec.step not in (None, 1):
            raise InputError(f"{label}: a step is not supported, got {spec}")
        start, stop = spec.start, spec.stop
    elif isinstance(spec, str):
        m = re.fullmatch(r"\s*(-?\d*)\s*:\s*(-?\d*)\s*", spec)
        one = re.fullmatch(r"\s*(-?\d+)\s*", spec)
        if one:
            start, stop, single = int(one.group(1)), None, True
        elif m:
            start, stop = (int(x) if x else None for x in m.groups())
        else:
            raise InputError(f"{label} {spec}: expected A:B with integers A and B (e.g. 0:100, :50, 10:, -10:) "
                             f"or a single frame N; {valid}")
    else:
        try:
            start, stop = spec
        except (TypeError, ValueError):
            raise InputError(f"{label}: expected 'A:B', a slice or a (start, stop) pair, got {spec!r}") from None
    text = spec if isinstance(spec, str) else repr(spec)
    if single:
        i = start + frame_count if start < 0 else start
        if not 0 <= i < frame_count:
            raise InputError(f"{label} {text}: frame {start} is outside the archive; {valid}")
        return i, i + 1
    a = 0 if start is None else (start + frame_count if start < 0 else start)
    b = frame_count if stop is None else (stop + frame_count if stop < 0 else stop)
    for name, given, value in (("start", start, a), ("stop", stop, b)):
        if not 0 <= value <= frame_count:
            raise InputError(f"{label} {text}: the {name} {given} is outside the archive; {valid}")
    if a > b:
        raise InputError(f"{label} {text}: the range is reversed (start {a} is after stop {b}); "
                         f"expected A:B with A < B; {valid}")
    if a == b:
        raise InputError(f"{label} {text}: the range is empty (start = stop = {a}); "
                         f"expected A:B with A < B (B is excluded); {valid}")
    return a, b


def _times(archive_times: np.ndarray, start: int, stop: int, fps: float | None) -> np.ndarray:
    if fps is not None:
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"fps: expected a positive number, got {fps}")
        t = np.arange(stop - start, dtype=np.float64) / float(fps)
    else:
        t = np.asarray(archive_times[start:stop], dtype=np.float64) - float(archive_times[start])
    t32 = t.astype(np.float32)
    if len(t32) > 1 and np.any(np.diff(t32) <= 0):
        f = int(np.argmax(np.diff(t32) <= 0)) + 1 + start
        raise InputError(f"frame times are not strictly increasing in float32 (as glTF stores them) at "
                         f"frame {f} ({t[f - start - 1]!r} then {t[f - start]!r} s after the first); "
                         f"give --fps to play the frames at a fixed rate")
    return t32


class _Blob:
    """The GLB binary chunk: bufferViews aligned to 4 bytes, accessors on them."""

    def __init__(self, gltf, pg):
        self.gltf, self.pg = gltf, pg
        self.parts: list[bytes] = []
        self.size = 0
        self.sections: dict[str, int] = {}

    def view(self, data: bytes, section: str, target=None, stride=None) -> int:
        pad = -self.size % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        self.gltf.bufferViews.append(self.pg.BufferView(buffer=0, byteOffset=self.size, byteLength=len(data),
                                                        target=target, byteStride=stride))
        self.parts.append(data)
        self.size += len(data)
        self.sections[section] = self.sections.get(section, 0) + len(data) + pad
        return len(self.gltf.bufferViews) - 1

    def accessor(self, view: int | None, dtype, count: int, components: int, *, offset: int = 0,
                 normalized: bool = False, lo=None, hi=None, name=None) -> int:
        acc = self.pg.Accessor(bufferView=view, byteOffset=offset or None,
                               componentType=_COMPONENT[np.dtype(dtype)], count=int(count),
                               type=_TYPE[components], normalized=True if normalized else None, name=name)
        if lo is not None:
            acc.min, acc.max = [_num(x) for x in lo], [_num(x) for x in hi]
        else:
            acc.min, acc.max = None, None
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def attribute(self, array: np.ndarray, section: str, *, normalized=False, minmax=False, name=None) -> int:
        """A vertex attribute [N, C]; elements padded to 4 bytes (glTF 3.6.2.4)."""
        a = np.ascontiguousarray(array)
        n, c = a.shape
        stride = None
        if (a.itemsize * c) % 4:
            width = -(-a.itemsize * c // 4) * 4 // a.itemsize
            padded = np.zeros((n, width), dtype=a.dtype)
            padded[:, :c] = a
            data, stride = padded.tobytes(), width * a.itemsize
        else:
            data = a.tobytes()
        v = self.view(data, section, target=ARRAY_BUFFER, stride=stride)
        lo, hi = (a.min(0), a.max(0)) if minmax else (None, None)
        return self.accessor(v, a.dtype, n, c, normalized=normalized, lo=lo, hi=hi, name=name)

    def blob(self) -> bytes:
        pad = -self.size % 4
        return b"".join(self.parts) + b"\0" * pad


def _num(x):
    return int(x) if np.issubdtype(type(x), np.integer) else float(x)


def _f32(values) -> list[float]:
    """float32 values for the JSON, in the shortest decimals that parse back to the same float32."""
    return [float(np.format_float_positional(np.float32(x), unique=True, trim="-")) for x in values]


class _Extensions:
    """glTF extensions the file uses, and those it requires."""

    def __init__(self):
        self.used: list[str] = []
        self.required: list[str] = []

    def add(self, name: str):
        self.used.append(name)
        self.required.append(name)


def _mesh(pg, gltf, blob, ext, rig, archive, *, draco, quantize, normals, draco_bits):
    """The bind-pose mesh with joints and weights; returns its vertex count and the map from
    quantized positions back to scene units (None unless ``quantize``)."""
    joints, weights = joint_weight_sets(rig.weight_indices, archive.quantized_weights, archive.weight_max,
                                        rig.bone_count)
    vnormals = rest_normals(rig.vertices, rig.faces) if normals else None
    attrs = pg.Attributes()
    if draco:
        indices, prim_ext, vertex_count = _draco_attributes(blob, attrs, rig, vnormals, joints, weights, draco_bits)
        ext.add(KHR_DRACO)
        dequantize = None
    else:
        prim_ext = {}
        indices, vertex_count, dequantize = _plain_attributes(blob, attrs, rig, vnormals, joints, weights, quantize)
        if quantize:
            ext.add(KHR_QUANT)
    gltf.materials.append(pg.Material(
        name="stretchskin", doubleSided=True,
        pbrMetallicRoughness=pg.PbrMetallicRoughness(baseColorFactor=[0.80, 0.72, 0.62, 1.0],
                                                     metallicFactor=0.0, roughnessFactor=0.7)))
    gltf.meshes.append(pg.Mesh(name="bind pose", primitives=[
        pg.Primitive(attributes=attrs, indices=indices, material=0, mode=4, extensions=prim_ext)]))
    return vertex_count, dequantize


def _draco_attributes(blob, attrs, rig, vnormals, joints, weights, draco_bits):
    """KHR_draco_mesh_compression: accessors without bufferViews, the Draco stream in one view."""
    from .draco import encode_primitive
    dp = encode_primitive(rig.vertices, rig.faces, vnormals, joints, weights, position_bits=draco_bits)
    view = blob.view(dp.data, "mesh (draco)")
    p = dp.decoded["POSITION"]
    attrs.POSITION = blob.accessor(None, np.float32, len(p), 3, lo=p.min(0), hi=p.max(0), name="POSITION")
    if vnormals is not None:
        attrs.NORMAL = blob.accessor(None, np.float32, len(p), 3, name="NORMAL")
    for s in range(len(joints)):
        setattr(attrs, f"JOINTS_{s}", blob.accessor(None, joints[s].dtype, len(p), 4, name=f"JOINTS_{s}"))
        setattr(attrs, f"WEIGHTS_{s}", blob.accessor(None, weights[s].dtype, len(p), 4, normalized=True,
                                                     name=f"WEIGHTS_{s}"))
    itype = np.uint16 if len(p) <= 65535 else np.uint32
    indices = blob.accessor(None, itype, dp.decoded["indices"].size, 1, name="indices")
    return indices, {KHR_DRACO: {"bufferView": view, "attributes": dict(dp.attribute_ids)}}, len(p)


def _plain_attributes(blob, attrs, rig, vnormals, joints, weights, quantize):
    """Float attributes, or integers under KHR_mesh_quantization; the faces as indices."""
    dequantize = None
    if quantize:
        qpos, dequantize = quantize_positions(rig.vertices)
        attrs.POSITION = blob.attribute(qpos, "positions", minmax=True, name="POSITION")
        if vnormals is not None:
            attrs.NORMAL = blob.attribute(quantize_normals(vnormals), "normals", normalized=True, name="NORMAL")
    else:
        attrs.POSITION = blob.attribute(np.asarray(rig.vertices, dtype=np.float32), "positions", minmax=True,
                                        name="POSITION")
        if vnormals is not None:
            attrs.NORMAL = blob.attribute(vnormals, "normals", name="NORMAL")
    for s in range(len(joints)):
        setattr(attrs, f"JOINTS_{s}", blob.attribute(joints[s], "joints+weights", name=f"JOINTS_{s}"))
        setattr(attrs, f"WEIGHTS_{s}", blob.attribute(weights[s], "joints+weights", normalized=True,
                                                      name=f"WEIGHTS_{s}"))
    nv = rig.vertex_count
    itype = np.uint8 if nv <= 255 else np.uint16 if nv <= 65535 else np.uint32
    faces = np.ascontiguousarray(rig.faces, dtype=itype).reshape(-1)
    iview = blob.view(faces.tobytes(), "indices", target=ELEMENT_ARRAY_BUFFER)
    return blob.accessor(iview, itype, faces.size, 1, name="indices"), nv, dequantize


def _skeleton(pg, gltf, blob, rig, metadata, dequantize, scene_axes):
    """Nodes 0 (mesh) and 1 (skeleton, carrying the scene axes), the flat joints 2.., the skin."""
    b = rig.bone_count
    names = metadata.get("bone_names") or [f"bone_{j}" for j in range(b)]
    rest = mapping.joint_tracks(rig.orientations, np.tile([1.0, 0.0, 0.0, 0.0], (1, b, 1)),
                                np.asarray(rig.pivots)[None], None)
    skeleton = pg.Node(name="skeleton", children=list(range(2, 2 + b)))
    if scene_axes:
        q, unit = mapping.scene_transform(metadata)
        if not np.allclose(q, [1, 0, 0, 0]):
            skeleton.rotation = [float(x) for x in mapping.wxyz_to_xyzw(q)]      # float64: exact unit
        if unit != 1.0:
            skeleton.scale = [unit] * 3
    gltf.nodes.append(pg.Node(name="mesh", mesh=0, skin=0))
    gltf.nodes.append(skeleton)
    for j in range(b):
        gltf.nodes.append(pg.Node(name=str(names[j]), translation=_f32(rest.translations[0, j]),
                                  rotation=_f32(rest.rotations[0, j])))
    ibm = mapping.inverse_bind_matrices(rig.pivots, rig.orientations, dequantize)
    ibm_cm = np.ascontiguousarray(np.swapaxes(ibm, -1, -2), dtype=np.float32)     # glTF: column-major
    ibm_acc = blob.accessor(blob.view(ibm_cm.tobytes(), "inverse bind matrices"), np.float32, b, 16,
                            name="inverse bind matrices")
    gltf.skins.append(pg.Skin(name="bones", inverseBindMatrices=ibm_acc, skeleton=1, joints=list(range(2, 2 + b))))
    gltf.scenes.append(pg.Scene(name="stretchskin", nodes=[0, 1]))
    gltf.scene = 0


def _animation(pg, gltf, blob, rig, motion, times, quantize):
    """One sampler per joint and path (translation, rotation, scale), all on one time accessor."""
    n, b = len(times), rig.bone_count
    tracks = mapping.joint_tracks(rig.orientations, motion.rotations, motion.translations, motion.scales)
    t_acc = blob.accessor(blob.view(times.tobytes(), "animation"), np.float32, n, 1,
                          lo=[times[0]], hi=[times[-1]], name="times")
    anim = pg.Animation(name="stretchskin")
    channels = [("translation", np.swapaxes(tracks.translations, 0, 1).astype(np.float32), 3, False)]
    rot = np.swapaxes(tracks.rotations, 0, 1)
    channels.append(("rotation", quantize_rotations(rot) if quantize else rot.astype(np.float32), 4, quantize))
    if tracks.scales is not None:
        channels.append(("scale", np.swapaxes(tracks.scales, 0, 1).astype(np.float32), 3, False))
    for path, data, comps, normalized in channels:
        data = np.ascontiguousarray(data)
        view = blob.view(data.tobytes(), "animation")
        per_joint = n * comps * data.itemsize
        for j in range(b):
            acc = blob.accessor(view, data.dtype, n, comps, offset=j * per_joint, normalized=normalized)
            anim.samplers.append(pg.AnimationSampler(input=t_acc, output=acc, interpolation=None))  # LINEAR
            anim.channels.append(pg.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                     target=pg.AnimationChannelTarget(node=2 + j, path=path)))
    gltf.animations.append(anim)


def _container(pg, gltf, blob, ext, archive, start, stop, fps) -> bytes:
    """The asset (with the archive's provenance in extras), the buffer, and the GLB bytes."""
    from .._version import __version__
    extras = {"stretchskin": {"version": __version__, "frames": [start, stop],
                              "time_of_first_frame": float(archive.times[start])}}
    if fps is not None:
        extras["stretchskin"]["fps"] = float(fps)
    for key in ("unit", "unit_m", "producer"):
        if key in archive.metadata:
            extras["stretchskin"][key] = archive.metadata[key]
    gltf.asset = pg.Asset(version="2.0", generator=f"{GENERATOR} {__version__} (pygltflib)", extras=extras)
    gltf.extensionsUsed = ext.used
    gltf.extensionsRequired = ext.required
    data = blob.blob()
    gltf.buffers.append(pg.Buffer(byteLength=len(data)))
    gltf.set_binary_blob(data)
    return b"".join(gltf.save_to_bytes())


def export_gltf(archive_or_path, out_path, frames=None, draco: bool = False, fps: float | None = None, *,
                quantize: bool = False, normals: bool = True, scene_axes: bool = True,
                draco_bits: int | None = None, overwrite: bool = True) -> ExportReport:
    """Write ``archive_or_path`` (an archive from :func:`stretchskin.open`, a path or bytes) as a GLB.

    Parameters
    ----------
    out_path : str or os.PathLike
        Written atomically (a temporary file in the same folder, renamed on success).
    frames : None, "A:B", slice or (start, stop)
        Archive frames to export (default all). The animation starts at time 0.
    draco : bool
        Compress the mesh with KHR_draco_mesh_compression (extension required by the file).
    fps : float, optional
        Play frame ``start + i`` at ``i / fps`` seconds instead of at the archive's own times
        (shifted to start at 0). The samples are the archive's frames either way: nothing is
        resampled or interpolated.
    quantize : bool
        Store positions as integers (u16 indices on the archive's own Draco grid when it has one,
        which is lossless, else i16) and normals as i8 (KHR_mesh_quantization, required by the
        file; not with ``draco``, which quantizes the mesh itself), and rotations as normalized
        i16 (core glTF). Measured: adds 2e-6 to 6e-6 of the bounding-box diagonal; docs/gltf.md.
    normals : bool
        Include rest-pose vertex normals (smooth shading; glTF viewers shade flat without them).
    scene_axes : bool
        Turn the archive's up axis (META ``up``, else minus ``gravity``) to glTF's +Y and scale
        by ``unit_m`` to metres, on the skeleton node. ``False`` keeps the archive's coordinates.
    draco_bits : int, optional
        Draco position bits (default: the smallest depth that re-quantizes the archive's own bind
        pose without change, else 16).
    overwrite : bool
        ``False``: an existing ``out_path`` is a ``FileExistsError`` and keeps its bytes.

    Returns
    -------
    ExportReport

    Examples
    --------
    >>> import os, tempfile, stretchskin.gltf
    >>> out = os.path.join(tempfile.mkdtemp(), "worm.glb")
    >>> r = stretchskin.gltf.export_gltf("tests/vectors/valid/worm-100.ssk", out)   # from the repository
    >>> r.frames, r.joints
    ((0, 100), 30)
    """
    import pygltflib as pg

    from ..container.atomic import atomic_output

    if draco_bits is not None and not (isinstance(draco_bits, int) and 1 <= draco_bits <= 30):
        raise InputError(f"draco_bits: expected an integer from 1 to 30, got {draco_bits!r}")
    if isinstance(archive_or_path, (str, os.PathLike, bytes, bytearray)):
        from .. import open as open_archive
        with open_archive(archive_or_path) as archive:
            return export_gltf(archive, out_path, frames, draco, fps, quantize=quantize, normals=normals,
                               scene_axes=scene_axes, draco_bits=draco_bits, overwrite=overwrite)
    archive = archive_or_path
    rig = archive.rig
    start, stop = parse_frames(frames, archive.frame_count)
    times = _times(archive.times, start, stop, fps)
    motion = archive.motion(start, stop)

    gltf = pg.GLTF2()
    blob = _Blob(gltf, pg)
    ext = _Extensions()
    vertex_count, dequantize = _mesh(pg, gltf, blob, ext, rig, archive, draco=draco, quantize=quantize,
                                     normals=normals, draco_bits=draco_bits)
    _skeleton(pg, gltf, blob, rig, archive.metadata, dequantize, scene_axes)
    _animation(pg, gltf, blob, rig, motion, times, quantize)
    glb = _container(pg, gltf, blob, ext, archive, start, stop, fps)
    with atomic_output(out_path, overwrite=overwrite) as f:
        f.write(glb)
    dropped = None
    if archive.has_residual:         # glTF has no residual layer: say what leaving it out costs
        dropped = max(float(np.abs(archive.residuals(a, min(a + 256, stop))).max()) for a in range(start, stop, 256))
    return ExportReport(Path(out_path), len(glb), (start, stop), float(times[-1]), vertex_count, rig.bone_count,
                        tuple(ext.used), dict(blob.sections), dropped)
