"""ERPPO against SB3's PPO on the same simulator, seeds and budget; task metrics on the same evaluation seeds."""

import os

import maritime_env
from stable_baselines3 import PPO

from sb3_erppo import ERPPO
from sb3_erppo.search.evaluation import evaluate, model_policy, random_policy, summarize

timesteps = int(os.environ.get("EXAMPLE_TIMESTEPS", 100_000))
episodes = int(os.environ.get("EXAMPLE_EPISODES", 10))
common = dict(n_steps=200, batch_size=1000, learning_rate=5e-4, gamma=0.99, gae_lambda=0.95, clip_range=0.2, seed=0)

results = {}
for name, algo, extra in [("ppo", PPO, {}), ("erppo", ERPPO, {"er_coef": 1.0})]:
    model = algo("MultiInputPolicy", maritime_env.make_vec_env(4, seed=0, backend="batched"), **common, **extra)
    model.learn(timesteps)
    eval_env = maritime_env.make_vec_env(2, seed=1000, backend="batched")
    results[name] = summarize(evaluate(model_policy(model), eval_env, episodes))
eval_env = maritime_env.make_vec_env(2, seed=1000, backend="batched")
results["random"] = summarize(evaluate(random_policy(eval_env), eval_env, episodes))

for name, row in results.items():
    print(f"{name:8s} return {row['return']:8.1f}  objects confirmed {row['confirmed']:.2f}  "
          f"false confirmations {row['false_confirmations']:.2f}")
