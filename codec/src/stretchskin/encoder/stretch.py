"""Stretching: per frame and bone the scale factors along the bone's rest axes (encoder stage 3;
the paper's Section 3 and 4.3).

Takes the skeleton, the rest pose and per-frame measurements of the body; gives scales
[F, B, 3] along the rest axes (along the bone, across it in the floor plane, along up).

``none``
    No scales: plain rigid skinning, the paper's baseline.
``physical`` (the paper)
    Every chain segment is a cylinder of width ``w`` (the mean SDF of its vertices), length
    ``l`` and mass ``m = density * pi (w/2)^2 l``, supported from the top and stretched by its own
    weight: ``dw = m g pi / (2 E l)`` (Eq. 6), so its compression factor is
    ``c = dw / w = density pi^2 g w / (8 E)``. The segment is compressed along gravity by
    ``1 - c`` and widened across gravity and skeleton by ``1 / (1 - c)`` (its cross-section, hence
    its volume, kept). The length factor of every segment is ``Psi(kappa) / L`` (Eq. 8), where
    ``kappa`` is the total curvature of the skeleton (Eq. 7, the sum of the angles between
    consecutive segments), ``L`` the rest length of the skeleton and ``Psi`` a line fitted by least
    squares to the archive's own frames (length against curvature; its R^2 is reported; the
    paper found ``Psi = -10.191 kappa + 306.03`` with R^2 = 0.9761). The rest pose (frame 0, the
    bind pose) is the unloaded body; the gravity compression applies from frame 1 on.

    **Units and calibration.** Table 1 of the paper in SI units (l = 0.88 mm, w = 0.085 mm,
    m = 2 ug, E = 3770 Pa, g = 9.81 m/s^2) gives ``dw = 9.29e-9 m`` by Eq. 6, a compression of
    about 1e-4, *not* the ``1.022e-2 mm`` (12%) the paper states: its number comes out of the bare
    values with m = 2 (mg) and l = 0.8 (mm), i.e. mixed units. Real frames do flatten by about
    that much (the OpenWorm pair: height x0.872, width x1.164), so the code keeps Eq. 6's form
    (compression proportional to each segment's width, thicker segments flatten more) and, by
    default, calibrates ``E`` from the first frames: the least-squares ``K`` of
    ``c_measured = K w`` over the segments and frames 1..``calibration_frames``, where
    ``c_measured = 1 - s_up`` comes from the per-bone least-squares scale fit, and
    ``E = density pi^2 g / (8 K)``. Both the Table 1 value and the calibrated one are stored in
    the archive's metadata ("stretch"), with Psi, R^2, the segment widths and lengths, the
    compression factors and the per-frame curvature (``kappa_f16le``: float16, little-endian, one
    per frame; the encoder uses the rounded values), from which the stored scales are reproduced
    by :func:`physical_scales` (before quantization). ``calibrate=False`` uses ``E`` as given (Table 1 by default).
``fitted`` (beyond the paper)
    Per bone and frame the least-squares scale along the bone's rest axes
    (:func:`stretchskin.encoder.transforms.fit_transforms` with ``scale_mode="fitted"``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Table 1 of the paper (McCulloch & Gems 2003; Sznitman et al. 2010), SI units.
TABLE1 = {"length_m": 0.88e-3, "width_m": 0.085e-3, "mass_kg": 2e-9, "E_pa": 3770.0}
G = 9.81
DENSITY = TABLE1["mass_kg"] / (math.pi * (TABLE1["width_m"] / 2) ** 2 * TABLE1["length_m"])   # ~400.6 kg/m^3
MODES = ("none", "physical", "fitted")


def eq6_dw(mass_kg, g, E_pa, length_m):
    """Paper Eq. 6: ``dw = m g pi / (2 E l)`` (metres when the inputs are SI)."""
    return np.asarray(mass_kg) * g * np.pi / (2.0 * E_pa * np.asarray(length_m))


def compression(width_m, density, g, E_pa):
    """``dw / w`` of a cylinder of width ``w`` whose mass is ``density * pi (w/2)^2 l``: the length
    cancels, ``c = density pi^2 g w / (8 E)``."""
    return density * np.pi ** 2 * g * np.asarray(width_m) / (8.0 * E_pa)


def fit_psi(kappa, length) -> tuple[float, float, float]:
    """Least-squares line ``Psi(kappa) = a kappa + b`` and its R^2."""
    k = np.asarray(kappa, dtype=np.float64)
    l = np.asarray(length, dtype=np.float64)
    if len(k) < 2 or np.ptp(k) <= 1e-12:
        return 0.0, float(l.mean()), 1.0
    a, b = np.polyfit(k, l, 1)
    resid = l - (a * k + b)
    tot = np.sum((l - l.mean()) ** 2)
    r2 = 1.0 - float(np.sum(resid ** 2) / tot) if tot > 0 else 1.0
    return float(a), float(b), r2


@dataclass(frozen=True)
class PhysicalModel:
    """Parameters of the physical model (see the module docstring); all msgpack-able via :meth:`metadata`."""
    E_pa: float
    E_table_pa: float
    density: float
    g: float
    scene_unit_m: float
    psi: tuple[float, float]
    r2: float
    rest_length: float
    segment_width: np.ndarray
    segment_length: np.ndarray
    compression: np.ndarray
    calibrated: bool
    calibration_frames: int
    loaded_from_frame: int = 1
    dw_table_m: float = field(default=0.0)

    def length_factor(self, kappa) -> np.ndarray:
        a, b = self.psi
        return np.clip((a * np.asarray(kappa) + b) / self.rest_length, 0.5, 2.0)

    @classmethod
    def from_metadata(cls, meta: dict) -> "PhysicalModel":
        """The model back from an archive's ``metadata["stretch"]``."""
        return cls(float(meta["E"]), float(meta["E_table"]), float(meta["density"]), float(meta["g"]),
                   float(meta["scene_unit"]), tuple(meta["psi"]), float(meta["psi_r2"]), float(meta["rest_length"]),
                   np.asarray(meta["segment_width"], dtype=np.float64),
                   np.asarray(meta["segment_length"], dtype=np.float64),
                   np.asarray(meta["compression"], dtype=np.float64), bool(meta["E_calibrated"]),
                   int(meta["calibration_frames"]), int(meta["loaded_from_frame"]), float(meta["dw_table1_si_m"]))

    def metadata(self, kappa=None) -> dict:
        out = {"model": "physical", "E": self.E_pa, "E_table": self.E_table_pa, "E_calibrated": self.calibrated,
               "calibration_frames": self.calibration_frames, "density": self.density, "g": self.g,
               "scene_unit": self.scene_unit_m, "psi": [self.psi[0], self.psi[1]], "psi_r2": self.r2,
               "rest_length": self.rest_length, "segment_width": [float(x) for x in self.segment_width],
               "segment_length": [float(x) for x in self.segment_length],
               "compression": [float(x) for x in self.compression], "loaded_from_frame": self.loaded_from_frame,
               "dw_table1_si_m": self.dw_table_m, "axes": ["along bone", "across (floor plane)", "up"]}
        if kappa is not None:
            out["kappa_f16le"] = np.asarray(kappa).astype("<f2").tobytes()
        return out


