"""Optional adapter for a real open-vocabulary detector: ultralytics YOLO-World with local weights.

The paper's detector is YOLOv8-World prompted with "a person in water" and "ship". This adapter
runs it on the simulator's camera frames and returns the same (k, 7) detections array as
:func:`maritime_env.image_detector.detect_objects`, so it can replace the classical detector in
surveys or evaluation.

Nothing is ever downloaded. You supply the weights file yourself, and the adapter checks that it
exists before ultralytics is touched (ultralytics would otherwise fetch a missing file by name).
Changing the prompt classes of a YOLO-World model makes ultralytics load a CLIP text encoder, which
it may try to download; so by default the requested classes must already be baked into the
weights, e.g. prepared once on a machine with internet access::

    from ultralytics import YOLOWorld
    model = YOLOWorld("yolov8s-worldv2.pt")
    model.set_classes(["person in water", "ship"])
    model.save("yolov8s-world-maritime.pt")

Pass ``set_classes=True`` to let ultralytics re-prompt the model (only where its CLIP weights are
already in its local cache).

Requires ``pip install ultralytics`` (not a dependency of this package, not installed in CI: it needs torchvision,
whose registry build failed to load under torch 2.13.0+cpu, and the non-headless opencv-python). The tested way to
run the same models is to export them to ONNX with their classes baked in and use ``detector="onnx"``
(:class:`maritime_env.detectors.ONNXDetector`, OpenCV's DNN module; ``docs/maritime_env.md``, "Detector weights").
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from maritime_env.image_detector import assign_object_ids, empty_detections
from maritime_env.rendering import CameraScene

__all__ = ["YOLOWorldDetector", "yolo_boxes_to_detections"]


def yolo_boxes_to_detections(
    xywh: np.ndarray,
    confidences: np.ndarray,
    class_indices: np.ndarray,
    class_ids: Sequence[int],
    scene: CameraScene,
    max_detections: int = 8,
) -> np.ndarray:
    """Convert YOLO boxes (centre x, y, width, height in pixels) to the project's (k, 7) detections array.

    :param xywh: (n, 4) box centres and sizes in pixels of the frame.
    :param confidences: (n,) scores.
    :param class_indices: (n,) indices into the model's prompt classes.
    :param class_ids: the project class id of each prompt class (0 person in water, 1 ship); a box of a
        prompt class mapped to a negative id is dropped.
    :param scene: for labelling only: which true object each box contains (object_id, else -1).
    :param max_detections: rows k; the most confident boxes are kept, the rest padded (confidence 0).
    """
    out = empty_detections(max_detections)
    xywh = np.asarray(xywh, dtype=np.float64).reshape(-1, 4)
    conf = np.asarray(confidences, dtype=np.float64).reshape(-1)
    cls_idx = np.asarray(class_indices, dtype=np.int64).reshape(-1)
    if not (len(xywh) == len(conf) == len(cls_idx)):
        raise ValueError(
            f"xywh ({len(xywh)}), confidences ({len(conf)}) and class_indices ({len(cls_idx)}) must have equal lengths"
        )
    ids = np.asarray(class_ids, dtype=np.int64)
    valid = (cls_idx >= 0) & (cls_idx < len(ids))
    mapped = np.where(valid, ids[np.clip(cls_idx, 0, max(len(ids) - 1, 0))], -1) if len(ids) else np.full(len(cls_idx), -1)
    keep = np.flatnonzero((mapped >= 0) & (conf > 0))
    keep = keep[np.argsort(-conf[keep], kind="stable")][:max_detections]
    k = len(keep)
    if k == 0:
        return out
    out[:k, 0] = mapped[keep]
    out[:k, 1] = np.clip(conf[keep], 0.0, 1.0)
    out[:k, 2:6] = xywh[keep]
    out[:k, 6] = assign_object_ids(xywh[keep, 0], xywh[keep, 1], xywh[keep, 2], xywh[keep, 3], scene, class_ids=mapped[keep])
    return out


class YOLOWorldDetector:
    """YOLO-World on camera frames, returning the project's detections array.

    :param weights_path: path of a local YOLO-World ``.pt`` file (never downloaded, see the module doc).
    :param classes: the text prompts, in the order of ``class_ids``; default the paper's.
    :param class_ids: project class id of each prompt (0 person in water, 1 ship).
    :param conf: the model's confidence threshold (ultralytics' ``conf``); low, since the low scores are
        the ambiguous detections the method is about.
    :param iou: NMS IoU threshold.
    :param imgsz: inference size; None uses the frame's larger side rounded up to a multiple of 32.
    :param device: torch device string for ultralytics (None: its default).
    :param set_classes: allow re-prompting the model when ``classes`` differ from the names saved in the
        weights (ultralytics then needs a CLIP text encoder, which it may download).
    :raises FileNotFoundError: the weights file does not exist.
    :raises ImportError: the ultralytics package is not installed.
    :raises ValueError: the weights' classes differ from ``classes`` and ``set_classes`` is False.
    """

    def __init__(
        self,
        weights_path: str | os.PathLike[str],
        classes: Sequence[str] = ("person in water", "ship"),
        class_ids: Sequence[int] = (0, 1),
        conf: float = 0.05,
        iou: float = 0.5,
        imgsz: int | None = None,
        device: str | None = None,
        set_classes: bool = False,
    ) -> None:
        path = os.fspath(weights_path)
        if not os.path.isfile(path):
            raise FileNotFoundError(
                f"YOLO-World weights not found at {path!r}. This adapter never downloads: get a YOLO-World checkpoint "
                "(e.g. yolov8s-worldv2.pt from https://docs.ultralytics.com/models/yolo-world/) yourself, bake in the "
                "classes with model.set_classes([...]); model.save(...), and pass the local file path."
            )
        if len(classes) != len(class_ids):
            raise ValueError(f"classes ({len(classes)}) and class_ids ({len(class_ids)}) must have the same length")
        if not 0.0 <= conf <= 1.0:
            raise ValueError(f"conf={conf!r} must be in [0, 1]")
        try:
            from ultralytics import YOLOWorld
        except ImportError as exc:
            raise ImportError(
                "YOLOWorldDetector needs the 'ultralytics' package, which is not installed: pip install ultralytics "
                f"(weights file {path!r} was found). ({exc})"
            ) from exc
        self.weights_path = path
        self.classes = tuple(str(c) for c in classes)
        self.class_ids = tuple(int(i) for i in class_ids)
        self.conf, self.iou, self.imgsz, self.device = float(conf), float(iou), imgsz, device
        self.model = YOLOWorld(path)
        names = getattr(self.model, "names", None) or {}
        saved = [str(names[i]).lower() for i in sorted(names)] if isinstance(names, dict) else [str(n).lower() for n in names]
        if saved != [c.lower() for c in self.classes]:
            if not set_classes:
                raise ValueError(
                    f"the weights at {path!r} carry classes {saved}, not {list(self.classes)}; re-prompting needs a CLIP "
                    "text encoder that ultralytics may download. Save weights with these classes baked in, or pass "
                    "set_classes=True if its CLIP weights are cached locally."
                )
            self.model.set_classes(list(self.classes))

    def detect_objects(self, frame: np.ndarray, scene: CameraScene, max_detections: int = 8) -> np.ndarray:
        """Run the model on an RGB uint8 frame; returns float32 (max_detections, 7) like the classical detector."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frame must be an RGB uint8 (h, w, 3) array, got {frame.dtype} {frame.shape}")
        imgsz = self.imgsz or int(32 * np.ceil(max(frame.shape[:2]) / 32))
        bgr = np.ascontiguousarray(frame[..., ::-1])  # ultralytics takes numpy images in OpenCV's BGR order
        kwargs: dict[str, object] = {"conf": self.conf, "iou": self.iou, "imgsz": imgsz, "verbose": False}
        if self.device is not None:
            kwargs["device"] = self.device
        result = self.model.predict(bgr, **kwargs)[0]
        boxes = result.boxes
        if boxes is None or len(boxes) == 0:
            return empty_detections(max_detections)
        return yolo_boxes_to_detections(
            boxes.xywh.cpu().numpy(), boxes.conf.cpu().numpy(), boxes.cls.cpu().numpy(), self.class_ids, scene, max_detections
        )

    __call__ = detect_objects
