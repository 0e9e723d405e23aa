"""maritime_env: a multi-UAV maritime search simulator in which detection ambiguity comes from physics.

Public API: :func:`parallel_env` (PettingZoo ParallelEnv), :func:`env` (AEC), :class:`MaritimeSearchConfig`,
:data:`PRESETS`, :data:`OBSERVATION_FORMATS`, :func:`make_vec_env` (SB3 VecEnv, SuperSuit or batched backend),
:class:`BatchedMaritimeVecEnv`; the camera model is :mod:`maritime_env.camera`.
"""

from __future__ import annotations

from typing import Any

from maritime_env.config import PRESETS, MaritimeSearchConfig, make_config
from maritime_env.core import SimulationCore
from maritime_env.parallel_env import OBSERVATION_FORMATS, MaritimeSearchParallelEnv, parallel_env

__all__ = [
    "OBSERVATION_FORMATS",
    "PRESETS",
    "BatchedMaritimeVecEnv",
    "MaritimeSearchConfig",
    "MaritimeSearchParallelEnv",
    "SimulationCore",
    "env",
    "make_config",
    "make_vec_env",
    "parallel_env",
]


def env(preset: str | MaritimeSearchConfig = "paper", render_mode: str | None = None, observation_format: str = "dict",
        **overrides: Any):
    """The AEC version of :func:`parallel_env` (PettingZoo's ``parallel_to_aec``), with the same arguments."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(preset, render_mode=render_mode, observation_format=observation_format,
                                        **overrides))


def __getattr__(name: str):  # the vec envs import SB3/SuperSuit: load them on first use
    if name in ("make_vec_env", "BatchedMaritimeVecEnv", "SuperSuitVecEnv"):
        from maritime_env import vec_env

        return getattr(vec_env, name)
    raise AttributeError(f"module 'maritime_env' has no attribute {name!r}")
