"""The depth sensor: what a real RGB-D camera would report instead of a camera's true depth image.

The one home of the sensor model (docs/guides/sensors.md, "Depth sensor model"). :class:`SensorModel` turns a rendered
z-depth image [m] into a measured one plus a validity mask, and draws each camera's extrinsic
calibration error. Its components, each a field with its unit:

* **axial noise** along the optical axis, growing with depth and with the incidence angle θ between
  the viewing ray and the surface normal: ``σ_z = c0 + c1 z + c2 z² + k_θ θ² / (√z (π/2 − θ)²)`` [m];
  spatially correlated: unit white noise low-pass filtered by a Gaussian of ``correlation_rad``
  (an angle, so the same field at any render size), then scaled by ``σ_z`` per pixel;
* **lateral noise**: each pixel reads the depth of a neighbour displaced by a Gaussian angle of
  ``lateral_sigma_rad`` (rounded to whole pixels), so depth edges wander off the segmentation's;
* **edges**: at a depth discontinuity (a 3x3 neighbourhood spanning more than ``edge_jump_m``) a
  pixel is a *flying pixel* (depth drawn between the neighbourhood's nearest and farthest) with
  probability ``flying_fraction`` or *missing* with probability ``edge_missing_fraction``; a
  stereo or structured-light camera also loses the background just beside a nearer object,
  which its second view (``baseline_m`` to the right) cannot see;
* **grazing angles**: pixels whose surface is seen at more than ``max_incidence_rad`` from its normal
  (normals from the depth image, one-sided differences across edges) are missing;
* **quantisation** of the inverse depth (disparity, ``inverse_depth_step`` [1/m]) and of the depth
  itself (``depth_step_m``); **range**: no depth outside [``min_range_m``, ``max_range_m``];
* **calibration**: each camera's extrinsic pose is believed to be off by a seeded offset, Gaussian
  per axis with ``extrinsic_translation_m`` / ``extrinsic_rotation_rad`` (clipped at 3 σ), so the
  fused views do not line up perfectly;
* **resolution**: the camera has ``resolution_scale`` times the pixels of the scan's render size along
  each axis (``CameraConfig.width`` x ``height``), so the pixel-level effects above (edges, lateral
  read-out, stereo shadow, the depth filter's windows) act at the modelled camera's pixel pitch and a
  thin part (a plug's 2 mm pins) is not erased by pixels several times the camera's own.

``depth_filter`` is what perception does with the measured depth before an object's pixels become
points (:class:`DepthFilter`). ``scaled(k)`` multiplies every noise magnitude by ``k``
(``--sensor-noise-scale``); ``k = 0`` is the ideal sensor. Randomness: every draw comes from the
scan's generator, one seed per camera (:meth:`SensorModel.camera_rng`), so a scan is reproducible and
a worker scans as a serial run does. The ideal sensor draws nothing and changes nothing: its clouds
are those of the plain render.

Presets (:data:`PRESETS`, :func:`get_sensor`) carry the sources of their figures. An installed package adds one
through an entry point of the group ``simassembly.sensors`` (:data:`ENTRY_POINT_GROUP`) whose name is the
preset's and whose value is its :class:`SensorPreset`, ``module:ATTRIBUTE``::

    [project.entry-points."simassembly.sensors"]
    cam = "widget_pkg.sensor:PRESET"        # PRESET = SensorPreset("cam", SensorModel(...), "...", "...")

It is listed by :func:`sensor_names` from the metadata alone and imported when first looked up. A plugin that does
not import, names something other than a preset of its own name, or takes a built-in preset's name is a
:class:`ConfigError` naming its entry point and distribution, at every lookup of that name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage

from .. import plugins
from ..errors import ConfigError, UnknownNameError
from ..geometry import axis_angle_to_matrix, make_pose

_MAX_OCCLUSION_PX = 64  # widest stereo shadow looked for [px]: a disparity jump beyond is cut at this


def _is_real(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_non_negative(cls: str, key: str, v: object) -> None:
    if not (_is_real(v) and math.isfinite(v) and v >= 0):
        raise ConfigError(f"{cls}.{key} = {v!r}: must be a finite number >= 0")


def _check_positive(cls: str, key: str, v: object) -> None:
    if not (_is_real(v) and math.isfinite(v) and v > 0):
        raise ConfigError(f"{cls}.{key} = {v!r}: must be a finite number > 0")


@dataclass(frozen=True)
class DepthFilter:
    """Perception's clean-up of a measured depth image before an object's pixels are back-projected.

    ``consistency_window_px`` (odd, 0 = off): each object pixel is compared with the median depth of the
    same object's valid pixels in this window around it, and dropped when it differs by more than
    ``consistency_tolerance_m`` [m]. Flying pixels and pixels that read the background's depth
    (lateral noise) sit far from their object's own median; an object's border pixels with the right
    depth keep it. ``erode_px``: the object's mask is eroded by this many pixels first (0 = off).
    """

    consistency_window_px: int = 0
    consistency_tolerance_m: float = 0.01
    erode_px: int = 0

    def __post_init__(self) -> None:
        w = self.consistency_window_px
        if not _is_int(w) or w < 0 or (w and (w < 3 or w % 2 == 0)):
            raise ConfigError(f"DepthFilter.consistency_window_px = {w!r}: must be 0 (off) or an odd integer >= 3")
        _check_positive("DepthFilter", "consistency_tolerance_m", self.consistency_tolerance_m)
        if not _is_int(self.erode_px) or self.erode_px < 0:
            raise ConfigError(f"DepthFilter.erode_px = {self.erode_px!r}: must be an integer >= 0")

    @property
    def is_off(self) -> bool:
        return self.consistency_window_px == 0 and self.erode_px == 0

    def object_mask(self, mask: np.ndarray, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """The pixels of one object's ``mask`` (H,W) worth back-projecting from ``depth`` [m] (valid where ``valid``)."""
        keep = mask & valid
        if self.erode_px:
            keep &= ndimage.binary_erosion(mask, iterations=self.erode_px)
        if self.consistency_window_px and keep.any():
            r = self.consistency_window_px // 2
            own = np.pad(np.where(keep, depth, np.nan), r, constant_values=np.nan)
            v, u = np.nonzero(keep)
            windows = np.lib.stride_tricks.sliding_window_view(own, (2 * r + 1, 2 * r + 1))[v, u]
            median = np.nanmedian(windows.reshape(len(v), -1), axis=1)
            bad = np.abs(depth[v, u] - median) > self.consistency_tolerance_m
            keep[v[bad], u[bad]] = False
        return keep


