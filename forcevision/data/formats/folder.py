"""Reader for a generic layout: rgb/ (PNG or JPEG) and depth/ (16-bit PNG) folders, frames.csv, force.csv,
camera.json."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from forcevision.data.formats.errors import FolderFormatError, UnreadableFrameError
from forcevision.data.formats.force_log import first_frame_ns, read_force_log
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.sync import MAX_FORCE, MAX_STAMP_NS, SyncError, SyncResult, synchronise

IMAGE_SUFFIXES = (".png",)  # depth: 16-bit PNG only (JPEG holds 8 bits)
RGB_SUFFIXES = (".png", ".jpg", ".jpeg")
STAMP_COLUMNS = ("t_ns", "stamp")
FORCE_COLUMNS = ("fx", "fy", "fz")

Progress = Callable[[int], None]


def read_camera(root: Path) -> tuple[Intrinsics, float]:
    """Intrinsics and depth_scale (metres per depth unit) from ``camera.json``."""
    path = root / "camera.json"
    if not path.is_file():
        raise FolderFormatError(f"missing file {path} (needs fx, fy, cx, cy, depth_scale)")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise FolderFormatError(f"{path}: not valid JSON ({exc})") from None
    try:
        vals = {k: float(doc[k]) for k in ("fx", "fy", "cx", "cy", "depth_scale")}
    except KeyError as exc:
        raise FolderFormatError(f"{path}: missing key {exc}") from None
    except (TypeError, ValueError) as exc:
        raise FolderFormatError(f"{path}: non-numeric value ({exc})") from None
    if not all(math.isfinite(v) for v in vals.values()) or vals["depth_scale"] <= 0:
        raise FolderFormatError(f"{path}: values must be finite and depth_scale > 0, got {vals}")
    return Intrinsics(vals["fx"], vals["fy"], vals["cx"], vals["cy"]), vals["depth_scale"]


def image_files(folder: Path, suffixes: tuple[str, ...] = IMAGE_SUFFIXES) -> list[Path]:
    """The frames of ``folder`` (files with one of ``suffixes``) sorted by name."""
    if not folder.is_dir():
        raise FolderFormatError(f"missing folder {folder}")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes)
    if not files:
        raise FolderFormatError(f"no {' or '.join(suffixes)} frames in {folder}")
    return files


def _is_blank(row: list[str]) -> bool:
    return not row or all(not c.strip() for c in row)


def _csv_text(path: Path) -> io.StringIO:
    """A CSV file's text for ``csv.reader`` (UTF-8; a spreadsheet's BOM is dropped); other bytes name the file."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return io.StringIO(fh.read(), newline="")
    except UnicodeDecodeError as exc:
        raise FolderFormatError(f"{path} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _stamp_problem(stamp: int) -> str | None:
    if 0 <= stamp <= MAX_STAMP_NS:
        return None
    return f"stamp {stamp} is out of range (nanoseconds, 0..2**63-1)"


def _csv_rows(path: Path) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """Header and (line, row) pairs; blank rows inside the data are kept (callers report them)."""
    if not path.is_file():
        raise FolderFormatError(f"missing file {path}")
    with _csv_text(path) as fh:
        reader = csv.reader(fh)
        try:
            header = [c.strip() for c in next(reader)]
        except StopIteration:
            raise FolderFormatError(f"{path} is empty") from None
        rows = [(reader.line_num, row) for row in reader]
    while rows and _is_blank(rows[-1][1]):  # trailing blank lines are harmless
        rows.pop()
    if not rows:
        raise FolderFormatError(f"{path} has no data rows")
    return header, rows


def _stamp_col(path: Path, header: list[str]) -> int:
    for name in STAMP_COLUMNS:
        if name in header:
            return header.index(name)
    raise FolderFormatError(f"{path} has no timestamp column ({' or '.join(STAMP_COLUMNS)}); header {header}")


def read_frame_stamps(path: Path, n_frames: int) -> tuple[np.ndarray, list[int]]:
    """Per-frame stamps (int64 ns) from frames.csv (``frame`` = 0-based index), with their file lines."""
    header, rows = _csv_rows(path)
    if "frame" not in header:
        raise FolderFormatError(f"{path} has no column 'frame'; header {header}")
    fcol, scol = header.index("frame"), _stamp_col(path, header)
    stamps = np.full(n_frames, -1, dtype=np.int64)
    lines = [0] * n_frames
    for line, row in rows:
        if _is_blank(row):
            raise FolderFormatError(f"{path}, line {line}: empty row")
        try:
            frame, stamp = int(row[fcol]), int(row[scol])
        except (IndexError, ValueError):
            raise FolderFormatError(f"{path}, line {line}: missing or unparsable value in {row!r}") from None
        if _stamp_problem(stamp):
            raise FolderFormatError(f"{path}, line {line}: {_stamp_problem(stamp)}")
        if not 0 <= frame < n_frames:
            raise FolderFormatError(f"{path}, line {line}: frame {frame} out of range 0..{n_frames - 1}")
        if lines[frame]:
            raise FolderFormatError(
                f"{path}, line {line}: frame {frame} already given on line {lines[frame]}"
            )
        stamps[frame], lines[frame] = stamp, line
    missing = [i for i in range(n_frames) if not lines[i]]
    if missing:
        raise FolderFormatError(
            f"{path} has {len(rows)} rows for {n_frames} frames; no stamp for frame(s) {missing[:10]}"
        )
    return stamps, lines


def read_force_csv(
    path: Path, on_error: str = "raise", skipped: list[str] | None = None
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Force stamps int64 [M], values float32 [M,3] and file lines from force.csv (t_ns,fx,fy,fz).

    With ``on_error="skip"`` empty, unparsable and non-finite rows are left out and described in ``skipped``.
    """
    header, rows = _csv_rows(path)
    scol = _stamp_col(path, header)
    missing = [c for c in FORCE_COLUMNS if c not in header]
    if missing:
        raise FolderFormatError(f"{path} has no column(s) {missing}; header {header}")
    cols = [header.index(c) for c in FORCE_COLUMNS]
    stamps, values, lines = [], [], []
    for line, row in rows:
        problem = None
        if _is_blank(row):
            problem = f"{path}, line {line}: empty row"
        else:
            try:
                stamp = int(row[scol])
                vals = [float(row[c]) for c in cols]
            except (IndexError, ValueError):
                problem = f"{path}, line {line}: missing or unparsable value in {row!r}"
            else:
                if _stamp_problem(stamp):
                    problem = f"{path}, line {line}: {_stamp_problem(stamp)}"
                elif not all(math.isfinite(v) and abs(v) <= MAX_FORCE for v in vals):
                    problem = f"{path}, line {line}: non-finite force {vals} (as float32)"
        if problem is not None:
            if on_error != "skip":
                raise FolderFormatError(problem + " (on_error=skip drops such rows)")
            if skipped is not None:
                skipped.append(problem)
            continue
        stamps.append(stamp)
        values.append(vals)
        lines.append(line)
    if not stamps:
        raise FolderFormatError(f"{path}: every data row was skipped as unusable")
    return (
        np.asarray(stamps, dtype=np.int64),
        np.asarray(values, dtype=np.float32).reshape(-1, 3),
        lines,
    )


def decode_png(path: Path, depth: bool) -> np.ndarray:
    """One frame: RGB uint8 [H,W,3] or depth uint16 [h,w]; truncated/undecodable/8-bit depth raise."""
    data = path.read_bytes()
    if path.suffix.lower() == ".png" and b"IEND" not in data[-16:]:
        raise UnreadableFrameError(f"image {path} is truncated (no PNG end chunk)")
    if path.suffix.lower() in (".jpg", ".jpeg") and b"\xff\xd9" not in data[-16:]:
        raise UnreadableFrameError(f"image {path} is truncated (no JPEG end marker)")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED if depth else cv2.IMREAD_COLOR)
    if img is None:
        raise UnreadableFrameError(f"cannot decode image {path}")
    if depth:
        if img.dtype == np.uint8:
            raise FolderFormatError(
                f"depth image {path} is 8-bit; depth must be single-channel 16-bit (units of depth_scale m)"
            )
        if img.dtype != np.uint16 or img.ndim != 2:
            raise FolderFormatError(
                f"depth image {path} must be single-channel 16-bit, got {img.dtype} with shape {img.shape}"
            )
        return img
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_images(
    files: list[Path],
    depth: bool,
    progress: Progress | None = None,
    on_error: str = "raise",
    unreadable: dict[int, str] | None = None,
) -> np.ndarray:
    """Decode ``files`` into one array, checking every frame has the first frame's size.

    With ``on_error="skip"`` a truncated/undecodable file leaves its slot zero and is recorded in
    ``unreadable`` (position → message); the caller drops those frames.
    """
    out: np.ndarray | None = None
    first: Path | None = None
    for i, path in enumerate(files):
        try:
            img = decode_png(path, depth)
        except UnreadableFrameError as exc:
            if on_error != "skip":
                raise UnreadableFrameError(f"{exc} (on_error=skip drops such frames)") from None
            if unreadable is not None:
                unreadable[i] = str(exc)
            if progress is not None:
                progress(1)
            continue
        if out is None:
            out, first = np.zeros((len(files), *img.shape), dtype=img.dtype), path
        elif img.shape != out.shape[1:]:
            assert first is not None
            raise FolderFormatError(
                f"image {path} has size {img.shape}, but the first frame {first.name} has {out.shape[1:]}"
            )
        out[i] = img
        if progress is not None:
            progress(1)
    if out is None:
        raise FolderFormatError(f"no decodable frame among {len(files)} files in {files[0].parent}")
    return out


def drop_unreadable(rgb: np.ndarray, depth: np.ndarray, res: SyncResult, unreadable: Mapping[int, str]):
    """Remove the frames (positions in ``res.indices``) whose rgb or depth file could not be read."""
    if not unreadable:
        return rgb, depth, res
    keep = np.ones(len(res.indices), dtype=bool)
    keep[sorted(unreadable)] = False
    if not keep.any():
        raise FolderFormatError(f"every frame was unreadable; first: {unreadable[min(unreadable)]}")
    report = res.report
    report.dropped_unreadable_frame += int((~keep).sum())
    report.frames_kept = int(keep.sum())
    report.notes.extend(f"skipped {msg}" for _, msg in sorted(unreadable.items()))
    return rgb[keep], depth[keep], SyncResult(res.indices[keep], res.force[keep], report)


#: options of format=folder (and video) that read the force log as video_csv does (conf/ingest.yaml)
FORCE_LOG_OPTIONS = ("force_csv", "time_column", "time_unit", "force_columns", "fps", "video_start")


def _force_log_frame_times(
    root: Path, n_frames: int, options: Mapping[str, Any], on_error: str
) -> tuple[Any, np.ndarray, list[int] | None, str, str]:
    """The force log the options describe and the frame times on its clock (frames.csv, else ``fps``)."""
    force_csv = Path(str(options.get("force_csv") or "force.csv")).expanduser()
    force_csv = force_csv if force_csv.is_absolute() else root / force_csv
    log = read_force_log(
        force_csv,
        time_column=options.get("time_column"),
        time_unit=str(options.get("time_unit") or "auto"),
        force_columns=options.get("force_columns"),
        on_error=on_error,
    )
    fps = options.get("fps")
    frames_csv = root / "frames.csv"
    if fps is None:
        if options.get("video_start") is not None:
            raise ValueError(
                "video_start: sets the first frame's time when frame times come from fps=; give fps"
            )
        if not frames_csv.is_file():
            raise FolderFormatError(f"missing file {frames_csv} (frame,t_ns per frame); or give fps=")
        frame_t, lines = read_frame_stamps(frames_csv, n_frames)
        return log, frame_t, lines, str(frames_csv), f"{frames_csv.name} (ns)"
    if isinstance(fps, bool) or not float(fps) > 0:
        raise ValueError(f"fps: expected frames per second > 0, got {fps!r}")
    start, how = first_frame_ns(options.get("video_start"), log)
    frame_t = start + np.round(np.arange(n_frames) * (1e9 / float(fps))).astype(np.int64)
    return (
        log,
        frame_t,
        None,
        f"{root / 'rgb'} (frame index / {float(fps):g} fps)",
        f"index / fps; start {how}",
    )


def sync_streams(
    root: Path,
    n_frames: int,
    sync: Mapping[str, Any],
    on_error: str,
    rebias: Mapping[str, Any] | None,
    force_log: Mapping[str, Any] | None = None,
):
    """frames.csv + force.csv of ``root`` synchronised (see forcevision.data.sync).

    ``force_log`` (any of :data:`FORCE_LOG_OPTIONS`): the force CSV read as video_csv reads its log (its own
    time column and unit, named or detected force columns, another file name) and, with ``fps``, frame
    times counted from the first frame instead of frames.csv; empty → force.csv as t_ns,fx,fy,fz.
    """
    options = {k: v for k, v in (force_log or {}).items() if v is not None and v != "auto"}
    unknown = sorted(set(options) - set(FORCE_LOG_OPTIONS))
    if unknown:
        raise ValueError(
            f"unknown force-log option(s) {', '.join(unknown)}; valid: {', '.join(FORCE_LOG_OPTIONS)}"
        )
    skipped: list[str] = []
    notes: list[str] = []
    if options:
        log, frame_t, frame_lines, frame_label, how = _force_log_frame_times(
            root, n_frames, options, on_error
        )
        force_t, force, force_lines, force_label = log.stamps, log.force, log.lines, str(log.path)
        skipped = list(log.skipped)
        notes = [log.describe(), f"frame times: {how}"]
    else:
        frames_csv, force_csv = root / "frames.csv", root / "force.csv"
        frame_t, frame_lines = read_frame_stamps(frames_csv, n_frames)
        force_t, force, force_lines = read_force_csv(force_csv, on_error, skipped)
        frame_label, force_label = str(frames_csv), str(force_csv)
    try:
        res = synchronise(
            frame_t,
            force_t,
            force,
            method=str(sync.get("method", "nearest")),
            tolerance_ms=float(sync.get("tolerance_ms", 10.0)),
            on_error=on_error,
            rebias=rebias,
            frame_label=frame_label,
            force_label=force_label,
            frame_lines=frame_lines,
            force_lines=force_lines,
        )
    except SyncError as exc:
        raise FolderFormatError(str(exc)) from None
    res.report.dropped_bad_force_row = len(skipped)
    res.report.notes.extend([*notes, *(f"skipped {msg}" for msg in skipped)])
    return frame_t, res


def read_folder(
    root: str | Path,
    *,
    sync: Mapping[str, Any] | None = None,
    on_error: str = "raise",
    rebias: Mapping[str, Any] | None = None,
    name: str | None = None,
    progress: Callable[[int], Progress] | None = None,
    **force_log: Any,
) -> Recording:
    """Read a folder recording; only frames with a force sample within tolerance are decoded and kept.

    ``progress(total)`` may return a callback advanced once per decoded frame; ``force_log``: any of
    :data:`FORCE_LOG_OPTIONS` (see :func:`sync_streams`).
    """
    root = Path(root)
    if not root.is_dir():
        raise FolderFormatError(f"missing folder {root}")
    intr, depth_scale = read_camera(root)
    rgb_files, depth_files = image_files(root / "rgb", RGB_SUFFIXES), image_files(root / "depth")
    rgb_names, depth_names = {p.name for p in rgb_files}, {p.name for p in depth_files}
    if len(rgb_files) != len(depth_files):  # names may differ between the folders; counts may not
        only_rgb, only_depth = sorted(rgb_names - depth_names), sorted(depth_names - rgb_names)
        detail = "; ".join(
            f"missing from {root / sub}: {', '.join(names[:10])}"
            for sub, names in (("rgb", only_depth), ("depth", only_rgb))
            if names
        )
        raise FolderFormatError(
            f"{root / 'rgb'} has {len(rgb_files)} frames but {root / 'depth'} has {len(depth_files)}"
            + (f" ({detail})" if detail else "")
        )
    frame_t, res = sync_streams(root, len(rgb_files), sync or {}, on_error, rebias, force_log)
    keep = res.indices.tolist()
    tick = progress(2 * len(keep)) if progress else None
    bad: dict[int, str] = {}
    rgb = read_images([rgb_files[i] for i in keep], False, tick, on_error, bad)
    depth = read_images([depth_files[i] for i in keep], True, tick, on_error, bad)
    rgb, depth, res = drop_unreadable(rgb, depth, res, bad)
    return synced_recording(root, name, "folder", rgb, depth, frame_t, res, intr, depth_scale)


def synced_recording(
    root: Path,
    name: str | None,
    fmt: str,
    rgb: np.ndarray,
    depth: np.ndarray,
    frame_t: np.ndarray,
    res: Any,
    intr: Intrinsics,
    depth_scale: float,
    **meta: Any,
) -> Recording:
    """The Recording of the kept frames of a synchronised source, with its provenance in meta."""
    return Recording(
        name=name or root.name,
        rgb=rgb,
        depth=depth,
        force=res.force,
        t=frame_t[res.indices],
        intrinsics=intr,
        depth_scale=depth_scale,
        force_axis=2,
        meta={"source": str(root), "format": fmt, **meta, "sync": res.report.to_dict(), "n_frames": len(rgb)},
    )
