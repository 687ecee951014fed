"""The depth-sensor model (sim/sensor.py): each component on synthetic depth images, the ideal sensor's
bit-identical clouds, the presets, validation, and the flags that choose a sensor (run, dataset, resume)."""

from __future__ import annotations

import functools
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from simassembly.errors import ConfigError, UnknownNameError
from simassembly.eval.scan_accuracy import SurfaceDistance
from simassembly.sim import perception
from simassembly.sim.perception import CameraConfig, scan_clouds
from simassembly.sim.sensor import (
    IDEAL,
    PRESETS,
    DepthFilter,
    SensorModel,
    correlated_noise,
    get_sensor,
    incidence_angles,
    noisy_sensor_names,
    sense,
    sensor_names,
    stereo_shadow,
)

F = 230.5  # [px] focal length of the scene cameras at 320x240 (fovy 55°)
H, W = 240, 320
REALISTIC = get_sensor("realistic")


def plane(z: float, h: int = H, w: int = W) -> np.ndarray:
    return np.full((h, w), z)


def tilted_plane(incidence_deg: float, z0: float = 1.0) -> np.ndarray:
    """z-depth [m] of a plane through (0, 0, -z0) whose normal is turned ``incidence_deg`` about the camera's x axis."""
    t = math.radians(incidence_deg)
    ry = (-(np.arange(H) + 0.5 - 0.5 * H) / F)[:, None] * np.ones((1, W))
    return z0 * math.cos(t) / (math.cos(t) - math.sin(t) * ry)


def on_plane(depth: np.ndarray) -> np.ndarray:
    """Pixels whose ray meets the plane in front of the camera (within 5 m), two pixels clear of those that do not."""
    from scipy import ndimage

    return ndimage.binary_erosion((depth > 0) & (depth < 5.0), iterations=2, border_value=1)


def tilted_plane_incidence(incidence_deg: float) -> np.ndarray:
    """The exact incidence angle [deg] (H,W) of each pixel's ray on :func:`tilted_plane`."""
    t = math.radians(incidence_deg)
    v, u = np.mgrid[0:H, 0:W]
    rays = np.stack([(u + 0.5 - 0.5 * W) / F, -(v + 0.5 - 0.5 * H) / F, -np.ones((H, W))], axis=-1)
    normal = np.array([0.0, math.sin(t), math.cos(t)])
    return np.degrees(np.arccos(np.abs(rays @ normal) / np.linalg.norm(rays, axis=-1)))


def only(**fields) -> SensorModel:
    """The ideal sensor with just these components switched on."""
    return replace(IDEAL, **fields)


# ----------------------------------------------------------------------------- axial noise
def test_axial_noise_grows_with_depth_as_the_model_says():
    sensor = only(axial_sigma=REALISTIC.axial_sigma, correlation_rad=REALISTIC.correlation_rad)
    rng = np.random.default_rng(0)
    stds = []
    for z in (0.5, 1.0, 1.5):
        measured, valid = sensor.measure(plane(z), F, rng)
        assert valid.all()
        err = (measured - z)[60:180, 80:240]  # the centre: incidence below 25°, no border effects
        stds.append(err.std())
        assert err.std() == pytest.approx(sensor.axial_std(z), rel=0.15), z
    assert stds[0] < stds[1] < stds[2]
    assert stds[2] / stds[0] == pytest.approx(9.0, rel=0.2)  # the D415 figure grows as z²


def test_kinect_axial_noise_is_nguyen_et_al():
    kinect = get_sensor("kinect_v1")
    for z in (0.5, 1.0, 2.0):  # sigma_z = 1.2 mm + 1.9 mm (z - 0.4 m)² / m² at normal incidence
        assert kinect.axial_std(z) == pytest.approx(0.0012 + 0.0019 * (z - 0.4) ** 2, rel=1e-12)
    assert kinect.axial_std(1.0, math.radians(70)) > kinect.axial_std(1.0, math.radians(30)) > kinect.axial_std(1.0)


