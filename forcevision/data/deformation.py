"""Depth as deformation: each depth frame minus a rest-state depth of the same view.

Tissue that is pressed moves away from the camera by about the indentation, a few millimetres against a
~0.7 m working distance; subtracting a rest-state depth of the same (static) view removes the scene's
shape so that an encoder sees the dimple and the tools instead. The rest state is estimated without force
labels, as a robust per-pixel statistic (the median over valid samples) of the recording's training frames:
instruments and dimples occupy any one pixel for a minority of the frames, so the median is the surface.

The same holds for the image: the per-pixel median of the training frames' RGB is the unpressed, tool-free
scene, and ``rgb_change`` hands an encoder each frame beside it, so that what it sees is what changed (the
shading of a dimple, an instrument) rather than the specimen's texture, which differs from place to place.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Sequence

import numpy as np

from forcevision.data.recording import Recording
from forcevision.data.windows import evenly_spaced

__all__ = [
    "REST_IMAGE_INPUTS",
    "REST_INPUTS",
    "deformation_inputs",
    "estimate_rest_depth",
    "estimate_rest_image",
    "fit_rest_depths",
    "rest_fingerprint",
    "rgb_change_inputs",
    "valid_depth_stack",
]

#: modalities computed from a recording's rest state (their cached features are keyed by it too)
REST_INPUTS = ("deformation", "indentation", "rgb_change")
#: of those, the ones read from the rest image rather than the rest depth
REST_IMAGE_INPUTS = ("rgb_change",)
#: frames read for the estimate at most (evenly spaced); bounds time and memory on long recordings
MAX_REST_FRAMES = 256


def valid_depth_stack(
    depth: np.ndarray, frames: Sequence[int] | np.ndarray | None, max_frames: int, what: str
) -> np.ndarray:
    """Up to ``max_frames`` evenly spaced frames of ``depth`` [T, h, w] among ``frames`` (default all) as
    float32, invalid (≤ 0) samples NaN: what a per-pixel statistic over time reads; errors start with ``what``."""
    depth = np.asarray(depth)
    if depth.ndim != 3 or depth.shape[1] == 0 or depth.shape[2] == 0:
        raise ValueError(f"{what}: expected depth frames [T, h, w], got shape {depth.shape}")
    idx = np.arange(len(depth)) if frames is None else np.unique(np.asarray(frames, dtype=np.int64))
    if len(idx) == 0:
        raise ValueError(f"{what}: no frames to estimate it from")
    stack = depth[evenly_spaced(idx, max_frames)].astype(np.float32)
    stack[stack <= 0] = np.nan
    return stack


def estimate_rest_depth(
    depth: np.ndarray, frames: Sequence[int] | np.ndarray | None = None, max_frames: int = MAX_REST_FRAMES
) -> np.ndarray:
    """Per-pixel median of the valid (non-zero) samples of ``depth[frames]`` (raw units, 0 = invalid).

    ``depth`` is ``[T, h, w]`` (uint16 or float); ``frames`` defaults to all. A pixel with no valid sample
    is 0 (invalid) in the result, which has ``depth``'s dtype. No force label is read.
    """
    depth = np.asarray(depth)
    stack = valid_depth_stack(depth, frames, max_frames, "rest depth")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels → NaN → 0 below
        rest = np.nanmedian(stack, axis=0)
    rest = np.nan_to_num(rest, nan=0.0)
    if np.issubdtype(depth.dtype, np.integer):
        return np.round(rest).astype(depth.dtype)
    return rest.astype(depth.dtype)


def estimate_rest_image(
    rgb: np.ndarray, frames: Sequence[int] | np.ndarray | None = None, max_frames: int = MAX_REST_FRAMES
) -> np.ndarray:
    """Per-pixel, per-channel median of ``rgb[frames]`` (uint8 ``[T, H, W, 3]``) → uint8 ``[H, W, 3]``.

    ``frames`` defaults to all; at most ``max_frames`` of them, evenly spaced, are read. No label is read.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"rest image: expected RGB frames [T, H, W, 3], got shape {rgb.shape}")
    idx = np.arange(len(rgb)) if frames is None else np.unique(np.asarray(frames, dtype=np.int64))
    if len(idx) == 0:
        raise ValueError("rest image: no frames to estimate it from")
    rest = np.median(rgb[evenly_spaced(idx, max_frames)], axis=0)
    return np.round(rest).astype(np.uint8)


