"""Small 2-D CNN depth encoder; a validity mask keeps invalid (0 m) pixels from looking like near ones."""

from __future__ import annotations

import itertools

import torch
from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.models.weights import FreezableMixin, set_frozen
from forcevision.registry import ENCODERS

__all__ = ["DepthCNNEncoder", "depth_to_input"]


def depth_to_input(depth: Tensor) -> Tensor:
    """``[N, 1, h, w]`` metres (0 = invalid) → ``[N, 2, h, w]``: (depth − valid median) · mask, mask.

    Depth relative to each frame's median over valid pixels makes the features independent of the
    camera distance; invalid pixels read 0 (= the median) in channel 0 and are flagged in channel 1.
    A frame with no valid pixel becomes all zeros.
    """
    if depth.ndim != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth_cnn: expected depth [N, 1, h, w], got shape {tuple(depth.shape)}")
    depth = depth.float()
    valid = torch.isfinite(depth) & (depth > 0)
    flat = torch.where(valid, depth, torch.full_like(depth, float("nan"))).flatten(1)
    median = torch.nanmedian(flat, dim=1).values.nan_to_num(0.0).view(-1, 1, 1, 1)
    mask = valid.to(depth.dtype)
    rel = torch.where(valid, depth - median, torch.zeros_like(depth))
    return torch.cat([rel, mask], dim=1)


#: depth_cnn inputs: per-frame relative depth, or depth − the recording's rest depth (data/deformation.py)
DEPTH_INPUTS = ("depth", "deformation")
#: deformation is scaled from metres so that a centimetre of displacement reads 1
DEFORMATION_SCALE = 100.0


@ENCODERS.register("depth_cnn")
class DepthCNNEncoder(FreezableMixin, Encoder):
    """Four stride-2 conv blocks (width·1, 2, 4, 8 channels; BN, ReLU), global pool, Linear.

    ``input: depth`` reads each frame's depth relative to its own median (camera-distance free);
    ``input: deformation`` reads depth minus the recording's rest depth (the dimple and the tools, with the
    scene's shape removed), in centimetres. ``pool: avg | max`` (max keeps a small local dimple from being
    averaged away over the frame).
    """

    input_key = "depth"

    def __init__(
        self,
        out_dim: int = 256,
        width: int = 32,
        freeze: bool = False,
        input: str = "depth",  # noqa: A002 - the config key users write
        pool: str = "avg",
    ) -> None:
        super().__init__()
        if input not in DEPTH_INPUTS:
            raise ValueError(f"depth_cnn: unknown input '{input}'; valid: {', '.join(DEPTH_INPUTS)}")
        if pool not in ("avg", "max"):
            raise ValueError(f"depth_cnn: unknown pool '{pool}'; valid: avg, max")
        self.input_key = input  # type: ignore[misc]  # the instance reads the modality it was built for
        self.out_dim = int(out_dim)
        chans = [2, width, 2 * width, 4 * width, 8 * width]
        layers: list[nn.Module] = []
        for cin, cout in itertools.pairwise(chans):
            layers += [
                nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(cout),
                nn.ReLU(inplace=True),
            ]
        pooling = nn.AdaptiveAvgPool2d(1) if pool == "avg" else nn.AdaptiveMaxPool2d(1)
        self.body = nn.Sequential(*layers, pooling, nn.Flatten())
        self.head = nn.Linear(chans[-1], self.out_dim)
        set_frozen(self, freeze)

    def forward(self, x: Tensor) -> Tensor:
        if self.input_key == "deformation":
            if x.ndim != 4 or x.shape[1] != 2:
                raise ValueError(f"depth_cnn: expected deformation [N, 2, h, w], got shape {tuple(x.shape)}")
            x = torch.cat([x[:, :1].float() * DEFORMATION_SCALE, x[:, 1:].float()], dim=1)
            return self.head(self.body(x))
        return self.head(self.body(depth_to_input(x)))
