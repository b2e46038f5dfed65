"""Attention fusion: a small transformer encoder over the modality tokens of each frame."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from forcevision.models.base import Fusion
from forcevision.models.fusion.concat import check_features, check_in_dims
from forcevision.registry import FUSIONS

__all__ = ["AttentionFusion"]


@FUSIONS.register("attention")
class AttentionFusion(Fusion):
    """Per frame: project each slot to ``d_model``, add a learned slot embedding, run
    ``n_layers`` transformer-encoder layers across the M slot tokens, and pool.

    ``pool="mean"`` averages the tokens (out_dim = d_model); ``pool="concat"`` concatenates them in
    ``in_dims`` order (out_dim = M · d_model). Slots are always processed in ``in_dims`` order, so the
    result does not depend on the insertion order of the features dict.
    """

    def __init__(
        self,
        in_dims: dict[str, int],
        d_model: int = 256,
        n_heads: int = 4,
        n_layers: int = 1,
        pool: str = "mean",
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        name = "attention"
        self.in_dims = check_in_dims(in_dims, name)
        for key, value in (("d_model", d_model), ("n_heads", n_heads), ("n_layers", n_layers)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: '{key}' must be a positive integer, got {value!r}")
        if d_model % n_heads:
            raise ValueError(f"{name}: d_model={d_model} must be divisible by n_heads={n_heads}")
        if pool not in ("mean", "concat"):
            raise ValueError(f"{name}: pool must be 'mean' or 'concat', got {pool!r}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"{name}: 'dropout' must be in [0, 1), got {dropout}")
        self.pool = pool
        self.d_model = d_model
        m = len(self.in_dims)
        self.out_dim = d_model if pool == "mean" else m * d_model
        self.proj = nn.ModuleDict({slot: nn.Linear(dim, d_model) for slot, dim in self.in_dims.items()})
        self.slot_embedding = nn.Parameter(torch.randn(m, d_model) * 0.02)
        layer = nn.TransformerEncoderLayer(
            d_model, n_heads, dim_feedforward=4 * d_model, dropout=dropout, batch_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, num_layers=n_layers, enable_nested_tensor=False)

    def forward(self, features: dict[str, Tensor]) -> Tensor:
        """``{slot: [B, T, D_slot]} → [B, T, out_dim]``."""
        xs = check_features(features, self.in_dims, "attention")
        b, t = xs[0].shape[:2]
        tokens = torch.stack([self.proj[s](x) for s, x in zip(self.in_dims, xs, strict=True)], dim=2)
        tokens = tokens + self.slot_embedding  # [B, T, M, d]
        h = self.encoder(tokens.reshape(b * t, len(xs), self.d_model))  # [B·T, M, d]
        h = h.mean(dim=1) if self.pool == "mean" else h.reshape(b * t, -1)
        return h.reshape(b, t, self.out_dim)
