"""What a ``source=`` path is and how it becomes a Recording: a video file, a frame folder, or a recording.

A video file (RGB; optional ``depth=`` folder of 16-bit PNGs), a folder of PNG/JPG frames (optional
``depth=``), or a recording (a store, a gao2018 folder, a folder- or video-format recording, or a folder
of them). A source without forces becomes a Recording whose force is NaN (not measured), never zeros, so
it cannot pass for a zero force; :func:`has_force` tells the two apart. :func:`read_source` refuses a
checkpoint whose encoders need an input the source lacks before any frame is read or encoded.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from omegaconf import DictConfig

from forcevision.data.formats.folder import read_camera, read_folder, read_images
from forcevision.data.formats.video import VIDEO_SUFFIXES, count_frames, read_video, read_video_recording
from forcevision.data.loading import load_recordings
from forcevision.data.recording import Intrinsics, Recording
from forcevision.lit.module import ForceLitModule

__all__ = [
    "DEFAULT_FPS",
    "DEPTH_INPUTS",
    "FRAME_SUFFIXES",
    "Source",
    "check_inputs",
    "detect_source",
    "frame_rate",
    "has_force",
    "read_source",
    "source_inputs",
]

#: image files of a frame folder (sorted by name, numbers by value)
FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")
#: encoder inputs computed from depth frames (with the camera's intrinsics and depth scale)
DEPTH_INPUTS = ("depth", "points", "deformation")
#: a frame folder without ``fps=``: timestamps at this rate
DEFAULT_FPS = 30.0
_DIGITS = re.compile(r"(\d+)")


@dataclass(frozen=True)
class Source:
    """Where the frames come from: ``kind`` video | frames | recording, and the path given as ``source``."""

    kind: str
    path: Path

    @property
    def is_raw(self) -> bool:
        """A video file or frame folder: no force, depth only from ``depth=``."""
        return self.kind in ("video", "frames")


# -- sources ------------------------------------------------------------------------------------
def _natural_key(path: Path) -> list[Any]:
    """Sort key of a file name with its numbers compared by value (frame2 before frame10)."""
    return [int(p) if p.isdigit() else p.lower() for p in _DIGITS.split(path.name)]


def _image_files(folder: Path, suffixes: Sequence[str]) -> list[Path]:
    """The image files directly in ``folder``, sorted by name (numbers by value)."""
    return sorted(
        (
            p
            for p in folder.iterdir()
            if p.is_file() and p.suffix.lower() in suffixes and not p.name.startswith(".")
        ),
        key=_natural_key,
    )


def _is_synced_layout(folder: Path) -> bool:
    """A folder- or video-format recording (docs/data-format.md): camera.json, frames.csv, force.csv."""
    return all((folder / name).is_file() for name in ("camera.json", "frames.csv", "force.csv"))


def detect_source(source: str | Path) -> Source:
    """The kind of ``source``: a video file, a frame folder, or a recording (folder); a clear error else."""
    path = Path(str(source)).expanduser()
    if path.is_file():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise ValueError(
                f"source: '{path}' is a file but not a video ({', '.join(VIDEO_SUFFIXES)}); give a video, "
                "a folder of PNG/JPG frames or a recording folder"
            )
        return Source("video", path)
    if not path.is_dir():
        raise FileNotFoundError(f"source: '{path}' is neither a file nor a folder")
    if not _is_synced_layout(path) and _image_files(path, FRAME_SUFFIXES):
        return Source("frames", path)
    return Source("recording", path)


def _select(recordings: Sequence[Recording], name: str | None, source: Path) -> Recording:
    """The one recording to predict: the only one, or the one named by ``recording=``."""
    names = [r.name for r in recordings]
    if name is not None:
        if name not in names:
            raise ValueError(f"recording: '{name}' is not in source '{source}'; it holds {', '.join(names)}")
        return recordings[names.index(name)]
    if len(recordings) > 1:
        raise ValueError(
            f"source: '{source}' holds {len(recordings)} recordings ({', '.join(names)}); pick one with "
            "recording=<name>"
        )
    return recordings[0]


def _load_recording(path: Path, name: str | None) -> Recording:
    """A recording source: folder/video format, else anything load_recordings reads (store, gao2018)."""
    if _is_synced_layout(path):
        if (path / "rgb").is_dir():
            return read_folder(path)
        return read_video_recording(path)
    try:
        recordings = load_recordings({"root": str(path), "format": "auto"})
    except ValueError as exc:
        raise ValueError(
            f"source: '{path}' is not a video file, a folder of PNG/JPG frames or a recording "
            f"({str(exc).removeprefix('data.root: ')})"
        ) from None
    return _select(recordings, name, path)


def _video_fps(path: Path, fps: float | None) -> float:
    """The frame rate: ``fps=`` when given, else the container's (an error naming fps= when it has none)."""
    if fps is not None:
        return float(fps)
    cap = cv2.VideoCapture(str(path))
    try:
        rate = float(cap.get(cv2.CAP_PROP_FPS)) if cap.isOpened() else 0.0
    finally:
        cap.release()
    if not (math.isfinite(rate) and 0 < rate <= 1000):
        raise ValueError(f"fps: video '{path}' reports no usable frame rate ({rate}); give fps=<frames/s>")
    return rate


