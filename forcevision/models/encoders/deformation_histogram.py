"""Deformation histogram: the distribution of depth − rest depth over the frame, wherever the press is.

A learned encoder of the deformation map must find the dimple before it can measure it, and on a few
thousand training frames it learns *where* the training presses were instead (docs/results.md). This
encoder has no parameters and no notion of place: it reports which share of the valid pixels moved by how
much along the view ray. Tissue pushed in fills the positive bins (for a Winkler-like bed, force grows with
the displaced volume, Σ share × displacement), instruments in front of the rest surface fill the negative
ones. Staged training caches it like any frozen encoder.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from forcevision.models.base import Encoder
from forcevision.registry import ENCODERS

__all__ = ["DEFAULT_CENTRES_MM", "DeformationHistogramEncoder", "soft_histogram"]

#: bin centres in millimetres of displacement: fine near the dimple depths, coarse for instruments
DEFAULT_CENTRES_MM = (-20.0, -10.0, -5.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 10.0)


def soft_histogram(values: Tensor, valid: Tensor, centres: Tensor) -> Tensor:
    """``[N, P]`` values and validity → ``[N, K]`` share of each frame's valid values per bin.

    Linear (triangular) binning between neighbouring ``centres`` (ascending): a value between two centres
    splits its unit weight between them by distance, values beyond the ends count in the end bins. Each row
    sums to 1 (0 for a frame without a valid value). Differentiable in ``values``; element-wise ops and a sum
    only, so it exports to ONNX.
    """
    v = values.clamp(centres[0], centres[-1])
    mask = valid.to(v.dtype)
    k = centres.shape[0]
    columns = []
    for i in range(k):  # one [N, P] pass per bin: memory stays at the frame's size, whatever the resolution
        offset = v - centres[i]
        rising = 1.0 + offset / (centres[i] - centres[i - 1]) if i > 0 else torch.ones_like(v)
        falling = 1.0 - offset / (centres[i + 1] - centres[i]) if i < k - 1 else torch.ones_like(v)
        weight = torch.where(offset < 0, rising, falling).clamp(0.0, 1.0)
        columns.append((weight * mask).sum(dim=1))
    return torch.stack(columns, dim=1) / mask.sum(dim=1, keepdim=True).clamp_min(1.0)


@ENCODERS.register("deformation_histogram")
class DeformationHistogramEncoder(Encoder):
    """``[N, 2, h, w]`` deformation (m) and validity → ``[N, K]`` share of valid pixels per displacement bin.

    ``centres_mm``: ascending bin centres in millimetres (default :data:`DEFAULT_CENTRES_MM`). Reads the
    data module's ``deformation`` input (depth − the recording's rest depth, fitted on training frames
    without labels: data/deformation.py).
    """

    input_key = "deformation"

    def __init__(self, centres_mm: Sequence[float] = DEFAULT_CENTRES_MM) -> None:
        super().__init__()
        centres = torch.as_tensor([float(c) for c in centres_mm], dtype=torch.float32)
        if centres.numel() < 2 or not bool((centres[1:] > centres[:-1]).all()):
            raise ValueError(
                f"deformation_histogram: 'centres_mm' must be at least 2 strictly ascending values, got "
                f"{list(centres_mm)}"
            )
        self.register_buffer("centres", centres / 1000.0)  # metres, like the input
        self.out_dim = int(centres.numel())

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != 2:
            raise ValueError(
                f"deformation_histogram: expected deformation [N, 2, h, w], got shape {tuple(x.shape)}"
            )
        values = x[:, 0].flatten(1).float()
        valid = x[:, 1].flatten(1) > 0.5
        return soft_histogram(values, valid, self.centres)
