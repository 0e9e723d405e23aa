"""Frame detectors of the env: a protocol, a registry of names, and YOLO on an ONNX file through OpenCV's DNN module.

A *frame detector* takes a batch of RGB camera frames (one per UAV and env, rendered by
:func:`maritime_env.rendering.render_camera_frame`) with their :class:`~maritime_env.rendering.CameraScene` and
returns, per frame, rows ``class_id, confidence, u, v, w, h`` (class 0 person in water, 1 ship; box centre and size
in pixels of the frame). The env then sorts the rows by confidence, keeps ``max_detections`` of them and adds the
``object_id`` column by matching each box to the true objects (:func:`maritime_env.image_detector.assign_object_ids`,
as the classical detector does). That column is for evaluation and surveys only; nothing that runs in flight may
read it, and a detector must not use the scene's true object positions either (only its camera geometry).

The config names its detector (``MaritimeSearchConfig.detector``), so it stays serializable:

- ``"analytic"``: the vectorized physics model (no frames are rendered);
- ``"image"``: the classical OpenCV detector (:class:`ClassicalDetector`);
- ``"onnx"``: YOLOv8 / YOLO-World exported to ONNX (:class:`ONNXDetector`), with ``detector_weights`` (the file)
  and ``detector_classes`` (the mapping of the model's classes onto person and ship);
- any name added with :func:`register_detector`, whose factory gets the config.

Nothing is ever downloaded: weights are prepared once on a machine with internet access (``docs/maritime_env.md``).
"""

from __future__ import annotations

import ast
import os
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # the config is typed Any here: maritime_env.config imports this module (the registry)
    from maritime_env.rendering import CameraScene

__all__ = [
    "BUILTIN_DETECTORS",
    "DEFAULT_CLASS_NAMES",
    "ClassicalDetector",
    "FrameDetector",
    "ONNXDetector",
    "letterbox",
    "make_detector",
    "onnx_metadata",
    "register_detector",
    "registered_detectors",
]


@runtime_checkable
class FrameDetector(Protocol):
    """What the env needs of a detector that looks at camera frames.

    ``detect(frames, scenes)`` gets ``n`` RGB uint8 frames of shape ``(h, w, 3)`` (``scene.image_size`` is
    ``(w, h)``) and their camera scenes, batched across UAVs and envs, and returns ``n`` float arrays of shape
    ``(k_i, 6)``: rows ``class_id`` (0 person in water, 1 ship), ``confidence`` in (0, 1], ``u, v`` (box centre)
    and ``w, h`` (box size) in pixels of the frame, in any order and any number ``k_i >= 0``. A detector may read
    the scene's camera geometry (altitude, field of view: what a UAV knows) but not its true objects.
    """

    def detect(self, frames: Sequence[np.ndarray], scenes: Sequence[CameraScene]) -> Sequence[np.ndarray]:
        """Detections ``(k_i, 6)`` of each frame."""
        ...


#: ``factory(config)``: a :class:`~maritime_env.MaritimeSearchConfig` in, a :class:`FrameDetector` out.
DetectorFactory = Callable[[Any], FrameDetector]

#: Names every install knows; they cannot be re-registered. ``"analytic"`` renders no frames (no factory).
BUILTIN_DETECTORS: tuple[str, ...] = ("analytic", "image", "onnx")

#: Default mapping of model class names (lower case) onto the project's classes, used by :class:`ONNXDetector`
#: when ``classes`` is None and the file's metadata names its classes (YOLO-World prompts and COCO names).
DEFAULT_CLASS_NAMES: dict[str, int] = {
    "person": 0, "person in water": 0, "a person in water": 0, "swimmer": 0,
    "boat": 1, "ship": 1, "vessel": 1,
}


class ClassicalDetector:
    """The classical OpenCV detector (:func:`maritime_env.image_detector.detect_objects`) as a
    :class:`FrameDetector` (the ``"image"`` name; the env runs it with its own boxes' labels, bit for bit as before).

    :param max_detections: rows kept per frame (>= 1).
    :param min_confidence: detections below it are dropped, in [0, 1].
    """

    def __init__(self, max_detections: int = 8, min_confidence: float = 0.1) -> None:
        if not (isinstance(max_detections, int) and max_detections >= 1):
            raise ValueError(f"max_detections={max_detections!r}: allowed an integer >= 1")
        if not 0.0 <= min_confidence <= 1.0:
            raise ValueError(f"min_confidence={min_confidence!r}: allowed a number in [0, 1]")
        self.max_detections, self.min_confidence = max_detections, float(min_confidence)

    def detect(self, frames: Sequence[np.ndarray], scenes: Sequence[CameraScene]) -> list[np.ndarray]:
        """Rows ``(k_i, 6)`` of each frame (the detector's ``object_id`` column dropped)."""
        from maritime_env.image_detector import detect_objects

        _check_batch(frames, scenes)
        out = []
        for frame, scene in zip(frames, scenes, strict=True):
            rows = detect_objects(frame, scene, self.max_detections, self.min_confidence)
            out.append(rows[rows[:, 1] > 0, :6])
        return out