def _camera(camera: str | None, depth: Path) -> tuple[Intrinsics, float]:
    """Intrinsics and depth scale of the ``depth=`` frames: ``camera=`` or a camera.json beside them."""
    if camera is not None:
        path = Path(str(camera)).expanduser()
        if path.is_file() and path.name != "camera.json":
            raise ValueError(f"camera: '{path}' must be a camera.json file or the folder holding one")
        return read_camera(path if path.is_dir() else path.parent)
    for folder in (depth, depth.parent):
        if (folder / "camera.json").is_file():
            return read_camera(folder)
    raise FileNotFoundError(
        f"camera: no camera.json (fx, fy, cx, cy, depth_scale) in '{depth}' or its parent; the depth frames "
        "need the camera's intrinsics: give camera=<camera.json>"
    )


def _raw_recording(source: Source, cfg: DictConfig, needs_depth: bool) -> Recording:
    """A video file or frame folder as a Recording without force (NaN), timestamps from the frame rate."""
    if source.kind == "video":
        fps = _video_fps(source.path, cfg.fps)
        n_video = count_frames(source.path)
        if n_video == 0:
            raise ValueError(f"source: video '{source.path}' has no decodable frame")
        rgb = read_video(source.path, list(range(n_video)))
    else:
        fps = float(cfg.fps) if cfg.fps is not None else DEFAULT_FPS
        rgb = read_images(_image_files(source.path, FRAME_SUFFIXES), False)
    n = len(rgb)
    intrinsics, depth_scale = Intrinsics(1.0, 1.0, 0.0, 0.0), 0.001  # unused: no input reads depth
    depth = np.zeros((n, 1, 1), np.uint16)
    if needs_depth:
        folder = Path(str(cfg.depth)).expanduser()
        if not folder.is_dir():
            raise FileNotFoundError(
                f"depth: '{folder}' is not a folder (of 16-bit depth PNGs, one per frame)"
            )
        files = _image_files(folder, (".png",))
        if len(files) != n:
            raise ValueError(
                f"depth: '{folder}' has {len(files)} PNG frames but source '{source.path}' has {n}"
            )
        intrinsics, depth_scale = _camera(cfg.camera, folder)
        depth = read_images(files, True)
    return Recording(
        name=source.path.stem if source.kind == "video" else source.path.name,
        rgb=rgb,
        depth=depth,
        force=np.full((n, 3), np.nan, np.float32),  # not measured: NaN, never a zero force
        t=np.round(np.arange(n) * (1e9 / fps)).astype(np.int64),
        intrinsics=intrinsics,
        depth_scale=depth_scale,
        meta={"source": str(source.path), "format": source.kind, "fps": fps, "depth": needs_depth},
    )


def has_force(recording: Recording) -> bool:
    """Whether the recording's force was measured at every frame (a video's is NaN: not measured)."""
    return bool(np.isfinite(recording.target).all())


