"""A small causal transformer head: the force of a frame from it and the frames before it (lookahead 0).

Live streaming waits for no future frame with it, like the causal TCN; attention weighs the past frames
by content instead of by fixed kernel positions.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from forcevision.models.temporal.windowed import WindowedHead, check_positive
from forcevision.registry import TEMPORAL_HEADS

__all__ = ["CausalTransformer", "causal_mask"]


def causal_mask(length: int, device: torch.device | None = None) -> Tensor:
    """Boolean ``[length, length]`` attention mask, True where position i may *not* look (j > i)."""
    return torch.ones(length, length, dtype=torch.bool, device=device).triu(1)


@TEMPORAL_HEADS.register("causal_transformer")
class CausalTransformer(WindowedHead):
    """Per-frame projection to ``d_model`` + a learned position embedding, ``n_layers`` pre-norm
    transformer-encoder layers with a causal mask, and a linear read-out of the last (target) frame.

    The window is the ``window`` frames ending at the target (receptive field ``window``, lookahead 0).
    The causal mask lets each frame attend only to itself and earlier frames, so every intermediate
    state is causal too. ``forward_sequence`` is :class:`WindowedHead`'s unfolding: the position
    embedding is per window, so one masked pass over a long sequence would not equal the windows.
    """

    lookahead = 0

    def __init__(
        self,
        in_dim: int,
        window: int = 15,
        d_model: int = 64,
        n_heads: int = 4,
        n_layers: int = 2,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        head = "causal_transformer"
        self.in_dim = check_positive("in_dim", in_dim, head)
        self.receptive_field = check_positive("window", window, head)
        check_positive("d_model", d_model, head)
        check_positive("n_heads", n_heads, head)
        check_positive("n_layers", n_layers, head)
        if d_model % n_heads:
            raise ValueError(f"{head}: d_model={d_model} must be divisible by n_heads={n_heads}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"{head}: 'dropout' must be in [0, 1), got {dropout}")
        self.proj = nn.Linear(in_dim, d_model)
        self.position = nn.Parameter(torch.randn(window, d_model) * 0.02)
        layer = nn.TransformerEncoderLayer(
            d_model, n_heads, dim_feedforward=4 * d_model, dropout=dropout, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, num_layers=n_layers, enable_nested_tensor=False)
        self.register_buffer("mask", causal_mask(window), persistent=False)
        self.out = nn.Linear(d_model, 1)

    def _forward_window(self, x: Tensor) -> Tensor:
        h = self.proj(x) + self.position  # [B, window, d_model]
        h = self.encoder(h, mask=self.mask, is_causal=True)
        return self.out(h[:, -1]).squeeze(-1)
