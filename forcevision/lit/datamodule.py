"""ForceDataModule: recordings → leakage-aware splits of target frames → window batches."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from forcevision.data.clips import ClipDataset, collate_clips
from forcevision.data.datasets import WindowDataset, collate_windows
from forcevision.data.deformation import REST_IMAGE_INPUTS, fit_rest_depths
from forcevision.data.features import uses_rest_depth
from forcevision.data.frames import PointCloudSpec
from forcevision.data.loading import load_recordings, synthetic_held_out
from forcevision.data.numerics import apply_policy, check_on_nan, feature_faults, recording_faults
from forcevision.data.quality import handle_depth_glitches
from forcevision.data.recording import Recording
from forcevision.data.splits import CALIBRATION_SPLIT, PRESS_CONTACT, split_recordings
from forcevision.data.windows import WindowSpec
from forcevision.lit.sampling import EpochShuffle, loader_generator

SPLITS = ("train", "val", CALIBRATION_SPLIT, "test")
#: batch keys computed from the depth stream (a depth glitch reaches them)
DEPTH_KEYS = frozenset({"depth", "deformation", "indentation", "points"})
#: data.split keys of the by_recording / by_meta methods, passed on to split_recordings as they are
HELD_OUT_KEYS = ("test", "val", "leave_out", "key", "test_values", "val_values")
#: keys of the data.split config node: five common to all methods, then the held-out-recording options
SPLIT_KEYS = (
    "method",
    "fractions",
    "seed",
    "gap",
    "calibration",
    "held_out",
    "train_presses",
    "press_contact",
    *HELD_OUT_KEYS,
)


class ForceDataModule(L.LightningDataModule):
    """Loads recordings once, splits their target frames, serves windows of frames or cached features.

    The window (frames before and after each target, ``self.spec``) comes from the temporal head, so the
    data never restates a model dimension. ``data.margin`` (optional override, default 0; documented
    here only): at least that many frames at each end of a recording are never targets, whatever the
    head's window (by default targets are limited only by the head's own window). A comparison of heads
    with different windows passes the largest half-window (``++data.margin=<n>``, derived from the
    compositions it compares, never written in data YAML) so every head is scored on the same frames;
    the default blocked gap, max(window - 1, 2 * margin), covers it (data/splits.py).

    ``max_abs_force`` (the percent-of-max divisor and per-bin range) is the largest |force| over the
    training split's target frames; without training frames (``data.split=all``, evaluating a
    checkpoint) it must be given: the checkpoint's training value.

    ``on_nan`` (``stop`` | ``skip``, forcevision/data/numerics.py): what a NaN or Inf in a frame, target or
    cached feature that a window reads does: raise, naming the recording and frame, or drop those windows
    (counted in ``numerical_faults``).
    """

    def __init__(
        self,
        data: Mapping[str, Any],
        lookbehind: int,
        lookahead: int,
        keys: Sequence[str],
        recordings: Sequence[Recording] | None = None,
        clip_centres: int | None = None,
        max_abs_force: float | None = None,
        on_nan: str = "stop",
        seed: int | None = None,
        labelled: bool = True,
        tangential: bool = False,
    ) -> None:
        super().__init__()
        self.cfg = dict(data)
        #: model.target=xyz: windows carry the x and y forces too (``force_xy``)
        self.tangential = bool(tangential)
        #: the training order and every loader's generator derive from it (None: torch's initial seed, i.e.
        #: what seed_everything set), so a resumed run sees the same batches as an uninterrupted one
        self.seed = int(torch.initial_seed() if seed is None else seed) % 2**63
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
        self._max_abs_force = None if max_abs_force is None else float(max_abs_force)
        self.on_nan = check_on_nan(on_nan)
        #: False for data without force (forcevision.cli.predict on new video): its NaN targets are not faults
        self.labelled = bool(labelled)
        #: non-finite frames found and the windows dropped for them (on_nan=skip), for metrics.json
        self.numerical_faults: dict[str, int] = {"skipped_frames": 0, "skipped_windows": 0}
        #: depth frames found glitched per recording (data.depth_glitches), for metrics.json
        self.depth_glitches: dict[str, int] = {}

    # -- set-up -------------------------------------------------------------------------------
    @property
    def recordings(self) -> list[Recording]:
        """The recordings (loaded on first use)."""
        if self._recordings is None:
            self._recordings = self._handle_depth_glitches(load_recordings(self.cfg))
        return self._recordings

    def _handle_depth_glitches(self, recordings: list[Recording]) -> list[Recording]:
        """``data.depth_glitches`` (forcevision/data/quality.py): count, and repair where asked, whole depth
        frames that jump away from their neighbours; the counts go to metrics.json."""
        opts = dict(self.cfg.get("depth_glitches") or {})
        unknown = sorted(set(opts) - {"action", "threshold_mm", "window", "min_fraction"})
        if unknown:
            raise ValueError(
                f"unknown key data.depth_glitches.{unknown[0]}; valid keys: action, threshold_mm, window, min_fraction"
            )
        if not opts or not set(self.keys) & DEPTH_KEYS:
            return recordings
        out = []
        for rec in recordings:
            rec, count = handle_depth_glitches(
                rec,
                str(opts.get("action", "keep")),
                float(opts.get("threshold_mm", 10.0)),
                int(opts.get("window", 15)),
                float(opts.get("min_fraction", 0.5)),
            )
            self.depth_glitches[rec.name] = count
            out.append(rec)
        return out

    def setup(self, stage: str | None = None) -> None:
        """Split target frames (idempotent); every data.split key is passed on, unknown ones are errors."""
        if self.splits:
            return
        if self.cfg.get("split") == "all":  # evaluation of every window of the given recordings
            every = [(i, self.spec.targets(len(r), self.margin)) for i, r in enumerate(self.recordings)]
            self.splits = {"train": [], "val": [], CALIBRATION_SPLIT: [], "test": [], "all": every}
            self._drop_nonfinite_inputs()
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
            margin=self.margin,
            fractions=tuple(fractions) if fractions else None,
            seed=int(split.get("seed") or 0),
            gap=None if gap is None else int(gap),
            calibration=float(split.get("calibration") or 0.0),
            held_out=split["held_out"] if split.get("held_out") is not None else synthetic_held_out(self.cfg),
            train_presses=split.get("train_presses"),
            press_contact=PRESS_CONTACT
            if split.get("press_contact") is None
            else float(split["press_contact"]),
            **{k: split.get(k) for k in HELD_OUT_KEYS},
        )
        self._drop_nonfinite_inputs()
        self._fit_rest_depths()

    def keep_first_targets(self, n: int) -> None:
        """Keep only each split's first ``n`` target frames (dataset order), for a quick check
        (``trainer.fast_dev_run``): its few batches then read, and staged mode encodes, only their windows."""
        self.setup()
        if n < 1:
            raise ValueError(f"keep_first_targets: n must be >= 1, got {n}")
        kept: dict[str, list[tuple[int, np.ndarray]]] = {}
        for split, pairs in self.splits.items():
            left, out = n, []
            for rec, idx in pairs:
                if left <= 0:
                    break
                if len(idx):
                    out.append((rec, idx[:left]))
                    left -= len(idx[:left])
            kept[split] = out
        self.splits = kept

    @property
    def margin(self) -> int:
        """``data.margin``: frames at each recording end never used as targets (default 0, see the class)."""
        value = self.cfg.get("margin")
        if value is None:
            return 0
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"data.margin must be an integer >= 0 (frames), got {value!r}")
        return int(value)

    def _drop_nonfinite_inputs(self) -> None:
        """NaN/Inf in the input frames or targets that the splits' windows read: ``on_nan`` applies."""
        faults = {}
        for i, rec in enumerate(self.recordings):
            bad_input, bad_target, reasons = recording_faults(rec, self.keys, targets=self.labelled)
            if reasons:
                faults[i] = (bad_input, bad_target, reasons)
        if faults:
            self._apply_policy(faults, "data")

    def _apply_policy(self, faults: dict, what: str) -> None:
        names = [r.name for r in self.recordings]
        splits, windows, frames = apply_policy(self.splits, self.spec, faults, names, self.on_nan, what)
        if not windows:
            return
        if self.cfg.get("split") != "all" and not any(len(t) for _, t in splits["train"]):
            raise ValueError(
                f"on_nan=skip dropped every training window ({windows} windows read {frames} non-finite "
                "frame(s)); fix the data"
            )
        self.splits = splits  # a new dict: a copy of this module (serve_features) keeps its own
        done = self.numerical_faults
        self.numerical_faults = {
            "skipped_frames": done["skipped_frames"] + frames,
            "skipped_windows": done["skipped_windows"] + windows,
        }

    def _fit_rest_depths(self) -> None:
        """Inputs read from the rest state: each recording's rest depth (and, for ``rgb_change``, rest image),
        from its training frames (no labels read)."""
        self.rest_sources = {}
        if any(uses_rest_depth(key, self.points) for key in self.keys):
            images = any(key in REST_IMAGE_INPUTS for key in self.keys)
            self.rest_sources = fit_rest_depths(self.recordings, self.training_frames(), images=images)

    def targets(self, split: str) -> np.ndarray:
        """Reference forces (N) of a split's target frames, in dataset order."""
        self.setup()
        parts = [self.recordings[r].target[idx] for r, idx in self.splits[split]]
        return np.concatenate(parts) if parts else np.zeros(0, np.float32)

    def tangential_targets(self, split: str) -> np.ndarray:
        """The x and y forces (N) of a split's target frames ``[n, 2]``, in dataset order (model.target=xyz)."""
        self.setup()
        parts = [self.recordings[r].force[idx, :2] for r, idx in self.splits[split]]
        return np.concatenate(parts).astype(np.float32) if parts else np.zeros((0, 2), np.float32)

    @property
    def max_abs_force(self) -> float:
        """The percent-of-max divisor: largest |force| over the training targets (no val/test frame read).

        The constructor's ``max_abs_force``, when given, wins (evaluation passes the checkpoint's value);
        without training frames and without it, raises ValueError rather than read the evaluated data.
        """
        if self._max_abs_force is not None:
            return self._max_abs_force
        train = self.targets("train")
        if len(train) == 0:
            split = self.cfg.get("split")
            how = "data.split=all" if split == "all" else f"data.split={split!r}"
            raise ValueError(
                f"ForceDataModule.max_abs_force: the data module has no training frames ({how}); pass the "
                "checkpoint's training max_abs_force (ForceDataModule(..., max_abs_force=<N>)) instead of "
                "taking it from the evaluated data"
            )
        return float(np.abs(train).max())

    def frames_needed(self, splits: Sequence[str] = SPLITS) -> dict[int, np.ndarray]:
        """Frames any window of the given splits touches, per recording."""
        self.setup()
        pairs = [pair for s in splits for pair in self.splits[s]]
        return self.spec.frames_needed(pairs)

    def training_frames(self) -> dict[int, np.ndarray]:
        """Frames inside training windows (statistics must come from these only)."""
        return self.frames_needed(("train",))

    def use_features(
        self, features: list[dict[str, np.ndarray]], splits: Sequence[str] | None = None
    ) -> None:
        """Serve cached per-frame features instead of raw frames (staged training); windows of ``splits``
        (those the features were extracted for; None: all) that read a non-finite feature are handled as
        ``on_nan`` says. Frames no split asked for are NaN by design and are not looked at."""
        self.features = features
        faults = {}
        for rec, frames in self.frames_needed(tuple(splits or self.splits)).items():
            bad, reasons = feature_faults(features[rec], frames, len(self.recordings[rec]))
            if reasons:
                faults[rec] = (bad, None, reasons)
        if faults:
            self._apply_policy(faults, "cached features")

    # -- loaders ------------------------------------------------------------------------------
    def dataset(self, split: str) -> WindowDataset | ClipDataset:
        """Windows of one split (of cached features or raw frames), or clips in end-to-end mode."""
        self.setup()
        if self.features is None and self.clip_centres:
            return ClipDataset(
                self.recordings,
                self.splits[split],
                self.spec,
                self.clip_centres,
                keys=self.keys,
                points=self.points,
            )
        return WindowDataset(
            self.recordings,
            self.splits[split],
            self.spec,
            keys=self.keys,
            points=self.points,
            features=self.features,
            tangential=self.tangential,
        )

    def loader(self, split: str, shuffle: bool = False, share: tuple[int, int] | None = None) -> DataLoader:
        """A DataLoader over one split; shuffled in an order that depends on (seed, epoch) only. ``share``
        ``(rank, world)``: this rank's share under DDP (forcevision/lit/ddp.py): of the one-process order
        when shuffled, else each window on one rank only."""
        workers = 0 if self.features is not None else self.num_workers
        dataset = self.dataset(split)
        clips = isinstance(dataset, ClipDataset)
        sampler = EpochShuffle(len(dataset), self.seed) if shuffle else None
        if share is not None and share[1] > 1:
            from forcevision.lit.ddp import EpochShuffleShare, unrepeated_share

            if shuffle:
                sampler = EpochShuffleShare(len(dataset), self.seed, *share)
            elif len(dataset) >= share[1]:  # else Lightning's padded sampler: no rank may be left without one
                sampler = unrepeated_share(len(dataset), *share)
        return DataLoader(
            dataset,
            batch_size=max(1, self.batch_size // (self.clip_centres or 1)) if clips else self.batch_size,
            sampler=sampler,
            generator=loader_generator(self.seed),
            num_workers=workers,
            persistent_workers=workers > 0,
            drop_last=False,
            collate_fn=collate_clips if clips else collate_windows,
        )

    def _rank_share(self) -> tuple[int, int] | None:
        """(rank, world) of the trainer fitting this module across processes, else None."""
        trainer = self.trainer
        if trainer is None or trainer.world_size <= 1:
            return None
        return trainer.global_rank, trainer.world_size

    def train_dataloader(self) -> DataLoader:
        return self.loader("train", shuffle=True, share=self._rank_share())

    def val_dataloader(self) -> DataLoader:
        return self.loader("val", share=self._rank_share())

    @property
    def eval_splits(self) -> tuple[str, ...]:
        """The splits evaluated after training (or by forcevision.cli.eval): val, calib (where
        data.split.calibration holds one out) and test, or all."""
        self.setup()
        if "all" in self.splits:
            return ("all",)
        return ("val", CALIBRATION_SPLIT, "test") if self.splits.get(CALIBRATION_SPLIT) else ("val", "test")

    def test_dataloader(self) -> list[DataLoader]:
        return [self.loader(split) for split in self.eval_splits]
