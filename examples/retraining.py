"""The paper's retraining scenario: pretrain in one ocean, retrain from that checkpoint in an unseen one.

A DSA learner is fitted on a survey of the calm ocean; a centralized-critic policy is pretrained there with
M̂ in its observations. The unseen ocean is rougher and foggier. From the same checkpoint, ERPPO (term on) and
MAPPO (the same network and settings with the term off) are retrained for the same budget; the script prints
each one's mean return over the retraining, the learning slope (a linear fit of episode return against steps,
as in the paper's ablation) and the reward gap. The learning benchmark (benchmarks/) runs this over seeds.
"""

import os

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor

import maritime_env
from sb3_erppo import ERPPO
from sb3_erppo.dsa import DSALearner, survey
from sb3_erppo.dsa.wrappers import AmbiguityObservation

pretrain_steps = int(os.environ.get("EXAMPLE_TIMESTEPS", 100_000))
retrain_steps = int(os.environ.get("EXAMPLE_RETRAIN_TIMESTEPS", pretrain_steps))
calm = dict(fog_range=(0.0, 0.05), rain_range=(0.0, 0.2), wave_amplitude_range=(4.0, 20.0))
unseen = dict(fog_range=(0.2, 0.3), rain_range=(0.5, 1.0), wave_amplitude_range=(50.0, 80.0))


class EpisodeReturns(BaseCallback):
    def __init__(self):
        super().__init__()
        self.points = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                self.points.append((self.num_timesteps, info["episode"]["r"]))
        return True


learner = DSALearner()
learner.fit(survey(n_samples=int(os.environ.get("EXAMPLE_SURVEY_SAMPLES", 10_000)), seed=0, **calm),
            epochs=int(os.environ.get("EXAMPLE_EPOCHS", 10)))


def ocean(seed: int, weather: dict) -> VecMonitor:
    return VecMonitor(AmbiguityObservation(maritime_env.make_vec_env(4, seed=seed, backend="batched", **weather), learner))


common = dict(n_steps=200, batch_size=1000, learning_rate=5e-4, seed=0,
              policy_kwargs=dict(net_arch=dict(pi=[128, 128], vf=[128, 128])))
pretrained = ERPPO("CentralizedCriticPolicy", ocean(0, calm), er_coef=0.0, **common)
pretrained.learn(pretrain_steps)
pretrained.save("pretrained_calm")

results = {}
for name, er_coef in [("erppo", 1.0), ("mappo", 0.0)]:
    model = ERPPO.load("pretrained_calm", env=ocean(100, unseen), er_coef=er_coef)  # same checkpoint for both
    returns = EpisodeReturns()
    model.learn(retrain_steps, callback=returns, reset_num_timesteps=True)
    steps, rewards = np.array(returns.points).T if returns.points else (np.zeros(1), np.zeros(1))
    slope = np.polyfit(steps, rewards, 1)[0] if len(steps) > 1 else float("nan")
    results[name] = (float(np.mean(rewards)), float(slope))
    print(f"{name}: mean retraining return {results[name][0]:.2f}, slope {results[name][1] * 1e4:.3f} per 10k steps")

gap = results["erppo"][0] - results["mappo"][0]
print(f"reward gap (ERPPO - MAPPO): {gap:.2f}")
