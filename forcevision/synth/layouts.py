"""The synthetic benchmark written as a lab records it, in each raw layout ingest reads: the ground truth
for every ingest path (``python -m forcevision synth out=DIR layout=folder|video_csv|rosbag|store``).

A lab's recording differs from the in-memory one in how it is kept, not in what it holds: the robot's
kinematics log runs at another rate than the frames (``kinematics_per_frame`` samples per frame interval)
on a clock ``kinematics_offset_ms`` ahead of the frames', and records the tool's pose (a quaternion whose
−z axis is the shaft, as a dVRK tool-tip frame) and velocity; the force sensor samples ``force_per_frame``
times per frame interval; the hand-eye calibration is a file. Every log sample that falls on a frame holds
that frame's value exactly and the samples between hold linear blends, so a lossless layout ingests back
to the in-memory recording (the ingest command of each layout: :func:`ingest_options`). The video_csv
layout is an MP4 (lossy, RGB only): its frames come back within the codec's error.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from forcevision.data.recording import Recording
from forcevision.data.rotations import matrix_to_quaternion
from forcevision.data.store import write_store

__all__ = [
    "LAYOUTS",
    "LabClock",
    "camera_from_robot",
    "ingest_command",
    "ingest_options",
    "kinematics_log",
    "shaft_quaternions",
    "write_layout",
]

LAYOUTS = ("store", "folder", "video_csv", "rosbag")
#: the store's depth unit the layouts keep (depth PNGs and images hold millimetres)
DEPTH_SCALE = 0.001


@dataclass(frozen=True)
class LabClock:
    """How a lab's logs are sampled relative to the frames."""

    kinematics_per_frame: int = 4  # ≈ 120 Hz at 30 fps
    kinematics_offset_ms: float = 37.0  # the kinematics clock runs this far ahead of the frames'
    force_per_frame: int = 8  # ≈ 240 Hz


def camera_from_robot(rec: Recording) -> np.ndarray:
    """The 4×4 hand-eye matrix of ``meta.camera_from_specimen`` (a robot point p sits at origin + axesᵀ p)."""
    pose = rec.meta["camera_from_specimen"]
    out = np.eye(4)
    out[:3, :3] = np.asarray(pose["axes"], dtype=np.float64).reshape(3, 3).T
    out[:3, 3] = np.asarray(pose["origin"], dtype=np.float64)
    return out


