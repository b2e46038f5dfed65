"""Torch datasets: single frames (for feature extraction) and windows (of raw frames or cached features)."""

from __future__ import annotations

import mmap
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from forcevision.data.frames import PointCloudSpec, frame_inputs
from forcevision.data.recording import Recording
from forcevision.data.windows import WindowSpec

#: raw-frame items read between releases of a memory-mapped store's pages (bounds RSS, see release_pages)
RELEASE_EVERY = 64


def release_pages(recording: Recording) -> None:
    """Unmap the pages of a memory-mapped recording this process touched, so RSS stays bounded.

    Reading every window of a store maps all of it into the process (counted in RSS, however large the
    store); the pages stay in the OS page cache, so re-reading them later is a cheap minor fault.
    """
    advice = getattr(mmap, "MADV_DONTNEED", None)
    if advice is None:
        return
    for key in ("rgb", "depth", "state"):
        arr = getattr(recording, key, None)
        handle = getattr(arr, "_mmap", None)
        # read-only maps only: dropping pages of a copy-on-write map would discard its changes
        if handle is not None and getattr(arr, "mode", None) == "r" and hasattr(handle, "madvise"):
            handle.madvise(advice)


class _PageReleaser:
    """Calls release_pages on a recording every RELEASE_EVERY raw items read from it."""

    def __init__(self) -> None:
        self.reads: dict[int, int] = {}

    def tick(self, index: int, recording: Recording) -> None:
        n = self.reads.get(index, 0) + 1
        if n >= RELEASE_EVERY:
            release_pages(recording)
            n = 0
        self.reads[index] = n


def check_tangential(recordings: Iterable[Recording]) -> None:
    """Raise unless every recording's forces are (x, y, z) with z the modelled axis, as ``model.target=xyz``
    needs (its axis heads predict columns 0 and 1, the force head ``force_axis`` = 2)."""
    for rec in recordings:
        if rec.force.ndim != 2 or rec.force.shape[1] != 3 or int(rec.force_axis) != 2:
            raise ValueError(
                f"model.target=xyz: recording '{rec.name}' has forces of shape {tuple(rec.force.shape)} with "
                f"force_axis {rec.force_axis}; the 3-axis target needs [T, 3] forces (x, y, z) and force_axis 2"
            )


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
        self._pages = _PageReleaser()

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, object]:
        rec, frame = self.items[i]
        inputs = frame_inputs(self.recordings[rec], np.array([frame]), self.keys, self.points)
        item: dict[str, object] = {k: torch.from_numpy(v[0]) for k, v in inputs.items()}
        item["recording"] = rec
        item["frame"] = frame
        self._pages.tick(rec, self.recordings[rec])
        return item


class WindowDataset(Dataset):
    """One item per target frame: its window of inputs (raw frames, or cached features) and its force.

    Items carry ``force`` (newtons), ``recording`` (index), ``frame`` and ``t`` (ns) so predictions
    can be written back with their provenance; with ``tangential`` (``model.target=xyz``) also ``force_xy``,
    the frame's x and y forces ``[2]``.
    """

    def __init__(
        self,
        recordings: Sequence[Recording],
        targets: Sequence[tuple[int, np.ndarray]],
        spec: WindowSpec,
        keys: Sequence[str] = (),
        points: PointCloudSpec | None = None,
        features: Sequence[dict[str, np.ndarray]] | None = None,
        tangential: bool = False,
    ) -> None:
        for rec, tgt in targets:  # every target, not just the ends: a bad one would wrap around silently
            spec.check_targets(tgt, len(recordings[rec]), recordings[rec].name)
        if tangential:
            check_tangential(recordings[rec] for rec, _ in targets)
        self.tangential = bool(tangential)
        self.recordings = recordings
        self.spec = spec
        self.keys = tuple(sorted(keys))
        self.points = points or PointCloudSpec()
        self.features = features
        self._pages = _PageReleaser()
        self.items = [(rec, int(f)) for rec, tgt in targets for f in tgt]

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, object]:
        rec, frame = self.items[i]
        recording = self.recordings[rec]
        window = self.spec.indices(frame)
        item: dict[str, object] = {
            "force": torch.tensor(float(recording.target[frame])),  # the cached column, indexed (no copy)
            "recording": rec,
            "frame": frame,
            "t": int(recording.t[frame]),
        }
        if self.tangential:
            item["force_xy"] = torch.tensor(recording.force[frame, :2], dtype=torch.float32)
        if self.features is not None:
            item["features"] = {
                slot: torch.from_numpy(arr[window]) for slot, arr in self.features[rec].items()
            }
        else:
            inputs = frame_inputs(recording, window, self.keys, self.points)
            item.update({k: torch.from_numpy(v) for k, v in inputs.items()})
            self._pages.tick(rec, recording)
        return item


def collate_windows(items: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Batch window items as default_collate does (same keys, dtypes, shapes), stacking with numpy.

    torch.stack's multi-threaded copy stalls on a loaded machine (up to ~100× slower on 2 shared cores);
    a single-threaded numpy copy does not. Pass as ``DataLoader(collate_fn=collate_windows)``.
    """
    first = items[0]
    out: dict[str, Any] = {}
    for key, value in first.items():
        if isinstance(value, Mapping):
            out[key] = collate_windows([it[key] for it in items])
        elif isinstance(value, torch.Tensor):
            out[key] = torch.from_numpy(np.stack([it[key].numpy() for it in items]))
        elif isinstance(value, int):
            out[key] = torch.tensor([it[key] for it in items], dtype=torch.int64)
        else:
            out[key] = [it[key] for it in items]
    return out
