"""Soak benchmark: a long ERPPO + DSA training run with the process's memory sampled over time.

Everything that accumulates during a field deployment runs: the DSA callback's bounded record buffer and its
scheduled retrains, atomic checkpoints (model + DSA learner + buffer) with pruning, SB3's logger, and a video of
the mission written every ``--video-every`` steps. RSS (resident set size, from /proc/self/status) is sampled
every ``--sample-every`` environment steps. Memory is *bounded* when the growth over the second half of the run
(after the buffers have filled) stays below ``--max-growth-mb``.

Run: ``python benchmarks/soak.py`` (1M env steps by default; writes ``benchmarks/results/soak.json`` and
``benchmarks/results/soak_rss.png``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor

from benchmarks._machine import RESULTS_DIR, machine_info, write_json


def rss_mb() -> float:
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


class MemorySampler(BaseCallback):
    def __init__(self, every: int, video_every: int, video_dir: Path) -> None:
        super().__init__()
        self.every, self.video_every, self.video_dir = every, video_every, video_dir
        self.samples: list[tuple[int, float, float]] = []
        self.start = time.time()
        self._next_sample = 0
        self._next_video = video_every
        self.videos = 0

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next_sample:
            self.samples.append((self.num_timesteps, time.time() - self.start, rss_mb()))
            self._next_sample += self.every
        if self.num_timesteps >= self._next_video:
            from sb3_erppo.zoo.enjoy import write_video

            frames = [self.training_env.get_images()[0] for _ in range(3)]
            write_video(frames, str(self.video_dir / "soak.gif"))  # overwritten: tests the writer, not the disk
            self.videos += 1
            self._next_video += self.video_every
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=1_000_000)
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--sample-every", type=int, default=20_000)
    parser.add_argument("--video-every", type=int, default=100_000)
    parser.add_argument("--max-growth-mb", type=float, default=50.0)
    parser.add_argument("--output", default="soak.json")
    args = parser.parse_args()
    th.set_num_threads(1)

    import maritime_env
    from sb3_erppo import ERPPO
    from sb3_erppo.dsa.callbacks import DSACallback
    from sb3_erppo.common.checkpoints import AtomicCheckpointCallback
    from sb3_erppo.dsa import DSALearner, survey
    from sb3_erppo.dsa.wrappers import AmbiguityObservation

    work = Path(tempfile.mkdtemp(prefix="sb3_erppo_soak_"))
    learner = DSALearner()
    learner.fit(survey(n_samples=5_000, seed=0), epochs=5)
    venv = VecMonitor(AmbiguityObservation(maritime_env.make_vec_env(args.n_envs, seed=0, backend="batched"), learner))
    dsa = DSACallback(learner, retrain_freq=100_000, buffer_size=100_000, epochs=1, save_path=str(work))
    checkpoints = AtomicCheckpointCallback(save_freq=max(200_000 // venv.num_envs, 1), save_path=work, dsa_callback=dsa,
                                           config={"benchmark": "soak"}, keep_last=2)
    sampler = MemorySampler(args.sample_every, args.video_every, work)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = ERPPO("CentralizedCriticPolicy", venv, n_steps=200, batch_size=1000, n_epochs=4, seed=0, verbose=0)
        start = time.time()
        model.learn(args.timesteps, callback=[dsa, checkpoints, sampler])
        elapsed = time.time() - start
    sampler.samples.append((model.num_timesteps, time.time() - sampler.start, rss_mb()))

    steps, seconds, rss = (np.array(column) for column in zip(*sampler.samples, strict=True))
    half = steps >= steps[-1] / 2
    growth_second_half = float(rss[half][-1] - rss[half][0])
    slope_per_100k = float(np.polyfit(steps[half], rss[half], 1)[0] * 1e5) if half.sum() > 1 else float("nan")
    payload = {
        "benchmark": "soak",
        "timesteps": int(model.num_timesteps),
        "wall_clock_s": elapsed,
        "fps": model.num_timesteps / elapsed,
        "rss_mb": {"start": float(rss[0]), "max": float(rss.max()), "end": float(rss[-1])},
        "growth_second_half_mb": growth_second_half,
        "slope_second_half_mb_per_100k_steps": slope_per_100k,
        "bounded": bool(growth_second_half < args.max_growth_mb),
        "max_growth_mb": args.max_growth_mb,
        "dsa_retrains": dsa.n_retrains,
        "dsa_buffer_records": len(dsa.buffer),
        "checkpoints_written": len(checkpoints.saved),
        "videos_written": sampler.videos,
        "samples": [
            {"timesteps": int(s), "seconds": float(t), "rss_mb": float(r)} for s, t, r in zip(steps, seconds, rss, strict=True)
        ],
        "machine": machine_info(),
    }
    path = write_json(args.output, payload)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.6), dpi=120)
    ax.plot(steps, rss, marker=".")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("RSS [MB]")
    ax.set_title(f"ERPPO + DSA soak: {model.num_timesteps:,} steps, growth in 2nd half {growth_second_half:+.1f} MB")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(RESULTS_DIR / "soak_rss.png")
    print(f"wrote {path}: RSS {rss[0]:.0f} -> {rss[-1]:.0f} MB (max {rss.max():.0f}), "
          f"second-half growth {growth_second_half:+.1f} MB, {payload['fps']:.0f} fps")


if __name__ == "__main__":
    main()
