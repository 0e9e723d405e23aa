"""Frames per second of the env's detectors side by side: analytic, image (classical OpenCV) and ONNX (OpenCV DNN).

Two measurements, in one run, single process:

- ``detect_only``: the detector alone on pre-rendered 256x144 frames (``render_throughput.make_scenes``); the
  analytic detector has no frames, so it has no entry here;
- ``env``: :class:`maritime_env.SimulationCore` stepping with random actions (preset ``paper``, 5 UAVs), camera
  frames per second = env steps x UAVs per second, everything included (for ``image`` and ``onnx``: rendering,
  detection, matching the boxes to the objects).

The ONNX model is **generated** here, not a trained YOLO (nothing is downloaded): a small random-weight network with
YOLOv8's strides 8/16/32 and output layout ``(1, 4 + 2, n_anchors)`` (8400 anchors at 640), class-score bias -6 so
that only a few boxes pass the 0.05 threshold, as on open sea. Its compute is far below YOLOv8n's (about 8.7
GFLOPs at 640), so the ONNX numbers are an upper bound for a real export: they time the letterbox, OpenCV's DNN
forward on a small net, the decoding and NMS. Needs torch and onnx (the ``test`` extra) to generate the model.

Usage::

    python benchmarks/detector_throughput.py   # 3 s per measurement, writes benchmarks/results/detector_throughput.json
    python benchmarks/detector_throughput.py --duration 1
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout without installing

import maritime_env
from benchmarks.render_throughput import _machine, _rate, make_scenes
from sb3_erppo.common.files import atomic_write_json
from maritime_env.detectors import ClassicalDetector, ONNXDetector
from maritime_env.rendering import render_camera_frame

INPUT_SIZES = (320, 640)


def write_generated_yolo(path: str, input_size: int, seed: int = 0) -> dict:
    """Export a small random-weight network with YOLOv8's output layout to ONNX; returns a description of it."""
    import torch

    torch.manual_seed(seed)
    def block(c_in: int, c_out: int) -> torch.nn.Module:
        return torch.nn.Sequential(torch.nn.Conv2d(c_in, c_out, 3, 2, 1), torch.nn.SiLU())

    class TinyYOLOLayout(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.p8 = torch.nn.Sequential(block(3, 8), block(8, 16), block(16, 16))
            self.p16 = block(16, 32)
            self.p32 = block(32, 32)
            self.box_heads = torch.nn.ModuleList(torch.nn.Conv2d(c, 4, 1) for c in (16, 32, 32))
            self.cls_heads = torch.nn.ModuleList(torch.nn.Conv2d(c, 2, 1) for c in (16, 32, 32))
            for head in self.cls_heads:
                torch.nn.init.constant_(head.bias, -6.0)  # few boxes above a 0.05 score, like open sea
            for stride in (8, 16, 32):  # box = (sigmoid - 0.5) * scale + offset: constants of the fixed input size
                n = input_size // stride
                gy, gx = torch.meshgrid(torch.arange(n, dtype=torch.float32), torch.arange(n, dtype=torch.float32),
                                        indexing="ij")
                centre = (torch.stack([gx, gy]).reshape(2, -1) + 0.5) * stride
                offset = torch.cat([centre, torch.full((2, n * n), 2.0 * stride)])[None]
                self.register_buffer(f"offset{stride}", offset)
                scale = torch.tensor([stride, stride, 4.0 * stride, 4.0 * stride])[None, :, None]
                self.register_buffer(f"scale{stride}", scale)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            f8 = self.p8(x)
            f16 = self.p16(f8)
            f32 = self.p32(f16)
            outs = []
            for feat, box_head, cls_head, stride in zip((f8, f16, f32), self.box_heads, self.cls_heads, (8, 16, 32),
                                                        strict=True):
                box = (torch.sigmoid(box_head(feat).flatten(2)) - 0.5) * getattr(self, f"scale{stride}")
                box = box + getattr(self, f"offset{stride}")
                outs.append(torch.cat([box, torch.sigmoid(cls_head(feat).flatten(2))], dim=1))
            return torch.cat(outs, dim=2)

    model = TinyYOLOLayout().eval()
    x = torch.zeros(1, 3, input_size, input_size)
    with torch.no_grad():
        n_anchors = int(model(x).shape[-1])
    torch.onnx.export(model, x, path, dynamo=False, input_names=["images"], output_names=["output0"], opset_version=17)
    import onnx

    proto = onnx.load(path)
    for key, value in (("imgsz", str([input_size, input_size])), ("names", str({0: "person in water", 1: "ship"}))):
        prop = proto.metadata_props.add()  # as ultralytics' exports do: the env's detector reads them
        prop.key, prop.value = key, value
    onnx.save(proto, path)
    n_params = sum(p.numel() for p in model.parameters())
    return {"kind": "generated random-weight network, YOLOv8 output layout (not a trained YOLO)", "input_size": input_size,
            "n_anchors": n_anchors, "n_classes": 2, "parameters": int(n_params), "file_bytes": os.path.getsize(path)}


def _env_rate(detector: str, duration_s: float, n_envs: int = 2, **overrides: object) -> dict[str, float]:
    core = maritime_env.SimulationCore(maritime_env.make_config("paper", detector=detector, **overrides), n_envs)
    core.reset(None, list(range(n_envs)))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (64, n_envs, core.n_uavs, 3))
    frames_per_step = n_envs * core.n_uavs
    state = {"i": 0}

    def step(_: int) -> None:
        core.step(actions[state["i"] % len(actions)])
        state["i"] += 1
        if np.any(core.terminated | core.truncated):
            core.reset(None, [int(s) for s in rng.integers(0, 2**31, n_envs)])

    res = _rate(step, duration_s, batch=8)
    for key in ("fps_wall", "fps_cpu", "fps_best_batch"):
        res[key] *= frames_per_step
    res["frames"] *= frames_per_step
    res["us_per_frame_cpu"] /= frames_per_step
    res["n_envs"], res["n_uavs"] = n_envs, core.n_uavs
    return res


