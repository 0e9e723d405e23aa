"""The centralized critic: actors on local views, critic on the global state, with the MAPPO recipe's options.

Shows that the actor never reads the global state (changing it leaves the actions unchanged) and that the
policy runs decentralized from the local observation alone.
"""

import os

import numpy as np

import maritime_env
from sb3_erppo import ERPPO

timesteps = int(os.environ.get("EXAMPLE_TIMESTEPS", 40_000))
venv = maritime_env.make_vec_env(n_envs=2, seed=1, backend="batched", action_type="discrete")
model = ERPPO(
    "CentralizedCriticPolicy",
    venv,
    n_steps=200,
    batch_size=2000,  # MAPPO: one minibatch ...
    n_epochs=15,  # ... and 15 epochs
    max_grad_norm=10.0,
    value_loss="huber",
    er_coef=0.0,  # the term off: this is MAPPO
    policy_kwargs=dict(layer_norm=True, normalize_value=True, critic_lr_scale=1.0, critic_keys=("state",)),
    seed=1,
)
model.learn(timesteps)

obs = venv.reset()
actions, _ = model.predict(obs, deterministic=True)
scrambled = {**obs, "state": np.random.default_rng(0).uniform(-1, 1, obs["state"].shape).astype(np.float32)}
same, _ = model.predict(scrambled, deterministic=True)
local_only, _ = model.predict({k: v for k, v in obs.items() if k != "state"}, deterministic=True)
assert np.array_equal(actions, same) and np.array_equal(actions, local_only)
print("actor keys:", model.policy.actor_keys, "critic keys:", model.policy.critic_keys)
print("the actor ignores the global state; decentralized predict works")
