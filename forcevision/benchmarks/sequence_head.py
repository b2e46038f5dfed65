"""The TCN's fully convolutional ``forward_sequence`` against its per-window forward on one long sequence."""

from __future__ import annotations

import torch

from forcevision.benchmarks.machine import median_ms

__all__ = ["sequence_head_speed"]


def sequence_head_speed(frames: int = 1000, in_dim: int = 1792, repeats: int = 5) -> dict[str, float]:
    """The TCN's fully convolutional ``forward_sequence`` against its per-window forward on one sequence:
    the speed-up, the largest difference of their outputs, and both times (medians of ``repeats``)."""
    from forcevision.registry import TEMPORAL_HEADS

    torch.manual_seed(0)
    tcn = TEMPORAL_HEADS.build({"name": "tcn"}, config_key="bench.head", in_dim=in_dim).eval()
    x = torch.randn(1, frames, in_dim)
    with torch.inference_mode():
        sequence, windows = tcn.forward_sequence(x), tcn.forward_clip(x)
        sequence_ms = median_ms(lambda: tcn.forward_sequence(x), repeats)
        windows_ms = median_ms(lambda: tcn.forward_clip(x), repeats)
    return {
        "speedup": windows_ms / sequence_ms,
        "max_abs_diff": float((sequence - windows).abs().max()),
        "sequence_ms": sequence_ms,
        "windows_ms": windows_ms,
        "frames": frames,
        "in_dim": in_dim,
    }
