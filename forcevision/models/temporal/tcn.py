"""Temporal convolutional head: the reference RPC-TCN of Gao et al. 2018 over a centred window."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from forcevision.models.temporal.windowed import WindowedHead, centred_lookahead, check_positive
from forcevision.registry import TEMPORAL_HEADS

__all__ = ["TCN"]


@TEMPORAL_HEADS.register("tcn")
class TCN(WindowedHead):
    """Per-frame projection, valid 1-D convolutions over the window, flatten, two linear layers.

    With the defaults this is exactly ``src/network/TCNNet.py``: Linear(in_dim → 256) per frame;
    Conv1d(256 → 64, k=7), BN, ReLU; Conv1d(64 → 128, k=3), BN, ReLU; Conv1d(128 → 256, k=3), BN, ReLU
    (lengths 15 → 9 → 7 → 5); flatten 1280; Linear(1280 → 1280) without activation; Linear(1280 → 1).
    ``dropout`` (default 0, as the reference) is applied after the flatten and the hidden layer.
    The receptive field is the whole window, centred on the target frame.
    """

    def __init__(
        self,
        in_dim: int,
        window: int = 15,
        proj_dim: int = 256,
        channels: Sequence[int] = (64, 128, 256),
        kernels: Sequence[int] = (7, 3, 3),
        hidden: int | None = None,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        head = "tcn"
        self.in_dim = check_positive("in_dim", in_dim, head)
        self.lookahead = centred_lookahead(window, head)
        self.receptive_field = window
        check_positive("proj_dim", proj_dim, head)
        channels, kernels = list(channels), list(kernels)
        if not channels or len(channels) != len(kernels):
            raise ValueError(
                f"{head}: 'channels' and 'kernels' must be non-empty lists of equal length, "
                f"got channels={channels} and kernels={kernels}"
            )
        for c in channels:
            check_positive("channels", c, head)
        for k in kernels:
            check_positive("kernels", k, head)
        lengths = [window]
        for k in kernels:
            lengths.append(lengths[-1] - (k - 1))
        if lengths[-1] < 1:
            raise ValueError(
                f"{head}: window={window} is too short for kernels={kernels}: valid convolutions shrink "
                f"it by sum(k - 1) = {sum(k - 1 for k in kernels)}, so the window must be at least "
                f"{sum(k - 1 for k in kernels) + 1} frames (lengths would be {lengths})"
            )
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"{head}: 'dropout' must be in [0, 1), got {dropout}")
        #: sequence length after the input and after each convolution (15, 9, 7, 5 by default)
        self.conv_lengths: list[int] = lengths
        flat = channels[-1] * lengths[-1]
        hidden = flat if hidden is None else check_positive("hidden", hidden, head)
        self.proj = nn.Linear(in_dim, proj_dim)
        layers: list[nn.Module] = []
        c_in = proj_dim
        for c, k in zip(channels, kernels, strict=True):
            layers += [nn.Conv1d(c_in, c, kernel_size=k), nn.BatchNorm1d(c), nn.ReLU(inplace=True)]
            c_in = c
        self.convs = nn.Sequential(*layers)
        self.fc = nn.Sequential(
            nn.Flatten(),
            nn.Dropout(dropout),
            nn.Linear(flat, hidden),
            nn.Dropout(dropout),
            nn.Linear(hidden, 1),
        )

    def _forward_window(self, x: Tensor) -> Tensor:
        h = self.proj(x)  # [B, T, proj]
        h = self.convs(h.transpose(1, 2))  # [B, C, T']
        return self.fc(h).squeeze(-1)
