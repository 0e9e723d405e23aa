"""Can render + image detection use both cores? Frames/s of one process against two threads and two processes.

The issue-3 target (render + image detection >= 1,000 frames/s at 256x144) is far from what one core does, so this
measures the multi-core routes on the same scenes as ``benchmarks/render_throughput.py``:

- ``serial``: one process, one frame after the other;
- ``threads``: a 2-thread pool (numpy and OpenCV release the GIL in their loops, Python between them does not);
- ``pool``: a 2-process pool, 40 frames per call split in halves (one env step of 8 copies x 5 UAVs), only the
  detections travel back;
- ``independent``: two processes each rendering its own frames with no communication (the machine's ceiling).

The renderer reuses per-geometry scratch buffers, so the thread case gives each thread its own geometry cache.
Each frame draws from its own generator, so all cases do the same work.

Run: ``python benchmarks/render_parallel.py [--frames 1600]`` → ``benchmarks/results/render_parallel.json``.
"""

from __future__ import annotations

import argparse
import functools
import multiprocessing as mp
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._machine import machine_info, write_json
from benchmarks.render_throughput import make_scenes
from maritime_env import image_detector, rendering

SCENES = make_scenes((256, 144))


def _frame(i: int) -> np.ndarray:
    scene = SCENES[i % len(SCENES)]
    return image_detector.detect_objects(rendering.render_camera_frame(scene, np.random.default_rng(i)), scene)


def _frames(indices: range) -> list[np.ndarray]:
    return [_frame(i) for i in indices]


def _rate(frames: int, seconds: float) -> float:
    return frames / seconds


def serial(n: int) -> float:
    start = time.perf_counter()
    _frames(range(n))
    return _rate(n, time.perf_counter() - start)


def threads(n: int) -> float:
    shared = rendering._geometry

    @functools.lru_cache(maxsize=64)
    def per_thread(width: int, height: int, fov: float, thread: int) -> Any:
        return rendering._Geometry(width, height, fov)

    rendering._geometry = lambda w, h, fov: per_thread(w, h, fov, threading.get_ident())  # type: ignore[assignment]
    try:
        with ThreadPoolExecutor(2) as pool:
            list(pool.map(_frame, range(64)))  # warm both threads' caches
            start = time.perf_counter()
            list(pool.map(_frame, range(n), chunksize=16))
            return _rate(n, time.perf_counter() - start)
    finally:
        rendering._geometry = shared


def pool(n: int) -> float:
    with mp.get_context("fork").Pool(2) as workers:
        workers.map(_frames, [range(32), range(32, 64)])
        start = time.perf_counter()
        for first in range(0, n, 40):
            workers.map(_frames, [range(first, first + 20), range(first + 20, first + 40)])
        return _rate(n, time.perf_counter() - start)


def _independent_worker(n: int, out: Any) -> None:
    _frames(range(64))
    start = time.perf_counter()
    _frames(range(n))
    out.put(_rate(n, time.perf_counter() - start))


def independent(n: int) -> float:
    ctx = mp.get_context("fork")
    out = ctx.Queue()
    procs = [ctx.Process(target=_independent_worker, args=(n // 2, out)) for _ in range(2)]
    for p in procs:
        p.start()
    rates = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return float(sum(rates))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1600)
    parser.add_argument("--output", default="render_parallel.json")
    args = parser.parse_args()
    _frames(range(64))  # warm the geometry and textures
    results = {name: fn(args.frames) for name, fn in
               (("serial", serial), ("threads", threads), ("pool", pool), ("independent", independent))}
    payload = {"benchmark": "render_parallel", "frames": args.frames, "image_size": [256, 144],
               "frames_per_s": results, "speedup_over_serial": {k: v / results["serial"] for k, v in results.items()},
               "note": "wall-clock frames/s of render + image detection; run on an otherwise idle machine",
               "machine": machine_info(), "load_average_at_end": os.getloadavg()}
    write_json(args.output, payload)
    for name, rate in results.items():
        print(f"{name:12s} {rate:7.0f} frames/s  ({rate / results['serial']:.2f}x serial)")


if __name__ == "__main__":
    main()
