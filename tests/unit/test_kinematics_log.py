"""Kinematics CSV reader and resampling to frame times: units, tools, slerp, gaps, and errors that name
the file and line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from forcevision.data.formats.kinematics import (
    KinematicsLogError,
    read_kinematics_csv,
    resample_kinematics,
    slerp,
)
from tests.conftest import fuzz

RATE = 200.0  # Hz, the log
FPS = 30.0  # the frames
T0 = 1_700_000_000.0  # Unix seconds: the log's clock …
OFFSET = 0.123  # … and the frames start this much later
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0
OMEGA = 0.8  # rad/s about AXIS


def _quat(angle: np.ndarray) -> np.ndarray:
    """The analytic xyzw quaternion of a rotation by ``angle`` about AXIS."""
    angle = np.asarray(angle, dtype=np.float64)
    return np.concatenate([np.sin(angle / 2)[..., None] * AXIS, np.cos(angle / 2)[..., None]], axis=-1)


def _pos(t: np.ndarray, k: int = 0) -> np.ndarray:
    """Linear motion in metres, different per tool."""
    return np.stack([0.01 + 0.02 * t + k * 0.05, -0.03 * t, 0.1 - 0.005 * (k + 1) * t], axis=-1)


def _write(path: Path, header: list[str], rows: list[list[object]]) -> Path:
    path.write_text(",".join(header) + "\n" + "".join(",".join(str(v) for v in r) + "\n" for r in rows))
    return path


def _log(tmp_path: Path, *, n: int = 400, tools=("",), scale: float = 1.0, quat=True, flip=False, jaw=False):
    """A 200 Hz log on a Unix-time clock in seconds; returns the path and the relative times."""
    rel = np.arange(n) / RATE
    header, cols = ["time"], []
    for k, tool in enumerate(tools):
        p = f"{tool}_" if tool else ""
        header += [f"{p}x", f"{p}y", f"{p}z"]
        cols.append(_pos(rel, k) * scale)
        if quat:
            q = _quat(OMEGA * rel)
            if flip:
                q[1::2] *= -1
            header += [f"{p}qx", f"{p}qy", f"{p}qz", f"{p}qw"]
            cols.append(q)
        if jaw:
            header.append(f"{p}jaw")
            cols.append((0.2 + 0.5 * rel)[:, None])
    table = np.concatenate(cols, axis=1)
    rows = [[f"{T0 + r:.6f}", *(repr(float(v)) for v in row)] for r, row in zip(rel, table, strict=True)]
    return _write(tmp_path / "kin.csv", header, rows), rel


def _frames(n: int = 50, start: float = OFFSET) -> tuple[np.ndarray, np.ndarray]:
    rel = start + np.arange(n) / FPS
    return np.round((T0 + rel) * 1e9).astype(np.int64), rel


def test_linear_motion_and_constant_rotation_are_exact_at_frame_times(tmp_path):
    path, _ = _log(tmp_path, jaw=True)
    log = read_kinematics_csv(path)
    assert log.time_unit == "s" and log.position_unit == "m" and log.tools == ["tool"]
    assert log.positions.shape == (400, 1, 3) and log.orientations.shape == (400, 1, 4)
    f_ns, rel = _frames()
    state, fields, report = resample_kinematics(log, f_ns)
    assert state.dtype == np.float32 and state.shape == (50, 9 + 4 + 1)
    assert fields == ["x0", "y0", "z0", "vx0", "vy0", "vz0", "ax0", "ay0", "az0"] + [
        "qx0", "qy0", "qz0", "qw0", "jaw0"
    ]  # fmt: skip
    np.testing.assert_allclose(state[:, :3], _pos(rel), atol=1e-6)
    # the log has no velocity: central differences of its positions (linear motion: exact)
    np.testing.assert_allclose(state[:, 3:6], np.broadcast_to([0.02, -0.03, -0.005], (50, 3)), atol=1e-6)
    assert report["velocity"] == "derived" and report["shaft_axis"] == "-z"
    q = _quat(OMEGA * rel)
    np.testing.assert_allclose(state[:, 9:13], q, atol=1e-6)
    # the shaft axis: minus the rotation's third column (dVRK's tool z points out of the tip)
    x, y, z, w = q.T
    third = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
    np.testing.assert_allclose(state[:, 6:9], -third, atol=1e-6)
    np.testing.assert_allclose(state[:, 13], 0.2 + 0.5 * rel, atol=1e-6)
    assert report["rate_hz"] == pytest.approx(RATE, rel=1e-3)
    assert report["span_s"] == pytest.approx(399 / RATE, rel=1e-6)
    assert report["frames_nan"] == 0 and report["gaps_found"] == 0


def test_two_tools_fields_follow_the_contact_contract(tmp_path):
    path, _ = _log(tmp_path, tools=("psm1", "psm2"))
    log = read_kinematics_csv(path)
    assert log.tools == ["psm1", "psm2"]
    f_ns, rel = _frames(20)
    state, fields, _ = resample_kinematics(log, f_ns)
    block = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")
    assert fields[:18] == [f"{a}{k}" for k in (0, 1) for a in block]  # per tool, as the synthetic state
    assert fields[18:] == [f"{a}{k}" for k in (0, 1) for a in ("qx", "qy", "qz", "qw")]
    for k in (0, 1):
        np.testing.assert_allclose(state[:, 9 * k : 9 * k + 3], _pos(rel, k), atol=1e-6)
    only2 = read_kinematics_csv(path, tools=["psm2"])
    assert only2.tools == ["psm2"]
    np.testing.assert_allclose(resample_kinematics(only2, f_ns)[0][:, :3], _pos(rel, 1), atol=1e-6)
    with pytest.raises(KinematicsLogError, match=r"kin\.csv.*psm3"):
        read_kinematics_csv(path, tools=["psm3"])


def test_pos_style_columns_and_millimetres(tmp_path):
    rel = np.arange(100) / RATE
    p = _pos(rel) * 1000.0
    rows = [[int(r * 1e9), *v] for r, v in zip(rel, p, strict=True)]
    path = _write(tmp_path / "mm.csv", ["t_ns", "psm1_pos_x", "psm1_pos_y", "psm1_pos_z"], rows)
    log = read_kinematics_csv(path)
    assert log.tools == ["psm1"] and log.position_unit == "mm" and log.time_unit == "ns"
    assert log.orientations is None and log.jaw is None
    np.testing.assert_allclose(log.positions[:, 0], _pos(rel), atol=1e-9)
    # a small workspace in mm reads as metres unless told
    small = _write(
        tmp_path / "small.csv",
        ["t_ns", "x", "y", "z"],
        [[i * 5_000_000, 0.1 * i, 0.2, 0.3] for i in range(9)],
    )
    assert read_kinematics_csv(small).position_unit == "m"
    forced = read_kinematics_csv(small, position_unit="mm")
    assert forced.position_unit == "mm" and forced.position_unit_reason == "given"
    np.testing.assert_allclose(forced.positions[:, 0, 1], 0.2e-3)


def test_rotation_matrix_columns_give_the_same_quaternions(tmp_path):
    rel = np.arange(80) / RATE
    angle = OMEGA * 4 * rel + 2.5  # passes through angles where w is small (Shepperd's other branches)
    k = np.array([[0, -AXIS[2], AXIS[1]], [AXIS[2], 0, -AXIS[0]], [-AXIS[1], AXIS[0], 0]])
    mats = [np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k for a in angle]
    header = ["time", "x", "y", "z"] + [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
    rows = [[f"{r:.6f}", 0.0, 0.0, 0.0, *m.ravel()] for r, m in zip(rel, mats, strict=True)]
    log = read_kinematics_csv(_write(tmp_path / "rot.csv", header, rows))
    q = log.orientations[:, 0]
    expected = _quat(angle)
    expected *= np.sign(np.sum(expected * q, axis=1))[:, None]
    np.testing.assert_allclose(q, expected, atol=1e-9)


def test_quaternion_sign_flips_are_made_continuous(tmp_path):
    path, _ = _log(tmp_path, flip=True)
    log = read_kinematics_csv(path)
    q = log.orientations[:, 0]
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    f_ns, rel = _frames()
    state, fields, _ = resample_kinematics(log, f_ns)
    at = fields.index("qx0")
    np.testing.assert_allclose(state[:, at : at + 4], _quat(OMEGA * rel), atol=1e-6)


def test_frames_outside_the_span_and_in_gaps_get_nan_rows(tmp_path):
    path, rel = _log(tmp_path, n=400)
    lines = path.read_text().splitlines()
    keep = [ln for i, ln in enumerate(lines) if not (100 < i < 140)]  # drop samples 100..138: a 200 ms hole
    path.write_text("\n".join(keep) + "\n")
    log = read_kinematics_csv(path)
    f_ns, frel = _frames(80, start=-0.09)  # 3 frames before the log starts; the last ones after it ends
    state, _, report = resample_kinematics(log, f_ns, max_gap_ms=50)
    before = frel < 0
    after = frel > rel[-1]
    gap = (frel > rel[99]) & (frel < rel[139])
    nan_rows = np.isnan(state).all(axis=1)
    np.testing.assert_array_equal(nan_rows, before | after | gap)
    assert report["frames_before_log"] == before.sum() == 3
    assert report["frames_after_log"] == after.sum() > 0
    assert report["frames_in_gaps"] == gap.sum() > 0
    assert report["frames_nan"] == nan_rows.sum()
    assert report["gaps_found"] == 1 and report["gaps"][0]["ms"] == pytest.approx(40 * 5.0, abs=1e-3)
    assert report["gaps"][0]["after_line"] == 101
    ok = ~nan_rows
    np.testing.assert_allclose(state[ok, :3], _pos(frel[ok]), atol=1e-6)
    # a looser limit bridges the hole
    assert resample_kinematics(log, f_ns, max_gap_ms=250)[2]["frames_in_gaps"] == 0


# -- bad input: each names the file and the line or column ---------------------------------------------
def _bad(tmp_path: Path, header: str, *rows: str) -> Path:
    path = tmp_path / "broken_kin.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize(
    ("header", "rows", "pattern"),
    [
        ("when,x,y,z", ["0.0,1,2,3"], r"broken_kin\.csv has no time column"),
        ("time,a,b,c", ["0.0,1,2,3"], r"broken_kin\.csv has no position columns"),
        (
            "time,x,y,z",
            ["0.000,0.1,0.1,0.1", "0.005,0.1,abc,0.1"],
            r"broken_kin\.csv, line 3: column 'y' value 'abc'",
        ),
        (
            "time,x,y,z",
            ["0.000,0.1,0.1,0.1", "0.005,0.1,0.1,0.1", "0.005,0.1,0.1,0.1"],
            r"broken_kin\.csv, line 4: time",
        ),
        (
            "time,x,y,z",
            ["0.010,0.1,0.1,0.1", "0.005,0.1,0.1,0.1"],
            r"broken_kin\.csv, line 3: time .* not after",
        ),
        (
            "time,x,y,z,qx,qy,qz,qw",
            ["0.000,0,0,0,0,0,0,1", "0.005,0,0,0,0,0,0,0"],
            r"broken_kin\.csv, line 3: tool tool's quaternion has zero norm",
        ),
        (
            "time,x,y,z," + ",".join(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)),
            [
                "0.000,0,0,0,1,0,0,0,1,0,0,0,1",
                "0.005,0,0,0,1,0,0,0,1,0,0,0,1",
                "0.010,0,0,0,1,0.5,0,0,1,0,0,0,1",
            ],
            r"broken_kin\.csv, line 4: tool tool's rotation matrix is not orthonormal",
        ),
        ("time,x,y,z", ["0.000,0.1,0.1"], r"broken_kin\.csv, line 2: 3 values"),
        (
            "time,x,y,z",
            ["0.000,0.1,0.1,0.1", "0.005,1e400,0.1,0.1"],
            r"broken_kin\.csv, line 3: column .x. value .1e400.",
        ),
    ],
    ids=[
        "no-time",
        "no-position",
        "non-numeric",
        "repeated-time",
        "decreasing-time",
        "zero-quat",
        "not-ortho",
        "short",
        "overflow",
    ],
)
def test_bad_input_names_file_and_line(tmp_path, header, rows, pattern):
    with pytest.raises(KinematicsLogError, match=pattern) as info:
        read_kinematics_csv(_bad(tmp_path, header, *rows))
    assert isinstance(info.value, ValueError)


def test_a_given_time_column_that_is_missing_is_named(tmp_path):
    path = _bad(tmp_path, "time,x,y,z", "0.0,1,2,3", "0.005,1,2,3")
    with pytest.raises(KinematicsLogError, match=r"broken_kin\.csv has no time column 'stamp_ms'"):
        read_kinematics_csv(path, time_column="stamp_ms")
    with pytest.raises(ValueError, match="position_unit"):
        read_kinematics_csv(path, position_unit="cm")
    assert read_kinematics_csv(path, time_unit="ms").t_ns[1] == 5_000


def test_force_and_quaternion_columns_are_not_read_as_tools(tmp_path):
    header = "time,force_x,force_y,force_z,psm1_x,psm1_y,psm1_z,psm1_q_x,psm1_q_y,psm1_q_z,psm1_q_w,psm1_jaw"
    path = _bad(
        tmp_path, header, "0.000,1,2,3,0.1,0.1,0.1,0,0,0,2,0.3", "0.005,1,2,3,0.1,0.1,0.1,0,0,0,2,0.3"
    )
    log = read_kinematics_csv(path)
    assert log.tools == ["psm1"]
    np.testing.assert_allclose(log.orientations[0, 0], [0, 0, 0, 1])  # normalised
    np.testing.assert_allclose(log.jaw[:, 0], 0.3)


# -- slerp properties ---------------------------------------------------------------------------------
_unit = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 1e-3
)


@fuzz(150)
@given(a=_unit, b=_unit, w=st.floats(0, 1))
def test_slerp_is_unit_norm_and_between_its_ends(a, b, w):
    q0 = np.asarray(a) / np.linalg.norm(a)
    q1 = np.asarray(b) / np.linalg.norm(b)
    q = slerp(q0, q1, w)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-9)

    def angle(p, r):  # rotation angle between two quaternions (sign-free), in [0, π]
        return 2 * np.arccos(min(1.0, abs(float(np.dot(p, r)))))

    total = angle(q0, q1)
    assert angle(q0, q) <= total + 1e-6 and angle(q, q1) <= total + 1e-6
    assert angle(q0, q) + angle(q, q1) == pytest.approx(total, abs=1e-5)
    assert angle(q0, q) == pytest.approx(w * total, abs=1e-5)


def test_slerp_takes_the_shorter_arc_and_hits_its_ends():
    q0 = _quat(0.0)
    q1 = -_quat(0.6)  # the same rotation as _quat(0.6), other sign
    np.testing.assert_allclose(slerp(q0, q1, 0.5), _quat(0.3), atol=1e-12)
    np.testing.assert_allclose(slerp(q0, q1, 0.0), q0, atol=1e-12)
    np.testing.assert_allclose(np.abs(slerp(q0, q1, 1.0)), np.abs(q1), atol=1e-12)
    np.testing.assert_allclose(slerp(q0, q0, 0.3), q0, atol=1e-12)


def test_a_logged_velocity_is_used_as_logged_in_the_positions_unit(tmp_path):
    rel = np.arange(60) / RATE
    p = _pos(rel) * 1000.0  # millimetres …
    v = np.stack([np.sin(rel), np.cos(rel), rel], axis=1) * 1000.0  # … and mm/s, not the positions' slope
    rows = [[int(r * 1e9), *a, *b] for r, a, b in zip(rel, p, v, strict=True)]
    path = _write(tmp_path / "vel.csv", ["t_ns", "x", "y", "z", "vx", "vy", "vz"], rows)
    log = read_kinematics_csv(path)
    assert log.position_unit == "mm" and log.velocities is not None
    f_ns = np.round(rel[5:50:4] * 1e9).astype(np.int64)
    state, fields, report = resample_kinematics(log, f_ns)
    assert fields == ["x0", "y0", "z0", "vx0", "vy0", "vz0"] and report["velocity"] == "log"
    assert report["shaft_axis"] is None  # no orientation, no axis
    np.testing.assert_allclose(state[:, 3:6], v[5:50:4] / 1000.0, atol=1e-6)


def test_a_tool_without_a_logged_velocity_derives_its_own(tmp_path):
    rel = np.arange(60) / RATE
    p0, p1 = _pos(rel, 0), _pos(rel, 1)
    v0 = np.stack([np.sin(rel), np.cos(rel), rel], axis=1)
    header = [
        "t_ns",
        "psm1_x",
        "psm1_y",
        "psm1_z",
        "psm1_vx",
        "psm1_vy",
        "psm1_vz",
        "psm2_x",
        "psm2_y",
        "psm2_z",
    ]
    rows = [[int(r * 1e9), *a, *b, *c] for r, a, b, c in zip(rel, p0, v0, p1, strict=True)]
    log = read_kinematics_csv(_write(tmp_path / "two.csv", header, rows), position_unit="m")
    f_ns = np.round(rel[5:50:4] * 1e9).astype(np.int64)
    state, fields, report = resample_kinematics(log, f_ns)
    np.testing.assert_allclose(state[:, 3:6], v0[5:50:4], atol=1e-6)
    slope = np.broadcast_to([0.02, -0.03, -0.01], (len(f_ns), 3))  # tool 2's linear motion
    np.testing.assert_allclose(state[:, fields.index("vx1") : fields.index("vx1") + 3], slope, atol=1e-6)
    assert report["velocity"] == "log for 1 of 2 tools, else derived"