# ---------------------------------------------------------------------------------------------------------------
# registry
# ---------------------------------------------------------------------------------------------------------------
def _image_factory(config: Any) -> FrameDetector:
    return ClassicalDetector(config.max_detections)


def _onnx_factory(config: Any) -> FrameDetector:
    if config.detector_weights is None:
        raise ValueError("detector='onnx' needs detector_weights, the path of a YOLOv8 / YOLO-World ONNX file")
    classes = None if config.detector_classes is None else dict(config.detector_classes)
    return ONNXDetector(config.detector_weights, classes=classes)


_FACTORIES: dict[str, DetectorFactory | None] = {"analytic": None, "image": _image_factory, "onnx": _onnx_factory}


def register_detector(name: str, factory: DetectorFactory, *, replace: bool = False) -> None:
    """Make ``detector=name`` available to the config, the env and the survey.

    :param name: a non-empty string, not one of :data:`BUILTIN_DETECTORS`.
    :param factory: called with the env's :class:`~maritime_env.MaritimeSearchConfig` (which carries
        ``detector_weights``, ``detector_classes``, ``image_size`` and ``max_detections``) when an env is built;
        returns an object implementing :class:`FrameDetector`. Registration is per process: subprocess VecEnvs
        started with ``spawn`` must register it again (e.g. at import of the module that defines it).
    :param replace: allow replacing an earlier registration of ``name``.
    :raises ValueError: a bad name, a built-in name, an already registered name without ``replace``, or a factory
        that is not callable.
    """
    if not isinstance(name, str) or not name or name != name.strip():
        raise ValueError(f"name={name!r}: allowed a non-empty string without surrounding spaces")
    if name in BUILTIN_DETECTORS:
        raise ValueError(f"name={name!r} is a built-in detector ({', '.join(BUILTIN_DETECTORS)}) and cannot be replaced")
    if not callable(factory):
        raise ValueError(f"factory={factory!r}: allowed a callable taking the config and returning a FrameDetector")
    if name in _FACTORIES and not replace:
        raise ValueError(f"detector {name!r} is already registered; pass replace=True to replace it")
    _FACTORIES[name] = factory


def registered_detectors() -> tuple[str, ...]:
    """The names ``MaritimeSearchConfig.detector`` accepts now: the built-ins, then the registered ones."""
    return tuple(_FACTORIES)


def make_detector(config: Any) -> FrameDetector | None:
    """The frame detector of a config (None for ``"analytic"``, which renders no frames).

    :raises ValueError: the name is not registered, or the factory's result has no ``detect`` method.
    """
    name = config.detector
    if name not in _FACTORIES:
        raise ValueError(f"detector={name!r} is not registered: registered {', '.join(map(repr, _FACTORIES))}")
    factory = _FACTORIES[name]
    if factory is None:
        return None
    detector = factory(config)
    if not isinstance(detector, FrameDetector):
        raise ValueError(f"the factory of detector {name!r} returned {type(detector).__name__}, which has no "
                         "detect(frames, scenes) method (see maritime_env.detectors.FrameDetector)")
    return detector


def _check_batch(frames: Sequence[np.ndarray], scenes: Sequence[CameraScene]) -> None:
    if len(frames) != len(scenes):
        raise ValueError(f"frames ({len(frames)}) and scenes ({len(scenes)}) must have the same length")


