"""Tests for maritime_env.image_detector (classical OpenCV detector) and the YOLO-World adapter's error paths."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from maritime_env.image_detector import assign_object_ids, detect_objects, empty_detections
from maritime_env.rendering import CameraScene, render_camera_frame

SHIP, PERSON = 0, 1
N_SEEDS = 12


def make_scene(z: float = 35.0, **overrides) -> CameraScene:
    kwargs = dict(
        uav_position=np.array([250.0, 250.0, z]),
        fov_deg=80.0,
        image_size=(256, 144),
        object_positions=np.array([[240.0, 246.0], [257.0, 253.0]]),
        object_classes=np.array([1, 0]),
        object_sizes=np.array([[24.0, 7.0], [0.7, 0.5]]),
        object_headings=np.array([0.4, 0.0]),
        object_visible_fraction=np.array([1.0, 1.0]),
        wave_length=2000.0,
        wave_amplitude=8.0,
        time_s=1.0,
        extinction_per_m=0.0,
        rain=0.0,
        whitecap_fraction=0.0,
        glint_strength=0.0,
        sun_azimuth=0.8,
    )
    kwargs.update(overrides)
    return CameraScene(**kwargs)


def detect(scene: CameraScene, seed: int) -> np.ndarray:
    frame = render_camera_frame(scene, np.random.default_rng(seed))
    return detect_objects(frame, scene, max_detections=8)


def best_confidence(dets: np.ndarray, object_id: int, class_id: int) -> float:
    hit = (dets[:, 6] == object_id) & (dets[:, 0] == class_id) & (dets[:, 1] > 0)
    return float(dets[hit, 1].max()) if hit.any() else 0.0


def n_false_positives(dets: np.ndarray) -> int:
    return int(((dets[:, 6] < 0) & (dets[:, 1] > 0)).sum())


def test_output_format():
    dets = detect(make_scene(), 0)
    assert dets.shape == (8, 7) and dets.dtype == np.float32
    conf = dets[:, 1]
    assert np.all(np.diff(conf) <= 0)  # sorted by confidence
    assert np.all((conf >= 0) & (conf <= 1))
    empty = conf == 0
    np.testing.assert_array_equal(dets[empty, 6], -1)
    np.testing.assert_array_equal(dets[empty, :6], 0)
    assert set(np.unique(dets[~empty, 0])) <= {0.0, 1.0}
    assert detect_objects(
        render_camera_frame(make_scene(), np.random.default_rng(0)), make_scene(), max_detections=3
    ).shape == (3, 7)
    np.testing.assert_array_equal(empty_detections(2), [[0, 0, 0, 0, 0, 0, -1]] * 2)


@pytest.mark.parametrize("seed", range(4))
def test_finds_clear_ship_and_person_in_calm_clear_weather(seed):
    scene = make_scene()
    dets = detect(scene, seed)
    assert best_confidence(dets, SHIP, class_id=1) > 0.8
    assert best_confidence(dets, PERSON, class_id=0) > 0.6
    # the boxes sit on the objects
    ship_row = dets[(dets[:, 6] == SHIP) & (dets[:, 0] == 1)][0]
    assert ship_row[4] * scene.gsd > 12.0  # at least half the ship's length across (wake included)
    person_row = dets[(dets[:, 6] == PERSON) & (dets[:, 0] == 0)][0]
    assert person_row[4] <= 8 and person_row[5] <= 8


def test_heavy_fog_misses_more_and_lowers_confidence():
    clear, foggy = make_scene(), make_scene(extinction_per_m=0.07)  # visibility 56 m
    conf_clear = np.array(
        [[best_confidence(d, SHIP, 1), best_confidence(d, PERSON, 0)] for d in (detect(clear, s) for s in range(N_SEEDS))]
    )
    conf_fog = np.array(
        [[best_confidence(d, SHIP, 1), best_confidence(d, PERSON, 0)] for d in (detect(foggy, s) for s in range(N_SEEDS))]
    )
    assert conf_fog.mean() < conf_clear.mean() - 0.3
    assert (conf_fog < 0.5).sum() > (conf_clear < 0.5).sum()  # more misses at the 0.5 level
    assert conf_fog[:, 1].mean() < conf_clear[:, 1].mean()


def test_person_confidence_falls_with_altitude():
    means = []
    for z in (30.0, 80.0, 250.0):
        scene = make_scene(z=z, object_positions=np.array([[230.0, 240.0], [253.0, 252.0]]))
        means.append(np.mean([best_confidence(detect(scene, s), PERSON, 0) for s in range(6)]))
    assert means[0] > means[1] > means[2], means


def test_false_positives_rise_with_whitecaps_and_glint():
    def mean_fp(**kw) -> float:
        scene = make_scene(z=80.0, wave_amplitude=30.0, **kw)
        return float(np.mean([n_false_positives(detect(scene, s)) for s in range(N_SEEDS)]))

    assert mean_fp(whitecap_fraction=0.05) > mean_fp(whitecap_fraction=0.0) + 1.0
    assert mean_fp(glint_strength=1.0, sun_elevation=1.25) > mean_fp(glint_strength=0.0, sun_elevation=1.25) + 1.0
    # and they are mostly low-confidence
    scene = make_scene(z=80.0, wave_amplitude=30.0, whitecap_fraction=0.05)
    fp_conf = np.concatenate([d[(d[:, 6] < 0) & (d[:, 1] > 0), 1] for d in (detect(scene, s) for s in range(N_SEEDS))])
    assert np.median(fp_conf) < 0.5


def test_bad_input():
    scene = make_scene()
    frame = render_camera_frame(scene, np.random.default_rng(0))
    with pytest.raises(ValueError, match="frame"):
        detect_objects(frame[:, :100], scene)
    with pytest.raises(ValueError, match="frame"):
        detect_objects(frame.astype(np.float32), scene)
    with pytest.raises(ValueError, match="max_detections"):
        detect_objects(frame, scene, max_detections=0)
    with pytest.raises(ValueError, match="min_confidence"):
        detect_objects(frame, scene, min_confidence=2.0)


def test_assign_object_ids():
    scene = make_scene(z=100.0)  # gsd ~0.65: ship at about (112.6, 65.8), person at (138.8, 76.6)
    ids = assign_object_ids(
        np.array([113.0, 139.0, 20.0]),
        np.array([66.0, 77.0, 20.0]),
        np.array([10.0, 3.0, 4.0]),
        np.array([6.0, 3.0, 4.0]),
        scene,
    )
    np.testing.assert_array_equal(ids, [SHIP, PERSON, -1])


# --- YOLO-World adapter: error paths and the box conversion (no model is ever run or downloaded) ---


def test_yolo_missing_weights_file(tmp_path):
    from maritime_env.yolo import YOLOWorldDetector

    with pytest.raises(FileNotFoundError, match="never downloads"):
        YOLOWorldDetector(tmp_path / "missing-yolov8s-world.pt")


def test_yolo_without_ultralytics(tmp_path, monkeypatch):
    from maritime_env.yolo import YOLOWorldDetector

    weights = tmp_path / "w.pt"
    weights.write_bytes(b"not a real checkpoint")
    monkeypatch.setitem(sys.modules, "ultralytics", None)  # import fails as if not installed
    with pytest.raises(ImportError, match="pip install ultralytics"):
        YOLOWorldDetector(weights)


def test_yolo_box_conversion():
    from maritime_env.yolo import yolo_boxes_to_detections

    scene = make_scene(z=100.0)
    xywh = np.array([[139.0, 77.0, 3.0, 3.0], [113.0, 66.0, 30.0, 12.0], [10.0, 10.0, 5.0, 5.0]])
    dets = yolo_boxes_to_detections(xywh, np.array([0.3, 0.9, 0.1]), np.array([0, 1, 0]), (0, 1), scene, max_detections=4)
    assert dets.shape == (4, 7) and dets.dtype == np.float32
    np.testing.assert_allclose(dets[:3, :2], [[1, 0.9], [0, 0.3], [0, 0.1]], atol=1e-6)
    np.testing.assert_array_equal(dets[:, 6], [SHIP, PERSON, -1, -1])
    assert dets[3, 1] == 0


def test_assign_object_ids_prefers_the_box_class():
    scene = make_scene(z=100.0, object_positions=np.array([[240.0, 246.0], [241.0, 246.5]]))  # swimmer beside the ship
    uv = np.array([114.0]), np.array([66.0])
    box = np.array([30.0]), np.array([14.0])
    assert assign_object_ids(*uv, *box, scene, class_ids=np.array([1]))[0] == SHIP
    assert assign_object_ids(*uv, *box, scene, class_ids=np.array([0]))[0] == PERSON