def fit_rest_depths(
    recordings: Sequence[Recording], frames: dict[int, np.ndarray], images: bool = False
) -> dict[str, str]:
    """Set ``recording.rest_depth`` (and with ``images``, ``recording.rest_rgb``) for every recording from
    its ``frames`` (the training frames).

    A recording without frames there (held out whole, or evaluated from a checkpoint) uses all of its own
    frames: still no label is read. An RGB-only recording (depth frames of size 0) gets no rest depth
    (None), only its rest image. Returns the source per recording name (``train`` or ``all``), for
    metrics.json.
    """
    sources = {}
    for i, rec in enumerate(recordings):
        own = frames.get(i)
        has_train = own is not None and len(own) > 0
        depth = np.asarray(rec.depth)
        # an RGB-only recording (video_csv): no depth, so no rest depth to fit
        no_depth = depth.ndim == 3 and 0 in depth.shape[1:]
        rec.rest_depth = None if no_depth else estimate_rest_depth(depth, own if has_train else None)
        if images:
            rec.rest_rgb = estimate_rest_image(rec.rgb, own if has_train else None)
        sources[rec.name] = "train" if has_train else "all"
    return sources


def rest_fingerprint(recording: Recording) -> str:
    """A short hash of the recording's rest depth and rest image ('' without either), for feature-cache keys."""
    arrays = [
        a
        for a in (getattr(recording, "rest_depth", None), getattr(recording, "rest_rgb", None))
        if a is not None
    ]
    if not arrays:
        return ""
    h = hashlib.blake2b(digest_size=6)
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def deformation_inputs(recording: Recording, frames: np.ndarray) -> np.ndarray:
    """``[n, 2, h, w]`` float32: depth − rest depth in metres (0 where either is invalid), validity mask.

    Positive values move away from the camera (tissue pushed in); instruments in front of the rest surface
    are negative.
    """
    rest = getattr(recording, "rest_depth", None)
    if rest is None:
        raise ValueError(
            f"recording '{recording.name}' has no rest depth, but an encoder needs 'deformation' "
            "(the data module fits it from the training frames; call fit_rest_depths first)"
        )
    depth = recording.depth[np.asarray(frames, dtype=np.int64)].astype(np.float32)
    rest = np.asarray(rest, dtype=np.float32)[None]
    valid = (depth > 0) & (rest > 0)
    disp = np.where(valid, (depth - rest) * np.float32(recording.depth_scale), np.float32(0.0))
    return np.stack([disp, valid.astype(np.float32)], axis=1)


def rgb_change_inputs(recording: Recording, frames: np.ndarray) -> np.ndarray:
    """``[n, 6, H, W]`` uint8: each frame's RGB (channels 0–2) beside the recording's rest image (3–5).

    The encoder takes the difference itself, so the input stays uint8 and the rest image travels with the
    frame (a streaming predictor hands over the same pair).
    """
    rest = getattr(recording, "rest_rgb", None)
    if rest is None:
        raise ValueError(
            f"recording '{recording.name}' has no rest image, but an encoder needs 'rgb_change' "
            "(the data module fits it from the training frames; call fit_rest_depths(..., images=True) first)"
        )
    rgb = recording.rgb[np.asarray(frames, dtype=np.int64)].transpose(0, 3, 1, 2)
    rest = np.broadcast_to(np.asarray(rest, dtype=np.uint8).transpose(2, 0, 1)[None], rgb.shape)
    return np.ascontiguousarray(np.concatenate([rgb, rest], axis=1))
