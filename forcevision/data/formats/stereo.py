"""Reader for a stereo endoscope's recording: left/ and right/ frames (or left and right videos), frames.csv,
force.csv and a stereo calibration; the depth is computed from the pair (forcevision.data.stereo_depth).

Layout::

    SOURCE/
      left/*.png|*.jpg, right/*.png|*.jpg   the two eyes' frames, sorted by name (or left.mp4 and right.mp4,
                                            any video suffix, decoded in step)
      frames.csv, force.csv                 as the folder layout (frame i of both eyes shares one stamp)
      stereo.yaml                           OpenCV FileStorage: K1, D1, K2, D2, R, T, image size (or calibration=)

The store holds the left image (undistorted where D1 is not zero), the depth registered to it (uint16 mm,
0 where the matcher is not confident) and the left camera's intrinsics K1.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from forcevision.data.formats.errors import FolderFormatError, UnreadableFrameError
from forcevision.data.formats.folder import (
    RGB_SUFFIXES,
    Progress,
    decode_png,
    drop_unreadable,
    image_files,
    sync_streams,
    synced_recording,
)
from forcevision.data.formats.stereo_calibration import read_stereo_calibration
from forcevision.data.formats.video import VIDEO_SUFFIXES, count_frames
from forcevision.data.recording import Recording
from forcevision.data.stereo_depth import StereoRig, depth_to_mm

__all__ = ["CALIBRATION_NAMES", "StereoFormatError", "read_stereo", "stereo_sources"]

#: calibration files looked for in SOURCE when no ``calibration`` is given
CALIBRATION_NAMES = ("stereo.yaml", "stereo.yml")


class StereoFormatError(FolderFormatError):
    """The stereo layout is missing a file or its two eyes disagree; the message names the files."""


def _video(root: Path, eye: str) -> Path | None:
    found = sorted(p for p in root.glob(f"{eye}.*") if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
    if len(found) > 1:
        raise StereoFormatError(f"{root} holds several {eye} videos: {', '.join(p.name for p in found)}")
    return found[0] if found else None


def stereo_sources(root: Path) -> tuple[list[Path], list[Path]] | tuple[Path, Path]:
    """The two eyes of ``root``: (left frame files, right frame files) or (left video, right video)."""
    if (root / "left").is_dir() or (root / "right").is_dir():
        return image_files(root / "left", RGB_SUFFIXES), image_files(root / "right", RGB_SUFFIXES)
    left, right = _video(root, "left"), _video(root, "right")
    if left is None or right is None:
        raise StereoFormatError(
            f"{root}: no stereo frames: need left/ and right/ frame folders (PNG or JPEG) or left and right "
            f"videos ({', '.join('left' + s for s in VIDEO_SUFFIXES[:2])}, …); missing "
            + " and ".join(e for e, v in (("left", left), ("right", right)) if v is None)
        )
    return left, right


def _calibration_path(root: Path, calibration: str | Path | None) -> Path:
    if calibration is not None:
        path = Path(calibration).expanduser()
        return path if path.is_absolute() or path.exists() else root / path
    for name in CALIBRATION_NAMES:
        if (root / name).is_file():
            return root / name
    raise StereoFormatError(
        f"{root}: no stereo calibration ({' or '.join(CALIBRATION_NAMES)}); give stereo.calibration=FILE"
    )


def _video_pairs(left: Path, right: Path, keep: list[int]) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(position in ``keep``, left RGB, right RGB) of the kept frames, both videos decoded in step."""
    caps = [cv2.VideoCapture(str(p)) for p in (left, right)]
    try:
        for cap, path in zip(caps, (left, right), strict=True):
            if not cap.isOpened():
                raise StereoFormatError(f"cannot open video {path}")
        wanted = {i: k for k, i in enumerate(keep)}
        for i in range(keep[-1] + 1 if keep else 0):
            imgs = []
            for cap, path in zip(caps, (left, right), strict=True):
                if not cap.grab():
                    raise StereoFormatError(f"video {path} ended at frame {i}; frame {keep[-1]} is needed")
                if i in wanted:
                    ok, img = cap.retrieve()
                    if not ok or img is None or img.ndim != 3:
                        raise StereoFormatError(f"video {path}: cannot decode frame {i}")
                    imgs.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
            if imgs:
                yield wanted[i], imgs[0], imgs[1]
    finally:
        for cap in caps:
            cap.release()


