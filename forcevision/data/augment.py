"""Training-time image augmentation that keeps the geometry the force depends on: colour jitter and small shifts.

Fine-tuning an image encoder on a few thousand frames of a few presses learns the frames' colours and
positions as easily as the tissue's deformation. :class:`ImageAugment` varies what a force does not depend on,
per training sample: brightness, contrast (about mid-grey) and saturation (about each pixel's luminance) by a
random factor each, and a shift of the whole image by a few pixels (edges replicated), as a camera that moved
slightly would see it. Scale, rotation and crops are left out: they change the image size of the tool and of
the dent, which is what the force is read from. An ``rgb_change`` input (the frame, then its recording's rest
image: ``[N, 6, H, W]``) gets one jitter and one shift for both halves, so wherever the frame equals its rest
image it still does. Depth and point clouds are never augmented here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

__all__ = ["ImageAugment"]

#: ITU-R BT.601 luma weights (what saturation pivots about)
_LUMA = (0.299, 0.587, 0.114)
_MID_GREY = 127.5


@dataclass(frozen=True)
class ImageAugment:
    """Per-sample colour jitter (each factor uniform in ``[1 − a, 1 + a]``) and an integer shift of at most
    ``shift_px`` pixels in x and y, on uint8 images ``[N, 3k, H, W]`` (k groups of RGB: a frame, or a frame and
    its rest image), returned as uint8 of the same shape. All zero: the identity."""

    brightness: float = 0.0
    contrast: float = 0.0
    saturation: float = 0.0
    shift_px: int = 0

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation"):
            value = float(getattr(self, name))
            if not 0.0 <= value < 1.0:
                raise ValueError(f"augment.{name}: a fraction in [0, 1) (factors 1 ± it), got {value}")
        if int(self.shift_px) < 0:
            raise ValueError(f"augment.shift_px: pixels ≥ 0, got {self.shift_px}")

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | None, key: str = "finetune.augment") -> ImageAugment:
        """From a config mapping (``brightness``, ``contrast``, ``saturation``, ``shift_px``); None: identity.
        An unknown key is an error naming ``key``."""
        values = dict(cfg or {})
        unknown = sorted(set(values) - {"brightness", "contrast", "saturation", "shift_px"})
        if unknown:
            raise ValueError(
                f"{key}.{unknown[0]}: unknown key; valid: brightness, contrast, saturation, shift_px"
            )
        try:
            return cls(**{k: (int(v) if k == "shift_px" else float(v)) for k, v in values.items()})
        except ValueError as exc:
            raise ValueError(str(exc).replace("augment.", f"{key}.", 1)) from None

    @property
    def enabled(self) -> bool:
        """Whether this changes anything."""
        return bool(self.brightness or self.contrast or self.saturation or self.shift_px)

    def __call__(self, images: Tensor, generator: torch.Generator | None = None) -> Tensor:
        if images.ndim != 4 or images.shape[1] % 3 or images.dtype != torch.uint8:
            raise ValueError(
                f"augment: expected uint8 images [N, 3k, H, W], got {images.dtype} {tuple(images.shape)}"
            )
        if not self.enabled:
            return images
        n, c, h, w = images.shape
        x = images.float().view(n, c // 3, 3, h, w)

        def factor(amount: float) -> Tensor:
            u = torch.rand(n, 1, 1, 1, 1, generator=generator, device=images.device)
            return 1.0 + float(amount) * (2.0 * u - 1.0)

        x = x * factor(self.brightness)
        x = (x - _MID_GREY) * factor(self.contrast) + _MID_GREY
        luma = torch.tensor(_LUMA, device=images.device).view(1, 1, 3, 1, 1)
        grey = (x * luma).sum(dim=2, keepdim=True)
        x = grey + (x - grey) * factor(self.saturation)
        out = x.clamp_(0, 255).round_().to(torch.uint8).view(n, c, h, w)
        return self._shifted(out, generator) if self.shift_px else out

    def _shifted(self, images: Tensor, generator: torch.Generator | None) -> Tensor:
        """Each image moved by its own (dx, dy) in ``[−shift_px, shift_px]``, edges replicated."""
        n, _, h, w = images.shape
        s = int(self.shift_px)
        offsets = torch.randint(-s, s + 1, (n, 2), generator=generator, device=images.device)
        padded = torch.nn.functional.pad(images.float(), (s, s, s, s), mode="replicate").to(images.dtype)
        rows = []
        for i, (dx, dy) in enumerate(offsets.tolist()):
            rows.append(padded[i, :, s - dy : s - dy + h, s - dx : s - dx + w])
        return torch.stack(rows)
