"""Temporal convolutional head: the reference RPC-TCN of Gao et al. 2018 over a centred (or causal) window."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn
from torch.nn import functional as F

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
    The receptive field is the whole window: centred on the target frame (``causal: false``, the
    reference; lookahead ``window // 2``, window odd), or the ``window`` frames ending at the target
    (``causal: true``: lookbehind ``window − 1``, lookahead 0, so a live stream waits for no future frame).

    Sequence mode (``forward_sequence``, eval mode) runs the same layers once over a whole sequence:
    the projection is per frame, the valid convolutions slide over the sequence, and the flatten + the
    two linear layers are one Conv1d with kernel ``T'`` (the last conv length), see ``_readout_kernel``.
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
        causal: bool = False,
    ) -> None:
        super().__init__()
        head = "tcn"
        self.in_dim = check_positive("in_dim", in_dim, head)
        if not isinstance(causal, bool):
            raise ValueError(f"{head}: 'causal' must be true or false, got {causal!r}")
        self.causal = causal
        check_positive("window", window, head)
        self.lookahead = 0 if causal else centred_lookahead(window, head)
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

    def forward_sequence(self, x: Tensor) -> Tensor:
        """``[B, L, in_dim] → [B, L − window + 1]`` in one convolutional pass (eval mode).

        Equal to the per-window forward of every window of the sequence, at a fraction of its cost: each
        frame is projected once and each convolution output is shared by the windows that overlap it.
        Column ``j`` is frame ``j + lookbehind``. In training mode BatchNorm normalises with the batch's
        statistics, which differ between a batch of windows and a sequence, so training mode falls back
        to the windows (``forward_clip``) and keeps the per-window semantics.
        """
        self._check_sequence(x)
        if self.training:
            return self.forward_clip(x)
        h = self.convs(self.proj(x).transpose(1, 2))  # [B, C, L − sum(k − 1)]; BatchNorm is per channel
        weight, bias = self._readout_kernel()
        return F.conv1d(h, weight, bias).squeeze(1)

    def _readout_kernel(self) -> tuple[Tensor, Tensor]:
        """The flatten + two linear layers as one Conv1d(C → 1, kernel T'): its weight [1, C, T'] and bias.

        Flatten orders ``[C, T']`` channel-major (index ``c·T' + t``), so the first Linear's weight
        ``[hidden, C·T']`` is a Conv1d weight ``[hidden, C, T']`` over the conv output, and the read-out
        Linear a 1×1 conv after it. Nothing but dropout (identity in eval mode) lies between the two
        linear layers, so they compose exactly into one kernel ``W₂·W₁`` with bias ``W₂·b₁ + b₂``
        (folded in float64): per target ``C·T'`` multiply-adds instead of ``hidden·(C·T' + 1)``.
        """
        flat, out = self.fc[2], self.fc[4]  # Flatten, Dropout, Linear, Dropout, Linear
        w1, w2 = flat.weight.double(), out.weight.double()
        weight = (w2 @ w1).view(1, self.convs_out_channels, self.conv_lengths[-1])
        bias = w2 @ flat.bias.double() + out.bias.double()
        return weight.to(flat.weight.dtype), bias.to(flat.weight.dtype)

    @property
    def convs_out_channels(self) -> int:
        """Channels of the last convolution (the ``C`` of the flattened ``[C, T']``)."""
        return int(self.fc[2].in_features // self.conv_lengths[-1])