#: The largest ``resolution_scale`` a sensor may state; the scan also needs the render to fit the scene's offscreen
#: buffer (640x480: scale 2 at the default 320x240), which it checks before rendering.
MAX_RESOLUTION_SCALE = 4


@dataclass(frozen=True)
class SensorModel:
    """A depth camera's errors; lengths [m], angles [rad]. The defaults are the ideal sensor (see the module
    docstring for each component). Validated when made: a bad value raises :class:`ConfigError` naming the field."""

    axial_sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)  # (c0 [m], c1 [-], c2 [1/m]) of σ_z(z) = c0 + c1 z + c2 z²
    axial_angle_coeff: float = 0.0  # k_θ [m^1.5] of the incidence term k_θ θ² / (√z (π/2 − θ)²)
    correlation_rad: float = 0.0  # std of the Gaussian low-pass of the axial noise field [rad]; 0: independent pixels
    lateral_sigma_rad: float = 0.0  # std of each pixel's read-out displacement [rad]
    edge_jump_m: float = 0.015  # a 3x3 neighbourhood spanning more depth than this is a discontinuity [m]
    flying_fraction: float = 0.0  # share of discontinuity pixels whose depth mixes foreground and background
    edge_missing_fraction: float = 0.0  # share of discontinuity pixels with no depth
    baseline_m: float = 0.0  # second view's offset along the image's +x [m] (stereo shadow); 0: none
    max_incidence_rad: float = math.pi / 2  # surfaces seen more obliquely than this give no depth
    inverse_depth_step: float = 0.0  # quantisation step of 1/z [1/m] (disparity step / (f b)); 0: none
    depth_step_m: float = 0.0  # quantisation step of the reported depth [m]; 0: none
    min_range_m: float = 0.0
    max_range_m: float = math.inf
    extrinsic_translation_m: float = 0.0  # std per axis of each camera's position error [m]
    extrinsic_rotation_rad: float = 0.0  # std per axis of each camera's orientation error (rotation vector) [rad]
    depth_filter: DepthFilter = field(default_factory=DepthFilter)
    resolution_scale: int = 1  # the camera's pixels per render pixel along each axis (1..MAX_RESOLUTION_SCALE)

    def __post_init__(self) -> None:
        name = "SensorModel"
        c = self.axial_sigma
        if not (isinstance(c, tuple) and len(c) == 3 and all(_is_real(x) and math.isfinite(x) for x in c)):
            raise ConfigError(f"{name}.axial_sigma = {c!r}: must be a tuple of 3 finite numbers (c0 [m], c1, c2 [1/m])")
        c0, c1, c2 = c
        lowest = c0 if c1 >= 0 else (c0 - c1 * c1 / (4 * c2) if c2 > 0 else -math.inf)  # min of σ_z over z >= 0
        if c0 < 0 or c2 < 0 or lowest < -1e-12:
            raise ConfigError(f"{name}.axial_sigma = {c!r}: σ_z(z) = c0 + c1 z + c2 z² must be >= 0 for every depth z >= 0")
        for key in ("axial_angle_coeff", "correlation_rad", "lateral_sigma_rad", "baseline_m", "inverse_depth_step",
                    "depth_step_m", "min_range_m", "extrinsic_translation_m", "extrinsic_rotation_rad"):
            _check_non_negative(name, key, getattr(self, key))
        _check_positive(name, "edge_jump_m", self.edge_jump_m)
        for key in ("flying_fraction", "edge_missing_fraction"):
            v = getattr(self, key)
            if not (_is_real(v) and 0.0 <= v <= 1.0):
                raise ConfigError(f"{name}.{key} = {v!r}: must be a fraction in [0, 1]")
        if self.flying_fraction + self.edge_missing_fraction > 1.0 + 1e-12:
            raise ConfigError(f"{name}.flying_fraction + edge_missing_fraction = "
                              f"{self.flying_fraction + self.edge_missing_fraction!r}: must be <= 1")
        a = self.max_incidence_rad
        if not (_is_real(a) and 0.0 < a <= math.pi / 2):
            raise ConfigError(f"{name}.max_incidence_rad = {a!r}: must be in (0, pi/2]")
        hi = self.max_range_m
        if not (_is_real(hi) and not math.isnan(hi) and hi > self.min_range_m):
            raise ConfigError(f"{name}.max_range_m = {hi!r}: must be a number > min_range_m ({self.min_range_m!r}); inf: no limit")
        if not isinstance(self.depth_filter, DepthFilter):
            raise ConfigError(f"{name}.depth_filter = {self.depth_filter!r}: must be a DepthFilter")
        r = self.resolution_scale
        if not (_is_int(r) and 1 <= r <= MAX_RESOLUTION_SCALE):
            raise ConfigError(f"{name}.resolution_scale = {r!r}: must be an integer from 1 to {MAX_RESOLUTION_SCALE}")

    # ------------------------------------------------------------------ derived models
    @property
    def is_ideal(self) -> bool:
        """True when the sensor changes nothing: the plain render's clouds, no random draws."""
        return self == IDEAL

    @property
    def calibrated(self) -> bool:
        """True when the extrinsics are exact."""
        return self.extrinsic_translation_m == 0.0 and self.extrinsic_rotation_rad == 0.0

    def scaled(self, k: float) -> SensorModel:
        """Every noise magnitude times ``k`` >= 0 (axial and lateral noise, edge fractions (at most 1), stereo
        baseline, quantisation steps, calibration error); ``k = 0`` is the ideal sensor. The range limits, the
        grazing cut-off, the edge threshold, the correlation length and the filter are the camera's and stay."""
        if not (_is_real(k) and math.isfinite(k) and k >= 0):
            raise ConfigError(f"sensor noise scale {k!r}: must be a finite number >= 0")
        if k == 0:
            return IDEAL
        return self if k == 1 else self._times(*[float(k)] * 6)

    def randomised(self, rng: np.random.Generator, low: float, high: float) -> SensorModel:
        """A variant for data augmentation: each group of noise magnitudes (axial, lateral, edge fractions, stereo
        baseline, quantisation, calibration) times its own factor drawn uniformly from [``low``, ``high``]."""
        if not (_is_real(low) and _is_real(high) and 0 <= low <= high and math.isfinite(high)):
            raise ConfigError(f"sensor randomisation range [{low!r}, {high!r}]: needs 0 <= low <= high, finite")
        return self._times(*(float(x) for x in rng.uniform(low, high, size=6)))

    def _times(self, axial: float, lateral: float, edges: float, baseline: float, quantisation: float,
               calibration: float) -> SensorModel:
        fly, miss = min(1.0, edges * self.flying_fraction), min(1.0, edges * self.edge_missing_fraction)
        if fly + miss > 1.0:  # both saturate: keep their ratio
            fly, miss = fly / (fly + miss), miss / (fly + miss)
        return replace(self, axial_sigma=tuple(axial * x for x in self.axial_sigma), axial_angle_coeff=axial * self.axial_angle_coeff,
                       lateral_sigma_rad=lateral * self.lateral_sigma_rad, flying_fraction=fly, edge_missing_fraction=miss,
                       baseline_m=baseline * self.baseline_m, inverse_depth_step=quantisation * self.inverse_depth_step,
                       depth_step_m=quantisation * self.depth_step_m,
                       extrinsic_translation_m=calibration * self.extrinsic_translation_m,
                       extrinsic_rotation_rad=calibration * self.extrinsic_rotation_rad)

    # ------------------------------------------------------------------ the model
    def axial_std(self, z: np.ndarray, incidence: np.ndarray | float = 0.0) -> np.ndarray:
        """σ_z [m] at depth ``z`` [m] and incidence angle ``incidence`` [rad] (below pi/2)."""
        c0, c1, c2 = self.axial_sigma
        z = np.asarray(z, dtype=np.float64)
        sigma = c0 + c1 * z + c2 * z * z
        if self.axial_angle_coeff:
            theta = np.minimum(np.asarray(incidence, dtype=np.float64), 0.5 * math.pi - 1e-3)
            sigma = sigma + self.axial_angle_coeff * theta**2 / (np.sqrt(np.maximum(z, 1e-6)) * (0.5 * math.pi - theta) ** 2)
        return np.maximum(sigma, 0.0)

    @staticmethod
    def camera_rng(rng: np.random.Generator) -> tuple[np.random.Generator, np.random.Generator]:
        """One camera's (calibration, image) generators, from a single draw of the scan's ``rng``: the number
        of draws the scan makes per camera does not depend on what the camera sees."""
        seed = int(rng.integers(2**63))
        return np.random.default_rng([seed, 0]), np.random.default_rng([seed, 1])

    def extrinsic_error(self, rng: np.random.Generator) -> np.ndarray:
        """``T_cam_believed``: where the camera is believed to be, in the true camera frame (4x4, [m]).

        Translation and rotation vector are Gaussian per axis, clipped at 3 σ: a translation of at most
        3 ``extrinsic_translation_m`` per axis, a turn of at most 3√3 ``extrinsic_rotation_rad``."""
        t = np.clip(rng.normal(size=3), -3, 3) * self.extrinsic_translation_m
        w = np.clip(rng.normal(size=3), -3, 3) * self.extrinsic_rotation_rad
        angle = float(np.linalg.norm(w))
        R = axis_angle_to_matrix(w / angle, angle) if angle > 0 else np.eye(3)
        return make_pose(R, t)

    def measure(self, depth: np.ndarray, f: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The measured depth (H,W) [m] of a true z-depth image ``depth`` [m] seen with focal length ``f`` [px],
        and where it is valid (bool (H,W)); invalid pixels read 0, as a RealSense reports no data."""
        true = np.asarray(depth, dtype=np.float64)
        h, w = true.shape
        z = true
        if self.lateral_sigma_rad > 0:
            vv, uu = np.mgrid[0:h, 0:w]
            shift = np.rint(rng.normal(0.0, self.lateral_sigma_rad * f, size=(2, h, w))).astype(int)
            z = true[np.clip(vv + shift[0], 0, h - 1), np.clip(uu + shift[1], 0, w - 1)]
        valid = np.ones((h, w), dtype=bool)
        grazing_cut = self.max_incidence_rad < math.pi / 2
        incidence = incidence_angles(z, f) if grazing_cut or self.axial_angle_coeff else 0.0
        if grazing_cut:
            valid &= incidence <= self.max_incidence_rad
        zmax, zmin = ndimage.maximum_filter(z, size=3), ndimage.minimum_filter(z, size=3)
        edge_v, edge_u = np.nonzero(zmax - zmin > self.edge_jump_m)
        measured = z.copy()
        if self.flying_fraction or self.edge_missing_fraction:
            draw = rng.random(len(edge_v))
            fly = draw < self.flying_fraction
            miss = (draw >= self.flying_fraction) & (draw < self.flying_fraction + self.edge_missing_fraction)
            fv, fu = edge_v[fly], edge_u[fly]
            measured[fv, fu] = zmin[fv, fu] + rng.random(len(fv)) * (zmax[fv, fu] - zmin[fv, fu])
            valid[edge_v[miss], edge_u[miss]] = False
        if self.baseline_m > 0:
            valid &= ~stereo_shadow(z, f, self.baseline_m)
        sigma = self.axial_std(z, incidence)
        if np.any(sigma > 0):
            measured = measured + sigma * correlated_noise((h, w), self.correlation_rad * f, rng)
        if self.inverse_depth_step > 0:
            q = self.inverse_depth_step
            measured = 1.0 / (np.maximum(np.rint(1.0 / np.maximum(measured, 1e-9) / q), 1.0) * q)
        if self.depth_step_m > 0:
            measured = np.rint(measured / self.depth_step_m) * self.depth_step_m
        valid &= (measured >= self.min_range_m) & (measured <= self.max_range_m) & np.isfinite(measured)
        return np.where(valid, measured, 0.0), valid


def sense(sensor: SensorModel, depth: np.ndarray, masks: list[np.ndarray], f: float, cam_pos: np.ndarray,
          cam_mat: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, np.ndarray]:
    """One camera's view as perception gets it: the measured depth (H,W) [m], each object's mask of pixels to
    back-project (after the sensor's invalid pixels and its :class:`DepthFilter`), and the camera pose the
    cloud is computed with (position (3,) [m], rotation (3,3), world frame: the true pose times the
    calibration error). ``depth`` is the true z-depth render, ``masks`` the segmentation's, ``f`` [px].

    The ideal sensor returns its inputs as they are and draws nothing from ``rng``; any other draws exactly
    one seed from it (:meth:`SensorModel.camera_rng`)."""
    if sensor.is_ideal:
        return depth, masks, cam_pos, cam_mat
    calibration_rng, image_rng = sensor.camera_rng(rng)
    T_cam_believed = sensor.extrinsic_error(calibration_rng)
    measured, valid = sensor.measure(depth, f, image_rng)
    masks = [sensor.depth_filter.object_mask(m, measured, valid) for m in masks]
    return measured, masks, cam_pos + cam_mat @ T_cam_believed[:3, 3], cam_mat @ T_cam_believed[:3, :3]


# What a non-ideal sensor's clouds go through, as a version: results, sweeps and cached clouds record it, so
# clouds of another pipeline are never mixed with today's. 1: the depth filter and the outlier filter; 2: and
# each camera's extrinsics refined on the workcell (registration.py); 3: and the real presets render at twice the
# scan's size (their resolution_scale). The ideal sensor's clouds are the exact render in every version.
PERCEPTION_VERSION = 3

#: The sensor every entry point scans with unless told otherwise (the run spec, run_trial, the gym envs, the
#: commands): a RealSense D415-class camera, so a library caller and a command-line user get the same numbers.
DEFAULT_SENSOR = "realistic"


def perception_tag(sensor: SensorModel, version: int = PERCEPTION_VERSION) -> str:
    """``"exact"`` for the ideal sensor (its clouds never change), else ``"v<version>"`` of the pipeline."""
    return "exact" if sensor.is_ideal else f"v{version}"



def correlated_noise(shape: tuple[int, int], sigma_px: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-variance Gaussian noise (H,W) whose correlation falls off as a Gaussian of ``sigma_px`` [px]
    (white noise low-pass filtered, divided by the filter's exact gain); independent pixels at 0."""
    white = rng.standard_normal(shape)
    if sigma_px <= 0:
        return white
    smooth = ndimage.gaussian_filter(white, sigma_px, mode="reflect")
    n = 2 * int(math.ceil(4 * sigma_px)) + 1  # the kernel's support (truncate = 4)
    impulse = np.zeros((n, n))
    impulse[n // 2, n // 2] = 1.0
    gain = math.sqrt(float(np.sum(ndimage.gaussian_filter(impulse, sigma_px, mode="constant") ** 2)))
    return smooth / gain


def incidence_angles(depth: np.ndarray, f: float) -> np.ndarray:
    """Angle [rad] (H,W) between each pixel's viewing ray and the surface normal of a z-depth image [m] seen with
    focal length ``f`` [px] (principal point at the image centre).

    With ray r = ((u - cx)/f, -(v - cy)/f, -1) and point P = d r, the normal ∂P/∂u x ∂P/∂v is (d/f) m with
    m = (-d_u, d_v, -r_x d_u + r_y d_v - d/f), and n.r = d²/f², so cos θ = (d/f) / (|m| |r|). The depth
    derivatives d_u, d_v are one-sided, from the neighbour with the smaller step: across a discontinuity a
    pixel keeps its own surface's normal."""
    d = np.asarray(depth, dtype=np.float64)
    h, w = d.shape
    rx = ((np.arange(w) + 0.5 - 0.5 * w) / f)[None, :]
    ry = (-(np.arange(h) + 0.5 - 0.5 * h) / f)[:, None]
    du, dv = _one_sided_slope(d, 1), _one_sided_slope(d, 0)
    mz = -rx * du + ry * dv - d / f
    cos = (d / f) / (np.sqrt(du * du + dv * dv + mz * mz) * np.sqrt(rx * rx + ry * ry + 1.0))
    return np.arccos(np.clip(cos, 0.0, 1.0))


def _one_sided_slope(d: np.ndarray, axis: int) -> np.ndarray:
    """Per-pixel depth step [m/px] along ``axis`` to the neighbour with the smaller step (the one neighbour at a border)."""
    if d.shape[axis] < 2:
        return np.zeros_like(d)
    step = np.diff(d, axis=axis)
    inf = np.full_like(np.take(d, [0], axis=axis), np.inf)
    fwd, back = np.concatenate([step, inf], axis=axis), np.concatenate([inf, step], axis=axis)
    return np.where(np.abs(back) < np.abs(fwd), back, fwd)


def stereo_shadow(depth: np.ndarray, f: float, baseline: float) -> np.ndarray:
    """Pixels (H,W) a second view ``baseline`` [m] along the image's +x cannot see: a nearer pixel k to the
    right whose disparity f b / z [px] exceeds this one's by at least k hides it."""
    disparity = f * baseline / np.maximum(depth, 1e-9)
    span = float(disparity.max() - disparity.min())
    shadow = np.zeros(depth.shape, dtype=bool)
    for k in range(1, min(int(math.ceil(span)), _MAX_OCCLUSION_PX, depth.shape[1] - 1) + 1):
        shadow[:, :-k] |= disparity[:, k:] - disparity[:, :-k] >= k
    return shadow


# ----------------------------------------------------------------------------- presets
IDEAL = SensorModel()


@dataclass(frozen=True)
class SensorPreset:
    """A named sensor: the model, one line of what it is, and where its figures come from."""

    name: str
    model: SensorModel
    description: str
    sources: str

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ConfigError(f"SensorPreset.name = {self.name!r}: must be an identifier string")
        if not isinstance(self.model, SensorModel):
            raise ConfigError(f"sensor preset {self.name!r}: model is a {type(self.model).__name__}, not a SensorModel")
        for key in ("description", "sources"):
            if not isinstance(getattr(self, key), str) or not getattr(self, key).strip():
                raise ConfigError(f"sensor preset {self.name!r}: {key} must be a non-empty string (what it is; where its figures come from)")


ENTRY_POINT_GROUP = plugins.SENSORS_GROUP
PRESETS: dict[str, SensorPreset] = {}  # the built-ins, in registration order, then each plugin preset once loaded
_BUILTIN_PRESETS: list[str] = []


def register_sensor(name: str, model: SensorModel, description: str, sources: str) -> SensorPreset:
    """A built-in preset (a plugin's comes through its entry point instead, see the module docstring)."""
    if not isinstance(name, str) or not name.isidentifier() or name in PRESETS:
        raise ConfigError(f"sensor preset {name!r}: must be a new identifier (have {', '.join(PRESETS)})")
    PRESETS[name] = SensorPreset(name, model, description, sources)
    _BUILTIN_PRESETS.append(name)
    return PRESETS[name]


def _plugin_preset(name: str) -> SensorPreset:
    ep = plugins.single("sensor preset", name, plugins.entry_points(ENTRY_POINT_GROUP)[name])
    if name in _BUILTIN_PRESETS:
        raise ConfigError(f"sensor preset {name!r}: {plugins.describe(ep)} takes the name of a built-in preset; "
                          "the plugin must name its preset otherwise")
    if name not in PRESETS:
        def check(obj: object) -> str | None:
            if not isinstance(obj, SensorPreset):
                return (f"names a {type(obj).__name__}, not a simassembly.sim.sensor.SensorPreset "
                        "(expected module:ATTRIBUTE, the preset itself)")
            if obj.name != name:
                return f"names the preset {obj.name!r}: the entry point's name must be the preset's"
            return None

        PRESETS[name] = plugins.load("sensor preset", ep, check)  # type: ignore[assignment]
    return PRESETS[name]


def _preset(name: str) -> SensorPreset:
    if isinstance(name, str) and name in plugins.entry_points(ENTRY_POINT_GROUP):
        return _plugin_preset(name)
    if name not in PRESETS:
        raise UnknownNameError("sensor", str(name), sensor_names())
    return PRESETS[name]


def sensor_names() -> tuple[str, ...]:
    """Every preset: the built-ins in their order, then the installed plugins' (by entry-point name, not imported)."""
    extra = sorted(set(plugins.entry_points(ENTRY_POINT_GROUP)) - set(_BUILTIN_PRESETS))
    return (*_BUILTIN_PRESETS, *extra)


def noisy_sensor_names() -> tuple[str, ...]:
    """The presets with noise to scale or randomise (all but those that are the exact render); plugins are loaded."""
    return tuple(n for n in sensor_names() if not _preset(n).model.is_ideal)


def get_sensor(name: str, noise_scale: float = 1.0) -> SensorModel:
    """The preset ``name`` with its noise magnitudes times ``noise_scale`` (:meth:`SensorModel.scaled`).

    A scale other than 0 or 1 on a preset without noise (``ideal``) is refused: it would run the exact
    render under a label that says otherwise."""
    model = _preset(name).model
    scaled = model.scaled(noise_scale)  # validates the scale
    if model.is_ideal and noise_scale not in (0, 1):
        raise ConfigError(f"sensor noise scale {noise_scale!r} for sensor {name!r}: it has no noise to scale (every scale "
                          f"gives the exact render); use 1, or a sensor with noise: {', '.join(noisy_sensor_names())}")
    return scaled


# Perception's depth clean-up for every real camera below: an object pixel more than 10 mm off its object's
# median depth in a 5x5 window is dropped (a border pixel on a surface seen at up to 75° is at most ~1 px
# x 4.3 mm x tan 75° = 16 mm from a one-sided median; the 10 mm is tuned on the scans, see bench_scan_accuracy).
REAL_CAMERA_FILTER = DepthFilter(consistency_window_px=5, consistency_tolerance_m=0.01)

_D415_F_PX = 640 / math.tan(math.radians(65 / 2))  # 1280 px across a 65° horizontal field of view: 1004.6 px
_D435_F_PX = 424 / math.tan(math.radians(90 / 2))  # 848 px across 90°: 424 px
_KINECT_F_PX = 580.0  # Kinect v1 depth camera, 640x480
_NGUYEN_LATERAL_PX = 0.8  # Kinect v1 lateral noise at normal incidence [px] (Nguyen et al. 2012, Eq. 1)
_NGUYEN_ANGLE_COEFF = 1e-4  # [m^1.5] (Nguyen et al. 2012, Eq. 3's incidence term)



#: Render pixels of the real presets per pixel of the 320x240 scan: the scene cameras' 55° vertical field of view
#: over 480 rows is 2.2 mrad a pixel, against 1.0 (D415 at 1280 px), 2.4 (D435 at 848) and 1.7 (Kinect v1 at 640);
#: at 320x240 (4.3 mrad) every pixel-level effect would act on pixels 2-4 times the camera's own.
REAL_CAMERA_RESOLUTION_SCALE = 2


def _real_camera(**params: float) -> SensorModel:
    """A real camera's model: Nguyen et al.'s incidence term, the depth filter above and the render at
    :data:`REAL_CAMERA_RESOLUTION_SCALE`, shared by every preset below, and ``params`` for the rest."""
    return SensorModel(axial_angle_coeff=_NGUYEN_ANGLE_COEFF, depth_filter=REAL_CAMERA_FILTER,
                       resolution_scale=REAL_CAMERA_RESOLUTION_SCALE, **params)


register_sensor("ideal", IDEAL, "the exact render: no noise, no invalid pixels, exact extrinsics", "none")
register_sensor(
    "realistic",
    _real_camera(axial_sigma=(0.0, 0.0, 0.08 / (_D415_F_PX * 0.055)), correlation_rad=0.008,
                 lateral_sigma_rad=_NGUYEN_LATERAL_PX / _KINECT_F_PX, flying_fraction=0.3, edge_missing_fraction=0.2,
                 baseline_m=0.055, max_incidence_rad=math.radians(75), depth_step_m=0.001, min_range_m=0.3,
                 max_range_m=3.0, extrinsic_translation_m=0.002, extrinsic_rotation_rad=math.radians(0.2)),
    "an Intel RealSense D415-class active stereo camera at 1280x720: 1.4 mm axial noise at 1 m, 2 mm / 0.2° calibration",
    "axial: Intel's stereo RMS formula σ_z = z² s / (f b) with subpixel s = 0.08 px (Grunnet-Jepsen et al., 'Tuning "
    "depth cameras for best performance'), f = 1004.6 px (1280 px across the D415's 65° field of view), b = 55 mm; "
    "incidence term and lateral 0.8 px at 580 px: Kinect v1, Nguyen, Izadi & Lovell 2012, Eqs. 1 and 3; 1 mm depth "
    "unit: the D400 default; correlation length, edge fractions, range and calibration error: modelling choices",
)
register_sensor(
    "harsh",
    _real_camera(axial_sigma=(0.001063, 0.0007278, 0.003949), correlation_rad=0.012,
                 lateral_sigma_rad=_NGUYEN_LATERAL_PX / _D435_F_PX, flying_fraction=0.5, edge_missing_fraction=0.3,
                 baseline_m=0.050, max_incidence_rad=math.radians(70), depth_step_m=0.001, min_range_m=0.3,
                 max_range_m=3.0, extrinsic_translation_m=0.005, extrinsic_rotation_rad=math.radians(0.5)),
    "an Intel RealSense D435 as measured on a mobile robot (5.7 mm axial noise at 1 m), poorly calibrated (5 mm / 0.5°)",
    "axial: Ahn, Chae, Noh, Nam & Hong 2019, 'Analysis and noise modeling of the Intel RealSense D435 for mobile "
    "robots', Eq. 2 at normal incidence, σ_z = 0.001063 + 0.0007278 z + 0.003949 z² [m] (their hand-set incidence "
    "term is replaced by Nguyen et al.'s); lateral: 0.8 px at the D435's 424 px (848 px across 90°); baseline 50 mm; "
    "edge fractions, grazing cut-off, range and calibration error: modelling choices",
)
register_sensor(
    "kinect_v1",
    _real_camera(axial_sigma=(0.0012 + 0.0019 * 0.4**2, -2 * 0.4 * 0.0019, 0.0019), correlation_rad=0.008,
                 lateral_sigma_rad=_NGUYEN_LATERAL_PX / _KINECT_F_PX, flying_fraction=0.3, edge_missing_fraction=0.3,
                 baseline_m=0.075, max_incidence_rad=math.radians(75), inverse_depth_step=0.125 / (_KINECT_F_PX * 0.075),
                 min_range_m=0.5, max_range_m=4.0, extrinsic_translation_m=0.002, extrinsic_rotation_rad=math.radians(0.2)),
    "a Microsoft Kinect v1 structured-light camera: 1.9 mm axial noise at 1 m, 1/8 px disparity steps (2.9 mm at 1 m)",
    "axial and lateral: Nguyen, Izadi & Lovell 2012, 'Modeling Kinect sensor noise for improved 3D reconstruction and "
    "tracking', σ_z = 0.0012 + 0.0019 (z - 0.4)² + 0.0001 θ² / (√z (π/2 - θ)²) [m] (Eq. 3), σ_L = 0.8 px (Eq. 1 at "
    "θ = 0); quantisation: 1/8 px disparity with f = 580 px and a 75 mm projector baseline, Δz = 2.9e-3 z² [m]; "
    "edge effects (shadows, flying pixels): Mallick, Das & Majumdar 2014, 'Characterizations of noise in Kinect depth "
    "images: a review'; fractions, range and calibration error: modelling choices",
)
