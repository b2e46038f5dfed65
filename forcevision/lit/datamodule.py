"""ForceDataModule: recordings → leakage-aware splits of target frames → window batches."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
from torch.utils.data import DataLoader

from forcevision.data.clips import ClipDataset, collate_clips
from forcevision.data.datasets import WindowDataset, collate_windows
from forcevision.data.deformation import fit_rest_depths
from forcevision.data.features import uses_rest_depth
from forcevision.data.frames import PointCloudSpec, needed_frames
from forcevision.data.loading import load_recordings
from forcevision.data.recording import Recording
from forcevision.data.splits import split_recordings
from forcevision.data.windows import WindowSpec, target_indices

SPLITS = ("train", "val", "test")
#: keys of the data.split config node: four common to all methods, then the held-out-recording options
SPLIT_KEYS = (
    "method",
    "fractions",
    "seed",
    "gap",
    "test",
    "val",
    "leave_out",
    "key",
    "test_values",
    "val_values",
)


class ForceDataModule(L.LightningDataModule):
    """Loads recordings once, splits their target frames, serves windows of frames or cached features.

    The window (frames before and after each target) comes from the temporal head, so the data never
    restates a model dimension.
    """

    def __init__(
        self,
        data: Mapping[str, Any],
        lookbehind: int,
        lookahead: int,
        keys: Sequence[str],
        recordings: Sequence[Recording] | None = None,
        clip_centres: int | None = None,
    ) -> None:
        super().__init__()
        self.cfg = dict(data)
        self.spec = WindowSpec(lookbehind=lookbehind, lookahead=lookahead)
        self.keys = tuple(sorted(keys))
        self.points = PointCloudSpec.from_config(self.cfg.get("points"))
        self.batch_size = int(self.cfg.get("batch_size", 32))
        self.num_workers = int(self.cfg.get("num_workers", 0))
        self._recordings = list(recordings) if recordings is not None else None
        self.splits: dict[str, list[tuple[int, np.ndarray]]] = {}
        self.features: list[dict[str, np.ndarray]] | None = None
        #: where each recording's rest depth came from (train | all), when an input needs one
        self.rest_sources: dict[str, str] = {}
        self.clip_centres = clip_centres  # end-to-end: clips with this many centres instead of windows

    # -- set-up -------------------------------------------------------------------------------
    @property
    def recordings(self) -> list[Recording]:
        """The recordings (loaded on first use)."""
        if self._recordings is None:
            self._recordings = load_recordings(self.cfg)
        return self._recordings

    def setup(self, stage: str | None = None) -> None:
        """Split target frames (idempotent); every data.split key is passed on, unknown ones are errors."""
        if self.splits:
            return
        if self.cfg.get("split") == "all":  # evaluation of every window of the given recordings
            margin = int(self.cfg.get("margin", 0))
            every = [
                (i, target_indices(len(r), self.spec.lookbehind, self.spec.lookahead, margin))
                for i, r in enumerate(self.recordings)
            ]
            self.splits = {"train": [], "val": [], "test": [], "all": every}
            self._fit_rest_depths()
            return
        split = dict(self.cfg.get("split") or {})
        unknown = sorted(set(split) - set(SPLIT_KEYS))
        if unknown:
            raise ValueError(f"unknown key data.split.{unknown[0]}; valid keys: {', '.join(SPLIT_KEYS)}")
        fractions = split.get("fractions")
        gap = split.get("gap")
        self.splits = split_recordings(
            self.recordings,
            self.spec,
            method=split.get("method") or "blocked",
            margin=int(self.cfg.get("margin", 0)),
            fractions=tuple(fractions) if fractions else None,
            seed=int(split.get("seed") or 0),
            gap=None if gap is None else int(gap),
            **{k: split.get(k) for k in SPLIT_KEYS[4:]},
        )
        self._fit_rest_depths()

    def _fit_rest_depths(self) -> None:
        """Inputs read from the rest depth: each recording's, from its training frames (no labels read)."""
        self.rest_sources = {}
        if any(uses_rest_depth(key, self.points) for key in self.keys):
            self.rest_sources = fit_rest_depths(self.recordings, self.training_frames())

    def targets(self, split: str) -> np.ndarray:
        """Reference forces (N) of a split's target frames, in dataset order."""
        self.setup()
        parts = [self.recordings[r].target[idx] for r, idx in self.splits[split]]
        return np.concatenate(parts) if parts else np.zeros(0, np.float32)

    @property
    def max_abs_force(self) -> float:
        """Largest |force| over every frame of every recording (the paper's percent-of-max divisor)."""
        return float(max(np.abs(r.target).max() for r in self.recordings))

    def frames_needed(self, splits: Sequence[str] = SPLITS) -> dict[int, np.ndarray]:
        """Frames any window of the given splits touches, per recording."""
        self.setup()
        pairs = [pair for s in splits for pair in self.splits[s]]
        return needed_frames(pairs, self.spec.lookbehind, self.spec.lookahead)

    def training_frames(self) -> dict[int, np.ndarray]:
        """Frames inside training windows (statistics must come from these only)."""
        return self.frames_needed(("train",))

    def use_features(self, features: list[dict[str, np.ndarray]]) -> None:
        """Serve cached per-frame features instead of raw frames (staged training)."""
        self.features = features

    # -- loaders ------------------------------------------------------------------------------
    def dataset(self, split: str) -> WindowDataset | ClipDataset:
        """Windows of one split (of cached features or raw frames), or clips in end-to-end mode."""
        self.setup()
        if self.features is None and self.clip_centres:
            return ClipDataset(
                self.recordings,
                self.splits[split],
                self.spec.lookbehind,
                self.spec.lookahead,
                self.clip_centres,
                keys=self.keys,
                points=self.points,
            )
        return WindowDataset(
            self.recordings,
            self.splits[split],
            self.spec.lookbehind,
            self.spec.lookahead,
            keys=self.keys,
            points=self.points,
            features=self.features,
        )

    def loader(self, split: str, shuffle: bool = False) -> DataLoader:
        """A DataLoader over one split."""
        workers = 0 if self.features is not None else self.num_workers
        dataset = self.dataset(split)
        clips = isinstance(dataset, ClipDataset)
        return DataLoader(
            dataset,
            batch_size=max(1, self.batch_size // (self.clip_centres or 1)) if clips else self.batch_size,
            shuffle=shuffle,
            num_workers=workers,
            persistent_workers=workers > 0,
            drop_last=False,
            collate_fn=collate_clips if clips else collate_windows,
        )

    def train_dataloader(self) -> DataLoader:
        return self.loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self.loader("val")

    @property
    def eval_splits(self) -> tuple[str, ...]:
        """The splits evaluated after training (or by forcevision.eval): val and test, or all."""
        self.setup()
        return ("all",) if "all" in self.splits else ("val", "test")

    def test_dataloader(self) -> list[DataLoader]:
        return [self.loader(split) for split in self.eval_splits]
