"""The three component contracts: per-frame encoders, fusion ops and temporal heads.

Shapes: an encoder maps one modality of N frames ``[N, ...] → [N, out_dim]``; a fusion op maps
``{slot: [B, T, D_m]} → [B, T, out_dim]``; a temporal head maps ``[B, receptive_field, in_dim] → [B]``
and declares how many future frames (``lookahead``) its window needs.

Modality tensors as the data layer delivers them:
- ``rgb``: uint8 ``[N, 3, H, W]`` in RGB order (encoders do their own scaling / normalisation);
- ``rgb_change``: uint8 ``[N, 6, H, W]``: the frame, then the recording's rest image (per-pixel median);
- ``depth``: float32 ``[N, 1, h, w]`` in metres, 0 where invalid;
- ``deformation``: float32 ``[N, 2, h, w]``: depth − the recording's rest depth (metres), validity mask;
- ``indentation``: float32 ``[N, tools]``: rest-surface height around each tool tip − the tip height (m);
- ``points``: float32 ``[N, P, 3]``, normalised to the unit sphere;
- ``state``: float32 ``[N, S]`` robot state.
"""

from __future__ import annotations

from torch import Tensor, nn

MODALITIES = ("rgb", "rgb_change", "depth", "deformation", "indentation", "points", "state")


class Encoder(nn.Module):
    """A per-frame encoder of one modality."""

    input_key: str = "rgb"
    out_dim: int
    #: whether pretrained weights were actually loaded (recorded in metrics.json)
    pretrained_loaded: bool = False

    def forward(self, x: Tensor) -> Tensor:  # pragma: no cover - interface
        raise NotImplementedError


class Fusion(nn.Module):
    """Combines per-modality feature sequences into one sequence."""

    out_dim: int

    def forward(self, features: dict[str, Tensor]) -> Tensor:  # pragma: no cover - interface
        raise NotImplementedError


class TemporalHead(nn.Module):
    """Maps a window of fused features to the force of its target frame.

    Optional sequence contract: a head may define ``forward_sequence(fused: [B, L, in_dim]) →
    [B, L − receptive_field + 1]`` that predicts every target of a long sequence at once (column ``j`` is
    frame ``j + lookbehind``), equal to ``forward`` on each of its windows in eval mode. It lets offline
    prediction share work between overlapping windows (the TCN runs its convolutions once over the
    sequence). Heads without one are run on every window (``ForceEstimator.forward_sequence`` unfolds).
    """

    receptive_field: int
    lookahead: int

    @property
    def lookbehind(self) -> int:
        """Past frames the window needs before the target frame."""
        return self.receptive_field - 1 - self.lookahead

    def forward(self, x: Tensor) -> Tensor:  # pragma: no cover - interface
        raise NotImplementedError
