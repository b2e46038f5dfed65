"""Reader for a plain video + force CSV pair: a screen recording and a force-sensor log with its own clock.

No frames.csv, depth or camera.json: each frame's time is the container's presentation time
(``CAP_PROP_POS_MSEC``; frame index / fps where the container has none), placed on the CSV's clock by
``video_start`` (the CSV time of the first frame; ``csv_start`` = the earliest CSV time). The force is
then attached by :func:`forcevision.data.sync.synchronise`, and the recording is RGB-only: its depth
is an empty ``[T, 0, 0]`` array, which the store keeps and compositions needing depth refuse.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.data.formats.folder import Progress, synced_recording
from forcevision.data.formats.force_log import CSV_START, first_frame_ns, read_force_log
from forcevision.data.formats.video import (
    VideoFormatError,
    container_fps,
    find_video,
    frame_times_ms,
    read_video,
)
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.sync import SyncError, synchronise

__all__ = ["CSV_START", "NO_DEPTH_INTRINSICS", "VideoCsvFormatError", "frame_times_ns", "read_video_csv"]

#: ``video_start=csv_start``: the first frame is at the earliest time of the force CSV
#: placeholder intrinsics of a recording without depth (nothing back-projects it)
NO_DEPTH_INTRINSICS = Intrinsics(1.0, 1.0, 0.0, 0.0)


class VideoCsvFormatError(VideoFormatError):
    """The video or force CSV is missing, malformed, or they do not overlap in time; names the file."""


def _csv_of(source: Path, video: Path, force_csv: str | None) -> Path:
    """The force CSV: ``force_csv`` (relative to a source folder when not found as given), else
    ``<video stem>.csv`` beside the video, else the single .csv of a source folder."""
    if force_csv is not None:
        path = Path(str(force_csv)).expanduser()
        if not path.is_file() and source.is_dir() and not path.is_absolute():
            path = source / path
        if not path.is_file():
            raise VideoCsvFormatError(f"force_csv: missing file {path}")
        return path
    beside = video.with_suffix(".csv")
    if beside.is_file():
        return beside
    if source.is_dir():
        found = sorted(p for p in source.iterdir() if p.is_file() and p.suffix.lower() == ".csv")
        if len(found) == 1:
            return found[0]
        if found:
            names = ", ".join(p.name for p in found)
            raise VideoCsvFormatError(f"{source} holds several CSV files ({names}); pick one with force_csv=")
    raise VideoCsvFormatError(f"no force CSV for video {video} (no {beside.name} beside it); give force_csv=")


def frame_times_ns(path: Path, fps: float | None = None) -> tuple[np.ndarray, str]:
    """Each frame's time in ns from the first frame, int64 [N], and where it came from.

    The container's presentation times when they strictly increase, else frame index / fps (the
    container's rate, or ``fps`` which, when given, always wins).
    """
    ms = frame_times_ms(path)
    if len(ms) == 0:
        raise VideoCsvFormatError(f"video {path} has no decodable frame")
    why = ""
    if fps is None:
        steps = np.diff(ms)
        if np.isfinite(ms).all() and (steps > 0).all() and (len(ms) > 1 or ms[0] == 0):
            return np.round((ms - ms[0]) * 1e6).astype(np.int64), "container presentation times"
        why = "the container's times do not increase; "
        fps = container_fps(path)
        if fps is None:
            raise VideoCsvFormatError(
                f"video {path}: no usable frame times or frame rate; give fps=<frames/s>"
            )
    elif not 0 < float(fps) <= 1000:
        raise ValueError(f"fps: must be in (0, 1000] frames/s, got {fps}")
    step = 1e9 / float(fps)
    return np.round(np.arange(len(ms)) * step).astype(np.int64), f"{why}frame index / {float(fps):g} fps"


def _span(a: int, b: int, unit: str) -> str:
    scale = {"ns": 1, "us": 1e3, "ms": 1e6, "s": 1e9}[unit]
    return f"{a / scale:.6g}..{b / scale:.6g} {unit} ({(b - a) / 1e9:.3f} s long)"


def read_video_csv(
    source: str | Path,
    *,
    force_csv: str | None = None,
    video: str | None = None,
    time_column: str | None = None,
    time_unit: str = "auto",
    force_columns: Sequence[str] | str | None = None,
    video_start: Any = None,
    fps: float | None = None,
    sync: Mapping[str, Any] | None = None,
    on_error: str = "raise",
    rebias: Mapping[str, Any] | None = None,
    name: str | None = None,
    progress: Callable[[int], Progress] | None = None,
) -> Recording:
    """Read a video file (or the one video of a folder) and its force CSV into an RGB-only Recording.

    Frames without a force sample within ``sync.tolerance_ms`` (frames before or after the log, say) are
    dropped and counted; only kept frames are decoded. ``progress(total)`` may return a per-frame callback.
    """
    source = Path(source).expanduser()
    if source.is_dir():
        path = find_video(source, video)
    elif source.is_file():
        if video is not None:
            raise ValueError(f"video: picks the video of a source folder; source '{source}' is a file")
        path = source
    else:
        raise VideoCsvFormatError(f"missing video file or folder {source}")
    csv_path = _csv_of(source, path, force_csv)
    log = read_force_log(
        csv_path, time_column=time_column, time_unit=time_unit, force_columns=force_columns, on_error=on_error
    )
    rel, times_from = frame_times_ns(path, fps)
    start, start_how = first_frame_ns(video_start, log)
    frame_t = rel + start
    sync = dict(sync or {})
    tol = int(round(float(sync.get("tolerance_ms", 10.0)) * 1e6))
    lo, hi = int(log.stamps.min()), int(log.stamps.max())
    video_span = _span(int(frame_t[0]), int(frame_t[-1]), log.time_unit)
    csv_span = _span(lo, hi, log.time_unit)
    if frame_t[-1] < lo - tol or frame_t[0] > hi + tol:
        raise VideoCsvFormatError(
            f"video {path} and force CSV {csv_path} do not overlap in time: on the CSV's clock the video spans "
            f"{video_span} (video_start {start_how}), the CSV's column '{log.time_column}' spans {csv_span}; "
            "set video_start= to the CSV time of the first frame"
        )
    try:
        res = synchronise(
            frame_t,
            log.stamps,
            log.force,
            method=str(sync.get("method", "nearest")),
            tolerance_ms=float(sync.get("tolerance_ms", 10.0)),
            on_error=on_error,
            rebias=rebias,
            frame_label=str(path),
            force_label=str(csv_path),
            force_lines=log.lines,
        )
    except SyncError as exc:
        raise VideoCsvFormatError(str(exc)) from None
    report = res.report
    report.dropped_bad_force_row = len(log.skipped)
    report.notes.extend(
        [
            log.describe(),
            f"frame times: {times_from}; video_start: {start_how}",
            f"on the CSV's clock the video spans {video_span}, the force CSV {csv_span}",
            "no depth: an RGB-only recording (depth.npy is [T, 0, 0])",
            *(f"skipped {msg}" for msg in log.skipped),
        ]
    )
    keep = res.indices.tolist()
    tick = progress(len(keep)) if progress else None
    rgb = read_video(path, keep, progress=tick)
    depth = np.zeros((len(keep), 0, 0), dtype=np.uint16)
    return synced_recording(
        source,
        name or path.stem,
        "video_csv",
        rgb,
        depth,
        frame_t,
        res,
        NO_DEPTH_INTRINSICS,
        0.001,
        video=path.name,
        force_csv=str(csv_path),
        time_column=log.time_column,
        time_unit=log.time_unit,
        force_columns=log.force_columns,
        video_start_ns=start,
        frame_times=times_from,
        has_depth=False,
    )
