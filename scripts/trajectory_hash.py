"""Print one SHA-256 over fixed simulator trajectories: check that a refactoring changes no number.

Batched VecEnv (continuous with and without holding every step's observations and infos, discrete) and the
ParallelEnv, random actions from fixed seeds; the hash covers observations, states, rewards, dones, detections,
poses and terminal observations, and (for the held run) that arrays handed out earlier were never overwritten.
Run it before and after a change (``git stash``) and compare; a different hash means a different simulator, which
belongs in the env card's version history.

Two hashes: the v0 interface (``maritime_env.config.V0_OVERRIDES``: no belief map, the detection-count reward),
whose number the env card's version history pins, and the v1 defaults (the belief map keys and the POS reward).

Run: ``python scripts/trajectory_hash.py``
"""

from __future__ import annotations

import hashlib

import numpy as np

import maritime_env
from maritime_env.config import V0_OVERRIDES


def trajectory_hash(steps: int = 450, version: int = 0) -> str:
    overrides = dict(V0_OVERRIDES) if version == 0 else {}
    h = hashlib.sha256()
    for action_type, hold in (("continuous", False), ("continuous", True), ("discrete", False)):
        venv = maritime_env.make_vec_env(16, seed=3, backend="batched", action_type=action_type, **overrides)
        venv.reset()
        rng = np.random.default_rng(0)
        held = []
        for _ in range(steps):
            if action_type == "continuous":
                actions = rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32)
            else:
                actions = rng.integers(0, 7, venv.num_envs)
            obs, rewards, dones, infos = venv.step(actions)
            if hold:
                held.append((obs, infos[0]["detections"]))
            maps = [obs[k] for k in ("map", "map_coarse") if k in obs]
            for x in (obs["obs"], obs["state"], rewards, dones, infos[3]["detections"], infos[7]["pose"], *maps):
                h.update(np.ascontiguousarray(x).tobytes())
            for i in np.flatnonzero(dones)[:3]:
                h.update(infos[i]["terminal_observation"]["obs"].tobytes())
        kept = hashlib.sha256()
        for obs, det in held:
            kept.update(obs["obs"].tobytes())
            kept.update(obs["state"].tobytes())
            kept.update(det.tobytes())
        h.update(kept.digest())
    env = maritime_env.parallel_env(**overrides)
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(250):
        if not env.agents:
            env.reset(seed=6)
        obs, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
        for agent in sorted(obs):
            h.update(obs[agent]["obs"].tobytes())
            h.update(infos[agent]["detections"].tobytes())
    return h.hexdigest()


if __name__ == "__main__":
    print("v0", trajectory_hash(version=0))
    print("v1", trajectory_hash(version=1))
