"""Example third-party encoder: per-cell mean and std of the RGB image (a cheap, weight-free baseline)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.registry import ENCODERS


@ENCODERS.register("colour_stats")
class ColourStats(Encoder):
    """Mean and std of each colour channel over a ``grid × grid`` partition of the image."""

    input_key = "rgb"

    def __init__(self, grid: int = 4) -> None:
        super().__init__()
        if grid < 1:
            raise ValueError(f"colour_stats: grid must be ≥ 1, got {grid}")
        self.grid = grid
        self.out_dim = 2 * 3 * grid * grid
        self.pretrained_loaded = False
        self.register_buffer("_dummy", torch.zeros(()), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        x = x.float() / 255.0
        mean = nn.functional.adaptive_avg_pool2d(x, self.grid)
        sq = nn.functional.adaptive_avg_pool2d(x * x, self.grid)
        std = (sq - mean * mean).clamp_min(0).sqrt()
        return torch.cat([mean.flatten(1), std.flatten(1)], dim=1)
