"""LSTM temporal head over a centred (or causal, past-only) window of fused features."""

from __future__ import annotations

from torch import Tensor, nn

from forcevision.models.temporal.windowed import WindowedHead, centred_lookahead, check_positive
from forcevision.registry import TEMPORAL_HEADS

__all__ = ["LSTMHead"]


@TEMPORAL_HEADS.register("lstm")
class LSTMHead(WindowedHead):
    """Optional per-frame projection, a stacked LSTM over the window, and a linear read-out.

    Windows: ``causal=False`` centres the window on the target (lookahead ``window // 2``, window
    odd); ``causal=True`` uses the ``window`` past frames ending at the target (lookahead 0).

    ``linear_skip`` (default true) adds a linear read-out of the target frame's features: the LSTM's own
    outputs are bounded by tanh, so without it the prediction saturates and cannot reach forces beyond
    the training range.

    Read-out: a unidirectional LSTM predicts from its *last* step's output, which has seen the whole
    window (for a causal window the last step is the target itself). A bidirectional LSTM predicts
    from its output at the target frame's position (index ``window − 1 − lookahead``), where the
    forward direction has seen frames up to the target and the backward one frames from it, so
    together they cover the window.

    Sequence mode: the LSTM's state starts afresh at the first frame of every window, so one recurrent
    pass over a long sequence would not give the per-window outputs (its state would carry the whole
    past). ``forward_sequence`` therefore keeps :class:`WindowedHead`'s fallback, which unfolds the
    sequence into windows and runs each (one window's cost per target).
    """

    def __init__(
        self,
        in_dim: int,
        window: int = 15,
        hidden: int = 256,
        layers: int = 2,
        proj_dim: int | None = 256,
        bidirectional: bool = False,
        causal: bool = False,
        dropout: float = 0.0,
        linear_skip: bool = True,
    ) -> None:
        super().__init__()
        head = "lstm"
        self.in_dim = check_positive("in_dim", in_dim, head)
        check_positive("window", window, head)
        check_positive("hidden", hidden, head)
        check_positive("layers", layers, head)
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"{head}: 'dropout' must be in [0, 1), got {dropout}")
        self.causal = bool(causal)
        self.bidirectional = bool(bidirectional)
        self.receptive_field = window
        self.lookahead = 0 if self.causal else centred_lookahead(window, head)
        if proj_dim is None:
            self.proj: nn.Module = nn.Identity()
            lstm_in = in_dim
        else:
            self.proj = nn.Linear(in_dim, check_positive("proj_dim", proj_dim, head))
            lstm_in = proj_dim
        self.lstm = nn.LSTM(
            lstm_in,
            hidden,
            num_layers=layers,
            batch_first=True,
            bidirectional=self.bidirectional,
            dropout=dropout if layers > 1 else 0.0,
        )
        self.drop = nn.Dropout(dropout)
        self.out = nn.Linear(hidden * (2 if self.bidirectional else 1), 1)
        #: index of the window step whose output feeds the read-out
        self.readout_index = window - 1 - self.lookahead if self.bidirectional else window - 1
        # the LSTM's outputs are bounded (tanh), so its read-out saturates; a linear path from the target
        # frame's features lets the prediction grow beyond the training range (large presses)
        self.skip = nn.Linear(in_dim, 1, bias=False) if linear_skip else None
        if self.skip is not None:
            nn.init.zeros_(self.skip.weight)

    def _forward_window(self, x: Tensor) -> Tensor:
        h, _ = self.lstm(self.proj(x))  # [B, T, H·dirs]
        out = self.out(self.drop(h[:, self.readout_index])).squeeze(-1)
        if self.skip is not None:
            out = out + self.skip(x[:, self.readout_index_target]).squeeze(-1)
        return out

    @property
    def readout_index_target(self) -> int:
        """Index of the target frame in the window."""
        return self.receptive_field - 1 - self.lookahead
