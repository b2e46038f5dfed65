"""Depth glitches: whole frames whose depth jumps away from their neighbours, found and repaired without labels.

Consumer RGB-D cameras now and then deliver a depth frame that belongs to another registration or
exposure: the shared real sample (gao2018-liver-1-1) has 48 of 700 such frames, whose median depth is
~35 mm (4.8 %) off the frames around them while the scene has not moved. Every point-cloud or depth
feature of such a frame is noise, and a 15-frame window reads one on average.

A frame is a glitch when most of its pixels (``min_fraction``) differ by more than ``threshold_mm`` from
the per-pixel median of the frames around it (``window`` each side). Tool motion and tissue indentation
move a small part of the image; a glitch moves nearly all of it. Repair
replaces a glitch's depth by that of the nearest good frame (in time), never reading a force.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from forcevision.data.recording import Recording

__all__ = ["GLITCH_ACTIONS", "changed_fraction", "depth_glitches", "handle_depth_glitches"]

GLITCH_ACTIONS = ("keep", "repair")


def _median_shift_mm(depth: np.ndarray, depth_scale: float, window: int, step: int) -> np.ndarray:
    """Per frame: |its median valid depth − the running median of those medians| (mm); cheap, a pre-filter."""
    grid = np.asarray(depth)[:, ::step, ::step]
    medians = (
        np.array([np.median(f[f > 0]) if (f > 0).any() else np.nan for f in grid]) * depth_scale * 1000.0
    )
    running = np.array(
        [np.nanmedian(medians[max(0, i - window) : i + window + 1]) for i in range(len(medians))]
    )
    return np.abs(medians - running)


def changed_fraction(
    depth: np.ndarray,
    depth_scale: float,
    threshold_mm: float = 10.0,
    window: int = 15,
    step: int = 8,
    frames: np.ndarray | None = None,
) -> np.ndarray:
    """Per frame [T]: the share of its valid pixels (on a grid of every ``step``-th pixel) that differ by more
    than ``threshold_mm`` from the per-pixel median of the frames around it (``window`` each side); only
    ``frames`` are measured when given (the others are 0)."""
    grid = np.asarray(depth)[:, ::step, ::step].astype(np.float32) * (depth_scale * 1000.0)
    grid[grid == 0] = np.nan
    out = np.zeros(len(grid))
    for i in range(len(grid)) if frames is None else frames:
        around = grid[max(0, i - window) : i + window + 1]
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a pixel invalid in every frame around
            diff = np.abs(grid[i] - np.nanmedian(around, axis=0))
        valid = np.isfinite(diff)
        out[i] = float((diff[valid] > threshold_mm).mean()) if valid.any() else 0.0
    return out


def depth_glitches(
    depth: np.ndarray,
    depth_scale: float,
    threshold_mm: float = 10.0,
    window: int = 15,
    min_fraction: float = 0.5,
) -> np.ndarray:
    """Boolean mask [T] of glitched depth frames: more than ``min_fraction`` of the frame moved (see the
    module docstring; on the real sample glitches move 85 % of the pixels, presses and tools at most 2.5 %)."""
    if threshold_mm <= 0 or window < 1 or not 0 < min_fraction < 1:
        raise ValueError(
            "depth glitches: threshold_mm must be > 0, window >= 1 and min_fraction in (0, 1); got "
            f"{threshold_mm}, {window}, {min_fraction}"
        )
    # a frame most of whose pixels moved by threshold_mm moves its median by about that much: only frames whose
    # median moved by half of it are measured pixel by pixel (a glitch of the real sample moves it ~35 mm)
    candidates = np.flatnonzero(_median_shift_mm(depth, depth_scale, window, 2) > threshold_mm / 2)
    return changed_fraction(depth, depth_scale, threshold_mm, window, frames=candidates) > min_fraction


def handle_depth_glitches(
    recording: Recording,
    action: str = "keep",
    threshold_mm: float = 10.0,
    window: int = 15,
    min_fraction: float = 0.5,
) -> tuple[Recording, int]:
    """The recording with its depth glitches kept or repaired, and how many were found."""
    if action not in GLITCH_ACTIONS:
        raise ValueError(
            f"data.depth_glitches.action: unknown '{action}'; valid: {', '.join(GLITCH_ACTIONS)}"
        )
    bad = depth_glitches(recording.depth, recording.depth_scale, threshold_mm, window, min_fraction)
    count = int(bad.sum())
    if action == "keep" or count == 0:
        return recording, count
    good = np.flatnonzero(~bad)
    if len(good) == 0:
        raise ValueError(
            f"recording '{recording.name}': every depth frame looks glitched; check the depth stream"
        )
    nearest = good[np.abs(good[None, :] - np.arange(len(bad))[:, None]).argmin(axis=1)]
    depth = np.asarray(recording.depth)[nearest]  # a copy: the source (maybe memory-mapped) is untouched
    repaired = dataclasses.replace(recording, depth=depth)
    repaired.meta = {**recording.meta, "depth_glitches_repaired": count}
    return repaired, count
