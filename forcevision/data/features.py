"""Staged training's feature cache: frozen encoders run once per frame, heads train on the result.

The reference code encoded every frame once per window (15×); here each needed frame is encoded
exactly once and windows index into per-recording feature arrays.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader

from forcevision.data.datasets import FrameDataset
from forcevision.data.frames import PointCloudSpec
from forcevision.data.recording import Recording
from forcevision.models.estimator import ForceEstimator


def resolve_device(device: str) -> torch.device:
    """``auto`` → CUDA when available, else CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


@torch.no_grad()
def extract_features(
    estimator: ForceEstimator,
    recordings: Sequence[Recording],
    frames: dict[int, np.ndarray],
    points: PointCloudSpec,
    batch_size: int = 8,
    device: str = "auto",
    precision: str = "32",
    num_workers: int = 0,
    progress: bool = True,
) -> list[dict[str, np.ndarray]]:
    """Features of the given frames for every encoder slot, as ``[T, D]`` float32 arrays per recording.

    Frames not asked for stay NaN, so an indexing mistake cannot silently read another frame's
    features. Encoders run in eval mode under ``torch.no_grad``; ``precision="bf16"`` uses autocast.
    """
    dev = resolve_device(device)
    slots = estimator.encoder_slots()
    keys = sorted({enc.input_key for enc in slots.values()})
    out = [
        {slot: np.full((len(r), enc.out_dim), np.nan, dtype=np.float32) for slot, enc in slots.items()}
        for r in recordings
    ]
    dataset = FrameDataset(recordings, frames, keys, points)
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers)
    was_training = {slot: enc.training for slot, enc in slots.items()}
    devices = {slot: next(enc.parameters(), torch.empty(0)).device for slot, enc in slots.items()}
    autocast = (
        torch.autocast(device_type=dev.type, dtype=torch.bfloat16)
        if str(precision) in {"bf16", "bf16-mixed"}
        else contextlib.nullcontext()
    )
    iterator = loader
    if progress:
        from rich.progress import track

        iterator = track(loader, description=f"encoding {len(dataset)} frames once each", transient=True)
    try:
        for enc in slots.values():
            enc.to(dev).eval()
        for batch in iterator:
            recs = batch["recording"].numpy()
            fr = batch["frame"].numpy()
            with autocast:
                for slot, enc in slots.items():
                    feats = enc(batch[enc.input_key].to(dev)).float().cpu().numpy()
                    for r in np.unique(recs):
                        sel = recs == r
                        out[r][slot][fr[sel]] = feats[sel]
    finally:
        for slot, enc in slots.items():
            enc.to(devices[slot]).train(was_training[slot])
    return out


def feature_statistics(
    features: Sequence[dict[str, np.ndarray]], frames: dict[int, np.ndarray]
) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Per-slot mean and std over the given (training) frames, for the estimator's standardisers."""
    slots = features[0].keys() if features else []
    stats = {}
    for slot in slots:
        stacked = np.concatenate([features[r][slot][idx] for r, idx in frames.items()])
        stats[slot] = (torch.from_numpy(stacked.mean(0)), torch.from_numpy(stacked.std(0)))
    return stats
