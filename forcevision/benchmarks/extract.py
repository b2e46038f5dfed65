"""Encode once per frame against once per window (the reference code's way), same composition, same outputs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from forcevision.benchmarks.inputs import LITE_POINTNET_CAUSAL, decode, untrained_module
from forcevision.benchmarks.machine import budgeted_ms

__all__ = ["extract_speedup"]


def extract_speedup(
    frames: Sequence[Mapping[str, str]], recording: Any, window: int = 15, budget_s: float | None = None
) -> dict[str, Any]:
    """Encode once per frame then run the head on every window, against the reference code's way of
    encoding each window's frames anew (each frame ``window`` times); same composition, same outputs.
    Each way runs once to warm up, then once timed, unless the warm-up alone took ``budget_s``
    (:func:`~forcevision.benchmarks.machine.budgeted_ms`: it is then the measurement)."""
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

    forces: dict[str, torch.Tensor] = {}
    timings = {
        way: budgeted_ms(lambda way=way, fn=fn: forces.__setitem__(way, fn()), 1, budget_s)
        for way, fn in (("frame", once_per_frame), ("window", once_per_window))
    }
    t_frame, t_window = timings["frame"].ms, timings["window"].ms
    return {
        "speedup": t_window / t_frame,
        "once_per_frame_s": t_frame / 1e3,
        "once_per_window_s": t_window / 1e3,
        "max_abs_diff_n": float((forces["frame"] - forces["window"]).abs().max()),
        "frames": len(decoded),
        "windows": n_windows,
        "runs": {way: timing.record() for way, timing in timings.items()},
    }
