"""dVRK-style kinematics topics read back from ROS 1 and ROS 2 bags written by write_dvrk_bag, and bad bags."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip(
    "rosbags", reason="kinematics topics need the optional 'rosbags' package (pip install .[ros])"
)

from forcevision.data.formats.kinematics import resample_kinematics  # noqa: E402
from forcevision.data.formats.rosbag import read_rosbag  # noqa: E402
from forcevision.data.formats.rosbag_kinematics import read_kinematics_topics  # noqa: E402
from forcevision.data.formats.rosbag_messages import RosbagFormatError  # noqa: E402
from forcevision.data.rotations import slerp  # noqa: E402
from forcevision.synth.rosbag_writer import (  # noqa: E402
    DEFAULT_TOPICS,
    dvrk_messages,
    write_bag_messages,
    write_dvrk_bag,
)

T0 = 1_700_000_000 * 1_000_000_000
MS = 1_000_000
N, H, W = 3, 4, 5
FRAME_NS = 33_333_333
CAMERA = {k: DEFAULT_TOPICS[k] for k in ("rgb", "depth", "force", "camera_info")}
PSM1 = ["/PSM1/measured_cp", "/PSM1/measured_cv", "/PSM1/jaw/measured_js"]
PSM2 = ["/PSM2/measured_cp", "/PSM2/measured_cv", "/PSM2/jaw/measured_js"]


def frame_t() -> np.ndarray:
    return T0 + np.arange(N, dtype=np.int64) * FRAME_NS


def quat_z(angle: np.ndarray) -> np.ndarray:
    """Unit quaternions xyzw [K, 4] of rotations by ``angle`` about z."""
    a = np.asarray(angle, dtype=np.float64)
    return np.stack([0 * a, 0 * a, np.sin(a / 2), np.cos(a / 2)], axis=1)


def tool(t: np.ndarray, seed: int, jaw: bool = True, velocity: bool = True) -> dict[str, Any]:
    """A tool's samples at stamps ``t``: a linear tip path (m), a steady turn about z, jaw and velocity."""
    s = (t - T0) / 1e9
    rng = np.random.default_rng(seed)
    return {
        "t": t,
        "position": np.stack([0.01 + 0.02 * s, -0.03 * s, -0.1 + 0.01 * seed + 0 * s], axis=1),
        "orientation": quat_z(0.5 + 2.0 * s),
        "velocity": rng.normal(size=(len(t), 3)) if velocity else None,
        "jaw": 0.2 + 0.5 * s if jaw else None,
    }


def write(path: Path, version: int, kinematics: dict[str, Any], **kw: Any) -> Path:
    """A dVRK-style bag: N small frames, 100 Hz force, the given tools."""
    rgb = (np.arange(N * H * W * 3) % 251).astype(np.uint8).reshape(N, H, W, 3)
    depth = (500 + np.arange(N * H * W)).astype(np.uint16).reshape(N, H, W)
    force_t = T0 + np.arange(8, dtype=np.int64) * 10 * MS
    return write_dvrk_bag(
        path,
        version=version,
        rgb=rgb,
        rgb_t=frame_t(),
        depth=depth,
        depth_t=frame_t() + MS,
        intrinsics=(300.0, 301.0, 2.0, 1.5),
        force=np.arange(24, dtype=np.float64).reshape(8, 3) * 0.1,
        force_t=force_t,
        kinematics=kinematics,
        **kw,
    )


def bag_name(tmp_path: Path, version: int, name: str = "rec") -> Path:
    return tmp_path / (f"{name}.bag" if version == 1 else name)


