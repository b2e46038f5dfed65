"""Encode once per frame against once per window (the reference code's way), same composition, same outputs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from forcevision.benchmarks.inputs import LITE_POINTNET_CAUSAL, decode, untrained_module
from forcevision.benchmarks.machine import median_ms

__all__ = ["extract_speedup"]


def extract_speedup(
    frames: Sequence[Mapping[str, str]], recording: Any, window: int = 15
) -> dict[str, float]:
    """Encode once per frame then run the head on every window, against the reference code's way of
    encoding each window's frames anew (each frame ``window`` times); same composition, same outputs."""
    from forcevision.inference.backends import TorchBackend, frame_to_inputs

    model = {**LITE_POINTNET_CAUSAL, "temporal": {"name": "tcn", "window": window}}
    backend = TorchBackend(untrained_module(model))
    points = backend.points
    decoded = [decode(f) for f in frames]
    keys = set(backend.slots.values())

    def inputs(i: int) -> dict[str, torch.Tensor]:
        return frame_to_inputs(decoded[i], points, None, keys, intrinsics=recording.intrinsics)

    per_frame_inputs = [inputs(i) for i in range(len(decoded))]

    def stack(idx: Sequence[int]) -> dict[str, torch.Tensor]:
        return {
            slot: backend.encode(slot, torch.cat([per_frame_inputs[i][key] for i in idx]))
            for slot, key in backend.slots.items()
        }

    n_windows = len(decoded) - window + 1

    def once_per_frame() -> torch.Tensor:
        feats: dict[str, list[torch.Tensor]] = {}
        for start in range(0, len(decoded), 8):
            part = stack(range(start, min(start + 8, len(decoded))))
            for slot, f in part.items():
                feats.setdefault(slot, []).append(f)
        seq = {slot: torch.cat(f)[None] for slot, f in feats.items()}
        return backend.sequence(seq)

    def once_per_window() -> torch.Tensor:
        out = []
        for start in range(n_windows):
            feats = stack(range(start, start + window))
            out.append(backend.head({slot: f[None] for slot, f in feats.items()}))
        return torch.cat(out)

    fast = once_per_frame()
    t_frame = median_ms(once_per_frame, 1, warmup=0)
    slow = once_per_window()
    t_window = median_ms(once_per_window, 1, warmup=0)
    return {
        "speedup": t_window / t_frame,
        "once_per_frame_s": t_frame / 1e3,
        "once_per_window_s": t_window / 1e3,
        "max_abs_diff_n": float((fast - slow).abs().max()),
        "frames": len(decoded),
        "windows": n_windows,
    }
