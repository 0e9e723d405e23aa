"""Environment throughput: agent-steps/s of the ParallelEnv, the SuperSuit VecEnv and the batched VecEnv.

Measured side by side in one run, interleaved over several rounds (the machine is shared, so absolute numbers are
noisy; ratios within a round are what to compare): n_envs 1, 64, 1024 with the analytic detector, and small
n_envs with the image detector (render + OpenCV detection per UAV per step), also on both cores through SuperSuit's
process pool (``num_cpus=2``: its rate is wall-clock only, the work is in the workers); the batched VecEnv also with
``infos="minimal"`` (only SB3's info keys: what plain PPO/MAPPO training needs). Also the batched step's cost
breakdown and, when ``benchmarks/render_throughput.py`` exists, render + image-detection frames/s.

Run: ``python -m benchmarks.env_throughput [--duration 1.0] [--rounds 3]`` → ``benchmarks/results/env_throughput.json``.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import maritime_env
from benchmarks._machine import machine_info, write_json

TARGET_BATCHED_1024 = 1_000_000
TARGET_RATIO_VS_SUPERSUIT = 20.0
TARGET_RENDER_DETECT_FPS = 1_000.0


def _random_actions(space, n: int, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    if space.shape == (3,):
        return [rng.uniform(-1, 1, (n, 3)).astype(np.float32) for _ in range(count)]
    return [rng.integers(0, 7, n) for _ in range(count)]


def _timed(step: Callable[[int], None], duration_s: float, min_steps: int,
           max_steps: int) -> tuple[int, float, float]:
    """Run ``step(i)`` until ``duration_s`` has passed (at least ``min_steps``, at most ``max_steps``).

    Returns (steps, wall seconds, CPU seconds of this process): on a shared machine the CPU time is the fairer
    measure of the code's own cost, the wall time what a user would see on it.
    """
    start, start_cpu = time.perf_counter(), time.process_time()
    n = 0
    while n < max_steps and (n < min_steps or time.perf_counter() - start < duration_s):
        step(n)
        n += 1
    return n, time.perf_counter() - start, time.process_time() - start_cpu


class _Case:
    def __init__(self, name: str, kind: str, n_envs: int, detector: str, infos: str = "full",
                 num_cpus: int = 0) -> None:
        self.name, self.kind, self.n_envs, self.detector = name, kind, n_envs, detector
        self.num_cpus = num_cpus
        if kind == "parallel":
            self.env = maritime_env.parallel_env(detector=detector)
            self.env.reset(seed=0)
            self.n_agents = self.env.config.n_uavs
            rng = np.random.default_rng(0)
            self.actions = [{a: rng.uniform(-1, 1, 3).astype(np.float32) for a in self.env.possible_agents}
                            for _ in range(64)]
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.env = maritime_env.make_vec_env(n_envs, seed=0, backend=kind, detector=detector, infos=infos,
                                                        num_cpus=num_cpus)
            self.env.reset()
            self.n_agents = self.env.num_envs
            self.actions = _random_actions(self.env.action_space, self.env.num_envs, np.random.default_rng(0), 16)

    def step(self, i: int) -> None:
        if self.kind == "parallel":
            if not self.env.agents:
                self.env.reset()
            self.env.step(self.actions[i % len(self.actions)])
        else:
            self.env.step(self.actions[i % len(self.actions)])

    def measure(self, duration_s: float) -> tuple[float, float]:
        """(agent-steps per wall second, agent-steps per CPU second)."""
        heavy = self.detector == "image" or (self.kind == "supersuit" and self.n_envs >= 1024)
        steps, wall, cpu = _timed(self.step, duration_s, min_steps=2 if heavy else 5, max_steps=100_000)
        if self.num_cpus > 1:  # the work is in the worker processes: this process's CPU time says nothing
            return steps * self.n_agents / wall, float("nan")
        return steps * self.n_agents / wall, steps * self.n_agents / max(cpu, 1e-9)


def _batched_breakdown(n_envs: int = 1024, steps: int = 30) -> dict[str, float]:
    """CPU ms per batched step in physics+sensing, observations, info dicts, the whole VecEnv step (best of ``steps``)."""
    venv = maritime_env.make_vec_env(n_envs, seed=0, backend="batched")
    venv.reset()
    core = venv.core
    actions = np.random.default_rng(0).uniform(-1, 1, (n_envs, core.n_uavs, 3))
    best = {"core_step": 1e9, "observe": 1e9, "infos": 1e9, "vec_env_step": 1e9}
    flat = actions.reshape(-1, 3).astype(np.float32)
    clock = time.process_time
    for _ in range(steps):
        t0 = clock()
        core.step(actions)
        t1 = clock()
        core.observe()
        t2 = clock()
        core.agent_infos(time_limit_truncated=core.truncated)
        t3 = clock()
        venv.step(flat)
        t4 = clock()
        for key, dt in (("core_step", t1 - t0), ("observe", t2 - t1), ("infos", t3 - t2), ("vec_env_step", t4 - t3)):
            best[key] = min(best[key], dt * 1e3)
    return best


_STANDALONE = """
import json, sys, time
import numpy as np
import maritime_env
venv = maritime_env.make_vec_env({n_envs}, seed=0, backend="batched", infos="{infos}")
venv.reset()
actions = [np.random.default_rng(i).uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32) for i in range(16)]
for i in range(5):
    venv.step(actions[i])
