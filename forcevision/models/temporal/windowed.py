"""Shared pieces of the built-in temporal heads: window validation, unfold-based clip and sequence modes."""

from __future__ import annotations

from torch import Tensor

from forcevision.models.base import TemporalHead

__all__ = ["WindowedHead", "centred_lookahead", "check_positive"]


def check_positive(name: str, value: int, head: str) -> int:
    """Return ``value`` if it is a positive int, else raise naming the head and key."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{head}: '{name}' must be a positive integer, got {value!r}")
    return value


def centred_lookahead(window: int, head: str) -> int:
    """Lookahead of a window centred on its target frame; the window must be odd."""
    check_positive("window", window, head)
    if window % 2 == 0:
        raise ValueError(
            f"{head}: window={window} is even, but a centred window needs an odd length so that the "
            f"target frame sits in the middle (e.g. {window - 1} or {window + 1})"
        )
    return window // 2


class WindowedHead(TemporalHead):
    """A temporal head over a fixed window of ``receptive_field`` frames.

    Subclasses implement ``_forward_window([B, receptive_field, D]) -> [B]``; this class checks the
    input shape in ``forward`` and provides ``forward_clip``, which predicts every valid target of a
    longer clip by unfolding it into windows and reusing ``forward`` (so both paths agree), and
    ``forward_sequence`` (the optional sequence contract of :class:`TemporalHead`), by default the same
    unfolding. A head that can do better (one pass over the whole sequence, as the TCN's convolutions
    and the single-frame MLP) overrides ``forward_sequence``.
    """

    in_dim: int

    def _forward_window(self, x: Tensor) -> Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def _check_input(self, x: Tensor) -> None:
        name = type(self).__name__
        if x.dim() != 3:
            raise ValueError(f"{name}: expected input [B, T, D], got shape {tuple(x.shape)}")
        if x.shape[-1] != self.in_dim:
            raise ValueError(f"{name}: expected feature size D={self.in_dim}, got {x.shape[-1]}")

    def forward(self, x: Tensor) -> Tensor:
        """``[B, receptive_field, in_dim] → [B]``: the force of each window's target frame."""
        self._check_input(x)
        if x.shape[1] != self.receptive_field:
            raise ValueError(
                f"{type(self).__name__}: expected a window of T={self.receptive_field} frames, got "
                f"T={x.shape[1]} (input shape {tuple(x.shape)}); use forward_clip for longer clips"
            )
        return self._forward_window(x)

    def forward_clip(self, x: Tensor) -> Tensor:
        """``[B, L, in_dim] → [B, L − receptive_field + 1]``: every valid target of each clip.

        Output column ``j`` is the prediction for frame ``j + lookbehind`` of the clip.
        """
        self._check_input(x)
        b, length, d = x.shape
        w = self.receptive_field
        if length < w:
            raise ValueError(
                f"{type(self).__name__}: a clip needs at least {w} frames (the receptive field), got {length}"
            )
        n = length - w + 1
        windows = x.unfold(1, w, 1)  # [B, n, D, w]
        windows = windows.permute(0, 1, 3, 2).reshape(b * n, w, d)
        return self.forward(windows).reshape(b, n)

    def forward_sequence(self, x: Tensor) -> Tensor:
        """``[B, L, in_dim] → [B, L − receptive_field + 1]``: every target of a long sequence at once.

        Column ``j`` is frame ``j + lookbehind``. This default unfolds the sequence into windows (as
        ``forward_clip``), so it costs one window's forward per target; heads override it with a pass that
        shares work between overlapping windows where that gives the same outputs.
        """
        return self.forward_clip(x)

    def _check_sequence(self, x: Tensor) -> None:
        """Shape checks of ``forward_sequence``: ``[B, L, in_dim]`` with L at least the receptive field."""
        self._check_input(x)
        if x.shape[1] < self.receptive_field:
            raise ValueError(
                f"{type(self).__name__}: a sequence needs at least {self.receptive_field} frames (the "
                f"receptive field), got {x.shape[1]}"
            )
