"""Quickstart: ERPPO with a centralized critic on the maritime simulator (about ten lines)."""

import os

import maritime_env
from sb3_erppo import ERPPO

timesteps = int(os.environ.get("EXAMPLE_TIMESTEPS", 50_000))
venv = maritime_env.make_vec_env(n_envs=4, seed=0, backend="batched")  # 4 oceans x 5 UAVs = 20 sub-envs
model = ERPPO("CentralizedCriticPolicy", venv, n_steps=200, batch_size=1000, er_coef=1.0, seed=0, verbose=1)
model.learn(total_timesteps=timesteps)
model.save("erppo_quickstart")

obs = venv.reset()
# decentralized execution: each UAV's own keys ("obs" and its belief map), no global state
actions, _ = model.predict({k: v for k, v in obs.items() if k != "state"}, deterministic=True)
print("actions of the 20 UAVs:", actions.shape)