# ---------------------------------------------------------------------------------------------------------------
# ONNX (YOLOv8 / YOLO-World exports) through OpenCV's DNN module
# ---------------------------------------------------------------------------------------------------------------
def letterbox(frame: np.ndarray, size: int, pad_value: int = 114) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Ultralytics' letterbox: scale the frame to fit a ``size`` x ``size`` square keeping its aspect ratio (up or
    down), centre it and pad with ``pad_value``.

    :return: the square image, the scale ``gain`` and the padding ``(left, top)`` in pixels; a point ``(x, y)``
        of the square maps back to the frame as ``((x - left) / gain, (y - top) / gain)``.
    """
    import cv2

    h, w = frame.shape[:2]
    gain = min(size / h, size / w)
    new_w, new_h = round(w * gain), round(h * gain)
    dw, dh = (size - new_w) / 2.0, (size - new_h) / 2.0
    if (new_w, new_h) != (w, h):
        frame = cv2.resize(frame, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    top, bottom = round(dh - 0.1), round(dh + 0.1)
    left, right = round(dw - 0.1), round(dw + 0.1)
    out = cv2.copyMakeBorder(frame, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(pad_value,) * 3)
    return out, gain, (left, top)


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7


def onnx_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The ``metadata_props`` of an ONNX file (ultralytics writes ``names``, ``imgsz``, ``task`` there), read
    from the protobuf directly (no ``onnx`` package needed); ``{}`` when there are none or the file is not a
    well-formed ONNX model."""
    with open(path, "rb") as fh:
        data = fh.read()
    meta: dict[str, str] = {}
    pos = 0
    try:
        while pos < len(data):
            tag, pos = _varint(data, pos)
            field, wire = tag >> 3, tag & 7
            if wire == 0:
                _, pos = _varint(data, pos)
            elif wire == 1:
                pos += 8
            elif wire == 5:
                pos += 4
            elif wire == 2:
                n, pos = _varint(data, pos)
                chunk, pos = data[pos:pos + n], pos + n
                if field == 14:  # ModelProto.metadata_props: StringStringEntryProto {key = 1, value = 2}
                    entry: dict[int, str] = {}
                    p = 0
                    while p < len(chunk):
                        t, p = _varint(chunk, p)
                        m, p = _varint(chunk, p)
                        entry[t >> 3] = chunk[p:p + m].decode("utf-8", "replace")
                        p += m
                    meta[entry.get(1, "")] = entry.get(2, "")
            else:
                return meta
    except IndexError:
        return meta
    return meta


def _metadata_names(meta: Mapping[str, str]) -> list[str] | None:
    text = meta.get("names")
    if not text:
        return None
    try:
        names = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return None
    if isinstance(names, dict):
        return [str(names[i]) for i in sorted(names)]
    if isinstance(names, (list, tuple)):
        return [str(n) for n in names]
    return None


def _metadata_imgsz(meta: Mapping[str, str]) -> int | None:
    text = meta.get("imgsz")
    if not text:
        return None
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, (list, tuple)) and len(value) == 2 and value[0] == value[1] and isinstance(value[0], int):
        return value[0]
    return None


