"""Temporal windows around target frames: WindowSpec is the one owner of window offsets and target ranges.

Every module that needs the frames of a window (datasets, clips, splits, the data module, feature
extraction) asks a WindowSpec, so no window crosses a recording's ends and no one restates the offsets.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WindowSpec:
    """A window of ``lookbehind`` past frames, the target frame, and ``lookahead`` future frames."""

    lookbehind: int
    lookahead: int = 0

    def __post_init__(self) -> None:
        if self.lookbehind < 0 or self.lookahead < 0:
            raise ValueError(
                f"lookbehind and lookahead must be >= 0, got {self.lookbehind}, {self.lookahead}"
            )

    @property
    def length(self) -> int:
        """Number of frames in a window."""
        return self.lookbehind + 1 + self.lookahead

    @property
    def offsets(self) -> np.ndarray:
        """Frame offsets of a window from its target, int64 [L]: -lookbehind … lookahead."""
        return np.arange(-self.lookbehind, self.lookahead + 1, dtype=np.int64)

    def indices(self, targets: int | np.ndarray) -> np.ndarray:
        """Frame indices of the window(s) of ``targets``: [L] for an int, [N, L] for an array of targets."""
        return np.asarray(targets, dtype=np.int64)[..., None] + self.offsets

    def span(self, first: int, last: int) -> np.ndarray:
        """Frames the windows of the consecutive targets ``first`` … ``last`` cover, int64 [last-first+L]."""
        return np.arange(first - self.lookbehind, last + self.lookahead + 1, dtype=np.int64)

    def targets(self, n_frames: int, margin: int = 0) -> np.ndarray:
        """Frames of an ``n_frames`` recording that can be targets: int64 [N], ascending, consecutive.

        The first max(lookbehind, margin) and the last max(lookahead, margin) frames are excluded, so the
        window never crosses the recording's ends; a common ``margin`` (``data.margin``) makes heads with
        different windows be scored on identical frames. Possibly empty.
        """
        if n_frames < 0 or margin < 0:
            raise ValueError(f"n_frames and margin must be >= 0, got {n_frames}, {margin}")
        start = max(self.lookbehind, margin)
        stop = n_frames - max(self.lookahead, margin)
        return np.arange(start, max(start, stop), dtype=np.int64)

    def check_targets(self, targets: np.ndarray, n_frames: int, recording: str) -> None:
        """Raise ValueError naming ``recording`` and the first target whose window leaves 0 … n_frames-1.

        Vectorised over every target (a hand-made split may list targets too close to either end; their
        windows would otherwise index negative frames, which numpy wraps around silently).
        """
        t = np.asarray(targets, dtype=np.int64)
        bad = (t - self.lookbehind < 0) | (t + self.lookahead >= n_frames)
        if bad.any():
            f = int(t[np.argmax(bad)])
            raise ValueError(
                f"recording '{recording}': target frame {f} has no full window (frames "
                f"{f - self.lookbehind}..{f + self.lookahead}, the recording has 0..{n_frames - 1}; "
                f"{int(bad.sum())} of {len(t)} targets affected)"
            )

    def frames_needed(self, targets: Sequence[tuple[int, np.ndarray]]) -> dict[int, np.ndarray]:
        """Every frame any window of the (recording index, targets) pairs touches, per recording (sorted)."""
        out: dict[int, list[np.ndarray]] = {}
        for rec, tgt in targets:
            out.setdefault(rec, []).append(self.indices(np.asarray(tgt)).ravel())
        return {rec: np.unique(np.concatenate(parts)) for rec, parts in out.items()}


def evenly_spaced(indices: np.ndarray, at_most: int) -> np.ndarray:
    """At most ``at_most`` of ``indices``, evenly spaced from the first to the last (all if fewer)."""
    indices = np.asarray(indices)
    if len(indices) <= at_most:
        return indices
    return indices[np.linspace(0, len(indices) - 1, max(1, at_most)).round().astype(np.int64)]
