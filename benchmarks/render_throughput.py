"""Throughput of the camera renderer and the classical image detector.

Measures frames per second of ``render_camera_frame`` alone, ``detect_objects`` alone (on pre-rendered
frames) and render + detect, at 256x144 (the default camera) and 512x288, over a fixed set of scenes
drawn from the paper's ranges (altitude 20-500 m, fog up to the slider's 0.3, i.e. beta <= 0.03 1/m,
rain 0-1, wave length 521-6000 cm, amplitude 4-80 cm, whitecaps, glint).

All numbers come from one run, side by side, on a machine that other jobs may share: the wall-clock
rate and the process-CPU-time rate are both reported (their ratio shows how much CPU the benchmark
actually got). Target (issue 3): render + detect >= 1,000 frames/s at 256x144.

Usage::

    python benchmarks/render_throughput.py            # 5 s per measurement, writes benchmarks/results/render_throughput.json
    python benchmarks/render_throughput.py --duration 1
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout without installing

from benchmarks._machine import utc_now
from maritime_env.image_detector import detect_objects
from maritime_env.rendering import CameraScene, render_camera_frame

SIZES: tuple[tuple[int, int], ...] = ((256, 144), (512, 288))
N_SCENES = 32


def make_scenes(image_size: tuple[int, int], n: int = N_SCENES, seed: int = 0) -> list[CameraScene]:
    """``n`` scenes of one ship and two persons near the UAV, with weather and altitude from the paper's ranges."""
    rng = np.random.default_rng(seed)
    scenes = []
    for _ in range(n):
        z = rng.uniform(20.0, 500.0)
        uav = np.array([250.0, 250.0, z])
        spread = 0.4 * z  # objects within the footprint most of the time
        objects = uav[:2] + rng.uniform(-spread, spread, (3, 2))
        scenes.append(
            CameraScene(
                uav_position=uav,
                fov_deg=80.0,
                image_size=image_size,
                object_positions=objects,
                object_classes=np.array([1, 0, 0]),
                object_sizes=np.array([[30.0, 8.0], [0.7, 0.5], [0.7, 0.5]]),
                object_headings=rng.uniform(-np.pi, np.pi, 3),
                object_visible_fraction=np.array([1.0, *rng.uniform(0.3, 1.0, 2)]),  # persons hide in troughs, ships do not
                wave_length=rng.uniform(521.0, 6000.0),
                wave_amplitude=rng.uniform(4.0, 80.0),
                time_s=rng.uniform(0.0, 200.0),
                extinction_per_m=rng.uniform(0.0, 0.03),
                rain=rng.uniform(0.0, 1.0),
                whitecap_fraction=rng.uniform(0.0, 0.03),
                glint_strength=rng.uniform(0.0, 1.0),
                sun_azimuth=rng.uniform(-np.pi, np.pi),
                sun_elevation=rng.uniform(0.6, 1.4),
                wave_direction=rng.uniform(-np.pi, np.pi),
            )
        )
    return scenes


def _rate(step: Callable[[int], object], duration_s: float, batch: int = 32) -> dict[str, float]:
    """Frames per second over ``duration_s``: by wall clock, by this process's CPU time, and in the fastest
    batch of ``batch`` frames (the least disturbed by other jobs on a shared machine)."""
    step(0)  # warm the caches
    n = 0
    best = float("inf")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < duration_s:
        t0 = time.perf_counter()
        for _ in range(batch):
            step(n)
            n += 1
        best = min(best, time.perf_counter() - t0)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return {
        "frames": n,
        "wall_s": wall,
        "cpu_s": cpu,
        "fps_wall": n / wall,
        "fps_cpu": n / max(cpu, 1e-9),
        "fps_best_batch": batch / best,
        "us_per_frame_cpu": 1e6 * cpu / max(n, 1),
    }


def run(duration_s: float = 5.0) -> dict:
    """Measure render, detect and render + detect rates at each size; returns a JSON-able dict."""
    rng = np.random.default_rng(1)
    results: dict[str, dict] = {}
    for size in SIZES:
        scenes = make_scenes(size)
        frames = [render_camera_frame(s, rng) for s in scenes]
        key = f"{size[0]}x{size[1]}"

        def render(i: int, scenes: list[CameraScene] = scenes) -> object:
            return render_camera_frame(scenes[i % len(scenes)], rng)

        def detect(i: int, scenes: list[CameraScene] = scenes, frames: list[np.ndarray] = frames) -> object:
            return detect_objects(frames[i % len(frames)], scenes[i % len(scenes)])

        def both(i: int, scenes: list[CameraScene] = scenes) -> object:
            scene = scenes[i % len(scenes)]
            return detect_objects(render_camera_frame(scene, rng), scene)

        results[key] = {
            "render": _rate(render, duration_s),
            "detect": _rate(detect, duration_s),
            "render_detect": _rate(both, duration_s),
        }
    target = results["256x144"]["render_detect"]
    return {
        "benchmark": "render_throughput",
        "results": results,
        "target": {
            "render_detect_fps_256x144": 1000.0,
            "reached_wall": target["fps_wall"] >= 1000.0,
            "reached_cpu": target["fps_cpu"] >= 1000.0,
            "reached_best_batch": target["fps_best_batch"] >= 1000.0,
        },
        "scenes": f"{N_SCENES} scenes per size from the paper's ranges (make_scenes, seed 0): 1 ship + 2 persons, z 20-500 m",
        "note": (
            "single process, single thread; measured side by side in one run on a machine shared with other jobs: "
            "fps_wall is frames per wall-clock second, fps_cpu frames per second of this process's CPU time, "
            "fps_best_batch the rate in the fastest batch of 32 frames (closest to an idle machine)"
        ),
        "machine": _machine(),
    }


def _machine() -> dict:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--", "maritime_env"], capture_output=True, text=True, check=False
            ).stdout.strip()
        )
    except OSError:
        commit, dirty = "", False
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "cpu_model": cpu,
        "cpu_count": os.cpu_count(),
        "load_average_1_5_15": load,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "platform": platform.platform(),
        "git_commit": commit,
        "maritime_env_dirty": dirty,
        "timestamp_utc": utc_now(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per measurement")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "render_throughput.json"))
    args = parser.parse_args()
    report = run(args.duration)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(report, fh, indent=2)
    for size, res in report["results"].items():
        rates = (
            f"{k}: {v['fps_wall']:.0f} wall / {v['fps_cpu']:.0f} cpu / {v['fps_best_batch']:.0f} best-batch fps"
            for k, v in res.items()
        )
        print(size, "; ".join(rates))
    print("wrote", args.out)


if __name__ == "__main__":
    main()
