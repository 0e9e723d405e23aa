"""Training throughput against its bound: ERPPO (DSA observation, DSA callback, centralized critic) and SB3's PPO
at the packaged ``erppo.yml`` settings, each term of the bound measured in the same run.

    python benchmarks/train_throughput.py                 # about 4 min on 2 cores
    python benchmarks/train_throughput.py --quick         # smoke run
    python benchmarks/train_throughput.py --device cuda   # the same on a GPU (never required)

Writes ``benchmarks/results/train_throughput.json`` (``train_throughput_cuda.json`` with ``--device cuda``).

For each algorithm, on the run that ``python -m sb3_erppo.train`` builds (:func:`sb3_erppo.zoo.run.build_run`:
the batched simulator with minimal infos, ``AmbiguityObservation`` on it, ``VecMonitor``), per agent-step (one UAV's
step, SB3's ``num_timesteps``):

- ``t_env``: ``venv.step`` of the whole env stack (physics, frame arrays, M̂ of every sub-env and its neighbours);
- ``t_forward``: the rollout's policy call (``obs_as_tensor`` + ``policy(obs)``, as ``collect_rollouts`` does);
- ``t_update``: one update pass, per sample and epoch (``model.train()`` on a full rollout buffer, divided by
  ``n_epochs × buffer size``);
- ``bound = 1 / (t_env + t_forward + n_epochs · t_update)`` agent-steps/s, and the measured end-to-end rate of
  ``model.learn`` (SB3's ``fps``), whose ratio to the bound says how much time goes to everything else (rollout
  buffer, GAE, callbacks, logging);
- ERPPO also through the users' launcher in a subprocess, ``python -m sb3_erppo.train --algo erppo --env
  MaritimeSearch-v0`` (the packaged YAML and its DSA survey), SB3's own ``time/fps`` from its log.

It also measures what the frame arrays (``step_frames``/``current_frames``, what DSA reads) cost the batched env at
1024 oceans: its minimal-info step with them against the same step with them switched off, and against full infos.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks._machine import machine_info, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV_ID = "MaritimeSearch-v0"
TARGET_FPS = 50_000
TARGET_BOUND_RATIO = 0.8


def _per_agent_step(seconds: float, agent_steps: int) -> float:
    return seconds / max(agent_steps, 1)


def measure_algo(algo: str, device: str, learn_steps: int, env_steps: int, overrides: dict[str, Any]) -> dict[str, Any]:
    """The bound's terms and the end-to-end rate of ``algo`` at the packaged erppo.yml settings."""
    from stable_baselines3.common.utils import obs_as_tensor

    from sb3_erppo.zoo.run import RunSpec, build_run

    spec = RunSpec.from_config(algo, ENV_ID, overrides=overrides, seed=0)
    t0 = time.perf_counter()
    run = build_run(spec, device=device)
    setup_s = time.perf_counter() - t0
    model, venv = run.model, run.env
    n_envs = venv.num_envs
    rng = np.random.default_rng(0)

    # t_env: the whole stack's step
    venv.reset()
    actions = rng.uniform(-1, 1, (env_steps, n_envs, *venv.action_space.shape)).astype(np.float32)
    venv.step(actions[0])
    t0 = time.perf_counter()
    for a in actions[1:]:
        obs, *_ = venv.step(a)
    t_env = _per_agent_step(time.perf_counter() - t0, (env_steps - 1) * n_envs)

    # t_forward: the rollout's policy call
    policy = model.policy
    policy.set_training_mode(False)
    with torch.no_grad():
        policy(obs_as_tensor(obs, model.device))
        t0 = time.perf_counter()
        for _ in range(env_steps - 1):
            out = policy(obs_as_tensor(obs, model.device))
            out[0].cpu().numpy()
        t_forward = _per_agent_step(time.perf_counter() - t0, (env_steps - 1) * n_envs)

    # one learn() to warm up, a fresh rollout, t_update on it, then the end-to-end rate
    model.learn(model.n_steps * n_envs, callback=run.callbacks)
    _, callback = model._setup_learn(model.n_steps * n_envs, None, False, "throughput", False)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    t0 = time.perf_counter()
    model.train()
    update_s = time.perf_counter() - t0
    buffer_size = model.n_steps * n_envs
    t_update = update_s / (model.n_epochs * buffer_size)
    rollouts = max(1, learn_steps // buffer_size)
    t0 = time.perf_counter()
    model.learn(rollouts * buffer_size, callback=run.callbacks, reset_num_timesteps=False)
    learn_s = time.perf_counter() - t0
    fps = rollouts * buffer_size / learn_s
    bound = 1.0 / (t_env + t_forward + model.n_epochs * t_update)
    venv.close()
    return {
        "algo": algo,
        "class": type(model).__name__,
        "policy": type(model.policy).__name__,
        "n_envs_oceans": spec.n_envs,
        "num_envs": n_envs,
        "n_steps": model.n_steps,
        "batch_size": model.batch_size,
        "n_epochs": model.n_epochs,
        "dsa": run.dsa_learner is not None,
        "setup_s": setup_s,
        "t_env_us": t_env * 1e6,
        "t_forward_us": t_forward * 1e6,
        "t_update_us_per_sample_epoch": t_update * 1e6,
        "bound_agent_steps_per_s": bound,
        "learn_agent_steps": rollouts * buffer_size,
        "learn_agent_steps_per_s": fps,
        "bound_ratio": fps / bound,
    }


def measure_launcher(n_timesteps: int, device: str) -> dict[str, Any]:
    """``python -m sb3_erppo.train`` with the packaged YAML: SB3's last ``time/fps`` in its log."""
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "sb3_erppo.train", "--algo", "erppo", "--env", ENV_ID, "-n", str(n_timesteps),
                   "-f", folder, "--eval-freq", "-1", "--seed", "0", "--device", device]
        t0 = time.perf_counter()
        proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=1800)
        wall_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{proc.stderr[-3000:]}")
    fps = [int(v) for v in re.findall(r"\|\s+fps\s+\|\s+(\d+)", proc.stdout)]
    return {"command": " ".join(["python", *command[1:]]).replace(folder, "<tmp>"), "n_timesteps": n_timesteps,
            "sb3_fps_last": fps[-1] if fps else None, "sb3_fps_logged": fps, "wall_s_with_survey_and_setup": wall_s}


