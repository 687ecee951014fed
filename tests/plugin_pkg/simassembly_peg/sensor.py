"""``peg_cam``: a close-range active-stereo depth camera (the ``simassembly.sensors`` entry point names PEG_CAM)."""

from __future__ import annotations

import math

from simassembly.sim.sensor import REAL_CAMERA_FILTER, SensorModel, SensorPreset

_F_PX = 640 / math.tan(math.radians(87 / 2))  # 1280 px across an 87° field of view: 674 px
_BASELINE = 0.018  # [m] a short-baseline stereo pair
_SUBPIXEL = 0.08  # [px] stereo matching error

PEG_CAM = SensorPreset(
    "peg_cam",
    SensorModel(axial_sigma=(0.0, 0.0, _SUBPIXEL / (_F_PX * _BASELINE)), correlation_rad=0.008,
                lateral_sigma_rad=0.8 / _F_PX, flying_fraction=0.2, edge_missing_fraction=0.2, baseline_m=_BASELINE,
                max_incidence_rad=math.radians(75), depth_step_m=0.0001, min_range_m=0.07, max_range_m=1.5,
                extrinsic_translation_m=0.001, extrinsic_rotation_rad=math.radians(0.1), depth_filter=REAL_CAMERA_FILTER,
                resolution_scale=2),
    "a close-range active-stereo camera (18 mm baseline, 1280 px across 87°): 6.6 mm axial noise at 1 m",
    "axial: the stereo RMS formula σ_z = z² s / (f b) with s = 0.08 px, f = 674 px, b = 18 mm; the rest: modelling "
    "choices for this test plugin",
)