def segment_geometry(skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Width (mean SDF of each segment's vertices) and length of every chain segment [B] (scene units)."""
    b = skeleton.bone_count
    counts = np.bincount(skeleton.labels, minlength=b)
    width = np.bincount(skeleton.labels, weights=skeleton.sdf, minlength=b) / np.maximum(counts, 1)
    width = np.where(counts > 0, width, np.median(skeleton.sdf))
    length = np.linalg.norm(np.diff(skeleton.joints, axis=0), axis=1)
    return width, length


def physical_model(skeleton, kappa, length, *, scene_unit_m: float, E_pa: float = TABLE1["E_pa"],
                   density: float = DENSITY, g: float = G, calibrate: bool = True,
                   measured_up=None, calibration_frames: int = 0) -> PhysicalModel:
    """Build the model: Psi from (kappa, length) of every frame; E from Table 1, or calibrated from
    ``measured_up`` [n, B] (the least-squares up-axis scales of frames 1..n)."""
    width, seg_len = segment_geometry(skeleton)
    a, b, r2 = fit_psi(kappa, length)
    rest_length = float(seg_len.sum())
    w_m = width * scene_unit_m
    E = float(E_pa)
    calibrated = False
    if calibrate and measured_up is not None and len(measured_up):
        c_meas = 1.0 - np.asarray(measured_up, dtype=np.float64)             # n, B
        inner = slice(1, -1) if skeleton.bone_count > 4 else slice(None)     # the tips are no cylinders
        cm = c_meas[:, inner]
        wm = np.broadcast_to(w_m[inner], cm.shape)
        k = float(np.sum(cm * wm) / max(np.sum(wm * wm), 1e-300))
        if k > 0:
            E = density * np.pi ** 2 * g / (8.0 * k)
            calibrated = True
        else:
            E = math.inf
            calibrated = True
    c = compression(w_m, density, g, E) if math.isfinite(E) else np.zeros_like(w_m)
    c = np.clip(c, 0.0, 0.5)
    dw_table = float(eq6_dw(TABLE1["mass_kg"], g, TABLE1["E_pa"], TABLE1["length_m"]))
    return PhysicalModel(E, float(E_pa), float(density), float(g), float(scene_unit_m),
                         (a, b), r2, rest_length, width, seg_len, c, calibrated, int(calibration_frames),
                         dw_table_m=dw_table)


def physical_scales(model: PhysicalModel, kappa, frame_index) -> np.ndarray:
    """Scales [F, B, 3] (along, across, up) of the frames with curvature ``kappa`` [F] and indices ``frame_index``."""
    kappa = np.asarray(kappa, dtype=np.float64)
    loaded = (np.asarray(frame_index) >= model.loaded_from_frame)[:, None]
    c = np.where(loaded, model.compression[None, :], 0.0)                       # F, B
    lam = model.length_factor(kappa)[:, None] * np.ones_like(c)
    return np.stack([lam, 1.0 / (1.0 - c), 1.0 - c], axis=-1)