@pytest.mark.parametrize("version", [1, 2])
def test_round_trip_is_exact_at_the_stamps(tmp_path: Path, version: int) -> None:
    t = T0 + np.arange(12, dtype=np.int64) * 5 * MS  # 200 Hz, not the 30 Hz of the frames
    kin = tool(t, 1)
    kin["orientation"][1::2] *= -1  # q and −q: the reader makes the series sign-continuous
    kin["joints"] = np.ones((len(t), 6))
    bag = write(bag_name(tmp_path, version), version, {"psm1": kin})
    log = read_kinematics_topics(bag, [*PSM1, "/PSM1/measured_js"])
    assert log.tools == ["psm1"] and log.t_ns.tolist() == t.tolist() and log.lines == list(range(len(t)))
    np.testing.assert_array_equal(log.positions[:, 0], kin["position"])
    np.testing.assert_allclose(log.orientations[:, 0], quat_z(0.5 + 2.0 * (t - T0) / 1e9), atol=1e-12)
    np.testing.assert_array_equal(log.jaw[:, 0], kin["jaw"])
    np.testing.assert_array_equal(log.velocities[:, 0], kin["velocity"])
    assert log.time_column == "header.stamp" and log.time_unit == "ns" and log.position_unit == "m"
    assert log.columns["psm1"] == {
        "position": ["/PSM1/measured_cp"],
        "orientation": ["/PSM1/measured_cp"],
        "velocity": ["/PSM1/measured_cv"],
        "jaw": ["/PSM1/jaw/measured_js"],
        "joints": ["/PSM1/measured_js"],
    }
    assert any("'/PSM1/measured_js' holds the arm's joints" in n and "not used" in n for n in log.notes)
    # the same bag is what ingest format=rosbag reads
    rec = read_rosbag(bag, topics=CAMERA)
    assert len(rec.rgb) == N and rec.intrinsics.fy == 301.0 and rec.t.tolist() == frame_t().tolist()


@pytest.mark.parametrize("version", [1, 2])
def test_transform_stamped_and_bag_stamps(tmp_path: Path, version: int) -> None:
    t = T0 + np.arange(6, dtype=np.int64) * 10 * MS
    kin = tool(t, 2, jaw=False, velocity=False)
    bag = write(
        bag_name(tmp_path, version),
        version,
        {"psm1": kin},
        pose_type="TransformStamped",
        receive_delay_ns=4 * MS,
    )
    log = read_kinematics_topics(bag, ["/PSM1/measured_cp"])
    assert log.t_ns.tolist() == t.tolist() and log.jaw is None and log.velocities is None
    np.testing.assert_array_equal(log.positions[:, 0], kin["position"])
    np.testing.assert_allclose(log.orientations[:, 0], kin["orientation"], atol=1e-12)
    log = read_kinematics_topics(bag, ["/PSM1/measured_cp"], stamp="bag")
    assert log.t_ns.tolist() == (t + 4 * MS).tolist() and log.time_column == "bag receive time"
    np.testing.assert_array_equal(log.positions[:, 0], kin["position"])


