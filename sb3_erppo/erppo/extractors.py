"""Features extractors for Dict observations with small grid keys, such as the simulator's belief map.

SB3's ``CombinedExtractor`` sends image keys through ``NatureCNN``, which needs at least 36 × 36 pixels of uint8,
and flattens every other key. A belief map crop of 9 × 9 cells in float32 is neither: :class:`MapExtractor` gives
each 3-D ``Box`` key (channels, height, width) of float values a small CNN of its own, and flattens every other key,
in the space's key order, as ``CombinedExtractor`` does. With no 3-D key it is exactly ``CombinedExtractor`` on
vector keys (no parameters, the same concatenation), so it is the default extractor of
:class:`~sb3_erppo.erppo.policies.CentralizedCriticPolicy`, where the actor and the critic each build one on the
keys they read.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim, is_image_space
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, NatureCNN
from torch import nn

__all__ = ["GridCNN", "MapExtractor"]


class GridCNN(nn.Module):
    """A small CNN for a (C, H, W) float grid of a few cells per side: 3 × 3 convolutions at stride 2 with padding
    1 (overlapping windows that halve the grid), each with ReLU, then a linear layer to ``features_dim`` with ReLU.

    The default, one convolution of 16 channels, keeps training on a 2-core CPU at the packaged YAML's rate; a
    second convolution costs about 1.3 times as much per sample (``benchmarks/belief_throughput.py`` times both).

    :param space: the key's ``Box`` of shape (C, H, W)
    :param channels: output channels of each convolution (at least one)
    :param features_dim: the output size
    """

    def __init__(self, space: spaces.Box, channels: Sequence[int] = (16,), features_dim: int = 64) -> None:
        super().__init__()
        if len(space.shape) != 3:
            raise ValueError(f"GridCNN needs a (channels, height, width) Box, got shape {space.shape}")
        channels = tuple(int(c) for c in channels)
        if not channels or any(c < 1 for c in channels):
            raise ValueError(f"channels={channels!r}: allowed a non-empty sequence of integers >= 1")
        if isinstance(features_dim, bool) or not isinstance(features_dim, int) or features_dim < 1:
            raise ValueError(f"features_dim={features_dim!r}: allowed an integer >= 1")
        layers: list[nn.Module] = []
        previous = space.shape[0]
        for c in channels:
            layers += [nn.Conv2d(previous, c, kernel_size=3, stride=2, padding=1), nn.ReLU()]
            previous = c
        layers.append(nn.Flatten())
        self.cnn = nn.Sequential(*layers)
        with th.no_grad():
            n_flat = self.cnn(th.zeros((1, *space.shape), dtype=th.float32)).shape[1]
        self.linear = nn.Sequential(nn.Linear(n_flat, features_dim), nn.ReLU())
        self.features_dim = features_dim

    def forward(self, grid: th.Tensor) -> th.Tensor:
        return self.linear(self.cnn(grid))


def _is_grid(space: spaces.Space) -> bool:
    return isinstance(space, spaces.Box) and len(space.shape) == 3 and not is_image_space(space, check_channels=False)


class MapExtractor(BaseFeaturesExtractor):
    """Dict extractor: a :class:`GridCNN` per 3-D float ``Box`` key (a map), SB3's ``NatureCNN`` per image key, a
    flatten per other key, concatenated in the space's key order (module docstring).

    :param observation_space: the Dict space (of the keys this extractor reads)
    :param grid_channels: :class:`GridCNN`'s convolution channels
    :param grid_features_dim: output size of each map key's CNN
    :param cnn_output_dim: output size of ``NatureCNN`` for image keys (``CombinedExtractor``'s argument)
    :param normalized_image: ``CombinedExtractor``'s argument, for image keys
    """

    def __init__(self, observation_space: spaces.Dict, grid_channels: Sequence[int] = (16,),
                 grid_features_dim: int = 64, cnn_output_dim: int = 256, normalized_image: bool = False) -> None:
        super().__init__(observation_space, features_dim=1)
        extractors: dict[str, nn.Module] = {}
        total = 0
        for key, subspace in observation_space.spaces.items():
            if _is_grid(subspace):
                extractors[key] = GridCNN(subspace, grid_channels, grid_features_dim)
                total += grid_features_dim
            elif is_image_space(subspace, normalized_image=normalized_image):
                extractors[key] = NatureCNN(subspace, features_dim=cnn_output_dim, normalized_image=normalized_image)
                total += cnn_output_dim
            else:
                extractors[key] = nn.Flatten()
                total += get_flattened_obs_dim(subspace)
        self.extractors = nn.ModuleDict(extractors)
        self._features_dim = total

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return th.cat([extractor(observations[key]) for key, extractor in self.extractors.items()], dim=1)
