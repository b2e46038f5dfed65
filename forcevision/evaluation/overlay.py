"""Predicted force drawn onto video frames: a vertical force bar and a scrolling trace of recent forces.

:func:`draw_overlay` is pure (a new frame from a frame and a few numbers), so the drawing is testable
without a video; :func:`write_overlay_video` runs every frame through it into ``overlay.mp4`` (OpenCV,
mp4v), or a MJPG ``.avi`` beside it with a warning where the mp4 writer cannot open, under a temporary
name and then renamed. Frames and colours are RGB; only the writer converts to OpenCV's BGR.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from forcevision.utils.outputs import sibling_tempfile

__all__ = [
    "ALARM_COLOUR",
    "BAR_COLOUR",
    "CODECS",
    "draw_overlay",
    "history_window",
    "write_overlay_video",
]

#: RGB colour of the force bar and trace (no threshold, or |force| below it)
BAR_COLOUR = (60, 200, 90)
#: RGB colour of the bar at or above the excess-force threshold, and of the threshold marks
ALARM_COLOUR = (235, 45, 45)
TRACE_COLOUR = (255, 215, 60)
AXIS_COLOUR = (170, 170, 170)
TEXT_COLOUR = (255, 255, 255)
#: how much of the frame shows through the dark panels behind the bar and the trace
PANEL_SHADE = 0.45
#: (fourcc, suffix) tried in order: mp4v in .mp4, then MJPG in .avi
CODECS: tuple[tuple[str, str], ...] = (("mp4v", ".mp4"), ("MJPG", ".avi"))


def _shade(img: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> None:
    """Darken a rectangle of ``img`` in place (a translucent panel)."""
    region = img[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)]
    region[:] = (region.astype(np.float32) * PANEL_SHADE).astype(np.uint8)


def _alarm(force: float, threshold: float | None) -> bool:
    """Whether |force| reaches the excess-force threshold."""
    return threshold is not None and math.isfinite(force) and abs(force) >= threshold


def _draw_bar(img: np.ndarray, force: float, threshold: float | None, max_force: float, box: tuple) -> None:
    """The force bar in ``box`` (x0, y0, x1, y1): filled from the bottom to |force| / max_force."""
    x0, y0, x1, y1 = box
    _shade(img, x0, y0, x1, y1)
    height = y1 - y0
    if math.isfinite(force):
        level = min(abs(force) / max_force, 1.0)
        top = y1 - round(level * height)
        colour = ALARM_COLOUR if _alarm(force, threshold) else BAR_COLOUR
        if top < y1:
            cv2.rectangle(img, (x0, top), (x1 - 1, y1 - 1), colour, thickness=-1)
    if threshold is not None and threshold < max_force:
        mark = y1 - round(threshold / max_force * height)
        cv2.line(img, (x0, mark), (x1 - 1, mark), ALARM_COLOUR, 1)


def _draw_trace(
    img: np.ndarray, history: np.ndarray, threshold: float | None, max_force: float, box: tuple
) -> None:
    """The trace of ``history`` in ``box``: oldest at the left, ±max_force at the edges, zero in the middle."""
    x0, y0, x1, y1 = box
    if x1 - x0 < 3 or y1 - y0 < 3:
        return
    _shade(img, x0, y0, x1, y1)
    mid, half = (y0 + y1 - 1) / 2.0, (y1 - y0 - 1) / 2.0

    def y_of(value: float) -> int:
        return round(mid - max(-1.0, min(1.0, value / max_force)) * half)

    cv2.line(img, (x0, round(mid)), (x1 - 1, round(mid)), AXIS_COLOUR, 1)
    if threshold is not None and threshold < max_force:
        for sign in (1.0, -1.0):
            cv2.line(img, (x0, y_of(sign * threshold)), (x1 - 1, y_of(sign * threshold)), ALARM_COLOUR, 1)
    n = len(history)
    if n < 2:
        return
    xs = x0 + np.arange(n) * (x1 - 1 - x0) / (n - 1)
    finite = np.isfinite(history)
    # one polyline per run of frames with a prediction (gaps stay gaps)
    edges = np.flatnonzero(np.diff(np.r_[0, finite.astype(np.int8), 0]))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        pts = np.array([[round(xs[i]), y_of(float(history[i]))] for i in range(start, stop)], np.int32)
        cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, TRACE_COLOUR, 1, lineType=cv2.LINE_AA)


def draw_overlay(
    frame_rgb: np.ndarray,
    force: float | None,
    history: Sequence[float] | np.ndarray,
    threshold: float | None,
    max_force: float,
) -> np.ndarray:
    """A copy of ``frame_rgb`` (uint8 [H, W, 3]) with the force drawn on it, the same size.

    A vertical bar at the right shows |force| / ``max_force`` (N), in the alarm colour when |force| ≥
    ``threshold`` (N; None → never); a panel at the bottom traces ``history`` (the recent forces, oldest
    first, NaN where a frame has no prediction) between ±max_force; the value is written at the top
    left. ``force`` None or NaN (a frame without a full window) leaves the bar empty.
    """
    frame = np.asarray(frame_rgb)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"draw_overlay: frame must be uint8 [H, W, 3] RGB, got {frame.dtype} {frame.shape}")
    if not (math.isfinite(max_force) and max_force > 0):
        raise ValueError(f"max_force must be a positive number of newtons, got {max_force!r}")
    if threshold is not None and not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive number of newtons or None, got {threshold!r}")
    img = np.ascontiguousarray(frame).copy()
    value = float("nan") if force is None else float(force)
    h, w = img.shape[:2]
    margin = max(2, round(0.02 * min(h, w)))
    bar_w = max(4, w // 16)
    bar = (w - margin - bar_w, margin, w - margin, h - margin)
    _draw_bar(img, value, threshold, float(max_force), bar)
    trace_h = max(8, h // 4)
    trace = (margin, h - margin - trace_h, bar[0] - margin, h - margin)
    _draw_trace(img, np.asarray(history, dtype=np.float64).reshape(-1), threshold, float(max_force), trace)
    scale = max(0.3, min(h, w) / 480.0)
    text = f"{value:+.1f} N" if math.isfinite(value) else "no window"
    colour = ALARM_COLOUR if _alarm(value, threshold) else TEXT_COLOUR
    baseline = margin + round(22 * scale)
    cv2.putText(img, text, (margin, baseline), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return img


def history_window(forces: np.ndarray, frame: int, length: int) -> np.ndarray:
    """The ``length`` forces up to and including ``frame``, NaN-padded before the first frame (so the
    trace scrolls at a fixed rate from the start)."""
    start = frame + 1 - length
    out = np.full(length, np.nan, np.float64)
    out[max(0, -start) :] = forces[max(0, start) : frame + 1]
    return out


def _open_writer(path: Path, size: tuple[int, int], fps: float) -> tuple[cv2.VideoWriter, Path, Path]:
    """A writer for the first codec of CODECS that opens: (writer, temporary file, final path)."""
    for i, (fourcc, suffix) in enumerate(CODECS):
        final = path.with_suffix(suffix)
        fd, tmp = sibling_tempfile(final, suffix=suffix)
        os.close(fd)
        writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*fourcc), float(fps), size)
        if writer.isOpened():
            if i > 0:
                warnings.warn(
                    f"overlay: the {CODECS[0][0]} {CODECS[0][1]} writer did not open; writing {final} "
                    f"({fourcc}) instead",
                    RuntimeWarning,
                    stacklevel=3,
                )
            return writer, Path(tmp), final
        writer.release()
        Path(tmp).unlink(missing_ok=True)
    tried = ", ".join(f"{c} {s}" for c, s in CODECS)
    raise ValueError(f"overlay: cannot open a video writer for {path} ({tried}); overlay=false skips it")


def write_overlay_video(
    path: str | os.PathLike[str],
    frames: Sequence[np.ndarray] | np.ndarray,
    forces: np.ndarray,
    fps: float,
    threshold: float | None,
    max_force: float,
    trace_s: float = 5.0,
) -> Path:
    """Write every RGB frame with its overlay (force bar, trace of the last ``trace_s`` seconds) to a video.

    ``forces`` has one value per frame (NaN: no prediction). The video goes to ``path`` (mp4v), else to
    ``path`` with ``.avi`` (MJPG, with a RuntimeWarning); written under a temporary name and renamed, at
    ``fps`` frames per second. Returns the path written.
    """
    path = Path(path)
    forces = np.asarray(forces, dtype=np.float64).reshape(-1)
    if len(frames) != len(forces):
        raise ValueError(f"overlay: {len(frames)} frames but {len(forces)} forces")
    if len(frames) == 0:
        raise ValueError("overlay: no frames to write")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive frame rate, got {fps!r}")
    if not (math.isfinite(trace_s) and trace_s > 0):
        raise ValueError(f"trace_s must be a positive number of seconds, got {trace_s!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = np.asarray(frames[0]).shape[:2]
    length = max(2, round(trace_s * fps))
    writer, tmp, final = _open_writer(path, (int(w), int(h)), fps)
    try:
        for i in range(len(forces)):
            force = forces[i] if math.isfinite(forces[i]) else None
            drawn = draw_overlay(
                np.asarray(frames[i]), force, history_window(forces, i, length), threshold, max_force
            )
            writer.write(cv2.cvtColor(drawn, cv2.COLOR_RGB2BGR))
        writer.release()
        os.replace(tmp, final)
    except BaseException:
        writer.release()
        tmp.unlink(missing_ok=True)
        raise
    return final
