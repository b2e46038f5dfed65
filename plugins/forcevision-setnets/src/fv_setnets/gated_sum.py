"""Gated-sum fusion: each frame's modality features, projected to one width and mixed by learned gates.

Concatenation grows with every modality and weighs them equally; a gated sum keeps one width and lets
the model lean on the modality that is informative for the frame at hand (say, points while the tool
presses, robot state while it moves in air).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from forcevision.models.base import Fusion
from forcevision.models.fusion.concat import check_features, check_in_dims
from forcevision.registry import FUSIONS

__all__ = ["GatedSum"]


@FUSIONS.register("gated_sum")
class GatedSum(Fusion):
    """``{slot: [B, T, D_slot]} → [B, T, d_model]``: ``Σ_m g_m ⊙ W_m x_m`` with per-channel gates.

    Gates come from a linear layer over the concatenated slot features, softmax-normalised across the
    M slots for each channel (so they sum to one); with one slot the gate is 1 and this is a linear
    projection. Slots are processed in ``in_dims`` order (the features dict's order does not matter).
    """

    def __init__(self, in_dims: dict[str, int], d_model: int = 256) -> None:
        super().__init__()
        name = "gated_sum"
        self.in_dims = check_in_dims(in_dims, name)
        if isinstance(d_model, bool) or not isinstance(d_model, int) or d_model < 1:
            raise ValueError(f"{name}: 'd_model' must be a positive integer, got {d_model!r}")
        self.d_model = d_model
        self.out_dim = d_model
        self.proj = nn.ModuleDict({slot: nn.Linear(dim, d_model) for slot, dim in self.in_dims.items()})
        self.gate = nn.Linear(sum(self.in_dims.values()), len(self.in_dims) * d_model)

    def gates(self, features: dict[str, Tensor]) -> Tensor:
        """The mixing weights ``[B, T, M, d_model]`` (softmax over the M slots)."""
        xs = check_features(features, self.in_dims, "gated_sum")
        b, t = xs[0].shape[:2]
        logits = self.gate(torch.cat(xs, dim=-1)).view(b, t, len(xs), self.d_model)
        return logits.softmax(dim=2)

    def forward(self, features: dict[str, Tensor]) -> Tensor:
        """``{slot: [B, T, D_slot]} → [B, T, d_model]``."""
        xs = check_features(features, self.in_dims, "gated_sum")
        projected = torch.stack([self.proj[s](x) for s, x in zip(self.in_dims, xs, strict=True)], dim=2)
        return (self.gates(features) * projected).sum(dim=2)
