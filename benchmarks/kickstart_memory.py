"""What the kickstart's sample store costs in memory, at the packaged YAML (``MaritimeSearchDiscrete-v1``'s
``kickstart:`` block in ``mappo.yml``, on the ``sar`` preset and the POS reward, 256 oceans of 5 UAVs).

The kickstart alone runs (``KickstartCallback`` on a ``learn`` call whose budget it takes whole: ``max_share`` 1),
for ``--steps`` agent-steps, in a fresh process per size, and reports:

- the bytes of one agent's observation (every key of the Dict space) and the store's bytes per agent-step
  (``KickstartCallback.store_bytes`` / agent-steps: the critic's ``"state"`` is kept once per ocean);
- the process's peak resident memory above its resident memory before ``learn`` (``VmHWM`` − ``VmRSS`` of
  ``/proc/self/status``), per agent-step: the store, the minibatches and whatever else the kickstart holds at its
  peak.

    python benchmarks/kickstart_memory.py                          # 128k and 256k agent-steps
    python benchmarks/kickstart_memory.py --baseline 676dddd       # and the same sizes on that commit's code

``--baseline REV`` also measures the library of another commit (``git archive REV``, unpacked into a temporary
folder and imported from there by the same measuring code), side by side in this run: the committed result compares
the store with the per-step lists and concatenations that preceded it (``676dddd``).

Linux only (``/proc``). Writes ``benchmarks/results/kickstart_memory.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
ENV_ID = "MaritimeSearchDiscrete-v1"


def _status_kb(field: str) -> int:
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field}")


def one(steps: int, tree: str) -> dict[str, Any]:
    """The kickstart alone for ``steps`` agent-steps with the library of ``tree`` (run in a fresh process: the peak
    is the process's)."""
    sys.path.insert(0, tree)
    import numpy as np
    import torch

    import sb3_erppo
    from sb3_erppo.zoo.run import RunSpec, build_run

    torch.set_num_threads(1)
    spec = RunSpec.from_config("mappo", ENV_ID, overrides={"dsa": None}, env_kwargs={"preset": "sar", "reward": "pos"},
                               seed=0, n_timesteps=steps)
    kick = dict(spec.hyperparams["kickstart"], steps=steps, max_share=1.0)
    spec = spec.replace(hyperparams={**spec.hyperparams, "kickstart": kick})
    run = build_run(spec, device="cpu", monitor=False)
    space = run.model.observation_space
    obs_bytes = sum(int(np.prod(s.shape)) * np.dtype(s.dtype).itemsize for s in space.spaces.values())
    with open("/proc/self/clear_refs", "w") as handle:  # the peak from here on: VmHWM starts again at VmRSS
        handle.write("5")
    before_kb = _status_kb("VmRSS")
    start = time.perf_counter()
    run.model.learn(steps, callback=run.callbacks)
    wall = time.perf_counter() - start
    peak_kb = _status_kb("VmHWM")
    kicked = sum(h["agent_steps"] for h in run.callbacks[0].history)
    if kicked <= 0:
        raise RuntimeError(f"the kickstart flew no agent-steps with --steps {steps} (n_envs {run.model.n_envs})")
    return {
        "library": os.path.relpath(os.path.dirname(sb3_erppo.__file__), tree), "agent_steps": kicked,
        "n_envs": run.model.n_envs, "wall_s": wall,
        "observation_bytes_per_agent_step": obs_bytes,
        "store_bytes_per_agent_step": getattr(run.callbacks[0], "store_bytes", 0) / kicked or None,
        "peak_growth_bytes_per_agent_step": (peak_kb - before_kb) * 1024 / kicked,
        "peak_growth_mb": (peak_kb - before_kb) / 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[128_000, 256_000])
    parser.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)  # the child process's size
    parser.add_argument("--tree", default=ROOT, help=argparse.SUPPRESS)  # the child process's library
    parser.add_argument("--baseline", default=None, help="a git revision whose library is measured too")
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one, args.tree)))
        return
    sys.path.insert(0, ROOT)
    from benchmarks._machine import git_commit, machine_info
    from sb3_erppo.common.files import atomic_write_json

    if len(args.steps) < 2:
        parser.error("--steps needs two sizes or more (the cost per further agent-step is the slope between them)")
    root = ROOT
    result: dict[str, Any] = {
        "command": " ".join(["python benchmarks/kickstart_memory.py", *sys.argv[1:]]), "machine": machine_info(),
        "commit": git_commit(), "env_id": ENV_ID, "preset": "sar", "current": measure(root, args.steps),
    }
    if args.baseline:
        with tempfile.TemporaryDirectory() as tree:
            archive = subprocess.run(["git", "-C", root, "archive", args.baseline, "sb3_erppo", "maritime_env"],
                                     check=True, capture_output=True)
            subprocess.run(["tar", "-x", "-C", tree], input=archive.stdout, check=True)
            rev = subprocess.run(["git", "-C", root, "rev-parse", args.baseline], check=True, capture_output=True,
                                 text=True).stdout.strip()
            result["baseline"] = {"commit": rev, **measure(tree, args.steps)}
    atomic_write_json(os.path.join(RESULTS, "kickstart_memory.json"), result)
    print(json.dumps({k: v for k, v in result.items() if k != "machine"}, indent=2))


def measure(tree: str, sizes: list[int]) -> dict[str, Any]:
    """The runs of every size with the library of ``tree``, each in a fresh process, and the slope between the
    smallest and the largest: what each further agent-step costs, free of the fixed part (the teacher's maps,
    torch)."""
    rows = []
    for steps in sorted(sizes):
        out = subprocess.run([sys.executable, os.path.abspath(__file__), "--one", str(steps), "--tree", tree],
                             capture_output=True, text=True, cwd=tree)
        if out.returncode:
            raise SystemExit(f"the measurement of {steps} agent-steps in {tree} failed:\n{out.stderr[-4000:]}")
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(rows[-1], flush=True)
    a, b = rows[0], rows[-1]
    slope = (b["peak_growth_mb"] - a["peak_growth_mb"]) * 2**20 / (b["agent_steps"] - a["agent_steps"])
    return {"runs": rows, "peak_bytes_per_further_agent_step": slope,
            "projected_peak_gb_at_1m": (b["peak_growth_mb"] * 2**20 + slope * (1_000_000 - b["agent_steps"])) / 2**30}


if __name__ == "__main__":
    main()
