"""The ONNX detector path, offline: a tiny ONNX model built here emits YOLOv8's output layout with known boxes;
it runs through ``ONNXDetector``, the env (``detector="onnx"``) and the survey. No downloads, no weights in the repo."""

from __future__ import annotations

import numpy as np
import pytest

import maritime_env
from maritime_env import camera
from maritime_env.detectors import (
    ClassicalDetector,
    FrameDetector,
    ONNXDetector,
    letterbox,
    make_detector,
    onnx_metadata,
    register_detector,
    registered_detectors,
)

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx", reason="the ONNX detector tests build their model with torch.onnx.export, which "
                                          "needs the 'onnx' package (pip install onnx; it is in the test extra)")

# the legacy TorchScript exporter (dynamo=False) warns that it is deprecated
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

INPUT = 320  # the model's square input
#: the geometry these tests are written for: easy with a 256 x 144 camera, rendered at that size (letterbox gain 1.25,
#: 70 px padding top and bottom)
SMALL = {"image_size": (256, 144), "render_size": None}
FRAME = maritime_env.make_config("easy", **SMALL).frame_size
GAIN = min(INPUT / FRAME[0], INPUT / FRAME[1])
TOP = round((INPUT - FRAME[1] * GAIN) / 2.0 - 0.1)
NAMES = ["a person in water", "ship", "buoy"]
CLASSES = {"a person in water": 0, "person": 0, "ship": 1, "boat": 1}

# boxes in frame pixels (u, v, w, h), their model class and score
PERSON = (128.0, 72.0, 16.0, 16.0)
SHIP = (200.0, 40.0, 40.0, 16.0)
BOXES = [
    (PERSON, 0, 0.9),
    ((129.0, 73.0, 16.0, 16.0), 0, 0.6),  # overlaps the person box: NMS removes it
    (SHIP, 1, 0.65),  # below confirm_threshold 0.7: the episode goes on
    ((40.0, 100.0, 10.0, 10.0), 2, 0.95),  # a buoy: unmapped, dropped
    ((60.0, 20.0, 10.0, 10.0), 0, 0.01),  # below the confidence threshold
]