def run(duration_s: float = 3.0) -> dict:
    size = (256, 144)
    scenes = make_scenes(size)
    rng = np.random.default_rng(1)
    frames = [render_camera_frame(s, rng) for s in scenes]
    results: dict[str, dict] = {"detect_only": {}, "env": {}}
    models: dict[str, dict] = {}
    classical = ClassicalDetector()
    results["detect_only"]["image"] = _rate(lambda i: classical.detect([frames[i % 32]], [scenes[i % 32]]), duration_s)
    results["env"]["analytic"] = _env_rate("analytic", duration_s, n_envs=64)
    results["env"]["image"] = _env_rate("image", duration_s)
    with tempfile.TemporaryDirectory() as tmp:
        for input_size in INPUT_SIZES:
            path = os.path.join(tmp, f"generated_yolo_{input_size}.onnx")
            models[f"onnx_{input_size}"] = write_generated_yolo(path, input_size)
            det = ONNXDetector(path)
            results["detect_only"][f"onnx_{input_size}"] = _rate(lambda i, det=det: det.detect([frames[i % 32]]), duration_s)
            results["env"][f"onnx_{input_size}"] = _env_rate("onnx", duration_s, detector_weights=path)
    return {
        "benchmark": "detector_throughput",
        "image_size": list(size),
        "results": results,
        "onnx_models": models,
        "onnx_model_note": (
            "the ONNX models are generated by this script (write_generated_yolo), random weights with YOLOv8's "
            "output layout; far less compute than YOLOv8n, so the onnx rates are an upper bound for a real export"
        ),
        "note": (
            "single process; detect_only: the detector on pre-rendered 256x144 frames; env: SimulationCore steps "
            "(preset paper, 5 UAVs) with random actions, frames = steps x envs x UAVs, rendering and matching included; "
            "fps_wall per wall-clock second, fps_cpu per second of this process's CPU time (OpenCV's DNN may use "
            "several threads, so fps_cpu can be below fps_wall), fps_best_batch in the fastest batch"
        ),
        "machine": _machine(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="seconds per measurement")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "detector_throughput.json"))
    args = parser.parse_args()
    report = run(args.duration)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    atomic_write_json(args.out, report)  # never half a result file
    for kind, res in report["results"].items():
        print(kind, "; ".join(f"{k}: {v['fps_wall']:.0f} wall / {v['fps_cpu']:.0f} cpu fps" for k, v in res.items()))
    print("wrote", args.out)


if __name__ == "__main__":
    main()