def _file_pairs(
    left: list[Path], right: list[Path], keep: list[int], on_error: str, bad: dict[int, str]
) -> Iterator[tuple[int, np.ndarray | None, np.ndarray | None]]:
    """(position, left RGB, right RGB) of the kept frames; an unreadable file (``on_error=skip``) gives None."""
    for k, i in enumerate(keep):
        imgs = []
        for path in (left[i], right[i]):
            try:
                imgs.append(decode_png(path, False))
            except UnreadableFrameError as exc:
                if on_error != "skip":
                    raise UnreadableFrameError(f"{exc} (on_error=skip drops such frames)") from None
                bad[k] = str(exc)
                imgs.append(None)
        yield k, imgs[0], imgs[1]


def read_stereo(
    source: str | Path,
    *,
    calibration: str | Path | None = None,
    t_unit: str = "auto",
    sync: Mapping[str, Any] | None = None,
    on_error: str = "raise",
    rebias: Mapping[str, Any] | None = None,
    name: str | None = None,
    progress: Callable[[int], Progress] | None = None,
    force_log: Mapping[str, Any] | None = None,
    **params: Any,
) -> Recording:
    """Read a stereo recording and compute its depth; only frames with a force sample are decoded.

    ``calibration``: the stereo calibration file (default SOURCE/stereo.yaml), ``t_unit`` its T's unit (m, mm,
    auto); ``params``: the matcher's options (:data:`forcevision.data.stereo_depth.DEFAULT_PARAMS`);
    ``force_log`` as the folder layout's (:func:`forcevision.data.formats.folder.sync_streams`).
    """
    root = Path(source)
    if not root.is_dir():
        raise StereoFormatError(f"missing folder {root}")
    calib_path = _calibration_path(root, calibration)
    calib, t_note = read_stereo_calibration(calib_path, t_unit=t_unit)
    rig = StereoRig(calib, **params)  # a bad option is named (stereo.<key>); a bad rig names the file
    left, right = stereo_sources(root)
    if isinstance(left, list):
        n_left, n_right = len(left), len(right)  # type: ignore[arg-type]
        where = (root / "left", root / "right")
    else:
        n_left, n_right = count_frames(left), count_frames(right)  # type: ignore[arg-type]
        where = (left, right)
    if n_left != n_right:
        raise StereoFormatError(
            f"{where[0]} has {n_left} frames but {where[1]} has {n_right}: the two eyes must have one frame each "
            "per instant"
        )
    frame_t, res = sync_streams(root, n_left, sync or {}, on_error, rebias, force_log)
    keep = res.indices.tolist()
    tick = progress(len(keep)) if progress else None
    w, h = calib.image_size
    rgb = np.zeros((len(keep), h, w, 3), np.uint8)
    depth = np.zeros((len(keep), h, w), np.uint16)
    bad: dict[int, str] = {}
    pairs = (
        _file_pairs(left, right, keep, on_error, bad)  # type: ignore[arg-type]
        if isinstance(left, list)
        else _video_pairs(left, right, keep)  # type: ignore[arg-type]
    )
    valid_share: list[float] = []
    for k, img_l, img_r in pairs:
        if img_l is not None and img_r is not None:
            for img, eye in ((img_l, left), (img_r, right)):
                if img.shape[:2] != (h, w):
                    frame = eye[keep[k]] if isinstance(eye, list) else f"{eye} frame {keep[k]}"
                    raise StereoFormatError(
                        f"{frame}: {img.shape[1]}×{img.shape[0]} px, but {calib_path} says image_size {w}×{h}"
                    )
            d, ok = rig.depth(img_l, img_r)
            rgb[k], depth[k] = rig.left_image(img_l), depth_to_mm(d, ok)
            valid_share.append(float((depth[k] > 0).mean()))
        if tick is not None:
            tick(1)
    rgb, depth, res = drop_unreadable(rgb, depth, res, bad)
    report = {
        "calibration": str(calib_path),
        "t_unit": t_note,
        **rig.report(),
        "valid_fraction_p50": float(np.median(valid_share)) if valid_share else None,
    }
    res.report.notes.append(f"stereo: depth from {calib_path.name} ({t_note}), registered to the left camera")
    return synced_recording(
        root, name, "stereo", rgb, depth, frame_t, res, rig.intrinsics, 0.001, stereo=report
    )
