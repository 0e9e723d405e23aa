"""What ERPPO's two branches do: |ΔH| per update with the L1 branch forced against the L2 branch forced.

The ER penalty is ``er_coef·|ΔH|`` on the L1 branch (M̂ ≥ σ) and ``er_coef·½ΔH²`` on the L2 branch. Their
gradients are ``er_coef·sign(ΔH)`` (constant size) and ``er_coef·ΔH`` (vanishing as ΔH → 0), so for the small
entropy changes of a PPO update the L1 branch should hold the entropy tighter. This script measures it:

- L1 forced: σ = 0 (every M̂ ≥ 0 is ambiguous); L2 forced: σ = 1 (every M̂ < 1 is clear; checked per run);
- at each ``er_coef`` in ``--coefs`` and each seed, ERPPO trains on ``maritime_env.make_vec_env(n_envs,
  preset="easy")`` with an ``"ambiguity"`` key. The branches are forced, so M̂'s values do not choose anything:
  by default (``--ambiguity constant``) the key holds M̂ = 0.5 everywhere, which keeps the measurement
  independent of the DSA learner; ``--ambiguity learner`` uses :class:`sb3_erppo.dsa.AmbiguityObservation` with
  a small fitted DSA learner instead;
- |ΔH| per update is |mean over the rollout's observations of H(π_after) − H(π_before)|, the policy's action
  entropy after the update's last gradient step against the rollout policy's (ERPPO's ``old_entropy``), i.e. the
  entropy change between consecutive policies; ``train/entropy_change`` (the mean ΔH over the update's
  minibatches, what the penalty saw) is recorded too.

Writes ``benchmarks/results/er_branches/er_branches.json`` (with machine info) and ``docs/images/er_branches.png``.
Runs in about 2 minutes on 2 cores with the defaults::

    python benchmarks/er_branches.py
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._machine import machine_info, utc_now  # noqa: E402

RESULTS_DIR = ROOT / "benchmarks" / "results" / "er_branches"
FIGURE = ROOT / "docs" / "images" / "er_branches.png"
BRANCHES = {"L1": 0.0, "L2": 1.0}  # the forced branch and the σ that forces it


def _recording_class() -> type:
    from sb3_erppo import ERPPO

    class BranchERPPO(ERPPO):
        """ERPPO that records, after every update, the entropy change between the rollout policy and the new one."""

        def train(self) -> None:
            super().train()
            buffer = self.rollout_buffer
            n_total = buffer.buffer_size * buffer.n_envs
            spaces = self.observation_space.spaces
            observations = {k: v.reshape(n_total, *spaces[k].shape) for k, v in buffer.observations.items()}
            with th.no_grad():
                entropy = self.policy.get_distribution(self.policy.obs_to_tensor(observations)[0]).entropy()
            new = float(entropy.float().mean().item())
            old = float(np.mean(buffer.old_entropy))
            ambiguity = self._rollout_ambiguity()
            record = {
                "abs_entropy_change": abs(new - old),
                "logged_entropy_change": float(self.logger.name_to_value["train/entropy_change"]),
                "er_l1_fraction": float(self.logger.name_to_value["train/er_l1_fraction"]),
                "ambiguity_max": float(np.max(ambiguity)),
                "entropy_after": new,
            }
            self.branch_records = [*getattr(self, "branch_records", []), record]

    return BranchERPPO


class ConstantAmbiguity:
    """Adds the Dict key ``"ambiguity"`` holding ``value`` to every observation (a stand-in for M̂)."""

    def __new__(cls, venv: Any, value: float = 0.5) -> Any:
        from gymnasium import spaces
        from stable_baselines3.common.vec_env import VecEnvWrapper

        class _Wrapper(VecEnvWrapper):
            def __init__(self) -> None:
                space = spaces.Dict({**venv.observation_space.spaces,
                                     "ambiguity": spaces.Box(0.0, 1.0, (1,), np.float32)})
                super().__init__(venv, observation_space=space)

            def _augment(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
                return {**obs, "ambiguity": np.full((self.num_envs, 1), value, np.float32)}

            def reset(self) -> dict[str, np.ndarray]:
                return self._augment(self.venv.reset())

            def step_wait(self) -> Any:
                obs, rewards, dones, infos = self.venv.step_wait()
                for info in infos:
                    if "terminal_observation" in info:
                        info["terminal_observation"] = {**info["terminal_observation"],
                                                        "ambiguity": np.full(1, value, np.float32)}
                return self._augment(obs), rewards, dones, infos

        return _Wrapper()


def fit_learner(seed: int) -> Any:
    from sb3_erppo.dsa import DSALearner, survey

    learner = DSALearner(seed=seed)
    learner.fit(survey(n_samples=3000, preset="easy", seed=seed), epochs=5)
    return learner


def run_one(learner: Any, branch: str, er_coef: float, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    import maritime_env

    base = maritime_env.make_vec_env(args.n_envs, seed=seed, backend="batched", preset="easy")
    if learner is None:
        venv = ConstantAmbiguity(base, 0.5)
    else:
        from sb3_erppo.dsa import AmbiguityObservation

        venv = AmbiguityObservation(base, learner)
    model = _recording_class()(
        "CentralizedCriticPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.n_epochs,
        learning_rate=5e-4, gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, seed=seed,
        er_coef=er_coef, ambiguity_threshold=BRANCHES[branch], er_gating="batch", er_entropy="policy",
        policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64])),
    )
    model.learn(args.updates * args.n_steps * venv.num_envs)
    venv.close()
    records = model.branch_records
    expected = 1.0 if branch == "L1" else 0.0
    fractions = {r["er_l1_fraction"] for r in records}
    if fractions != {expected}:
        raise RuntimeError(f"{branch} was not forced: er_l1_fraction took the values {sorted(fractions)}")
    changes = np.array([r["abs_entropy_change"] for r in records])
    return {
        "branch": branch,
        "er_coef": er_coef,
        "seed": seed,
        "mean_abs_entropy_change": float(changes.mean()),
        "abs_entropy_change_per_update": changes.tolist(),
        "mean_abs_logged_entropy_change": float(np.mean([abs(r["logged_entropy_change"]) for r in records])),
        "entropy_final": records[-1]["entropy_after"],
        "ambiguity_max": max(r["ambiguity_max"] for r in records),
    }


def summarize(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for coef in sorted({r["er_coef"] for r in runs}):
        for branch in BRANCHES:
            values = np.array([r["mean_abs_entropy_change"] for r in runs if r["er_coef"] == coef and r["branch"] == branch])
            rows.append({"er_coef": coef, "branch": branch, "n_seeds": int(values.size),
                         "mean_abs_entropy_change": float(values.mean()), "std_over_seeds": float(values.std()),
                         "min": float(values.min()), "max": float(values.max())})
    return rows


def plot(rows: list[dict[str, Any]], path: Path, setup: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    coefs = sorted({r["er_coef"] for r in rows})
    positions = np.arange(len(coefs))
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    for offset, (branch, color, label) in zip((-0.18, 0.18), (("L1", "tab:red", "L1 forced (σ = 0): er_coef·|ΔH|"),
                                                             ("L2", "tab:blue", "L2 forced (σ = 1): er_coef·½ΔH²")),
                                              strict=True):
        data = [next(r for r in rows if r["er_coef"] == c and r["branch"] == branch) for c in coefs]
        means = np.array([d["mean_abs_entropy_change"] for d in data])
        low = means - np.array([d["min"] for d in data])
        high = np.array([d["max"] for d in data]) - means
        ax.bar(positions + offset, means, width=0.36, color=color, label=label, yerr=[low, high], capsize=3)
    ax.set_yscale("log")
    ax.set_xticks(positions, [f"{c:g}" for c in coefs])
    ax.set_xlabel("er_coef")
    ax.set_ylabel("mean |ΔH| per update (nats)")
    ax.set_title("ERPPO: entropy change per update by branch", fontsize=11)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    ax.text(0.99, 0.99, setup, transform=ax.transAxes, ha="right", va="top", fontsize=7, color="0.35")
    ax.grid(axis="y", which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--coefs", type=float, nargs="+", default=[0.0, 0.1, 1.0, 10.0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--updates", type=int, default=8, help="PPO updates per run")
    parser.add_argument("--n-envs", type=int, default=4, help="ocean copies (× the preset's UAVs)")
    parser.add_argument("--n-steps", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--n-epochs", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--ambiguity", choices=("constant", "learner"), default="constant",
                        help="M̂ = 0.5 everywhere (default), or a small fitted DSA learner's")
    parser.add_argument("--output", type=Path, default=RESULTS_DIR / "er_branches.json")
    parser.add_argument("--figure", type=Path, default=FIGURE)
    parser.add_argument("--plot-only", action="store_true", help="redraw the figure from --output")
    args = parser.parse_args(argv)
    if args.plot_only:
        payload = json.loads(args.output.read_text())
        setup = payload["setup"]
        plot(payload["summary"], args.figure, setup["label"])
        return
    th.set_num_threads(args.threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))

    started = time.perf_counter()
    runs = []
    for seed in args.seeds:
        learner = fit_learner(seed) if args.ambiguity == "learner" else None
        for coef in args.coefs:
            for branch in BRANCHES:
                runs.append(run_one(learner, branch, coef, seed, args))
                print(f"seed {seed} er_coef {coef:g} {branch}: mean |ΔH| {runs[-1]['mean_abs_entropy_change']:.3g}",
                      flush=True)
    rows = summarize(runs)
    setup = (f"maritime easy, {args.n_envs} oceans, n_steps {args.n_steps}, {args.updates} updates, "
             f"seeds {args.seeds}")
    payload = {
        "created": utc_now(),
        "machine": machine_info(),
        "wall_s": round(time.perf_counter() - started, 1),
        "setup": {
            "label": setup,
            "env": "maritime_env.make_vec_env(n_envs, preset='easy', backend='batched') + an 'ambiguity' key",
            "ambiguity": ("constant M̂ = 0.5 (the branches are forced by σ, so M̂'s values choose nothing)"
                          if args.ambiguity == "constant" else
                          "AmbiguityObservation with a DSALearner fitted on survey(n_samples=3000, preset='easy', "
                          "seed=seed), 5 epochs"),
            "policy": "CentralizedCriticPolicy, net_arch pi/vf [64, 64], continuous actions",
            "ppo": {"n_steps": args.n_steps, "batch_size": args.batch_size, "n_epochs": args.n_epochs,
                    "learning_rate": 5e-4, "ent_coef": 0.0, "updates": args.updates, "n_envs": args.n_envs},
            "branches": {"L1": "ambiguity_threshold=0.0", "L2": "ambiguity_threshold=1.0 (every M̂ < 1, checked)"},
            "gating": "er_gating='batch', er_entropy='policy'",
            "measure": "|mean_obs H(pi_after) - H(pi_before)| per update (nats), mean over the updates of a run; "
                       "summary: mean, std, min, max over seeds",
        },
        "summary": rows,
        "runs": runs,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=2))
    os.replace(tmp, args.output)
    plot(rows, args.figure, setup)
    for row in rows:
        print(f"er_coef {row['er_coef']:>5g} {row['branch']}: mean |ΔH| per update {row['mean_abs_entropy_change']:.3g} "
              f"(seeds {row['min']:.3g}–{row['max']:.3g})")
    print(f"wrote {args.output} and {args.figure} in {payload['wall_s']} s")


if __name__ == "__main__":
    main()