def shaft_quaternions(axis: np.ndarray) -> np.ndarray:
    """Unit quaternions xyzw [..., 4] of tool frames whose −z is the shaft's ``axis`` [..., 3] (tip to handle)."""
    z = -np.asarray(axis, dtype=np.float64)
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    helper = np.where(np.abs(z[..., :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return matrix_to_quaternion(np.stack([x, y, z], axis=-1))


def _blend(values: np.ndarray, per: int) -> np.ndarray:
    """``values`` [n, ...] with ``per - 1`` linear blends between neighbours: [(n - 1)·per + 1, ...]."""
    w = (np.arange(per) / per).reshape(-1, *([1] * (values.ndim - 1)))
    between = values[:-1, None] + w[None] * (values[1:, None] - values[:-1, None])
    return np.concatenate([between.reshape(-1, *values.shape[1:]), values[-1:]], axis=0)


def _blend_times(t: np.ndarray, per: int) -> np.ndarray:
    steps = np.arange(per)
    between = t[:-1, None] + (steps[None] * (t[1:, None] - t[:-1, None])) // per
    return np.concatenate([between.ravel(), t[-1:]]).astype(np.int64)


def _tools(rec: Recording) -> list[int]:
    fields = list(rec.meta["state_fields"])
    return [int(f[1:]) for f in fields if f[:1] == "x" and f[1:].isdigit()]


def _column(rec: Recording, name: str) -> np.ndarray:
    return rec.state[:, list(rec.meta["state_fields"]).index(name)].astype(np.float64)


def kinematics_log(rec: Recording, clock: LabClock, frame_t: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
    """Per tool (psm1, psm2, …): the log's stamps (its own clock), tip positions (m), velocities (m/s) and
    orientations, sampled ``clock.kinematics_per_frame`` times per frame interval."""
    per = clock.kinematics_per_frame
    t = _blend_times(np.asarray(frame_t, dtype=np.int64), per) + int(round(clock.kinematics_offset_ms * 1e6))
    out = {}
    for k in _tools(rec):
        pos = np.stack([_column(rec, f"{a}{k}") for a in "xyz"], axis=1)
        vel = np.stack([_column(rec, f"v{a}{k}") for a in "xyz"], axis=1)
        axis = np.stack([_column(rec, f"a{a}{k}") for a in "xyz"], axis=1)
        quat = shaft_quaternions(axis)
        blended_quat = _blend(quat, per)
        blended_quat /= np.linalg.norm(blended_quat, axis=1, keepdims=True)
        out[f"psm{k + 1}"] = {
            "t": t,
            "position": _blend(pos, per),
            "velocity": _blend(vel, per),
            "orientation": blended_quat,
        }
    return out


def _force_log(rec: Recording, clock: LabClock, frame_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    per = clock.force_per_frame
    return _blend_times(np.asarray(frame_t, dtype=np.int64), per), _blend(rec.force.astype(np.float64), per)


def _write_csv(path: Path, header: list[str], rows: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)
    os.replace(tmp, path)


def _write_kinematics_csv(path: Path, log: Mapping[str, Mapping[str, np.ndarray]]) -> None:
    """One row per stamp: t_ns, then per tool its position and velocity in millimetres and its quaternion."""
    tools = list(log)
    header = ["t_ns"]
    for name in tools:
        header += [f"{name}_{a}" for a in "xyz"] + [f"{name}_v{a}" for a in "xyz"]
        header += [f"{name}_q{a}" for a in "xyzw"]
    t = log[tools[0]]["t"]
    table = np.concatenate(
        [
            np.concatenate(
                [1e3 * log[n]["position"], 1e3 * log[n]["velocity"], log[n]["orientation"]], axis=1
            )
            for n in tools
        ],
        axis=1,
    )
    _write_csv(
        path, header, ([int(s), *(repr(float(v)) for v in row)] for s, row in zip(t, table, strict=True))
    )


def _write_calibration(path: Path, rec: Recording) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(
        json.dumps({"camera_from_robot": camera_from_robot(rec).tolist()}, indent=1), encoding="utf-8"
    )
    os.replace(tmp, path)


def _write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def _write_folder(rec: Recording, root: Path, clock: LabClock) -> None:
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(len(rec)):
        _write_png(root / "rgb" / f"{i:06d}.png", cv2.cvtColor(np.asarray(rec.rgb[i]), cv2.COLOR_RGB2BGR))
        _write_png(root / "depth" / f"{i:06d}.png", np.asarray(rec.depth[i], dtype=np.uint16))
    fx, fy, cx, cy = (
        float(v) for v in (rec.intrinsics.fx, rec.intrinsics.fy, rec.intrinsics.cx, rec.intrinsics.cy)
    )
    camera = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "depth_scale": DEPTH_SCALE}
    (root / "camera.json").write_text(json.dumps(camera), encoding="utf-8")
    _write_csv(root / "frames.csv", ["frame", "t_ns"], ([i, int(s)] for i, s in enumerate(rec.t)))
    force_t, force = _force_log(rec, clock, rec.t)
    _write_csv(
        root / "force.csv",
        ["t_ns", "fx", "fy", "fz"],
        ([int(s), *(repr(float(v)) for v in row)] for s, row in zip(force_t, force, strict=True)),
    )


def _write_video_csv(rec: Recording, root: Path, clock: LabClock, fps: float) -> None:
    """An MP4 of the RGB frames and a force log in seconds on the video's clock (index / fps from t0)."""
    root.mkdir(parents=True)
    h, w = rec.rgb.shape[1:3]
    video = root / f"{rec.name}.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise OSError(f"OpenCV cannot write {video} (mp4v)")
    for frame in rec.rgb:
        writer.write(cv2.cvtColor(np.asarray(frame), cv2.COLOR_RGB2BGR))
    writer.release()
    nominal = int(rec.t[0]) + np.round(np.arange(len(rec)) * 1e9 / fps).astype(np.int64)
    force_t, force = _force_log(rec, clock, nominal)
    rows = (
        [f"{int(s) / 1e9:.9f}", *(repr(float(v)) for v in row)] for s, row in zip(force_t, force, strict=True)
    )
    _write_csv(root / f"{rec.name}.csv", ["time_s", "force_x", "force_y", "force_z"], rows)


def _write_rosbag(rec: Recording, bag: Path, clock: LabClock, version: int) -> None:
    from forcevision.synth.rosbag_writer import write_dvrk_bag

    force_t, force = _force_log(rec, clock, rec.t)
    i = rec.intrinsics
    write_dvrk_bag(
        bag,
        version=version,
        rgb=np.asarray(rec.rgb),
        rgb_t=np.asarray(rec.t),
        depth=np.asarray(rec.depth, dtype=np.uint16),
        depth_t=np.asarray(rec.t),
        intrinsics=(i.fx, i.fy, i.cx, i.cy),
        force=force,
        force_t=force_t,
        kinematics=kinematics_log(rec, clock, rec.t),
        overwrite=True,
    )


def ingest_options(layout: str, rec: Recording, source: Path, clock: LabClock = LabClock()) -> dict[str, Any]:
    """The ``ingest`` arguments (format, source and options) that read ``source`` back: what a lab would type."""
    kin = {"offset_ms": clock.kinematics_offset_ms}
    calibration = (
        str(source / "calibration.json")
        if layout != "rosbag"
        else str(source.parent / f"{rec.name}.calibration.json")
    )
    if layout == "folder":
        return {"format": "folder", "source": str(source), "name": rec.name, "calibration": calibration,
                "kinematics": {**kin, "csv": str(source / "kinematics.csv")}}  # fmt: skip
    if layout == "video_csv":
        return {"format": "video_csv", "source": str(source), "name": rec.name, "fps": float(rec.meta.get("fps", 30.0)),
                "time_unit": "s"}  # fmt: skip
    if layout == "rosbag":
        from forcevision.synth.rosbag_writer import DEFAULT_TOPICS, kinematics_topics

        tools = [kinematics_topics(f"psm{k + 1}") for k in _tools(rec)]
        topics: dict[str, Any] = {k: DEFAULT_TOPICS[k] for k in ("rgb", "depth", "force", "camera_info")}
        topics["kinematics"] = [t[role] for t in tools for role in ("pose", "velocity")]
        return {"format": "rosbag", "source": str(source), "name": rec.name, "calibration": calibration,
                "topics": topics, "kinematics": kin}  # fmt: skip
    raise ValueError(f"layout: {layout} is ingested as is (a store) or unknown; valid: {', '.join(LAYOUTS)}")


def write_layout(
    rec: Recording, out: str | Path, layout: str, clock: LabClock = LabClock(), ros_version: int = 2
) -> Path:
    """Write ``rec`` under ``out`` in ``layout`` (a folder named after it; rosbag: ``<name>.bag`` for ROS 1,
    a bag folder for ROS 2); the source ingest reads, written under a temporary name, then renamed."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout: unknown layout '{layout}'; valid: {', '.join(LAYOUTS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if layout == "store":
        return write_store(rec, out / rec.name)
    if layout == "rosbag":
        bag = out / (f"{rec.name}.bag" if ros_version == 1 else rec.name)
        _write_rosbag(rec, bag, clock, ros_version)
        _write_calibration(out / f"{rec.name}.calibration.json", rec)
        return bag
    final = out / rec.name
    tmp = out / f".{rec.name}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    if layout == "folder":
        _write_folder(rec, tmp, clock)
        _write_kinematics_csv(tmp / "kinematics.csv", kinematics_log(rec, clock, rec.t))
        _write_calibration(tmp / "calibration.json", rec)
    else:
        _write_video_csv(rec, tmp, clock, float(rec.meta.get("fps", 30.0)))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


def _flat(prefix: str, value: Any) -> list[str]:
    if isinstance(value, Mapping):
        return [a for k, v in value.items() for a in _flat(f"{prefix}.{k}" if prefix else str(k), v)]
    if isinstance(value, list | tuple):
        return [f"{prefix}=[{','.join(str(v) for v in value)}]"]
    return [f"{prefix}={value}"]


def ingest_command(options: Mapping[str, Any], store: str | Path) -> str:
    """The command line that ingests a written layout into the store ``store``."""
    return " ".join(["python -m forcevision ingest", *_flat("", {**options, "out": str(store)})])