def test_two_tools_on_the_union_of_their_stamps(tmp_path: Path) -> None:
    t1 = T0 + np.arange(10, dtype=np.int64) * 10 * MS  # 100 Hz
    t2 = T0 + 5 * MS + np.arange(4, dtype=np.int64) * 20 * MS  # 50 Hz, 5 ms later
    t2 = np.concatenate([t2, [t2[-1] + 60 * MS]])  # then a 60 ms hole
    k1, k2 = tool(t1, 1), tool(t2, 2, jaw=False)
    bag = write(tmp_path / "two", 2, {"psm1": k1, "psm2": k2})
    log = read_kinematics_topics(bag, [*PSM1, PSM2[0], PSM2[1]])
    assert log.tools == ["psm1", "psm2"] and log.t_ns.tolist() == sorted({*t1.tolist(), *t2.tolist()})
    at1, at2 = np.isin(log.t_ns, t1), np.isin(log.t_ns, t2)
    np.testing.assert_array_equal(log.positions[at1, 0], k1["position"])  # exact at each tool's own stamps
    np.testing.assert_array_equal(log.positions[at2, 1], k2["position"])
    np.testing.assert_array_equal(log.velocities[at2, 1], k2["velocity"])
    np.testing.assert_allclose(log.orientations[at2, 1], k2["orientation"], atol=1e-12)
    # psm2 between its samples: its straight path and steady turn, interpolated; NaN before it starts
    inner = ~at2 & (log.t_ns > t2[0]) & (log.t_ns < t2[3])
    s = (log.t_ns[inner] - T0) / 1e9
    np.testing.assert_allclose(log.positions[inner, 1, 0], 0.01 + 0.02 * s, atol=1e-12)
    np.testing.assert_allclose(log.orientations[inner, 1], quat_z(0.5 + 2.0 * s), atol=1e-9)
    assert np.isnan(log.positions[log.t_ns < t2[0], 1]).all()
    assert np.isnan(log.positions[log.t_ns > t1[-1], 0]).all()  # after psm1's last sample
    assert not np.isnan(log.positions[log.t_ns <= t1[-1], 0]).any()
    # inside psm2's 60 ms hole (> max_gap_ms 50) psm2 is NaN; psm1 is not
    hole = (log.t_ns > t2[-2]) & (log.t_ns < t2[-1])
    assert hole.any() and np.isnan(log.positions[hole, 1]).all()
    log = read_kinematics_topics(bag, [*PSM1, PSM2[0], PSM2[1]], max_gap_ms=100)
    assert not np.isnan(log.positions[hole, 1]).any()
    assert np.isnan(log.jaw[:, 1]).all() and any("psm2 has no jaw topic" in n for n in log.notes)
    log = read_kinematics_topics(bag, [*PSM1, PSM2[0]], tools=["PSM2", "psm1"])
    assert log.tools == ["psm2", "psm1"]
    np.testing.assert_array_equal(log.positions[np.isin(log.t_ns, t2), 0], k2["position"])
    log = read_kinematics_topics(bag, [*PSM1, PSM2[0]], tools=["psm1"])
    assert log.tools == ["psm1"] and log.t_ns.tolist() == t1.tolist()
    assert any("skipped: ['/PSM2/measured_cp']" in n for n in log.notes)
    with pytest.raises(RosbagFormatError, match=r"no topics for tool\(s\) \['psm3'\]"):
        read_kinematics_topics(bag, PSM1, tools=["psm3"])


def test_resampled_to_frames_slerps_between_samples(tmp_path: Path) -> None:
    t = T0 + np.array([0, 40], dtype=np.int64) * MS  # two samples, a quarter turn apart
    kin = {"t": t, "position": [[0.0, 0, 0], [0.04, 0, 0]], "orientation": quat_z(np.array([0, np.pi / 2]))}
    bag = write(tmp_path / "rec.bag", 1, {"psm1": {**kin, "velocity": None, "jaw": [0.0, 0.4]}})
    log = read_kinematics_topics(bag, ["/PSM1/measured_cp", "/PSM1/jaw/measured_js"])
    frames = T0 + np.array([0, 10, 20, 30, 40, 50], dtype=np.int64) * MS
    state, fields, report = resample_kinematics(log, frames)
    col = {name: k for k, name in enumerate(fields)}
    quat = state[:5, [col[f"q{a}0"] for a in "xyzw"]]
    w = np.array([0, 0.25, 0.5, 0.75, 1])
    np.testing.assert_allclose(quat, quat_z(w * np.pi / 2), atol=1e-6)  # slerp: a constant turning rate
    np.testing.assert_allclose(quat, slerp(kin["orientation"][0], kin["orientation"][1], w), atol=1e-6)
    nlerp = (1 - w[1]) * kin["orientation"][0] + w[1] * kin["orientation"][1]
    assert not np.allclose(quat[1], nlerp / np.linalg.norm(nlerp), atol=1e-3)
    np.testing.assert_allclose(state[:5, col["x0"]], w * 0.04, atol=1e-7)
    np.testing.assert_allclose(state[:5, col["jaw0"]], w * 0.4, atol=1e-7)
    assert np.isnan(state[5]).all() and report["frames_after_log"] == 1 and report["samples"] == 2