class ONNXDetector:
    """YOLOv8 / YOLO-World exported to ONNX, run by OpenCV's DNN module (no torch, no torchvision, no ultralytics).

    Preprocessing as ultralytics does: :func:`letterbox` of the (16:9) frame into the square input, padding 114,
    RGB, /255, NCHW float32. The output must be YOLOv8's layout ``(1, 4 + n_classes, n_anchors)``: per anchor the
    box centre x, y and size w, h in input pixels, then one score per class (no objectness). Per anchor the best
    mapped class wins; boxes below ``conf_threshold`` are dropped, the rest go through ``cv2.dnn.NMSBoxes`` per
    project class, and are mapped back through the letterbox to frame pixels (clipped to the frame).

    :param path: the ``.onnx`` file (never downloaded).
    :param classes: the model's classes mapped onto the project's, ``{model class: 0 person | 1 ship}``; a key is a
        class index (int) or a class name (str, matched case-insensitively to ``names``); keys naming classes the
        model does not have are ignored (so one mapping can list aliases), unmapped model classes are dropped.
        None: :data:`DEFAULT_CLASS_NAMES` when the class names are known, else ``{0: 0, 1: 1}`` for a two-class
        model (YOLO-World with ``["a person in water", "ship"]`` baked in).
    :param conf_threshold: the score below which a box is dropped, in [0, 1]. Default 0.05, low like the paper's
        (its low scores are the ambiguous detections the method is about); ultralytics' own default is 0.25.
    :param iou_threshold: NMS IoU threshold, in (0, 1].
    :param input_size: side of the model's square input; None: the file's ``imgsz`` metadata (ultralytics
        exports), else 640.
    :param names: the model's class names in index order; None: the file's ``names`` metadata (ultralytics
        exports), else unknown (then ``classes`` needs index keys).
    :raises FileNotFoundError: the file does not exist.
    :raises ValueError: bad arguments, a file OpenCV cannot read, or an output not of the expected layout (the
        message names the file, the shape got and the shape expected).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        classes: Mapping[str | int, int] | None = None,
        conf_threshold: float = 0.05,
        iou_threshold: float = 0.5,
        input_size: int | None = None,
        names: Sequence[str] | None = None,
    ) -> None:
        import cv2

        self.path = os.fspath(path)
        if not os.path.isfile(self.path):
            raise FileNotFoundError(
                f"ONNX detector file not found: {self.path!r}. Nothing is downloaded: export YOLOv8 / YOLO-World to "
                "ONNX on a machine with internet access (docs/maritime_env.md, 'Detector weights') and pass its path."
            )
        if not (isinstance(conf_threshold, (int, float)) and 0.0 <= conf_threshold <= 1.0):
            raise ValueError(f"conf_threshold={conf_threshold!r}: allowed a number in [0, 1]")
        if not (isinstance(iou_threshold, (int, float)) and 0.0 < iou_threshold <= 1.0):
            raise ValueError(f"iou_threshold={iou_threshold!r}: allowed a number in (0, 1]")
        meta = onnx_metadata(self.path)
        if input_size is None:
            input_size = _metadata_imgsz(meta) or 640
        if not (isinstance(input_size, int) and not isinstance(input_size, bool) and input_size >= 32):
            raise ValueError(f"input_size={input_size!r}: allowed an integer >= 32 (pixels) or None")
        self.names = [str(n) for n in names] if names is not None else _metadata_names(meta)
        self.conf_threshold, self.iou_threshold, self.input_size = float(conf_threshold), float(iou_threshold), input_size
        try:
            self.net = cv2.dnn.readNetFromONNX(self.path)
        except cv2.error as exc:
            raise ValueError(f"OpenCV cannot read {self.path!r} as an ONNX model: {exc}") from exc
        # one forward pass on a blank input: checks the output layout now, not in the middle of an episode
        try:
            raw = self._forward(np.full((input_size, input_size, 3), 114, dtype=np.uint8))
        except cv2.error as exc:
            raise ValueError(
                f"OpenCV could not run {self.path!r} on a {input_size}x{input_size} input (input_size="
                f"{'from the file' if input_size == _metadata_imgsz(meta) else input_size}; ultralytics exports "
                f"record imgsz in their metadata, other files may need input_size=...): {exc}"
            ) from exc
        expected = f"(1, 4 + n_classes, n_anchors){'' if self.names is None else f' with n_classes = {len(self.names)}'}"
        if raw.ndim != 3 or raw.shape[0] != 1 or raw.shape[1] < 5 or (
                self.names is not None and raw.shape[1] != 4 + len(self.names)):
            raise ValueError(
                f"{self.path!r} outputs shape {tuple(raw.shape)}, expected YOLOv8's layout {expected}: boxes cx, cy, w, h "
                "then class scores per anchor (export with ultralytics' model.export(format='onnx'), no NMS)"
            )
        self.n_classes = int(raw.shape[1] - 4)
        self.class_map = self._class_map(classes)

    def _class_map(self, classes: Mapping[str | int, int] | None) -> np.ndarray:
        """(n_classes,) project class of each model class, -1 for dropped ones."""
        n = self.n_classes
        if classes is None:
            if self.names is not None:
                classes = DEFAULT_CLASS_NAMES
            elif n == 2:
                classes = {0: 0, 1: 1}
            else:
                raise ValueError(f"{self.path!r} has {n} classes and no class names: pass classes={{index: 0 | 1}} "
                                 "(0 person in water, 1 ship)")
        if not isinstance(classes, Mapping):
            raise ValueError(f"classes={classes!r}: allowed a mapping {{model class name or index: 0 | 1}}")
        lookup = {name.lower(): i for i, name in enumerate(self.names or [])}
        out = np.full(n, -1, dtype=np.int64)
        for key, value in classes.items():
            if value not in (0, 1) or isinstance(value, bool):
                raise ValueError(f"classes[{key!r}]={value!r}: allowed 0 (person in water) or 1 (ship)")
            if isinstance(key, bool) or not isinstance(key, (int, str, np.integer)):
                raise ValueError(f"classes key {key!r}: allowed a model class index (int) or name (str)")
            if isinstance(key, str):
                if self.names is None:
                    raise ValueError(f"classes key {key!r} is a name, but the class names of {self.path!r} are unknown "
                                     "(no 'names' metadata): use class indices, or pass names=[...]")
                if key.lower() in lookup:
                    out[lookup[key.lower()]] = value
            else:
                if not 0 <= int(key) < n:
                    raise ValueError(f"classes key {key!r}: the model {self.path!r} has class indices 0 … {n - 1}")
                out[int(key)] = value
        if not (out >= 0).any():
            known = "unknown" if self.names is None else self.names
            raise ValueError(f"classes={dict(classes)!r} maps none of the model's classes ({known}) onto person or ship")
        return out

    def _forward(self, square_rgb: np.ndarray) -> np.ndarray:
        import cv2

        blob = cv2.dnn.blobFromImage(square_rgb, scalefactor=1.0 / 255.0, swapRB=False, crop=False, ddepth=cv2.CV_32F)
        self.net.setInput(blob)
        return np.asarray(self.net.forward())

    def detect(self, frames: Sequence[np.ndarray], scenes: Sequence[CameraScene] | None = None) -> list[np.ndarray]:
        """Rows ``(k_i, 6)`` ``class_id, confidence, u, v, w, h`` of each RGB uint8 frame (``scenes`` unused:
        the model needs only the pixels)."""
        if scenes is not None:
            _check_batch(frames, scenes)
        return [self.detect_frame(frame) for frame in frames]

    def detect_frame(self, frame: np.ndarray) -> np.ndarray:
        """Rows ``(k, 6)`` of one RGB uint8 ``(h, w, 3)`` frame, by confidence."""
        import cv2

        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frame must be an RGB uint8 (h, w, 3) array, got {frame.dtype} {frame.shape}")
        square, gain, (left, top) = letterbox(frame, self.input_size)
        raw = self._forward(square)
        if raw.shape != (1, 4 + self.n_classes, raw.shape[-1]) or raw.ndim != 3:
            raise ValueError(f"{self.path!r} output shape {tuple(raw.shape)}, expected (1, {4 + self.n_classes}, n_anchors)")
        pred = raw[0].T  # (anchors, 4 + n_classes)
        mapped = np.flatnonzero(self.class_map >= 0)
        scores = pred[:, 4 + mapped]
        best = np.argmax(scores, axis=1)
        conf = scores[np.arange(len(pred)), best]
        keep = np.flatnonzero(conf >= max(self.conf_threshold, 1e-6))
        if keep.size == 0:
            return np.zeros((0, 6), dtype=np.float32)
        cls = self.class_map[mapped[best[keep]]]
        box = pred[keep, :4].astype(np.float64)
        conf = conf[keep].astype(np.float64)
        # back through the letterbox, then clip to the frame (as ultralytics' scale_boxes)
        h, w = frame.shape[:2]
        x0 = np.clip((box[:, 0] - box[:, 2] / 2.0 - left) / gain, 0.0, w)
        y0 = np.clip((box[:, 1] - box[:, 3] / 2.0 - top) / gain, 0.0, h)
        x1 = np.clip((box[:, 0] + box[:, 2] / 2.0 - left) / gain, 0.0, w)
        y1 = np.clip((box[:, 1] + box[:, 3] / 2.0 - top) / gain, 0.0, h)
        chosen = []
        for c in (0, 1):
            idx = np.flatnonzero(cls == c)
            if idx.size == 0:
                continue
            rects = np.stack([x0[idx], y0[idx], x1[idx] - x0[idx], y1[idx] - y0[idx]], axis=1).tolist()
            picked = cv2.dnn.NMSBoxes(rects, conf[idx].tolist(), self.conf_threshold, self.iou_threshold)
            chosen.extend(idx[np.asarray(picked, dtype=np.int64).reshape(-1)].tolist())
        sel = np.asarray(chosen, dtype=np.int64)
        sel = sel[np.argsort(-conf[sel], kind="stable")]
        out = np.empty((len(sel), 6), dtype=np.float32)
        out[:, 0] = cls[sel]
        out[:, 1] = np.clip(conf[sel], 0.0, 1.0)
        out[:, 2] = (x0[sel] + x1[sel]) / 2.0
        out[:, 3] = (y0[sel] + y1[sel]) / 2.0
        out[:, 4] = x1[sel] - x0[sel]
        out[:, 5] = y1[sel] - y0[sel]
        return out

    def __repr__(self) -> str:
        return f"ONNXDetector({self.path!r}, input_size={self.input_size}, n_classes={self.n_classes})"
