"""Point clouds of depth frames as PLY files, for inspection in MeshLab, CloudCompare or Open3D.

Two clouds per frame: ``encoder`` is exactly what the PointNet encoder sees (the frame's depth
back-projected with the recording's intrinsics, sampled and normalised by :class:`PointCloudSpec`, via
:func:`forcevision.data.frames.frame_inputs`); ``full`` is every valid depth pixel back-projected in
metres (camera frame: x right, y down, z forward) with the RGB frame's colours. Files are binary
little-endian PLY 1.0 (float x, y, z; uchar red, green, blue), written to a temporary name and renamed.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from forcevision.data.frames import PointCloudSpec, frame_inputs
from forcevision.data.geometry import depth_to_points, valid_points_mask
from forcevision.data.loading import load_recordings
from forcevision.data.recording import Recording
from forcevision.utils.outputs import disk_full_names, sibling_tempfile
from forcevision.utils.progress import progress_bar

__all__ = [
    "CLOUDS",
    "PlyError",
    "export_clouds",
    "export_ply",
    "frame_cloud",
    "frame_list",
    "has_depth",
    "read_ply",
    "write_ply",
]

CLOUDS = ("encoder", "full")
#: PLY scalar type names (both spellings) → little-endian numpy dtypes
PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "<i2", "int16": "<i2", "ushort": "<u2", "uint16": "<u2",
    "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4",
    "float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8",
}  # fmt: skip
_VERTEX = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
_COLOUR = [("red", "u1"), ("green", "u1"), ("blue", "u1")]


class PlyError(ValueError):
    """A PLY file (or the points to write) is malformed; the message names the file."""


def write_ply(
    path: str | os.PathLike[str],
    points: np.ndarray,
    colours: np.ndarray | None = None,
    comments: Sequence[str] = (),
) -> Path:
    """Write points float [N, 3] (and colours uint8 [N, 3]) as a binary little-endian PLY, atomically."""
    path = Path(path)
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise PlyError(f"{path}: points must be [N, 3], got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise PlyError(f"{path}: {int((~np.isfinite(pts).all(axis=1)).sum())} points are not finite")
    fields = list(_VERTEX)
    if colours is not None:
        col = np.asarray(colours)
        if col.shape != pts.shape or col.dtype != np.uint8:
            raise PlyError(
                f"{path}: colours must be uint8 {list(pts.shape)}, got {col.dtype} {list(col.shape)}"
            )
        fields += _COLOUR
    body = np.empty(len(pts), dtype=fields)
    for k, (name, _) in enumerate(_VERTEX):
        body[name] = pts[:, k]
    if colours is not None:
        for k, (name, _) in enumerate(_COLOUR):
            body[name] = col[:, k]
    lines = ["ply", "format binary_little_endian 1.0"]
    for text in comments:
        lines.append("comment " + " ".join(str(text).split()))  # one line each
    lines.append(f"element vertex {len(pts)}")
    lines += [f"property {'float' if dt == '<f4' else 'uchar'} {name}" for name, dt in fields]
    lines.append("end_header")
    header = ("\n".join(lines) + "\n").encode("ascii", errors="replace")
    path.parent.mkdir(parents=True, exist_ok=True)
    with disk_full_names(path, "PLY file"):
        fd, tmp = sibling_tempfile(path)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(header)
                fh.write(body.tobytes())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return path


def read_ply(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """Points float32 [N, 3] and colours uint8 [N, 3] (None without red/green/blue) of a binary
    little-endian PLY whose elements have scalar properties (as :func:`write_ply` and most tools write)."""
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise PlyError(f"{path}: not a PLY file (no 'ply' magic line or no end_header)")
    header = data[:end].decode("ascii", errors="replace").splitlines()
    offset = end + len(b"end_header\n")
    if "format binary_little_endian 1.0" not in header:
        raise PlyError(f"{path}: only binary_little_endian 1.0 is read, header says {header[1]!r}")
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for line in header[2:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "element" and len(words) == 3:
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and len(words) == 3 and elements and words[1] in PLY_TYPES:
            elements[-1][2].append((words[2], PLY_TYPES[words[1]]))
        else:
            raise PlyError(f"{path}: unsupported header line {line!r} (scalar properties only)")
    for name, count, props in elements:
        dtype = np.dtype(props)
        size = count * dtype.itemsize
        if offset + size > len(data):
            raise PlyError(
                f"{path}: truncated: element '{name}' needs {size} bytes, {len(data) - offset} left"
            )
        if name == "vertex":
            body = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
            names = set(dtype.names or ())
            if not {"x", "y", "z"} <= names:
                raise PlyError(f"{path}: vertex element has no x, y, z properties ({sorted(names)})")
            pts = np.stack([body[k] for k in "xyz"], axis=1).astype(np.float32)
            rgb = ("red", "green", "blue")
            col = np.stack([body[k] for k in rgb], axis=1).astype(np.uint8) if set(rgb) <= names else None
            return pts, col
        offset += size
    raise PlyError(f"{path}: no vertex element")


def has_depth(recording: Recording) -> bool:
    """Whether the recording has depth frames (an RGB-only one, e.g. from a video + CSV, has [T, 0, 0])."""
    return recording.depth.ndim == 3 and recording.depth.shape[1] * recording.depth.shape[2] > 0


def _colours_on_depth_grid(rgb: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The RGB frame resampled to the depth grid (as is when the sizes match), uint8 [h*w, 3]."""
    h, w = shape
    if rgb.shape[:2] != (h, w):
        rgb = cv2.resize(np.ascontiguousarray(rgb), (w, h), interpolation=cv2.INTER_AREA)
    return rgb.reshape(-1, 3)