def _to_input(box: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    u, v, w, h = box
    return u * GAIN, v * GAIN + TOP, w * GAIN, h * GAIN


def write_model(path, names: list[str] | None = NAMES, n_anchors: int = 16, layout: str = "yolov8") -> str:
    """A torch module that ignores its input (but for a zero-weighted mean, so the graph uses it) and emits
    YOLOv8's (1, 4 + n_classes, n_anchors) output with BOXES, exported with torch.onnx.export(dynamo=False)."""
    n_classes = len(NAMES)
    pred = torch.zeros(1, 4 + n_classes, n_anchors)
    for a, (box, cls, score) in enumerate(BOXES):
        pred[0, :4, a] = torch.tensor(_to_input(box))
        pred[0, 4 + cls, a] = score
    if layout == "transposed":
        pred = pred.transpose(1, 2).contiguous()

    class FixedYOLO(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("pred", pred)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.pred + 0.0 * x.mean()

    torch.onnx.export(FixedYOLO(), torch.zeros(1, 3, INPUT, INPUT), str(path), dynamo=False, input_names=["images"],
                      output_names=["output0"], opset_version=17)
    model = onnx.load(str(path))
    entries = {"imgsz": str([INPUT, INPUT])}
    if names is not None:
        entries["names"] = str(dict(enumerate(names)))
    for key, value in entries.items():
        prop = model.metadata_props.add()
        prop.key, prop.value = key, value
    onnx.save(model, str(path))
    return str(path)


@pytest.fixture(scope="module")
def model_path(tmp_path_factory) -> str:
    return write_model(tmp_path_factory.mktemp("onnx") / "fixed_yolo.onnx")


def _frame(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (FRAME[1], FRAME[0], 3), dtype=np.uint8)


def test_metadata_is_read_without_onnx(model_path):
    meta = onnx_metadata(model_path)
    assert meta["imgsz"] == str([INPUT, INPUT])
    assert meta["names"] == str(dict(enumerate(NAMES)))


def test_letterbox_matches_ultralytics_geometry():
    square, gain, (left, top) = letterbox(_frame(), INPUT)
    assert square.shape == (INPUT, INPUT, 3)
    assert gain == pytest.approx(1.25) and (left, top) == (0, 70)
    assert (square[:70] == 114).all() and (square[-70:] == 114).all()


def test_onnx_detector_boxes_back_through_the_letterbox(model_path):
    det = ONNXDetector(model_path, classes=CLASSES)
    assert isinstance(det, FrameDetector)
    assert det.input_size == INPUT and det.names == NAMES  # both from the file's metadata
    rows = det.detect_frame(_frame())
    assert rows.shape == (2, 6)  # person (its duplicate suppressed), ship; the buoy and the faint box dropped
    np.testing.assert_array_equal(rows[:, 0], [0, 1])
    np.testing.assert_allclose(rows[:, 1], [0.9, 0.65], atol=1e-6)
    np.testing.assert_allclose(rows[0, 2:], PERSON, atol=1e-3)
    np.testing.assert_allclose(rows[1, 2:], SHIP, atol=1e-3)
    # a batch: one result per frame
    batch = det.detect([_frame(1), _frame(2)], None)
    assert len(batch) == 2 and all(np.array_equal(b, rows) for b in batch)


def test_onnx_detector_class_mapping_by_index_and_threshold(model_path):
    det = ONNXDetector(model_path, classes={2: 1}, conf_threshold=0.5)  # the buoy as a "ship", nothing else
    rows = det.detect_frame(_frame())
    assert rows.shape == (1, 6) and rows[0, 0] == 1 and rows[0, 1] == pytest.approx(0.95)
    np.testing.assert_allclose(rows[0, 2:], (40.0, 100.0, 10.0, 10.0), atol=1e-3)
    # classes=None on a model whose names are known: DEFAULT_CLASS_NAMES (the buoy dropped)
    assert ONNXDetector(model_path).class_map.tolist() == [0, 1, -1]  # DEFAULT_CLASS_NAMES


def test_onnx_detector_errors(tmp_path, model_path):
    missing = tmp_path / "nope.onnx"
    with pytest.raises(FileNotFoundError, match=r"nope\.onnx"):
        ONNXDetector(missing)
    bad = write_model(tmp_path / "transposed.onnx", layout="transposed")
    with pytest.raises(ValueError, match=r"transposed\.onnx.*\(1, 16, 7\).*\(1, 4 \+ n_classes, n_anchors\)"):
        ONNXDetector(bad)
    with pytest.raises(ValueError, match="classes"):
        ONNXDetector(model_path, classes={"lifeboat": 1})
    with pytest.raises(ValueError, match="class indices 0"):
        ONNXDetector(model_path, classes={7: 0})
    with pytest.raises(ValueError, match="0 \\(person in water\\) or 1"):
        ONNXDetector(model_path, classes={"ship": 2})
    with pytest.raises(ValueError, match="conf_threshold"):
        ONNXDetector(model_path, conf_threshold=1.5)
    nameless = write_model(tmp_path / "nameless.onnx", names=None)
    with pytest.raises(ValueError, match="names"):
        ONNXDetector(nameless, classes={"ship": 1})
    with pytest.raises(ValueError, match="3 classes and no class names"):
        ONNXDetector(nameless)


def test_config_validation_and_registry(model_path):
    with pytest.raises(ValueError, match="detector_weights"):
        maritime_env.make_config("easy", **SMALL, detector="onnx")
    with pytest.raises(ValueError, match="detector_weights"):
        maritime_env.make_config("easy", **SMALL, detector="analytic", detector_weights=model_path)
    with pytest.raises(ValueError, match="detector_classes"):
        maritime_env.make_config("easy", **SMALL, detector="onnx", detector_weights=model_path, detector_classes={"ship": 3})
    with pytest.raises(ValueError, match=r"'yolo' is not registered: registered 'analytic', 'image', 'onnx'"):
        maritime_env.make_config("easy", **SMALL, detector="yolo")
    with pytest.raises(FileNotFoundError, match=r"missing\.onnx"):
        maritime_env.parallel_env("easy", **SMALL, detector="onnx", detector_weights="/nowhere/missing.onnx")
    cfg = maritime_env.make_config("easy", **SMALL, detector="onnx", detector_weights=model_path, detector_classes=CLASSES)
    assert cfg.detector_classes == tuple(CLASSES.items()) and hash(cfg)
    assert maritime_env.MaritimeSearchConfig(**cfg.to_dict()) == cfg  # serializable round trip
    assert isinstance(make_detector(cfg.replace(detector="image", detector_weights=None, detector_classes=None)),
                      ClassicalDetector)
    with pytest.raises(ValueError, match="built-in"):
        register_detector("onnx", lambda c: None)

    class Centre:
        def detect(self, frames, scenes):
            return [np.array([[0, 0.5, f.shape[1] / 2, f.shape[0] / 2, 8, 8]]) for f in frames]

    register_detector("test-centre", lambda c: Centre(), replace=True)
    assert "test-centre" in registered_detectors()
    env = maritime_env.parallel_env("easy", **SMALL, detector="test-centre")
    _, infos = env.reset(seed=0)
    for info in infos.values():
        row = info["detections"][0]
        assert row[0] == 0 and row[1] == pytest.approx(0.5) and tuple(row[2:4]) == (FRAME[0] / 2, FRAME[1] / 2)


def _placed_options(cfg) -> tuple[dict, np.ndarray]:
    """UAV 0 over the person with the ship where the model's ship box is; the other UAVs far from both."""
    uav0 = np.array([75.0, 75.0, 40.0])
    gsd = camera.ground_sampling_distance(uav0[2], cfg.camera_fov_deg, cfg.image_size[0])
    person = uav0[:2] + (np.array(PERSON[:2]) - np.array(cfg.image_size) / 2.0) * gsd
    ship = uav0[:2] + (np.array(SHIP[:2]) - np.array(cfg.image_size) / 2.0) * gsd
    uavs = np.array([uav0, [15.0, 140.0, 40.0], [140.0, 10.0, 40.0]])
    return {"uav_positions": uavs, "object_positions": np.array([person, ship])}, uavs


def test_env_episode_with_the_onnx_detector(model_path):
    env = maritime_env.parallel_env("easy", **SMALL, detector="onnx", detector_weights=model_path, detector_classes=CLASSES)
    cfg = env.core.config
    options, _ = _placed_options(cfg)
    _, infos = env.reset(seed=0, options=options)
    for step in range(3):
        if step:
            hold = 2.0 * (40.0 - cfg.min_altitude) / (cfg.max_altitude - cfg.min_altitude) - 1.0  # the 40 m they fly at
            hover = np.array([0.0, 0.0, hold], dtype=np.float32)
            _, _, _, _, infos = env.step({a: hover for a in env.agents})
        det = infos["uav_0"]["detections"]
        assert det.shape == (cfg.max_detections, 7)
        np.testing.assert_array_equal(det[:2, 0], [0, 1])
        np.testing.assert_allclose(det[:2, 1], [0.9, 0.65], atol=1e-6)
        np.testing.assert_allclose(det[0, 2:6], PERSON, atol=1e-3)
        np.testing.assert_allclose(det[1, 2:6], SHIP, atol=1e-3)
        np.testing.assert_array_equal(det[:2, 6], [0, 1])  # matched to the person (object 0) and the ship (object 1)
        assert (det[2:, 1] == 0).all() and (det[2:, 6] == -1).all()
        np.testing.assert_allclose(infos["uav_0"]["locational_probabilities"], [0.9, 0.65], atol=1e-6)
        for agent in ("uav_1", "uav_2"):  # the same boxes (the model ignores its input), but no object there
            other = infos[agent]["detections"]
            np.testing.assert_array_equal(other[:2, 0], [0, 1])
            assert (other[:, 6] == -1).all() and infos[agent]["n_false_positives"] == 2
    assert env.core.camera_frames[0] is not None and env.core.camera_frames[0][0].shape == (FRAME[1], FRAME[0], 3)


def test_batched_vec_env_with_the_onnx_detector(model_path):
    venv = maritime_env.make_vec_env(2, seed=0, backend="batched", preset="easy", **SMALL, detector="onnx",
                                     detector_weights=model_path, detector_classes=CLASSES)
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((venv.num_envs, 3), dtype=np.float32))
    assert len(infos) == venv.num_envs
    for info in infos:
        np.testing.assert_allclose(info["detections"][:2, 2:6], [PERSON, SHIP], atol=1e-3)
    venv.close()


def test_survey_with_the_onnx_detector(model_path):
    from sb3_erppo.dsa import survey

    cfg = maritime_env.make_config("easy", **SMALL)
    options, uavs = _placed_options(cfg)
    ds = survey(4, preset="easy", **SMALL, detector="onnx", detector_weights=model_path, detector_classes=CLASSES, seed=0,
                scene="fixed", object_positions=options["object_positions"], poses=np.repeat(uavs[:1], 4, axis=0),
                n_envs=1)
    assert len(ds) == 4 and ds.metadata["detector"] == "onnx"
    assert ds.metadata["config_overrides"]["detector_weights"] == model_path
    np.testing.assert_allclose(ds.features[:, :3], np.repeat(uavs[:1], 4, axis=0))
    # both objects found with their class at the model's confidences; the ship's is below confirm_threshold 0.7,
    # so every frame is ambiguous (label "unconfirmed")
    np.testing.assert_allclose(ds.confidences[:, :2], np.tile([0.9, 0.65], (4, 1)), atol=1e-6)
    assert (ds.labels == 1).all()