def test_missing_topic_and_wrong_type_name_the_bag(tmp_path: Path) -> None:
    bag = write(tmp_path / "rec", 2, {"psm1": tool(T0 + np.arange(3, dtype=np.int64) * MS, 1)})
    with pytest.raises(RosbagFormatError) as exc:
        read_kinematics_topics(bag, ["/PSM2/measured_cp"])
    msg = str(exc.value)
    assert f"bag {bag}" in msg and "no topic '/PSM2/measured_cp'" in msg
    assert (
        "/PSM1/measured_cp (geometry_msgs/msg/PoseStamped, 3 msgs)" in msg and "/force_sensor/wrench" in msg
    )
    with pytest.raises(
        RosbagFormatError, match=r"'/force_sensor/wrench' \(topics.kinematics\) has type .*Wrench"
    ):
        read_kinematics_topics(bag, ["/PSM1/measured_cp", "/force_sensor/wrench"])
    with pytest.raises(RosbagFormatError, match=r"tool psm1 has no pose topic .*'/PSM1/jaw/measured_js'"):
        read_kinematics_topics(bag, ["/PSM1/jaw/measured_js"])
    with pytest.raises(RosbagFormatError, match=r"stamp: must be one of header, bag"):
        read_kinematics_topics(bag, PSM1, stamp="receive")
    with pytest.raises(RosbagFormatError, match=rf"bag {tmp_path / 'nope.bag'}: no such file"):
        read_kinematics_topics(tmp_path / "nope.bag", PSM1)


def test_non_increasing_stamps_and_zero_quaternion(tmp_path: Path) -> None:
    t = T0 + np.array([0, 10, 10, 20], dtype=np.int64) * MS  # a repeated stamp
    bag = write(tmp_path / "dup.bag", 1, {"psm1": tool(t, 1)})
    with pytest.raises(
        RosbagFormatError, match=r"dup.bag: topic '/PSM1/measured_cp' message 2: stamp .* not after"
    ):
        read_kinematics_topics(bag, ["/PSM1/measured_cp"])
    # a header stamp going back while the receive times go forward
    t = T0 + np.arange(4, dtype=np.int64) * 10 * MS
    msgs = dvrk_messages(
        2, rgb=np.zeros((0, 2, 2, 3), np.uint8), rgb_t=np.zeros(0, np.int64), depth=np.zeros((0, 2, 2), np.uint16),
        depth_t=np.zeros(0, np.int64), intrinsics=(1, 1, 1, 1), force=np.zeros((0, 3)), force_t=np.zeros(0, np.int64),
        kinematics={"psm1": tool(t, 1)},
    )  # fmt: skip
    jaw = [m for topic, _, _, m in msgs if topic == "/PSM1/jaw/measured_js"]
    jaw[2].header.stamp.nanosec = 5 * MS  # 20 ms → 5 ms (T0 is whole seconds)
    bag = write_bag_messages(tmp_path / "back", 2, msgs)
    with pytest.raises(
        RosbagFormatError, match=r"back: topic '/PSM1/jaw/measured_js' message 2: stamp .* 1's"
    ):
        read_kinematics_topics(bag, ["/PSM1/jaw/measured_js", "/PSM1/measured_cp"])
    assert read_kinematics_topics(bag, PSM1, stamp="bag").t_ns.tolist() == t.tolist()
    kin = tool(T0 + np.arange(4, dtype=np.int64) * MS, 1)
    kin["orientation"][3] = 0
    bag = write(tmp_path / "zero.bag", 1, {"psm1": kin})
    with pytest.raises(
        RosbagFormatError, match=r"zero.bag: topic '/PSM1/measured_cp' message 3: .*zero norm"
    ):
        read_kinematics_topics(bag, ["/PSM1/measured_cp"])


def test_writer_is_atomic_and_checks_shapes(tmp_path: Path) -> None:
    kin = {"psm1": tool(T0 + np.arange(3, dtype=np.int64) * MS, 1)}
    bag = write(tmp_path / "rec", 2, kin)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write(tmp_path / "rec", 2, kin)
    kin["psm1"]["position"] = kin["psm1"]["position"] + 1.0
    write(tmp_path / "rec", 2, kin, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"] and (bag / "metadata.yaml").is_file()
    assert read_kinematics_topics(bag, PSM1).positions[0, 0, 0] == pytest.approx(1.01)
    bad = {"psm1": {**kin["psm1"], "orientation": np.zeros((3, 3))}}
    with pytest.raises(ValueError, match=r"kinematics\[psm1\].orientation: expected shape \[3, 4\]"):
        write(tmp_path / "bad.bag", 1, bad)
    with pytest.raises(ValueError, match="a ROS 1 bag is a .bag file"):
        write(tmp_path / "bad", 1, kin)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]