def frame_cloud(
    recording: Recording, frame: int, cloud: str = "encoder", points: PointCloudSpec | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """One frame's cloud: ``encoder`` (the encoder's normalised, sampled points [n, 3], no colours) or
    ``full`` (every valid depth pixel in metres, [P, 3], with RGB colours)."""
    if cloud not in CLOUDS:
        raise ValueError(f"cloud: must be one of {', '.join(CLOUDS)}, got '{cloud}'")
    if not has_depth(recording):
        raise ValueError(
            f"recording '{recording.name}' has no depth frames (an RGB-only recording, e.g. ingested with "
            "format=video_csv): there is no point cloud to export"
        )
    if not 0 <= int(frame) < len(recording):
        raise ValueError(
            f"frames: frame {frame} is out of range 0..{len(recording) - 1} of '{recording.name}'"
        )
    if cloud == "encoder":
        spec = points or PointCloudSpec()
        pts = frame_inputs(recording, np.array([int(frame)]), ["points"], spec)["points"][0]
        return np.ascontiguousarray(pts[:, :3], dtype=np.float32), None
    depth = np.asarray(recording.depth[int(frame)])
    xyz = depth_to_points(depth.astype(np.float64) * recording.depth_scale, recording.intrinsics)
    valid = valid_points_mask(xyz)
    colours = _colours_on_depth_grid(np.asarray(recording.rgb[int(frame)]), depth.shape)
    return xyz[valid].astype(np.float32), np.ascontiguousarray(colours[valid])


def export_ply(
    recording: Recording,
    frames: Iterable[int] | None,
    out: str | os.PathLike[str],
    cloud: str = "encoder",
    points: PointCloudSpec | None = None,
    progress: object = None,
) -> list[Path]:
    """Write ``<out>/<recording>_<frame:06d>.ply`` for each frame (all when ``frames`` is None).

    ``progress`` (a callable advanced once per file) is optional.
    """
    wanted = list(range(len(recording))) if frames is None else [int(f) for f in frames]
    for f in wanted:  # every index checked before the first file is written
        if not 0 <= f < len(recording):
            raise ValueError(
                f"frames: frame {f} is out of range 0..{len(recording) - 1} of '{recording.name}'"
            )
    spec = points or PointCloudSpec()
    what = (
        f"PointNet encoder input: n={spec.n} sampling={spec.sampling} centring={spec.centring} (normalised units)"
        if cloud == "encoder"
        else "every valid depth pixel, camera frame in metres (x right, y down, z forward), RGB colours"
    )
    paths = []
    for f in wanted:
        pts, col = frame_cloud(recording, f, cloud, spec)
        path = Path(out) / f"{recording.name}_{f:06d}.ply"
        comments = [f"forcevision recording {recording.name} frame {f} t_ns {int(recording.t[f])}", what]
        paths.append(write_ply(path, pts, col, comments))
        if callable(progress):
            progress(1)
    return paths


def frame_list(frames: Any) -> list[int] | None:
    """``frames=`` as a list of indices: null → None (every frame), one index, or a list of them."""
    if frames is None:
        return None
    items = frames if isinstance(frames, list | tuple) else [frames]
    if not items or any(isinstance(f, bool) or not isinstance(f, int) for f in items):
        raise ValueError(f"frames: expected a frame index or a list of them (e.g. [0,10]), got {frames!r}")
    return [int(f) for f in items]


def export_clouds(
    source: str | Path,
    out: str | Path,
    *,
    frames: Any = None,
    recording: str | None = None,
    cloud: str = "encoder",
    points: Mapping[str, Any] | None = None,
    show: bool = True,
) -> list[Path]:
    """Write one PLY per frame of every recording in ``source`` (a store, a gao2018 folder, or a folder of
    them; ``recording`` picks one) into ``out``; the paths written."""
    if cloud not in CLOUDS:
        raise ValueError(f"cloud: must be one of {', '.join(CLOUDS)}, got '{cloud}'")
    wanted = frame_list(frames)
    spec = PointCloudSpec.from_config(points)
    recordings = load_recordings({"root": str(source), "format": "auto"})
    if recording is not None:
        names = [r.name for r in recordings]
        if recording not in names:
            raise ValueError(
                f"recording: '{recording}' is not in source '{source}'; it holds {', '.join(names)}"
            )
        recordings = [recordings[names.index(recording)]]
    for rec in recordings:  # refuse before writing anything
        if not has_depth(rec):
            raise ValueError(
                f"source: recording '{rec.name}' has no depth frames (an RGB-only recording, e.g. ingested "
                "with format=video_csv): there is no point cloud to export"
            )
        if wanted is not None and (bad := [f for f in wanted if not 0 <= f < len(rec)]):
            raise ValueError(f"frames: {bad} out of range 0..{len(rec) - 1} of recording '{rec.name}'")
    total = sum(len(r) if wanted is None else len(wanted) for r in recordings)
    paths: list[Path] = []
    with progress_bar(total, "writing PLY files", enabled=show) as bar:
        for rec in recordings:
            paths += export_ply(rec, wanted, out, cloud, spec, progress=bar)
    return paths
