"""Reader for an RGB video file plus depth/ PNGs, frames.csv, force.csv and camera.json; video decoding helpers."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from forcevision.data.formats.folder import (
    FolderFormatError,
    Progress,
    drop_unreadable,
    image_files,
    read_camera,
    read_images,
    sync_streams,
    synced_recording,
)
from forcevision.data.recording import Recording

VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".m4v", ".webm")


class VideoFormatError(FolderFormatError):
    """The video file or its companions are missing or inconsistent; the message names the file."""


def find_video(root: Path, video: str | None = None) -> Path:
    """The video file of ``root``: the one named, else the single video file in it."""
    if video is not None:
        path = Path(video) if Path(video).is_absolute() else root / video
        if not path.is_file():
            raise VideoFormatError(f"missing video file {path}")
        return path
    found = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
    if not found:
        raise VideoFormatError(f"no video file ({', '.join(VIDEO_SUFFIXES)}) in {root}")
    if len(found) > 1:
        raise VideoFormatError(
            f"{root} holds several video files ({', '.join(p.name for p in found)}); pass video="
        )
    return found[0]


def count_frames(path: Path) -> int:
    """The number of decodable frames of a video (decoded, since container counts can be wrong)."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise VideoFormatError(f"cannot open video {path}")
    n = 0
    try:
        while cap.grab():
            n += 1
    finally:
        cap.release()
    return n


def container_fps(path: Path) -> float | None:
    """The frame rate the container declares (None when it declares none usable)."""
    cap = cv2.VideoCapture(str(path))
    try:
        rate = float(cap.get(cv2.CAP_PROP_FPS)) if cap.isOpened() else 0.0
    finally:
        cap.release()
    return rate if math.isfinite(rate) and 0 < rate <= 1000 else None


def frame_times_ms(path: Path) -> np.ndarray:
    """Each decodable frame's presentation time in ms (``CAP_PROP_POS_MSEC`` after each grab), float64 [N].

    Decodes every frame (container frame counts can be wrong); the caller checks that the times increase.
    """
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise VideoFormatError(f"cannot open video {path}")
    times: list[float] = []
    try:
        while cap.grab():
            times.append(float(cap.get(cv2.CAP_PROP_POS_MSEC)))
    finally:
        cap.release()
    return np.asarray(times, dtype=np.float64)


def read_video(path: Path, keep: list[int], progress: Progress | None = None) -> np.ndarray:
    """The frames ``keep`` (sorted 0-based indices) of a video as RGB uint8 [K,H,W,3]."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise VideoFormatError(f"cannot open video {path}")
    wanted = set(keep)
    out: np.ndarray | None = None
    k = 0
    try:
        for i in range(keep[-1] + 1 if keep else 0):
            if not cap.grab():
                raise VideoFormatError(f"video {path} ended at frame {i}; frame {keep[-1]} is needed")
            if i not in wanted:
                continue
            ok, img = cap.retrieve()
            if not ok or img is None or img.ndim != 3:
                raise VideoFormatError(f"video {path}: cannot decode frame {i}")
            if out is None:
                out = np.empty((len(keep), *img.shape), dtype=np.uint8)
            elif img.shape != out.shape[1:]:
                raise VideoFormatError(
                    f"video {path}: frame {i} has size {img.shape}, frame 0 {out.shape[1:]}"
                )
            cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=out[k])
            k += 1
            if progress is not None:
                progress(1)
    finally:
        cap.release()
    assert out is not None
    return out


def read_video_recording(
    root: str | Path,
    *,
    video: str | None = None,
    sync: Mapping[str, Any] | None = None,
    on_error: str = "raise",
    rebias: Mapping[str, Any] | None = None,
    name: str | None = None,
    progress: Callable[[int], Progress] | None = None,
) -> Recording:
    """Read a video recording: frame i of the video pairs with depth/ file i and frames.csv frame i."""
    root = Path(root)
    if not root.is_dir():
        raise VideoFormatError(f"missing folder {root}")
    intr, depth_scale = read_camera(root)
    path = find_video(root, video)
    depth_files = image_files(root / "depth")
    n_video = count_frames(path)
    if n_video != len(depth_files):
        raise VideoFormatError(
            f"video {path} has {n_video} frames but {root / 'depth'} has {len(depth_files)}"
        )
    frame_t, res = sync_streams(root, n_video, sync or {}, on_error, rebias)
    keep = res.indices.tolist()
    tick = progress(2 * len(keep)) if progress else None
    rgb = read_video(path, keep, progress=tick)
    bad: dict[int, str] = {}
    depth = read_images([depth_files[i] for i in keep], True, tick, on_error, bad)
    rgb, depth, res = drop_unreadable(rgb, depth, res, bad)
    return synced_recording(root, name, "video", rgb, depth, frame_t, res, intr, depth_scale, video=path.name)
