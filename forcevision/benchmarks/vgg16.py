"""VGG16's feature extraction rate, fp32 against bf16 weights + channels_last, and the flops it does per frame."""

from __future__ import annotations

from typing import Any

import torch

from forcevision.benchmarks.inputs import RPCTCN_VGG16, untrained_module
from forcevision.benchmarks.machine import median_ms

__all__ = ["count_flops", "vgg16_extraction"]


def count_flops(encoder: torch.nn.Module, x: torch.Tensor) -> float:
    """Multiply-add flops (×2) of the convolutions and linear layers of one forward of ``x``."""
    total = [0.0]

    def count(mod: torch.nn.Module, _inp: Any, out: torch.Tensor) -> None:
        if isinstance(mod, torch.nn.Conv2d):
            k = mod.kernel_size[0] * mod.kernel_size[1] * mod.in_channels // mod.groups
            total[0] += 2.0 * out.numel() * k
        elif isinstance(mod, torch.nn.Linear):
            total[0] += 2.0 * out.numel() * mod.in_features

    hooks = [m.register_forward_hook(count) for m in encoder.modules()]
    try:
        with torch.inference_mode():
            encoder(x)
    finally:
        for h in hooks:
            h.remove()
    return total[0]


def vgg16_extraction(batch: int = 8, repeats: int = 3, size: int = 224) -> dict[str, float]:
    """VGG16 (to ReLU(fc6)) feature extraction at ``batch``: fp32, and bf16 weights + channels_last.

    Returns ms per frame for both, GFLOP per frame, the bf16 rate and the relative feature difference.
    """
    from forcevision.inference.backends import TorchBackend

    x = torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8)
    fp32 = TorchBackend(untrained_module(RPCTCN_VGG16))
    flops = count_flops(fp32.estimator.encoders["rgb"], x[:1])
    ref = fp32.encode("rgb", x)
    fp32_ms = median_ms(lambda: fp32.encode("rgb", x), repeats) / batch
    bf16 = TorchBackend(untrained_module(RPCTCN_VGG16), precision={"rgb": "bf16"}, channels_last=True)
    out = bf16.encode("rgb", x)
    bf16_ms = median_ms(lambda: bf16.encode("rgb", x), repeats) / batch
    return {
        "gflop_per_frame": flops / 1e9,
        "fp32_ms_per_frame": fp32_ms,
        "bf16_ms_per_frame": bf16_ms,
        "bf16_gflops": flops / (bf16_ms * 1e-3) / 1e9,
        "bf16_relative_feature_difference": float((out - ref).norm() / ref.norm()),
        "batch": batch,
    }
