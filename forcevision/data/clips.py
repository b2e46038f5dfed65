"""Clips for end-to-end training: contiguous runs of frames, each encoded once, every centre predicted.

A clip covers up to ``centres`` consecutive target frames plus the head's context on both sides;
the head's ``forward_clip`` predicts all of them from one pass of the encoders over the clip.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from forcevision.data.frames import PointCloudSpec, frame_inputs
from forcevision.data.recording import Recording
from forcevision.data.windows import WindowSpec


def consecutive_runs(frames: np.ndarray) -> list[np.ndarray]:
    """Split sorted frame indices into runs of consecutive frames."""
    frames = np.asarray(frames)
    if len(frames) == 0:
        return []
    breaks = np.flatnonzero(np.diff(frames) != 1) + 1
    return np.split(frames, breaks)


class ClipDataset(Dataset):
    """One item per clip: inputs of ``[c + spec.length - 1]`` frames and the forces of its c centres."""

    def __init__(
        self,
        recordings: Sequence[Recording],
        targets: Sequence[tuple[int, np.ndarray]],
        spec: WindowSpec,
        centres: int,
        keys: Sequence[str],
        points: PointCloudSpec | None = None,
    ) -> None:
        if centres < 1:
            raise ValueError(f"data.clip_centres must be ≥ 1, got {centres}")
        for rec, tgt in targets:  # every target: a window before frame 0 would wrap around silently
            spec.check_targets(tgt, len(recordings[rec]), recordings[rec].name)
        self.recordings = recordings
        self.spec = spec
        self.keys = tuple(sorted(keys))
        self.points = points or PointCloudSpec()
        self.clips: list[tuple[int, np.ndarray]] = []
        for rec, tgt in targets:
            for run in consecutive_runs(np.sort(tgt)):
                for start in range(0, len(run), centres):
                    self.clips.append((rec, run[start : start + centres]))

    def __len__(self) -> int:
        return len(self.clips)

    def __getitem__(self, i: int) -> dict[str, Any]:
        rec, centres = self.clips[i]
        recording = self.recordings[rec]
        frames = self.spec.span(int(centres[0]), int(centres[-1]))
        item: dict[str, Any] = {
            k: torch.from_numpy(v) for k, v in frame_inputs(recording, frames, self.keys, self.points).items()
        }
        item["force"] = torch.from_numpy(recording.target[centres])  # a gather of the cached column
        item["frame"] = torch.from_numpy(centres.astype(np.int64))
        item["t"] = torch.from_numpy(recording.t[centres].astype(np.int64))
        item["recording"] = rec
        return item


def collate_clips(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Pad clips to the longest (repeating each clip's last frame); mark the real centres in ``valid`` and
    the real frames in ``frame_valid`` (the estimator encodes only those)."""
    n_centres = max(len(it["force"]) for it in items)
    batch: dict[str, Any] = {"valid": torch.zeros(len(items), n_centres, dtype=torch.bool)}
    for key in ("force", "frame", "t"):
        batch[key] = torch.zeros(len(items), n_centres, dtype=items[0][key].dtype)
    for b, it in enumerate(items):
        c = len(it["force"])
        batch["valid"][b, :c] = True
        for key in ("force", "frame", "t"):
            batch[key][b, :c] = it[key]
    batch["recording"] = torch.tensor([it["recording"] for it in items])
    modal = [k for k in items[0] if k not in {"force", "frame", "t", "recording"}]
    if modal:  # real (not padding) frames of each clip: encoders see only these
        lengths = [it[modal[0]].shape[0] for it in items]
        batch["frame_valid"] = torch.arange(max(lengths))[None] < torch.tensor(lengths)[:, None]
    for key in modal:
        length = max(it[key].shape[0] for it in items)
        padded = []
        for it in items:
            x = it[key]
            if x.shape[0] < length:
                x = torch.cat([x, x[-1:].expand(length - x.shape[0], *x.shape[1:])])
            padded.append(x)
        batch[key] = torch.stack(padded)
    return batch
