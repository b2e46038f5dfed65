"""Torch datasets: single frames (for feature extraction) and windows (of raw frames or cached features)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from forcevision.data.frames import PointCloudSpec, frame_inputs
from forcevision.data.recording import Recording


class FrameDataset(Dataset):
    """One item per (recording, frame): the model inputs of that frame."""

    def __init__(
        self,
        recordings: Sequence[Recording],
        frames: dict[int, np.ndarray],
        keys: Sequence[str],
        points: PointCloudSpec,
    ) -> None:
        self.recordings = recordings
        self.keys = tuple(sorted(keys))
        self.points = points
        self.items = [(rec, int(f)) for rec in sorted(frames) for f in frames[rec]]

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, object]:
        rec, frame = self.items[i]
        inputs = frame_inputs(self.recordings[rec], np.array([frame]), self.keys, self.points)
        item: dict[str, object] = {k: torch.from_numpy(v[0]) for k, v in inputs.items()}
        item["recording"] = rec
        item["frame"] = frame
        return item


class WindowDataset(Dataset):
    """One item per target frame: its window of inputs (raw frames, or cached features) and its force.

    Items carry ``force`` (newtons), ``recording`` (index), ``frame`` and ``t`` (ns) so predictions
    can be written back with their provenance.
    """

    def __init__(
        self,
        recordings: Sequence[Recording],
        targets: Sequence[tuple[int, np.ndarray]],
        lookbehind: int,
        lookahead: int,
        keys: Sequence[str] = (),
        points: PointCloudSpec | None = None,
        features: Sequence[dict[str, np.ndarray]] | None = None,
    ) -> None:
        self.recordings = recordings
        self.offsets = np.arange(-lookbehind, lookahead + 1)
        self.keys = tuple(sorted(keys))
        self.points = points or PointCloudSpec()
        self.features = features
        self.items = [(rec, int(f)) for rec, tgt in targets for f in tgt]
        for rec, f in self.items[:1] + self.items[-1:]:
            n = len(recordings[rec])
            if f - lookbehind < 0 or f + lookahead >= n:
                raise ValueError(f"target frame {f} of '{recordings[rec].name}' has no full window")

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, object]:
        rec, frame = self.items[i]
        recording = self.recordings[rec]
        window = frame + self.offsets
        item: dict[str, object] = {
            "force": torch.tensor(float(recording.target[frame])),
            "recording": rec,
            "frame": frame,
            "t": int(recording.t[frame]),
        }
        if self.features is not None:
            item["features"] = {
                slot: torch.from_numpy(arr[window]) for slot, arr in self.features[rec].items()
            }
        else:
            inputs = frame_inputs(recording, window, self.keys, self.points)
            item.update({k: torch.from_numpy(v) for k, v in inputs.items()})
        return item