def measure_frames(n_envs: int, steps: int, rounds: int) -> dict[str, Any]:
    """The batched env's step at ``n_envs`` oceans: minimal infos with frame arrays, the same with them off, full
    infos; interleaved over ``rounds``."""
    import maritime_env

    def rate(infos: str, frames: bool) -> float:
        venv = maritime_env.make_vec_env(n_envs, seed=0, backend="batched", infos=infos)
        if not frames:
            venv.core.frame_arrays = lambda: None  # what the env cost before it handed out frames
        venv.reset()
        rng = np.random.default_rng(0)
        acts = rng.uniform(-1, 1, (steps, venv.num_envs, 3)).astype(np.float32)
        venv.step(acts[0])
        t0 = time.perf_counter()
        for a in acts[1:]:
            venv.step(a)
        out = (steps - 1) * venv.num_envs / (time.perf_counter() - t0)
        venv.close()
        return out

    cases = {"minimal_with_frames": ("minimal", True), "minimal_without_frames": ("minimal", False),
             "full_infos": ("full", True)}
    per_round: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(rounds):
        for name, (infos, frames) in cases.items():
            per_round[name].append(rate(infos, frames))
    med = {k: float(np.median(v)) for k, v in per_round.items()}
    return {"n_envs": n_envs, "steps_per_case": steps, "rounds": rounds, "agent_steps_per_s_per_round": per_round,
            "agent_steps_per_s_median": med,
            "with_frames_over_without": med["minimal_with_frames"] / med["minimal_without_frames"],
            "with_frames_over_full_infos": med["minimal_with_frames"] / med["full_infos"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    parser.add_argument("--device", default="cpu", help="torch device of the models (cpu, cuda)")
    args = parser.parse_args()
    if args.device == "cpu":
        torch.set_num_threads(os.cpu_count() or 1)
    overrides: dict[str, Any] = {"n_envs": 16, "n_steps": 16} if args.quick else {}
    learn_steps = 20_000 if args.quick else 1_000_000
    env_steps = 10 if args.quick else 40
    t_start = time.perf_counter()
    algos = {algo: measure_algo(algo, args.device, learn_steps, env_steps, overrides) for algo in ("erppo", "ppo")}
    for name, row in algos.items():
        print(name, {k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    launcher = measure_launcher(40_000 if args.quick else 1_000_000, args.device)
    print("launcher", launcher["sb3_fps_last"], flush=True)
    frames = measure_frames(64 if args.quick else 1024, 10 if args.quick else 40, 1 if args.quick else 3)
    print("frames", frames["agent_steps_per_s_median"], flush=True)
    device_name = torch.cuda.get_device_name(0) if args.device.startswith("cuda") else None
    result = {
        "command": "python benchmarks/train_throughput.py" + (" --quick" if args.quick else "")
                   + (f" --device {args.device}" if args.device != "cpu" else ""),
        "machine": {**machine_info(), "torch_threads": torch.get_num_threads(), "device": args.device,
                    "device_name": device_name},
        "preset": "paper (MaritimeSearch-v0), the packaged YAML's settings" + (" (quick: smaller)" if args.quick else ""),
        "targets": {"launcher_fps": TARGET_FPS, "bound_ratio": TARGET_BOUND_RATIO,
                    "frames_over_minimal": 0.9},
        "algos": algos,
        "erppo_over_ppo_fps": algos["erppo"]["learn_agent_steps_per_s"] / algos["ppo"]["learn_agent_steps_per_s"],
        "launcher": launcher,
        "frames": frames,
        "wall_seconds": time.perf_counter() - t_start,
    }
    name = "train_throughput.json" if args.device == "cpu" else f"train_throughput_{args.device.split(':')[0]}.json"
    print(write_json(name, result))


if __name__ == "__main__":
    main()
