"""Indentation encoder: each tool's indentation below the rest surface as Hertz-like contact features.

Per tool: δ, max(δ, 0) and max(δ, 0)^1.5 in millimetres (Hertz contact: F ∝ δ^1.5), so even a linear head
extrapolates beyond the training range with the right shape; no parameters, so staged training caches it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from forcevision.data.contact import ANNULUS, SURFACE_BAND
from forcevision.models.base import Encoder
from forcevision.registry import ENCODERS

__all__ = ["IndentationEncoder"]


@ENCODERS.register("indentation")
class IndentationEncoder(Encoder):
    """``[N, tools]`` indentation (m) → ``[N, 3·tools]``: δ, δ₊ and δ₊^1.5 in mm (δ₊ = max(δ, 0))."""

    input_key = "indentation"

    def __init__(self, tools: int = 1) -> None:
        super().__init__()
        if int(tools) < 1:
            raise ValueError(f"indentation: 'tools' must be ≥ 1, got {tools}")
        self.tools = int(tools)
        self.out_dim = 3 * self.tools
        #: how the input was measured (forcevision/data/contact.py), in the feature-cache key: a change of the
        #: ring or of the surface estimate never reuses features computed the old way
        self.input_spec = {"annulus_m": list(ANNULUS), "surface": "densest_band", "band_m": SURFACE_BAND}
        self.register_buffer("_mm", torch.tensor(1000.0), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 2 or x.shape[1] != self.tools:
            raise ValueError(
                f"indentation: expected [N, {self.tools}] (one indentation per tool), got shape {tuple(x.shape)}"
            )
        mm = x.float() * self._mm
        pressed = mm.clamp_min(0.0)
        return torch.cat([mm, pressed, pressed.pow(1.5)], dim=1)
