"""Single-frame head: an MLP on the target frame alone (the no-temporal-context ablation)."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from forcevision.models.temporal.windowed import WindowedHead, check_positive
from forcevision.registry import TEMPORAL_HEADS

__all__ = ["SingleFrame"]


@TEMPORAL_HEADS.register("single_frame")
class SingleFrame(WindowedHead):
    """MLP ``in_dim → hidden… → 1`` with ReLU (and dropout) between layers; receptive field 1."""

    receptive_field = 1
    lookahead = 0

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int] = (256,),
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        head = "single_frame"
        self.in_dim = check_positive("in_dim", in_dim, head)
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"{head}: 'dropout' must be in [0, 1), got {dropout}")
        layers: list[nn.Module] = []
        d = in_dim
        for h in list(hidden):
            layers += [
                nn.Linear(d, check_positive("hidden", h, head)),
                nn.ReLU(inplace=True),
                nn.Dropout(dropout),
            ]
            d = h
        layers.append(nn.Linear(d, 1))
        self.mlp = nn.Sequential(*layers)

    def _forward_window(self, x: Tensor) -> Tensor:
        return self.mlp(x[:, 0]).squeeze(-1)

    def forward_sequence(self, x: Tensor) -> Tensor:
        """``[B, L, in_dim] → [B, L]``: the MLP on every frame (each frame is its own window)."""
        self._check_sequence(x)
        return self.mlp(x).squeeze(-1)