# -- what the checkpoint needs ----------------------------------------------------------------
def source_inputs(source: Source, recording: Recording | None = None, depth_given: bool = False) -> set[str]:
    """The encoder inputs a source can feed: rgb, depth-based ones with depth, state with robot state."""
    if source.is_raw:
        return {"rgb", "rgb_change", *DEPTH_INPUTS} if depth_given else {"rgb", "rgb_change"}
    inputs = {"rgb", "rgb_change"}  # rgb_change: the frame beside the rest image of the source's own frames
    # an RGB-only store (ingest format=video_csv) keeps depth as [T, 0, 0]: no depth-based input then
    has_depth = recording is None or (len(recording.depth) > 0 and recording.depth[0].size > 0)
    if has_depth:
        inputs.update(DEPTH_INPUTS)
    if recording is not None and recording.state is not None:
        inputs.add("state")
        if has_depth:
            inputs.add("indentation")  # the tool tip below the rest surface: state and depth
    return inputs


def check_inputs(module: ForceLitModule, available: set[str], ckpt_path: str, source: Source) -> None:
    """Refuse a checkpoint whose encoders need inputs the source lacks: before any frame is encoded (of a
    video or frame folder, before any is read), naming the input, the encoder and the checkpoint."""
    est = module.estimator
    missing = {
        slot: enc.input_key for slot, enc in est.encoder_slots().items() if enc.input_key not in available
    }
    if not missing:
        return
    keys = sorted(set(missing.values()))
    needs = sorted(keys + (["depth"] if set(keys) & set(DEPTH_INPUTS) and "depth" not in keys else []))
    what = ", ".join(
        f"'{slot}' ({est.encoder_configs[slot].get('name', slot)}) reads {key}"
        for slot, key in missing.items()
    )
    hint = (
        "give depth=<folder of 16-bit depth PNGs> (and camera=<camera.json>) or use an RGB-only checkpoint"
        if source.is_raw and set(keys) <= set(DEPTH_INPUTS)
        else "use a checkpoint whose encoders read only " + ", ".join(sorted(available))
    )
    raise ValueError(
        f"ckpt_path: checkpoint '{ckpt_path}' needs {' and '.join(needs)} input (encoder {what}), but source "
        f"'{source.path}' provides only {', '.join(sorted(available))}; {hint}"
    )


def read_source(source: Source, cfg: DictConfig, module: ForceLitModule) -> Recording:
    """The recording to predict, refused (before any encoding) if the checkpoint needs an input it lacks."""
    if source.is_raw:
        if cfg.camera is not None and cfg.depth is None:
            raise ValueError("camera: gives the intrinsics of depth= frames; without depth= it has no use")
        if cfg.recording is not None:
            raise ValueError(
                f"recording: source '{source.path}' is one {'video' if source.kind == 'video' else 'frame folder'}; "
                "recording= picks one recording of a folder that holds several"
            )
        available = source_inputs(source, depth_given=cfg.depth is not None)
        check_inputs(module, available, str(cfg.ckpt_path), source)
        needs_depth = bool(module.estimator.input_keys & set(DEPTH_INPUTS))
        return _raw_recording(source, cfg, needs_depth)
    given = [key for key in ("depth", "camera", "fps") if cfg.get(key) is not None]
    if given:
        raise ValueError(
            f"{given[0]}: source '{source.path}' is a recording, which has its own depth, camera and "
            f"timestamps; {given[0]}= applies only to a video file or a frame folder"
        )
    recording = _load_recording(source.path, cfg.recording)
    check_inputs(module, source_inputs(source, recording), str(cfg.ckpt_path), source)
    return recording


def frame_rate(recording: Recording) -> float:
    """Frames per second of a recording: its ``fps``, else from the median frame interval (30 if none)."""
    fps = recording.meta.get("fps")
    if fps:
        return float(fps)
    steps = np.diff(np.asarray(recording.t, dtype=np.int64))
    step = float(np.median(steps)) if len(steps) else 0.0
    return 1e9 / step if step > 0 else DEFAULT_FPS