t, c, n = time.perf_counter(), time.process_time(), 0
while n < 20 or time.perf_counter() - t < {duration}:
    venv.step(actions[n % 16]); n += 1
wall, cpu = time.perf_counter() - t, time.process_time() - c
print(json.dumps({{"steps": n, "agent_steps_per_s": n * venv.num_envs / wall,
                   "agent_steps_per_cpu_s": n * venv.num_envs / cpu}}))
"""


def _standalone_batched(n_envs: int = 1024, duration_s: float = 3.0, infos: str = "full") -> dict[str, Any]:
    """The batched VecEnv measured alone in a fresh process (no other env's objects in the heap)."""
    import json
    import subprocess
    import sys

    code = _STANDALONE.format(n_envs=n_envs, duration=duration_s, infos=infos)
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", code],
                         capture_output=True, text=True, check=True, cwd=str(Path(__file__).resolve().parent.parent))
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(duration_s: float = 1.0, rounds: int = 3, n_envs_list: tuple[int, ...] = (1, 64, 1024),
        image_n_envs: tuple[int, ...] = (1, 4), multiprocess_image_n_envs: int = 16) -> dict[str, Any]:
    standalone = {mode: [] for mode in ("full", "minimal")}
    for _ in range(rounds):  # alternating, so both modes see the same machine
        for mode in standalone:
            standalone[mode].append(_standalone_batched(1024, 2.0 * duration_s, mode))
    cases = [_Case("parallel_env[analytic]", "parallel", 1, "analytic")]
    for n in n_envs_list:
        cases.append(_Case(f"supersuit[analytic,n_envs={n}]", "supersuit", n, "analytic"))
        cases.append(_Case(f"batched[analytic,n_envs={n}]", "batched", n, "analytic"))
        if n == max(n_envs_list):
            cases.append(_Case(f"batched[analytic,n_envs={n},infos=minimal]", "batched", n, "analytic", "minimal"))
    cases.append(_Case("parallel_env[image]", "parallel", 1, "image"))
    for n in image_n_envs:
        cases.append(_Case(f"supersuit[image,n_envs={n}]", "supersuit", n, "image"))
        cases.append(_Case(f"batched[image,n_envs={n}]", "batched", n, "image"))
    # the SuperSuit cases hold thousands of Python objects: freeze them out of the cyclic GC so that collections
    # triggered in one case do not bill another case for scanning them (a user's process holds one env, not all)
    gc.collect()
    gc.freeze()
    per_round: dict[str, list[float]] = {c.name: [] for c in cases}
    per_round_cpu: dict[str, list[float]] = {c.name: [] for c in cases}
    ratios: dict[int, list[float]] = {n: [] for n in n_envs_list}
    ratios_cpu: dict[int, list[float]] = {n: [] for n in n_envs_list}
    def measure_round(round_cases: list[_Case]) -> None:
        for case in round_cases:
            wall_rate, cpu_rate = case.measure(duration_s)
            per_round.setdefault(case.name, []).append(wall_rate)
            per_round_cpu.setdefault(case.name, []).append(cpu_rate)

    for _ in range(rounds):
        measure_round(cases)
        for n in n_envs_list:
            b, ss = f"batched[analytic,n_envs={n}]", f"supersuit[analytic,n_envs={n}]"
            ratios[n].append(per_round[b][-1] / per_round[ss][-1])
            ratios_cpu[n].append(per_round_cpu[b][-1] / per_round_cpu[ss][-1])
    for case in cases:
        case.env.close()
    gc.unfreeze()

    # the image detector on both cores: SuperSuit's process pool, half of the copies (40 frames per step) per
    # process, against the same copies in one process, alternating, with none of the cases above alive (their
    # presence slowed every case here). With 10 frames per worker per step (n_envs=4) the pool reached ~1.1x one
    # process: a worker woken for a short batch renders ~25 % slower per frame than one that keeps running
    # (measured, 1.90 against 1.57 ms/frame for batches of 20 and 200 frames), so the batch per worker must be large
    if multiprocess_image_n_envs:
        n = multiprocess_image_n_envs
        pair = [_Case(f"supersuit[image,n_envs={n}]", "supersuit", n, "image"),
                _Case(f"supersuit[image,n_envs={n},num_cpus=2]", "supersuit", n, "image", num_cpus=2)]
        for _ in range(rounds):
            measure_round(pair)
        for case in pair:
            case.env.close()

    def cpu_or_none(values: list[float]) -> Any:  # multi-process cases have no meaningful CPU rate (NaN)
        return None if any(np.isnan(values)) else values

    results = {
        name: {"agent_steps_per_s_median": statistics.median(v), "agent_steps_per_cpu_s_median":
               None if cpu_or_none(per_round_cpu[name]) is None else statistics.median(per_round_cpu[name]),
               "per_round": v, "per_round_cpu": cpu_or_none(per_round_cpu[name])}
        for name, v in per_round.items()
    }
    key = "batched[analytic,n_envs=1024]"
    batched_1024 = results[key]["agent_steps_per_s_median"] if key in results else None
    batched_1024_cpu = results[key]["agent_steps_per_cpu_s_median"] if key in results else None
    key_min = "batched[analytic,n_envs=1024,infos=minimal]"
    minimal_1024 = results[key_min]["agent_steps_per_s_median"] if key_min in results else None
    minimal_1024_cpu = results[key_min]["agent_steps_per_cpu_s_median"] if key_min in results else None
    ratio_1024 = statistics.median(ratios[1024]) if 1024 in ratios else None
    ratio_1024_cpu = statistics.median(ratios_cpu[1024]) if 1024 in ratios_cpu else None
    two_core_key = next((name for name in results if name.startswith("supersuit[image") and "num_cpus=2" in name), None)
    two_core_fps = results[two_core_key]["agent_steps_per_s_median"] if two_core_key else None
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    payload: dict[str, Any] = {
        "benchmark": "env_throughput",
        "note": ("agent-steps/s = env steps x UAVs per second, random actions, wall clock; cases interleaved over "
                 f"{rounds} rounds of ~{duration_s}s each on a machine shared with other jobs: absolute numbers "
                 "are noisy, ratios within a round are the comparison. Image cases render and detect one "
                 "256x144 frame per UAV per step. Objects alive before the measurement are gc.freeze()d (see run())."),
        "machine": machine_info(),
        "config": {"preset": "paper", "n_uavs": 5, "duration_s": duration_s, "rounds": rounds},
        "results": results,
        "load_average_at_end": load,
        "batched_over_supersuit_ratio_median": {str(n): statistics.median(r) for n, r in ratios.items()},
        "batched_over_supersuit_ratio_median_cpu": {str(n): statistics.median(r) for n, r in ratios_cpu.items()},
        "batched_step_breakdown_ms_n_envs_1024": _batched_breakdown(),
        "batched_n_envs_1024_standalone_process": {
            mode: {
                "note": "measured alone in a fresh process, before the side-by-side cases; one entry per round",
                "agent_steps_per_s_median": statistics.median(r["agent_steps_per_s"] for r in runs),
                "agent_steps_per_cpu_s_median": statistics.median(r["agent_steps_per_cpu_s"] for r in runs),
                "per_round": runs,
            } for mode, runs in standalone.items()
        },
        "targets": {
            "batched_analytic_1024_agent_steps_per_s": {
                "target": TARGET_BATCHED_1024, "measured_wall": batched_1024, "measured_cpu": batched_1024_cpu,
                "met_wall": bool(batched_1024 is not None and batched_1024 >= TARGET_BATCHED_1024),
                "met_cpu": bool(batched_1024_cpu is not None and batched_1024_cpu >= TARGET_BATCHED_1024)},
            "batched_analytic_1024_infos_minimal_agent_steps_per_s": {
                "target": TARGET_BATCHED_1024, "measured_wall": minimal_1024, "measured_cpu": minimal_1024_cpu,
                "met_wall": bool(minimal_1024 is not None and minimal_1024 >= TARGET_BATCHED_1024),
                "met_cpu": bool(minimal_1024_cpu is not None and minimal_1024_cpu >= TARGET_BATCHED_1024)},
            "image_detector_both_cores_frames_per_s": {
                "target": TARGET_RENDER_DETECT_FPS, "case": two_core_key, "measured_wall": two_core_fps,
                "met_wall": bool(two_core_fps is not None and two_core_fps >= TARGET_RENDER_DETECT_FPS),
                "note": "frames/s = agent-steps/s with the image detector (one frame per UAV per step), end to end "
                        "through the env on SuperSuit's 2-process pool"},
            "batched_over_supersuit_at_1024": {
                "target": TARGET_RATIO_VS_SUPERSUIT, "measured_wall": ratio_1024, "measured_cpu": ratio_1024_cpu,
                "met_wall": bool(ratio_1024 is not None and ratio_1024 >= TARGET_RATIO_VS_SUPERSUIT),
                "met_cpu": bool(ratio_1024_cpu is not None and ratio_1024_cpu >= TARGET_RATIO_VS_SUPERSUIT)},
        },
    }
    try:
        from benchmarks import render_throughput

        payload["render_and_image_detection"] = render_throughput.run(duration_s=max(duration_s, 1.0))
    except ImportError as exc:  # the rendering helper's benchmark is optional
        payload["render_and_image_detection"] = {"skipped": str(exc)}
    return payload


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1.0, help="seconds per case per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--output", default="env_throughput.json")
    args = parser.parse_args()
    payload = run(args.duration, args.rounds)
    path = write_json(args.output, payload)
    for name, r in payload["results"].items():
        cpu = r["agent_steps_per_cpu_s_median"]
        print(f"{name:36s} {r['agent_steps_per_s_median']:>14,.0f} agent-steps/s (wall) "
              + ("" if cpu is None else f"{cpu:>14,.0f} agent-steps/CPU-s"))
    print("batched/supersuit:", payload["batched_over_supersuit_ratio_median"])
    print("breakdown (ms/step, n_envs=1024):", payload["batched_step_breakdown_ms_n_envs_1024"])
    print("standalone batched n_envs=1024:", payload["batched_n_envs_1024_standalone_process"])
    print("targets:", payload["targets"])
    print("wrote", path)


if __name__ == "__main__":
    main()
