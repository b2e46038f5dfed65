"""A lab's own recording with kinematics and a hand-eye calibration, ingested end to end: the robot state in the
store is the log resampled to the frame times, and the calibration is where the contact models read it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from forcevision.data.ingest import ingest
from forcevision.data.store import open_store
from tests.unit.test_ingest import N, make_folder

#: the log's clock: 200 Hz from 0.9 s (before the first frame, at 1 s) to well after the last
LOG_T_NS = 900_000_000 + np.arange(0, 2 * N * 7) * 5_000_000


def tip_mm(t_ns: np.ndarray) -> np.ndarray:
    """A tip moving linearly in time (mm): linear interpolation reproduces it exactly."""
    s = (np.asarray(t_ns, dtype=np.float64) - 1e9) / 1e9
    return np.stack([10 + 20 * s, -5 + 3 * s, 80 - 40 * s], axis=-1)


def write_log(path: Path) -> Path:
    rows = ["t_ns,x,y,z"] + [
        f"{t},{x:.6f},{y:.6f},{z:.6f}" for t, (x, y, z) in zip(LOG_T_NS, tip_mm(LOG_T_NS), strict=True)
    ]
    path.write_text("\n".join(rows) + "\n")
    return path


def write_calibration(path: Path) -> tuple[Path, np.ndarray]:
    angle = np.deg2rad(30.0)
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rot, [0.01, -0.02, 0.3]
    path.write_text(json.dumps({"camera_from_robot": matrix.tolist()}))
    return path, matrix


def test_folder_ingest_with_kinematics_and_calibration(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    log = write_log(tmp_path / "kinematics.csv")
    calibration, matrix = write_calibration(tmp_path / "calibration.json")
    out, _ = ingest("folder", src, tmp_path / "store", kinematics={"csv": str(log)}, calibration=str(calibration),
                    show=False)  # fmt: skip
    rec = open_store(out)
    assert rec.meta["state_fields"][:3] == ["x0", "y0", "z0"]
    expected_m = tip_mm(rec.t) / 1000.0  # millimetres detected, stored in metres
    np.testing.assert_allclose(rec.state[:, :3], expected_m, atol=1e-6)
    assert rec.meta["kinematics"]["source"] == str(log)
    # the contact models' reading of the calibration maps a robot point where the matrix does
    from forcevision.data.contact import tool_count

    assert tool_count(rec) == 1
    pose = rec.meta["camera_from_specimen"]
    point = np.array([0.05, 0.02, -0.01])
    origin, axes = np.asarray(pose["origin"]), np.asarray(pose["axes"])
    np.testing.assert_allclose(origin + point @ axes, matrix[:3, :3] @ point + matrix[:3, 3], atol=1e-9)


def test_a_log_on_a_clock_ahead_of_the_frames_reads_with_its_offset(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    ahead = tmp_path / "ahead.csv"
    rows = ["t_ns,x,y,z"] + [
        f"{t + 30_000_000},{x:.6f},{y:.6f},{z:.6f}"  # the same motion, stamped 30 ms later
        for t, (x, y, z) in zip(LOG_T_NS, tip_mm(LOG_T_NS), strict=True)
    ]
    ahead.write_text("\n".join(rows) + "\n")
    out, _ = ingest(
        "folder", src, tmp_path / "store", kinematics={"csv": str(ahead), "offset_ms": 30}, show=False
    )
    rec = open_store(out)
    np.testing.assert_allclose(rec.state[:, :3], tip_mm(rec.t) / 1000.0, atol=1e-6)


def test_frames_outside_the_log_are_refused_naming_the_log(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    log = tmp_path / "short.csv"
    keep = LOG_T_NS < 1_050_000_000  # ends after the second frame
    rows = ["t_ns,x,y,z"] + [f"{t},1,2,3" for t in LOG_T_NS[keep]]
    log.write_text("\n".join(rows) + "\n")
    with pytest.raises(ValueError, match=r"short\.csv: \d+ of \d+ frames .* fall outside the kinematics log"):
        ingest("folder", src, tmp_path / "store", kinematics={"csv": str(log)}, show=False)
    assert not (tmp_path / "store").exists()  # nothing half-written


def test_an_unknown_kinematics_key_is_named(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    with pytest.raises(ValueError, match="kinematics: unknown key.*tolerance"):
        ingest("folder", src, tmp_path / "store", kinematics={"csv": "k.csv", "tolerance": 3}, show=False)
