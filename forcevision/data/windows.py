"""Temporal windows around target frames, kept inside a recording so no window crosses its ends."""

from __future__ import annotations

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


def target_indices(n_frames: int, lookbehind: int, lookahead: int, margin: int = 0) -> np.ndarray:
    """Frames that can be window targets: int64 [N], ascending and consecutive (possibly empty).

    The first max(lookbehind, margin) and the last max(lookahead, margin) frames are excluded, so the
    window never crosses the recording's ends; a common ``margin`` makes heads with different windows be
    evaluated on identical frames.
    """
    if min(n_frames, lookbehind, lookahead, margin) < 0:
        raise ValueError("n_frames, lookbehind, lookahead and margin must be >= 0")
    start = max(lookbehind, margin)
    stop = n_frames - max(lookahead, margin)
    return np.arange(start, max(start, stop), dtype=np.int64)


def window_indices(target: int | np.ndarray, lookbehind: int, lookahead: int) -> np.ndarray:
    """Frame indices of the window(s) of ``target``: [L] for an int, [N, L] for an array of targets."""
    offsets = np.arange(-lookbehind, lookahead + 1, dtype=np.int64)
    t = np.asarray(target, dtype=np.int64)
    return t[..., None] + offsets


def evenly_spaced(indices: np.ndarray, at_most: int) -> np.ndarray:
    """At most ``at_most`` of ``indices``, evenly spaced from the first to the last (all if fewer)."""
    indices = np.asarray(indices)
    if len(indices) <= at_most:
        return indices
    return indices[np.linspace(0, len(indices) - 1, max(1, at_most)).round().astype(np.int64)]