def test_noise_is_spatially_correlated_and_unit_variance():
    rng = np.random.default_rng(1)

    def neighbour_correlation(field: np.ndarray) -> float:
        return float(np.corrcoef(field[:, :-1].ravel(), field[:, 1:].ravel())[0, 1])

    correlated = correlated_noise((H, W), REALISTIC.correlation_rad * F, rng)
    independent = correlated_noise((H, W), 0.0, rng)  # the control
    assert neighbour_correlation(correlated) > 0.8
    assert abs(neighbour_correlation(independent)) < 0.03
    assert correlated.std() == pytest.approx(1.0, rel=0.1) and independent.std() == pytest.approx(1.0, rel=0.02)
    # through the model: the error of neighbouring pixels on a plane is shared
    measured, _ = only(axial_sigma=REALISTIC.axial_sigma, correlation_rad=REALISTIC.correlation_rad).measure(plane(1.0), F, rng)
    white, _ = only(axial_sigma=REALISTIC.axial_sigma).measure(plane(1.0), F, rng)
    assert neighbour_correlation(measured - 1.0) > 0.8 > 0.03 > abs(neighbour_correlation(white - 1.0))


# ----------------------------------------------------------------------------- edges and grazing angles
def step_image(near: float = 0.8, far: float = 1.0, near_on_left: bool = True) -> np.ndarray:
    d = plane(far)
    if near_on_left:
        d[:, : W // 2] = near
    else:
        d[:, W // 2:] = near
    return d


def test_flying_and_missing_pixels_appear_at_discontinuities_only():
    sensor = only(flying_fraction=0.3, edge_missing_fraction=0.3)
    true = step_image()
    measured, valid = sensor.measure(true, F, np.random.default_rng(2))
    changed = ~valid | (measured != true)
    columns = np.unique(np.nonzero(changed)[1])
    assert set(columns) <= {W // 2 - 1, W // 2}  # the two columns beside the step, nowhere else
    edge = np.zeros((H, W), bool)
    edge[:, W // 2 - 1: W // 2 + 1] = True
    flying = valid & edge & (measured > 0.8) & (measured < 1.0)
    assert 0.3 * edge.sum() == pytest.approx(flying.sum(), rel=0.2)
    assert 0.3 * edge.sum() == pytest.approx((~valid).sum(), rel=0.2)
    assert np.all(measured[~valid] == 0.0)  # no data reads 0, as on a RealSense
    # a flat image has no discontinuity: nothing changes
    flat, flat_valid = sensor.measure(plane(0.9), F, np.random.default_rng(2))
    assert flat_valid.all() and np.array_equal(flat, plane(0.9))


def test_small_depth_steps_are_not_discontinuities():
    sensor = only(flying_fraction=0.5, edge_missing_fraction=0.5)
    measured, valid = sensor.measure(step_image(0.99, 1.0), F, np.random.default_rng(3))  # 10 mm < edge_jump_m
    assert valid.all() and np.array_equal(measured, step_image(0.99, 1.0))


def test_stereo_shadow_hides_the_background_left_of_a_nearer_object():
    b = 0.055
    width = int(math.floor(F * b * (1 / 0.8 - 1 / 1.0)))  # the disparity jump [px]: 3
    shadow = stereo_shadow(step_image(0.8, 1.0, near_on_left=False), F, b)
    assert np.array_equal(np.unique(np.nonzero(shadow)[1]), np.arange(W // 2 - width, W // 2))
    assert not stereo_shadow(step_image(0.8, 1.0, near_on_left=True), F, b).any()  # the far side sits right: seen
    _, valid = only(baseline_m=b).measure(step_image(0.8, 1.0, near_on_left=False), F, np.random.default_rng(0))
    assert np.array_equal(~valid, shadow)


def test_incidence_angles_from_the_depth_image():
    for deg in (0.0, 30.0, 60.0, 80.0):
        depth = tilted_plane(deg)
        ok = on_plane(depth)
        angles = np.degrees(incidence_angles(depth, F))
        np.testing.assert_allclose(angles[ok], tilted_plane_incidence(deg)[ok], atol=0.5)
    # on a fronto-parallel step each side keeps its own normal: every pixel's incidence is its ray's angle off the axis
    v, u = np.mgrid[0:H, 0:W]
    off_axis = np.degrees(np.arctan(np.hypot(u + 0.5 - 0.5 * W, v + 0.5 - 0.5 * H) / F))
    np.testing.assert_allclose(np.degrees(incidence_angles(step_image(), F)), off_axis, atol=1e-6)


def test_surfaces_seen_at_grazing_angles_give_no_depth():
    sensor = only(max_incidence_rad=math.radians(75))
    for deg in (30.0, 60.0, 80.0):
        depth = tilted_plane(deg)
        _, valid = sensor.measure(depth, F, np.random.default_rng(0))
        exact = tilted_plane_incidence(deg)
        clear = on_plane(depth) & (np.abs(exact - 75.0) > 0.5)  # pixels on the plane, not on the cut-off's boundary
        assert np.array_equal(valid[clear], exact[clear] <= 75.0), deg
    assert valid.mean() < 0.5 and not valid[H // 2, W // 2]  # 80°: mostly gone


def test_lateral_noise_moves_edges_not_flat_interiors():
    sensor = only(lateral_sigma_rad=2.0 / F)  # 2 px
    true = step_image()
    measured, valid = sensor.measure(true, F, np.random.default_rng(4))
    assert valid.all()
    moved = measured != true
    assert moved.any()
    assert np.abs(np.nonzero(moved)[1] - W // 2 + 0.5).max() < 12  # within a few sigma of the step
    flat, _ = sensor.measure(plane(1.0), F, np.random.default_rng(4))
    assert np.array_equal(flat, plane(1.0))


# ----------------------------------------------------------------------------- quantisation and range
def test_depth_quantisation_steps():
    ramp = np.tile(np.linspace(0.8, 1.2, 4000), (4, 1))  # finer than the step
    measured, _ = only(depth_step_m=0.001).measure(ramp, F, np.random.default_rng(0))
    np.testing.assert_allclose(measured / 0.001, np.rint(measured / 0.001), atol=1e-9)
    assert np.abs(measured - ramp).max() <= 0.0005 + 1e-12
    assert len(np.unique(np.round(measured, 9))) == 401  # 0.800, 0.801, ..., 1.200 m


def test_disparity_quantisation_steps_grow_as_depth_squared():
    q = get_sensor("kinect_v1").inverse_depth_step
    ramp = np.tile(np.linspace(0.6, 2.0, 4000), (4, 1))  # finer than the steps
    measured, _ = only(inverse_depth_step=q).measure(ramp, F, np.random.default_rng(0))
    inverse = 1.0 / measured[0]
    np.testing.assert_allclose(inverse / q, np.rint(inverse / q), atol=1e-6)
    levels = np.unique(np.round(measured[0], 9))
    steps = np.diff(levels)
    mids = levels[:-1] + 0.5 * steps
    np.testing.assert_allclose(steps, q * mids**2, rtol=0.02)  # Δz ≈ z² Δ(1/z): 2.9 mm at 1 m


def test_range_limits():
    ramp = np.tile(np.linspace(0.1, 5.0, W), (H, 1))
    measured, valid = only(min_range_m=0.3, max_range_m=3.0).measure(ramp, F, np.random.default_rng(0))
    inside = (ramp >= 0.3) & (ramp <= 3.0)
    assert np.array_equal(valid, inside)
    assert np.all(measured[~inside] == 0) and np.array_equal(measured[inside], ramp[inside])


# ----------------------------------------------------------------------------- calibration
def test_calibration_offsets_are_seeded_and_bounded():
    sensor = only(extrinsic_translation_m=0.002, extrinsic_rotation_rad=math.radians(0.2))
    same = [sensor.extrinsic_error(np.random.default_rng(7)) for _ in range(2)]
    assert np.array_equal(same[0], same[1])
    assert not np.array_equal(same[0], sensor.extrinsic_error(np.random.default_rng(8)))
    rng = np.random.default_rng(9)
    draws = np.array([sensor.extrinsic_error(rng) for _ in range(3000)])
    R, t = draws[:, :3, :3], draws[:, :3, 3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert np.abs(t).max() <= 3 * 0.002 + 1e-15 and np.abs(t).max() > 2.5 * 0.002  # clipped at 3 sigma
    assert t.std(axis=0) == pytest.approx([0.002] * 3, rel=0.1)
    angles = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert angles.max() <= 3 * math.sqrt(3) * math.radians(0.2) + 1e-12
    assert np.median(angles) == pytest.approx(1.54 * math.radians(0.2), rel=0.1)  # chi with 3 dof: median 1.54 sigma
    # the scan: each camera's cloud is computed with its believed pose, one seed drawn per camera
    rng = np.random.default_rng(10)
    pos, mat = np.array([0.3, -0.7, 0.7]), np.eye(3)
    _, _, pos2, mat2 = sense(sensor, plane(1.0), [np.ones((H, W), bool)], F, pos, mat, rng)
    assert 0 < np.abs(pos2 - pos).max() <= 0.006 and not np.array_equal(mat2, mat)
    np.testing.assert_allclose(mat2 @ mat2.T, np.eye(3), atol=1e-12)


# ----------------------------------------------------------------------------- the ideal sensor and the noise scale
def test_ideal_sensor_returns_its_inputs_and_draws_nothing():
    rng = np.random.default_rng(11)
    state = rng.bit_generator.state
    depth, masks = step_image(), [np.ones((H, W), bool)]
    pos, mat = np.zeros(3), np.eye(3)
    out = sense(IDEAL, depth, masks, F, pos, mat, rng)
    assert out[0] is depth and out[1] is masks and out[2] is pos and out[3] is mat
    assert rng.bit_generator.state == state
    assert get_sensor("ideal").is_ideal and REALISTIC.scaled(0).is_ideal and get_sensor("harsh", 0.0) is IDEAL


def test_noise_scale_multiplies_every_magnitude():
    double = REALISTIC.scaled(2.0)
    assert double.axial_std(1.0, 0.5) == pytest.approx(2 * REALISTIC.axial_std(1.0, 0.5))
    for key in ("lateral_sigma_rad", "baseline_m", "depth_step_m", "extrinsic_translation_m", "extrinsic_rotation_rad"):
        assert getattr(double, key) == pytest.approx(2 * getattr(REALISTIC, key)), key
    assert (double.flying_fraction, double.edge_missing_fraction) == pytest.approx((0.6, 0.4))
    saturated = REALISTIC.scaled(10.0)  # fractions cannot pass 1: they keep their ratio
    assert saturated.flying_fraction + saturated.edge_missing_fraction == pytest.approx(1.0)
    for key in ("max_incidence_rad", "min_range_m", "max_range_m", "correlation_rad", "edge_jump_m", "depth_filter"):
        assert getattr(double, key) == getattr(REALISTIC, key), key
    assert REALISTIC.scaled(1.0) is REALISTIC


def test_randomised_sensor_scales_within_the_range_and_is_seeded():
    a = REALISTIC.randomised(np.random.default_rng(0), 0.5, 1.5)
    assert a == REALISTIC.randomised(np.random.default_rng(0), 0.5, 1.5)
    assert a != REALISTIC.randomised(np.random.default_rng(1), 0.5, 1.5)
    ratio = a.axial_std(1.0) / REALISTIC.axial_std(1.0)
    assert 0.5 <= ratio <= 1.5 and 0.5 <= a.extrinsic_translation_m / REALISTIC.extrinsic_translation_m <= 1.5
    assert REALISTIC.randomised(np.random.default_rng(0), 0.0, 0.0).axial_std(1.0) == 0.0


# ----------------------------------------------------------------------------- validation and presets
@pytest.mark.parametrize(("fields", "named"), [
    (dict(axial_sigma=(-0.001, 0.0, 0.0)), "axial_sigma"),
    (dict(axial_sigma=(0.0012, -0.01, 0.0019)), "axial_sigma"),  # negative near z = 2.6 m
    (dict(axial_sigma=(0.001, 0.0)), "axial_sigma"),
    (dict(axial_sigma=(float("nan"), 0.0, 0.0)), "axial_sigma"),
    (dict(lateral_sigma_rad=float("nan")), "lateral_sigma_rad"),
    (dict(correlation_rad=-1.0), "correlation_rad"),
    (dict(flying_fraction=1.5), "flying_fraction"),
    (dict(flying_fraction=0.6, edge_missing_fraction=0.6), "flying_fraction + edge_missing_fraction"),
    (dict(max_incidence_rad=0.0), "max_incidence_rad"),
    (dict(max_incidence_rad=2.0), "max_incidence_rad"),
    (dict(min_range_m=1.0, max_range_m=0.5), "max_range_m"),
    (dict(edge_jump_m=0.0), "edge_jump_m"),
    (dict(depth_step_m=True), "depth_step_m"),
    (dict(extrinsic_rotation_rad=float("inf")), "extrinsic_rotation_rad"),
    (dict(depth_filter="strict"), "depth_filter"),
    (dict(resolution_scale=0), "resolution_scale"),
    (dict(resolution_scale=1.5), "resolution_scale"),
    (dict(resolution_scale=5), "resolution_scale"),
    (dict(resolution_scale=True), "resolution_scale"),
])
def test_validation_errors_name_the_bad_field(fields, named):
    with pytest.raises(ConfigError, match=f"SensorModel.{named}".replace("+", r"\+")):
        SensorModel(**fields)


@pytest.mark.parametrize(("fields", "named"), [
    (dict(consistency_window_px=4), "consistency_window_px"),
    (dict(consistency_window_px=1), "consistency_window_px"),
    (dict(consistency_tolerance_m=0.0), "consistency_tolerance_m"),
    (dict(erode_px=-1), "erode_px"),
])
def test_filter_validation_names_the_bad_field(fields, named):
    with pytest.raises(ConfigError, match=f"DepthFilter.{named}"):
        DepthFilter(**fields)


def test_unknown_preset_and_bad_scales_are_named():
    with pytest.raises(UnknownNameError, match=re.escape(f"unknown sensor 'd999'; valid choices: {', '.join(sorted(sensor_names()))}")):
        get_sensor("d999")
    for k in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="noise scale"):
            get_sensor("realistic", k)
    with pytest.raises(ConfigError, match="randomisation range"):
        REALISTIC.randomised(np.random.default_rng(0), 2.0, 1.0)


def test_a_noise_scale_on_the_ideal_sensor_is_refused_unless_it_changes_nothing():
    assert get_sensor("ideal", 0.0).is_ideal and get_sensor("ideal", 1.0).is_ideal
    for k in (0.5, 2.0):
        with pytest.raises(ConfigError, match=f"noise scale {k} for sensor 'ideal': it has no noise to scale.*"
                                              + re.escape(", ".join(noisy_sensor_names()))):
            get_sensor("ideal", k)
    with pytest.raises(ConfigError, match="must be a finite number >= 0"):  # a bad scale is named as such first
        get_sensor("ideal", -1.0)


REQUIRED_PRESETS = ("ideal", "realistic", "harsh", "kinect_v1")  # the ones the docs, defaults and baselines name


def test_the_required_presets_are_registered():
    assert set(REQUIRED_PRESETS) <= set(sensor_names()) and sensor_names()[0] == "ideal"
    assert set(noisy_sensor_names()) == {n for n in sensor_names() if not get_sensor(n).is_ideal}


@pytest.mark.parametrize("name", sensor_names())
def test_every_preset_carries_its_sources(name):
    get_sensor(name)  # a plugin's is loaded by its first lookup
    assert PRESETS[name].name == name and PRESETS[name].description and PRESETS[name].sources


def test_presets_carry_their_figures():
    # the figures the presets document, at 1 m and normal incidence
    assert REALISTIC.axial_std(1.0) == pytest.approx(0.08 / (640 / math.tan(math.radians(32.5)) * 0.055))  # 1.45 mm
    assert get_sensor("harsh").axial_std(1.0) == pytest.approx(0.001063 + 0.0007278 + 0.003949)  # 5.74 mm
    assert get_sensor("kinect_v1").inverse_depth_step * 1.0**2 == pytest.approx(0.0029, rel=0.02)  # 2.9 mm steps at 1 m
    for name in ("realistic", "harsh", "kinect_v1"):  # the real cameras: their own depth clean-up and calibration error
        assert not get_sensor(name).depth_filter.is_off and not get_sensor(name).calibrated


# ----------------------------------------------------------------------------- perception's filter
def test_depth_filter_drops_flying_pixels_and_keeps_a_clean_border():
    true = plane(1.0)
    true[80:160, 100:220] = 0.8  # an object in front of the table
    mask = true < 0.9
    valid = np.ones((H, W), bool)
    flt = REALISTIC.depth_filter
    assert np.array_equal(flt.object_mask(mask, true, valid), mask)  # exact depth: every pixel kept, border included
    measured = true.copy()
    rng = np.random.default_rng(5)
    border = mask & ~np.pad(mask[1:-1, 1:-1] & mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:], 1)
    bv, bu = np.nonzero(border)
    flying = rng.random(len(bv)) < 0.3
    measured[bv[flying], bu[flying]] = 0.8 + rng.uniform(0.05, 0.2, flying.sum())  # 5 to 20 cm behind: flying pixels
    keep = flt.object_mask(mask, measured, valid)
    assert not keep[bv[flying], bu[flying]].any()
    assert np.array_equal(keep, mask & (measured == true))
    valid[90, 110] = False
    assert not flt.object_mask(mask, true, valid)[90, 110]  # an invalid pixel is never kept


# ----------------------------------------------------------------------------- through the renderer
@functools.cache
def _scene(task: str, seed: int = 0):
    from simassembly.eval.trial import setup_trial
    from simassembly.tasks import get_task

    return setup_trial(get_task(task), seed)


def test_ideal_clouds_are_bit_identical_to_the_plain_render(monkeypatch):
    scene = _scene("plug").scene
    plain = scan_clouds(scene, rng=np.random.default_rng(3))
    for sensor in (IDEAL, get_sensor("realistic", 0.0)):
        for a, b in zip(scan_clouds(scene, CameraConfig(sensor=sensor), np.random.default_rng(3)), plain, strict=True):
            assert np.array_equal(a, b)
    # the render path without the sensor's hook at all gives the same clouds
    monkeypatch.setattr(perception, "sense", lambda sensor, depth, masks, f, pos, mat, rng: (depth, masks, pos, mat))
    for a, b in zip(scan_clouds(scene, rng=np.random.default_rng(3)), plain, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_realistic_scan_is_seeded_and_the_filter_keeps_points_near_the_surface():
    setup = _scene("cup")
    scene = setup.scene
    first = scan_clouds(scene, CameraConfig(sensor=REALISTIC), np.random.default_rng(0))
    again = scan_clouds(scene, CameraConfig(sensor=REALISTIC), np.random.default_rng(0))
    other = scan_clouds(scene, CameraConfig(sensor=REALISTIC), np.random.default_rng(1))
    assert all(np.array_equal(x, y) for x, y in zip(first, again, strict=True))
    assert not np.array_equal(first[0], other[0])
    ideal = scan_clouds(scene, rng=np.random.default_rng(0))
    assert not np.array_equal(first[0], ideal[0])
    surface_b = SurfaceDistance(setup.pair.b.mesh.copy().apply_transform(scene.pose_b()))
    unfiltered = replace(REALISTIC, depth_filter=DepthFilter(), extrinsic_translation_m=0.0, extrinsic_rotation_rad=0.0)
    filtered = replace(unfiltered, depth_filter=REALISTIC.depth_filter)
    d_raw = surface_b.distance(scan_clouds(scene, CameraConfig(sensor=unfiltered), np.random.default_rng(0))[1])
    d_flt = surface_b.distance(scan_clouds(scene, CameraConfig(sensor=filtered), np.random.default_rng(0))[1])
    assert d_flt.max() < 0.5 * d_raw.max()  # flying pixels gone
    assert np.percentile(d_flt, 95) < np.percentile(d_raw, 95)
    assert np.median(d_flt) < 1.5e-3 and np.percentile(d_flt, 95) < 5e-3  # [m] 1.45 mm axial noise at 1 m


def test_real_presets_render_at_their_cameras_resolution():
    """A real preset's pixel-level effects act on pixels near its camera's own (2.2 mrad at 640x480, against
    1.0-2.4 mrad for the modelled cameras), not the 4.3 mrad of the 320x240 scan; the ideal sensor keeps 320x240."""
    model = _scene("plug").scene.model
    assert perception.render_size(CameraConfig(), model) == (320, 240)
    assert perception.render_size(CameraConfig(sensor=get_sensor("realistic", 0.0)), model) == (320, 240)  # k=0: ideal
    for name in ("realistic", "harsh", "kinect_v1"):
        for sensor in (get_sensor(name), get_sensor(name, 0.5), get_sensor(name).randomised(np.random.default_rng(0), 0, 2)):
            assert sensor.resolution_scale == 2
            assert perception.render_size(CameraConfig(sensor=sensor), model) == (640, 480)
    with pytest.raises(ConfigError, match=r"render size 1280x960 px \(CameraConfig 640x480 x the sensor's resolution_scale 2\) "
                                          r"exceeds the scene's offscreen buffer 640x480"):
        perception.render_size(CameraConfig(width=640, height=480, sensor=REALISTIC), model)


@pytest.mark.slow
def test_a_plugs_pins_survive_the_realistic_camera():
    """The plug's pins (2 mm thick, 17 mm above the table) are its only front/back cue; with pixels of the scan's
    4.3 mrad the edge effects erased them, at the camera's resolution a share of them stays."""
    setup = _scene("plug")
    scene, pair = setup.scene, setup.pair
    tip_y = float(pair.a.mesh.vertices[:, 1].min())  # the pins point along -y from the body's front face [m]
    body_front_y = tip_y + pair.params["pin_length"]
    T_a_world = np.linalg.inv(scene.pose_a())

    def pin_points(sensor: SensorModel) -> tuple[int, int]:
        raw_a, _ = perception.Scanner(scene, CameraConfig(sensor=sensor)).raw_clouds(np.random.default_rng(0))
        local_y = raw_a @ T_a_world[1, :3] + T_a_world[1, 3]
        return int(np.sum(local_y < body_front_y - 0.002)), len(raw_a)

    coarse, n_coarse = pin_points(replace(REALISTIC, resolution_scale=1))
    fine, n_fine = pin_points(REALISTIC)
    exact, n_exact = pin_points(IDEAL)
    assert exact >= 3  # the exact render sees the pins
    assert fine / n_fine > 0.4 * exact / n_exact and fine > 3 * max(coarse, 1), (coarse, fine, exact)


# ----------------------------------------------------------------------------- choosing a sensor: run, resume, dataset
def test_run_refuses_a_bad_sensor_before_any_trial(capsys):
    from simassembly import run

    assert run.main(["--task", "cup", "--policy", "oracle", "--sensor", "d999"]) == 2
    assert f"unknown --sensor 'd999'; valid choices: {', '.join(sorted(sensor_names()))}" in capsys.readouterr().err
    for bad in ("-1", "nan", "inf"):
        assert run.main(["--task", "cup", "--policy", "oracle", "--sensor", "realistic", "--sensor-noise-scale", bad]) == 2
        assert "--sensor-noise-scale" in capsys.readouterr().err


def test_resume_refuses_a_file_of_another_sensor(tmp_path):
    import json

    from simassembly.eval.results import load_results, summarize
    from simassembly.eval.spec import RunSpec
    from simassembly.outputs import write_json_atomic
    from simassembly.tasks import get_task

    cup = get_task("cup")

    def spec(**kw):
        return RunSpec(task="cup", policy="oracle", **kw)

    path = tmp_path / "r.json"
    write_json_atomic(path, summarize(spec(sensor="realistic"), [], cup.sha256))  # a results file of schema 1
    assert load_results(path, spec(sensor="realistic"), cup) == []
    with pytest.raises(ConfigError, match="sensor: 'realistic' in the file, 'ideal' now"):
        load_results(path, spec(sensor="ideal"), cup)
    with pytest.raises(ConfigError, match="sensor_noise_scale: 1.0 in the file, 2.0 now"):
        load_results(path, spec(sensor="realistic", sensor_noise_scale=2.0), cup)
    # a file from before the sensor model was scanned with the ideal sensor
    old = json.loads(path.read_text())
    del old["config"]["sensor"], old["config"]["sensor_noise_scale"]
    path.write_text(json.dumps(old))
    assert load_results(path, spec(sensor="ideal"), cup) == []
    with pytest.raises(ConfigError, match="sensor: 'ideal' in the file, 'realistic' now"):
        load_results(path, spec(), cup)  # the default is realistic


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_dataset_camera_clouds_use_the_sensor(tmp_path, capsys):
    from simassembly import dataset
    from simassembly.eval.datasets import build_dataset
    from simassembly.tasks import get_task

    task = get_task("cup")
    kw = dict(split="train", n_shapes=1, n_points=64, progress=False)
    ideal = build_dataset(task, **kw)
    zero = build_dataset(task, **kw, sensor="realistic", sensor_noise_scale=0.0)
    noisy = build_dataset(task, **kw, sensor="realistic", sensor_randomise=(0.5, 1.5))
    assert str(ideal["sensor"]) == "ideal" and str(noisy["sensor"]) == "realistic, randomised 0.5..1.5"
    assert np.array_equal(ideal["cam_cloud_a"], zero["cam_cloud_a"]) and np.array_equal(ideal["full_cloud_a"], noisy["full_cloud_a"])
    assert not np.array_equal(ideal["cam_cloud_a"], noisy["cam_cloud_a"])
    for flags, says in ((["--sensor", "d999"], "unknown sensor"), (["--sensor-randomise", "2,1"], "--sensor-randomise"),
                        (["--sensor-randomise", "x"], "LO,HI"),
                        (["--sensor-randomise", "0,1"], "sensor 'ideal' at noise scale 1.0 has no noise to randomise"),
                        (["--sensor", "realistic", "--sensor-noise-scale", "0", "--sensor-randomise", "0,1"], "no noise to randomise"),
                        (["--sensor", "ideal", "--sensor-noise-scale", "2"], "it has no noise to scale")):
        assert dataset.main(["--task", "cup", "--out", str(tmp_path), *flags]) == 2
        assert says in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # refused before any work


@pytest.mark.slow
def test_workers_scan_as_a_serial_run_does():
    from simassembly.eval.runner import TrialJob, execute_jobs
    from simassembly.eval.spec import RunSpec
    from simassembly.tasks import get_task

    task = get_task("bread")
    jobs = lambda: [TrialJob(task, RunSpec(task=task.name, policy="twobytwo", sensor="realistic"), s) for s in (0, 1)]  # noqa: E731
    serial, parallel = {}, {}
    execute_jobs(jobs(), 1, lambda job, r: serial.__setitem__(job.seed, r))
    execute_jobs(jobs(), 2, lambda job, r: parallel.__setitem__(job.seed, r))
    for seed in (0, 1):
        assert serial[seed].pred_err_a_mm == parallel[seed].pred_err_a_mm
        assert serial[seed].final_pose_a == parallel[seed].final_pose_a


def test_scan_accuracy_scales_every_preset_but_the_exact_render(capsys, monkeypatch):
    """With no --sensor every preset is measured; a scale other than 1 applies to the ones with noise and leaves
    ``ideal`` as the exact render, while naming ``ideal`` with such a scale is refused before any scan."""
    from simassembly import bench_scan_accuracy

    seen = {}
    monkeypatch.setattr(bench_scan_accuracy, "scan_accuracy", lambda task, sensors, seeds: seen.update(sensors) or [])
    monkeypatch.setattr(bench_scan_accuracy, "format_accuracy_table", lambda rows: "")
    assert bench_scan_accuracy.main(["--task", "plug", "--seeds", "1", "--sensor-noise-scale", "2"]) == 0
    assert set(seen) == {f"{n} x2" if n in noisy_sensor_names() else n for n in sensor_names()}
    assert seen["ideal"].is_ideal and seen["realistic x2"] == get_sensor("realistic", 2.0)
    assert bench_scan_accuracy.main(["--task", "plug", "--sensor", "ideal", "--sensor-noise-scale", "2"]) == 2
    assert "it has no noise to scale" in capsys.readouterr().err
