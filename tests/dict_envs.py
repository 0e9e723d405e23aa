"""Small Dict-observation environments for the ERPPO and policy tests (no simulator needed)."""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class AmbiguityDictEnv(gym.Env):
    """A 1-D reach task with MAPPO-style keys: ``obs`` (local), ``state`` (global), ``ambiguity`` (M̂).

    ``ambiguity`` is a constant (``ambiguity_value``) or, with ``ambiguity_value=None``, depends on the position,
    so tests can make every sample ambiguous, none, or a mix.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self,
        discrete: bool = False,
        ambiguity_value: float | None = None,
        with_ambiguity: bool = True,
        with_state: bool = True,
        max_steps: int = 20,
    ) -> None:
        super().__init__()
        obs_spaces = {"obs": spaces.Box(-1.0, 1.0, (3,), np.float32)}
        if with_state:
            obs_spaces["state"] = spaces.Box(-1.0, 1.0, (5,), np.float32)
        if with_ambiguity:
            obs_spaces["ambiguity"] = spaces.Box(0.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Discrete(3) if discrete else spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.ambiguity_value = ambiguity_value
        self.max_steps = max_steps
        self._pos = 0.0
        self._goal = 0.5
        self._t = 0

    def _obs(self) -> dict[str, np.ndarray]:
        obs = {"obs": np.array([self._pos, self._goal - self._pos, self._t / self.max_steps], np.float32)}
        if "state" in self.observation_space.spaces:
            obs["state"] = np.array([self._pos, self._goal, self._t / self.max_steps, 0.0, 1.0], np.float32)
        if "ambiguity" in self.observation_space.spaces:
            # a constant is passed through unclipped, so tests can feed values outside [0, 1]
            m = min(abs(self._pos), 1.0) if self.ambiguity_value is None else self.ambiguity_value
            obs["ambiguity"] = np.full(3, m, np.float32)
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._pos = float(self.np_random.uniform(-0.5, 0.5))
        self._goal = float(self.np_random.uniform(-0.8, 0.8))
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        if isinstance(self.action_space, spaces.Discrete):
            move = (int(action) - 1) * 0.1
        else:
            move = float(np.clip(np.asarray(action).reshape(-1)[0], -1, 1)) * 0.1
        self._pos = float(np.clip(self._pos + move, -1.0, 1.0))
        self._t += 1
        reward = -abs(self._goal - self._pos)
        terminated = abs(self._goal - self._pos) < 0.05
        truncated = self._t >= self.max_steps
        return self._obs(), reward, terminated, truncated, {}
