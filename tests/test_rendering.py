"""Tests for maritime_env.rendering: the camera renderer, annotation, mission map and composite."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.make_readme_images import make_demo_images
from maritime_env.rendering import (
    CameraScene,
    annotate_frame,
    compose_render,
    ground_sampling_distance,
    project_to_pixels,
    render_camera_frame,
    render_mission_map,
)
import itertools

SHIP, PERSON = 0, 1  # object rows in make_scene


def make_scene(**overrides) -> CameraScene:
    kwargs = dict(
        uav_position=np.array([250.0, 250.0, 40.0]),
        fov_deg=80.0,
        image_size=(256, 144),
        object_positions=np.array([[238.0, 246.0], [262.0, 256.0]]),
        object_classes=np.array([1, 0]),
        object_sizes=np.array([[24.0, 7.0], [0.7, 0.5]]),
        object_headings=np.array([0.4, 0.0]),
        object_visible_fraction=np.array([1.0, 1.0]),
        wave_length=2000.0,
        wave_amplitude=10.0,
        time_s=2.0,
        extinction_per_m=0.0,
        rain=0.0,
        whitecap_fraction=0.0,
        glint_strength=0.0,
        sun_azimuth=0.8,
    )
    kwargs.update(overrides)
    return CameraScene(**kwargs)


def test_frame_shape_dtype():
    for size in [(256, 144), (101, 57), (16, 8)]:
        frame = render_camera_frame(make_scene(image_size=size), np.random.default_rng(0))
        assert frame.shape == (size[1], size[0], 3)
        assert frame.dtype == np.uint8


def test_render_is_deterministic_for_a_seed():
    scene = make_scene(whitecap_fraction=0.03, glint_strength=0.8, rain=0.5, extinction_per_m=0.004)
    a = render_camera_frame(scene, np.random.default_rng(123))
    b = render_camera_frame(scene, np.random.default_rng(123))
    c = render_camera_frame(scene, np.random.default_rng(124))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_sea_is_not_noise_and_mostly_blue():
    frame = render_camera_frame(
        make_scene(
            object_positions=np.zeros((0, 2)),
            object_classes=[],
            object_sizes=np.zeros((0, 2)),
            object_headings=[],
            object_visible_fraction=[],
        ),
        np.random.default_rng(0),
    ).astype(float)
    assert frame[..., 2].mean() > frame[..., 0].mean() + 20  # a blue sea
    # neighbouring pixels are strongly correlated (waves), unlike white noise
    lum = frame.mean(axis=2)
    corr = np.corrcoef(lum[:, :-1].ravel(), lum[:, 1:].ravel())[0, 1]
    assert corr > 0.5


def test_camera_model():
    gsd = ground_sampling_distance(100.0, 90.0, 200)
    assert gsd == pytest.approx(1.0)
    uv = project_to_pixels(np.array([[250.0, 250.0], [260.0, 245.0]]), np.array([250.0, 250.0, 100.0]), 90.0, (200, 100))
    np.testing.assert_allclose(uv, [[100.0, 50.0], [110.0, 45.0]])


def test_one_camera_model_for_physics_and_renderer():
    import math

    from maritime_env import camera, detection, rendering

    # the old names are the camera module's functions, not copies
    assert detection.ground_sampling_distance is rendering.ground_sampling_distance is camera.ground_sampling_distance
    assert rendering.project_to_pixels is camera.project_to_pixels
    # scalars and arrays, with the formulas of the module docstring
    z = np.array([[10.0, 50.0], [120.0, 400.0]])
    t = math.tan(math.radians(80.0) / 2.0)
    gsd = camera.ground_sampling_distance(z, 80.0, 256)
    assert gsd.shape == z.shape and np.array_equal(gsd, 2.0 * z * t / 256)
    assert camera.ground_sampling_distance(50.0, 80.0, 256) == gsd[0, 1]
    assert np.array_equal(camera.footprint_half_width(z, 80.0), z * t)
    assert np.array_equal(camera.footprint_width(z, 80.0), 2.0 * z * t)
    np.testing.assert_allclose(camera.footprint_size(z, 80.0, (256, 144)), np.stack([2 * z * t, 2 * z * t * 144 / 256], -1))
    assert camera.gsd_per_altitude(80.0, 256) == 2.0 * t / 256
    np.testing.assert_array_equal(camera.tan_half_fov(np.array([80.0, 80.0])), [t, t])
    # the renderer, its scenes and the physics agree (the physics keeps NumPy's tan: module docstring)
    scene = make_scene()
    assert scene.gsd == camera.ground_sampling_distance(40.0, 80.0, 256)
    assert rendering._geometry(256, 144, 80.0).tau * 40.0 == pytest.approx(scene.gsd, rel=1e-15)
    np.testing.assert_allclose(camera.ground_sampling_distance(z, 80.0, 256, tangent="numpy"), gsd, rtol=1e-15)
    # a float32 altitude stays float32 with libm's tangent (a Python float), as the inline copies did
    assert camera.ground_sampling_distance(z.astype(np.float32), 80.0, 256).dtype == np.float32


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda c: c.ground_sampling_distance(10.0, 0.0, 256), "fov_deg=0.0"),
        (lambda c: c.ground_sampling_distance(10.0, 180.0, 256), "fov_deg=180.0"),
        (lambda c: c.ground_sampling_distance(10.0, float("nan"), 256), "fov_deg=nan"),
        (lambda c: c.tan_half_fov(np.array([80.0, 190.0])), "fov_deg="),
        (lambda c: c.ground_sampling_distance(10.0, 80.0, 0), "width_px=0"),
        (lambda c: c.ground_sampling_distance(10.0, 80.0, 256, tangent="fast"), "tangent='fast'"),
        (lambda c: c.project_to_pixels(np.zeros((1, 2)), np.array([0.0, 0.0, 10.0]), 80.0, (256,)), "image_size"),
    ],
)
def test_camera_model_rejects_bad_input(call, match):
    from maritime_env import camera

    with pytest.raises(ValueError, match=match):
        call(camera)


def _orange_excess(scene: CameraScene, seed: int = 0) -> float:
    """Summed (R - B) that the person adds to the frame (same rng state with and without it)."""
    with_person = render_camera_frame(scene, np.random.default_rng(seed)).astype(float)
    hidden = scene.object_visible_fraction.copy()
    hidden[PERSON] = 0.0
    without = render_camera_frame(
        make_scene(**{**_fields(scene), "object_visible_fraction": hidden}), np.random.default_rng(seed)
    ).astype(float)
    diff = with_person - without
    return float((diff[..., 0] - diff[..., 2]).sum())


def _fields(scene: CameraScene) -> dict:
    return {name: getattr(scene, name) for name in scene.__dataclass_fields__}


def test_sub_pixel_person_still_contributes_and_fades_smoothly_with_altitude():
    excess = []
    for z in (20.0, 60.0, 150.0, 400.0):
        scene = make_scene(
            uav_position=np.array([250.0, 250.0, z]), object_positions=np.array([[238.0, 246.0], [251.0, 251.0]])
        )
        excess.append(_orange_excess(scene))
    # the person's total colour excess is ~ its area in pixels: falls with altitude (like 1/z^2), never vanishes
    assert all(a > b for a, b in itertools.pairwise(excess)), excess
    assert excess[-1] > 0.0
    assert excess[0] / excess[1] == pytest.approx(9.0, rel=0.35)


def test_visible_fraction_scales_the_person():
    full = _orange_excess(make_scene())
    half = _orange_excess(make_scene(object_visible_fraction=np.array([1.0, 0.5])))
    assert half == pytest.approx(0.5 * full, rel=0.2)


def test_fog_reduces_contrast_towards_airlight():
    stds, means = [], []
    for beta in (0.0, 0.005, 0.03):
        frame = render_camera_frame(make_scene(extinction_per_m=beta, wave_amplitude=40.0), np.random.default_rng(1)).astype(
            float
        )
        stds.append(frame.mean(axis=2).std())
        means.append(frame.mean())
    assert stds[0] > stds[1] > stds[2]
    assert means[0] < means[1] < means[2]  # towards the bright airlight


def test_whitecaps_and_glint_add_bright_pixels():
    def bright_fraction(**kw) -> float:
        frame = render_camera_frame(make_scene(**kw), np.random.default_rng(2))
        return float((frame.min(axis=2) > 180).mean())

    assert (
        bright_fraction(whitecap_fraction=0.0)
        < bright_fraction(whitecap_fraction=0.02)
        < bright_fraction(whitecap_fraction=0.1)
    )
    assert bright_fraction(glint_strength=0.0, sun_elevation=1.3) < bright_fraction(glint_strength=1.0, sun_elevation=1.3)


def test_rain_lowers_contrast():
    clear = render_camera_frame(make_scene(wave_amplitude=40.0), np.random.default_rng(3)).astype(float)
    rain = render_camera_frame(make_scene(wave_amplitude=40.0, rain=1.0), np.random.default_rng(3)).astype(float)
    assert rain.mean(axis=2).std() < clear.mean(axis=2).std()


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("uav_position", np.array([0.0, 0.0, 0.0]), "altitude"),
        ("uav_position", np.array([0.0, 0.0]), "uav_position"),
        ("fov_deg", 0.0, "fov_deg"),
        ("fov_deg", 200.0, "fov_deg"),
        ("image_size", (4, 4), "image_size"),
        ("wave_length", -1.0, "wave_length"),
        ("wave_amplitude", np.nan, "wave_amplitude"),
        ("extinction_per_m", -0.1, "extinction_per_m"),
        ("rain", 1.5, "rain"),
        ("whitecap_fraction", -0.1, "whitecap_fraction"),
        ("glint_strength", 2.0, "glint_strength"),
        ("sun_elevation", 0.0, "sun_elevation"),
        ("object_classes", np.array([1, 2]), "object_classes"),
        ("object_sizes", np.array([[24.0, 7.0], [0.0, 0.5]]), "object_sizes"),
        ("object_visible_fraction", np.array([1.0, 1.2]), "object_visible_fraction"),
        ("object_headings", np.array([0.0]), "object_headings"),
        ("object_positions", np.array([[1.0, 2.0, 3.0]]), "object_positions"),
    ],
)
def test_bad_scene_raises_value_error(field, value, match):
    with pytest.raises(ValueError, match=match):
        make_scene(**{field: value})


def test_render_rejects_non_scene():
    with pytest.raises(ValueError, match="CameraScene"):
        render_camera_frame({"uav_position": [0, 0, 10]}, np.random.default_rng(0))


def _has_colour(image: np.ndarray, rgb: tuple[int, int, int], tol: int = 30) -> bool:
    return bool((np.abs(image.astype(int) - np.array(rgb)).max(axis=2) <= tol).any())


def test_annotate_frame_green_for_high_red_for_low():
    frame = np.full((144, 256, 3), (20, 60, 90), dtype=np.uint8)
    high = np.array([[1, 0.9, 60, 50, 30, 12, 0]], dtype=np.float32)
    low = np.array([[0, 0.2, 180, 90, 6, 6, -1]], dtype=np.float32)
    empty = np.zeros((3, 7), dtype=np.float32)
    green, red = (40, 220, 60), (235, 40, 40)
    a = annotate_frame(frame, high)
    assert _has_colour(a, green) and not _has_colour(a, red)
    b = annotate_frame(frame, low)
    assert _has_colour(b, red) and not _has_colour(b, green)
    both = annotate_frame(frame, np.concatenate([high, low, empty]), threshold=0.5)
    assert _has_colour(both, green) and _has_colour(both, red)
    np.testing.assert_array_equal(annotate_frame(frame, empty), frame)  # empty slots draw nothing
    assert a.shape == frame.shape and a.dtype == np.uint8
    assert frame[..., 1].max() == 60  # the input is not modified
    with pytest.raises(ValueError, match="detections"):
        annotate_frame(frame, np.zeros((2, 6)))


def test_mission_map_and_composite_shapes():
    uavs = np.array([[100.0, 100.0, 50.0], [300.0, 400.0, 200.0]])
    feet = np.array([[84.0, 47.0], [336.0, 189.0]])
    objects = np.array([[120.0, 90.0], [400.0, 200.0], [250.0, 250.0]])
    dets = [np.array([[0, 0.8, 150, 60, 4, 4, 0]], np.float32), None]
    mission = render_mission_map(
        500.0, uavs, feet, objects, np.array([0, 0, 1]), np.array([True, False, False]), dets, size_px=300
    )
    assert mission.shape == (300, 300, 3) and mission.dtype == np.uint8
    frames = [render_camera_frame(make_scene(), np.random.default_rng(i)) for i in range(5)]
    comp = compose_render(mission, frames)
    assert comp.shape[0] == 300 and comp.shape[1] > 300 and comp.dtype == np.uint8
    np.testing.assert_array_equal(comp[:, :300], mission)
    with pytest.raises(ValueError, match="area_size"):
        render_mission_map(0.0, uavs, feet, objects, np.array([0, 0, 1]), np.array([True, False, False]))
    with pytest.raises(ValueError, match="footprints"):
        render_mission_map(500.0, uavs, feet[:1], objects, np.array([0, 0, 1]), np.array([True, False, False]))


def test_demo_images(tmp_path):
    paths = make_demo_images(str(tmp_path))
    assert len(paths) == 2
    import cv2

    for p in paths:
        img = cv2.imread(p)
        assert img is not None and img.ndim == 3 and img.shape[0] >= 144


def test_opencv_threads_set_once_unless_configured(monkeypatch):
    import cv2

    import maritime_env.rendering as rendering

    previous = cv2.getNumThreads()
    try:
        monkeypatch.setattr(rendering, "_OPENCV_THREADS_CONFIGURED", False)
        cv2.setNumThreads(2)
        render_camera_frame(make_scene(), np.random.default_rng(0))
        assert cv2.getNumThreads() == 1  # the first call makes OpenCV single-threaded
        monkeypatch.setattr(rendering, "_OPENCV_THREADS_CONFIGURED", False)
        rendering.configure_opencv_threads(None)  # the user keeps their own setting
        cv2.setNumThreads(2)
        render_camera_frame(make_scene(), np.random.default_rng(0))
        assert cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(previous)
