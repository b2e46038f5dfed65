"""What a recording gains from the robot: its kinematics resampled to the frame times (robot state) and the
hand-eye calibration that maps the robot frame into the camera's, as the models read them.

Ingest calls :func:`attach_kinematics` and :func:`attach_calibration` after a raw layout is read, so every
layout that has frame times gets them the same way: ``state`` [T, D] float32 with ``meta.state_fields``
(per tool k: x{k}, y{k}, z{k} its tip in metres, robot frame; vx{k} … its velocity; ax{k} … its shaft axis), the kinematics' sync report in
``meta.kinematics``, and ``meta.camera_from_specimen`` / ``meta.camera_from_robot`` from the calibration file.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.data.formats.calibration import read_calibration
from forcevision.data.formats.kinematics import (
    KinematicsLog,
    KinematicsLogError,
    read_kinematics_csv,
    resample_kinematics,
)
from forcevision.data.formats.video_csv import NO_DEPTH_INTRINSICS
from forcevision.data.recording import Recording

__all__ = [
    "KINEMATICS_OPTIONS",
    "attach_calibration",
    "attach_kinematics",
    "check_kinematics_keys",
    "read_kinematics_option",
]

#: keys of ingest's ``kinematics:`` option (conf/ingest.yaml) and what they are passed to
KINEMATICS_OPTIONS = (
    "csv",
    "time_column",
    "time_unit",
    "tools",
    "position_unit",
    "max_gap_ms",
    "offset_ms",
    "shaft_axis",
)


def check_kinematics_keys(options: Mapping[str, Any]) -> None:
    """Refuse a ``kinematics:`` key ingest does not know, naming the valid ones."""
    unknown = sorted(set(options) - set(KINEMATICS_OPTIONS))
    if unknown:
        raise ValueError(
            f"kinematics: unknown key(s) {', '.join(unknown)}; valid: {', '.join(KINEMATICS_OPTIONS)}"
        )


def read_kinematics_option(options: Mapping[str, Any]) -> KinematicsLog:
    """The kinematics CSV that ingest's ``kinematics:`` options name, parsed as they say."""
    check_kinematics_keys(options)
    path = Path(str(options["csv"])).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"kinematics.csv: '{path}' is not a file")
    unit = options.get("time_unit")
    position_unit = options.get("position_unit")
    return read_kinematics_csv(
        path,
        time_column=options.get("time_column"),
        time_unit=None if unit in (None, "auto") else str(unit),
        tools=list(options["tools"]) if options.get("tools") else None,
        position_unit=None if position_unit in (None, "auto") else str(position_unit),
    )


def attach_kinematics(rec: Recording, log: KinematicsLog, options: Mapping[str, Any]) -> Recording:
    """``rec`` with the kinematics ``log`` (a CSV's or a bag's topics) resampled to its frame times, in place.

    The log's clock is the frames' plus ``offset_ms`` (how far the log's clock runs ahead of the frames';
    negative where it lags): frame time t is looked up at t + offset_ms in the log. A frame outside the log
    or in one of its gaps has no state, which no model can read: that is an error naming the log and the
    frames, never a row of NaNs in the store.
    """
    check_kinematics_keys(options)
    path = log.path
    frame_t = np.asarray(rec.t, dtype=np.int64) + int(round(float(options.get("offset_ms") or 0) * 1e6))
    gap = options.get("max_gap_ms")
    state, fields, report = resample_kinematics(
        log,
        frame_t,
        shaft_axis=str(options.get("shaft_axis") or "-z"),
        **({"max_gap_ms": float(gap)} if gap else {}),
    )
    # a column with no value at all (a tool whose log has no orientation or jaw): not stored
    present = np.isfinite(state).any(axis=0)
    if not present.all():
        report = {
            **report,
            "dropped_fields": [f for f, keep in zip(fields, present, strict=True) if not keep],
        }
        state, fields = state[:, present], [f for f, keep in zip(fields, present, strict=True) if keep]
    missing = np.flatnonzero(~np.isfinite(state).all(axis=1))
    if len(missing):
        raise KinematicsLogError(
            f"{path}: {len(missing)} of {len(rec)} frames of '{rec.name}' fall outside the kinematics log or in "
            f"one of its gaps (first: frame {int(missing[0])}); trim the recording, or give kinematics.offset_ms "
            "if the two clocks differ"
        )
    rec.state = state.astype(np.float32)
    rec.meta["state_fields"] = list(fields)
    rec.meta["kinematics"] = {"source": str(path), **report}
    return rec


def attach_calibration(rec: Recording, path: str | Path) -> Recording:
    """``rec`` with the hand-eye calibration of file ``path`` in its meta (and its intrinsics where the
    layout had none), in place."""
    calibration = read_calibration(Path(path).expanduser())
    rec.meta.update(calibration.to_meta())
    rec.meta["calibration_source"] = str(calibration.source)
    given = calibration.intrinsics
    if given is not None and rec.intrinsics == NO_DEPTH_INTRINSICS:  # the layout had none (video_csv)
        rec.intrinsics = given
    elif given is not None and not np.allclose(
        [given.fx, given.fy, given.cx, given.cy],
        [rec.intrinsics.fx, rec.intrinsics.fy, rec.intrinsics.cx, rec.intrinsics.cy],
    ):
        raise ValueError(
            f"calibration: {calibration.source} gives intrinsics {given} but the recording's own are "
            f"{rec.intrinsics}; give them in one place"
        )
    if calibration.depth_scale is not None:
        rec.depth_scale = float(calibration.depth_scale)
    return rec
