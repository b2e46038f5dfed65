"""Ingest of ROS 1 and ROS 2 bags written by the test with rosbags' writers, and bad bags."""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

pytest.importorskip(
    "rosbags", reason="format=rosbag needs the optional 'rosbags' package (pip install .[ros])"
)

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402

try:
    from rosbags.rosbag2 import StoragePlugin
except ImportError:  # rosbags < 0.11 writes sqlite3 only
    StoragePlugin = None
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from forcevision.cli.ingest import main  # noqa: E402
from forcevision.data.formats.rosbag import RosbagFormatError, pair_frames  # noqa: E402
from forcevision.data.ingest import ingest  # noqa: E402
from forcevision.data.store import open_store  # noqa: E402

N, H, W = 6, 8, 8
SEC = 1_700_000_000
T0 = SEC * 1_000_000_000
MS = 1_000_000
FRAME_NS = 33_333_333
BAG_DELAY = 4 * MS  # receive time = header stamp + 4 ms
K = [300.0, 0.0, 4.0, 0.0, 301.0, 3.5, 0.0, 0.0, 1.0]
TOPICS = {
    "rgb": "/camera/color/image_raw",
    "depth": "/camera/depth/image_raw",
    "force": "/force_sensor/wrench",
    "camera_info": "/camera/depth/camera_info",
}


def frames_rgb() -> np.ndarray:
    """Distinct RGB frames uint8 [N,H,W,3]."""
    y, x = np.mgrid[0:H, 0:W]
    out = np.empty((N, H, W, 3), dtype=np.uint8)
    for i in range(N):
        out[i, ..., 0], out[i, ..., 1], out[i, ..., 2] = 20 * x + i, 25 * y, 40 + 30 * i
    return out


def frames_depth() -> np.ndarray:
    """Depth in mm uint16 [N,H,W]."""
    return (np.arange(N * H * W).reshape(N, H, W) + 500).astype(np.uint16)


def rgb_t() -> np.ndarray:
    return T0 + np.arange(N, dtype=np.int64) * FRAME_NS


def force_t() -> np.ndarray:
    """Force at 100 Hz, 3 ms after the first frame: nearest error ≤ 5 ms."""
    return T0 + 3 * MS + np.arange(22, dtype=np.int64) * 10 * MS


def force_values() -> np.ndarray:
    k = np.arange(len(force_t()))
    return np.stack([k * 0.01, -k * 0.02, -k * 0.1], axis=1)


def expected_force(frame_t: np.ndarray) -> np.ndarray:
    return force_values()[np.abs(frame_t[:, None] - force_t()[None, :]).argmin(axis=1)].astype(np.float32)


def _time(ts: Any, ns: int) -> Any:
    return ts.types["builtin_interfaces/msg/Time"](
        sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000)
    )


def _header(ts: Any, ns: int, ros1: bool) -> Any:
    kw = {"seq": 0} if ros1 else {}
    return ts.types["std_msgs/msg/Header"](stamp=_time(ts, ns), frame_id="cam", **kw)


def _image(ts: Any, ns: int, ros1: bool, arr: np.ndarray, enc: str) -> Any:
    data = np.ascontiguousarray(arr).view(np.uint8).reshape(-1)
    step = data.size // arr.shape[0]
    return ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, ns, ros1),
        height=arr.shape[0],
        width=arr.shape[1],
        encoding=enc,
        is_bigendian=0,
        step=step,
        data=data,
    )


def messages(ts: Any, ros1: bool, rgb: str = "rgb8", depth: str = "16UC1", info: bool = True):
    """(topic, msgtype, header stamp, message) of a short recording, in receive order."""
    out = []
    if info:
        cls = ts.types["sensor_msgs/msg/CameraInfo"]
        names = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
        vals = (np.zeros(5), np.asarray(K), np.eye(3).reshape(-1), np.zeros(12))
        fields = {"roi": ts.types["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False)}
        out.append(
            (
                TOPICS["camera_info"],
                "sensor_msgs/msg/CameraInfo",
                T0 - MS,
                cls(
                    header=_header(ts, T0 - MS, ros1),
                    height=H,
                    width=W,
                    distortion_model="plumb_bob",
                    binning_x=0,
                    binning_y=0,
                    **dict(zip(names, vals, strict=True)),
                    **fields,
                ),
            )
        )
    for i, (t, im, d) in enumerate(zip(rgb_t(), frames_rgb(), frames_depth(), strict=True)):
        if rgb == "compressed":
            ok, png = cv2.imencode(".png", cv2.cvtColor(im, cv2.COLOR_RGB2BGR))
            assert ok
            msg = ts.types["sensor_msgs/msg/CompressedImage"](
                header=_header(ts, int(t), ros1), format="png", data=png.reshape(-1)
            )
            out.append((TOPICS["rgb"], "sensor_msgs/msg/CompressedImage", int(t), msg))
        else:
            arr = im[..., ::-1] if rgb == "bgr8" else im
            out.append((TOPICS["rgb"], "sensor_msgs/msg/Image", int(t), _image(ts, int(t), ros1, arr, rgb)))
        dt = int(t) + 2 * MS  # depth 2 ms after colour
        if depth == "32FC1":
            m = d.astype(np.float32) / 1000.0
            if i == 1:
                m[0, 0], m[1, 1] = np.nan, np.inf
            dmsg = _image(ts, dt, ros1, m, "32FC1")
        else:
            dmsg = _image(ts, dt, ros1, d, "16UC1")
        out.append((TOPICS["depth"], "sensor_msgs/msg/Image", dt, dmsg))
    ws, vec, wr = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("WrenchStamped", "Vector3", "Wrench"))
    for t, (fx, fy, fz) in zip(force_t(), force_values(), strict=True):
        msg = ws(
            header=_header(ts, int(t), ros1), wrench=wr(force=vec(fx, fy, fz), torque=vec(0.0, 0.0, 0.0))
        )
        out.append((TOPICS["force"], "geometry_msgs/msg/WrenchStamped", int(t), msg))
    return sorted(out, key=lambda m: m[2])


def write_ros2(path: Path, storage: str = "sqlite3", **kw: Any) -> Path:
    """A ROS 2 bag folder (sqlite3 or mcap storage)."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    params = inspect.signature(Writer2).parameters
    extra: dict[str, Any] = {"version": 8} if "version" in params else {}
    if storage != "sqlite3":
        extra["storage_plugin"] = getattr(StoragePlugin, storage.upper())
    with Writer2(path, **extra) as w:
        conns: dict[str, Any] = {}
        for topic, typ, t, msg in messages(ts, False, **kw):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], t + BAG_DELAY, ts.serialize_cdr(msg, typ))
    return path


def write_ros1(path: Path, **kw: Any) -> Path:
    """A ROS 1 .bag file."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer1(path) as w:
        conns: dict[str, Any] = {}
        for topic, typ, t, msg in messages(ts, True, **kw):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], t + BAG_DELAY, ts.serialize_ros1(msg, typ))
    return path


def check_store(out: Path, frame_t: np.ndarray, shift: int = 0) -> Any:
    """The store holds what the bag holds; ``shift`` is added to all stamps (receive-time clock)."""
    rec = open_store(out)
    np.testing.assert_array_equal(rec.rgb, frames_rgb())
    np.testing.assert_array_equal(rec.depth, frames_depth())
    np.testing.assert_allclose(rec.force, expected_force(frame_t), atol=1e-6)
    assert rec.t.tolist() == (frame_t + shift).tolist()
    assert (rec.intrinsics.fx, rec.intrinsics.cx, rec.intrinsics.fy, rec.intrinsics.cy) == (300, 4, 301, 3.5)
    assert rec.depth_scale == 0.001
    sync = rec.meta["sync"]
    assert rec.meta["format"] == "rosbag" and sync["method"] == "nearest"
    assert sync["frames_in"] == N and sync["frames_kept"] == N and sync["error_ms_max"] <= 5
    assert any("rgb/depth pairs" in n for n in sync["notes"])
    return rec


def test_ros2_bag_round_trip(tmp_path: Path) -> None:
    bag = write_ros2(tmp_path / "rec2")
    out, summary = ingest("rosbag", bag, tmp_path / "store", show=False, topics=TOPICS)
    rec = check_store(out, rgb_t())
    assert rec.name == "rec2" and rec.meta["topics"] == TOPICS and rec.meta["stamp"] == "header"
    assert (
        rec.meta["pairing"]["pairs"] == N
        and rec.meta["intrinsics_source"] == f"topic {TOPICS['camera_info']}"
    )
    assert summary["frames_kept"] == N and summary["format"] == "rosbag"


@pytest.mark.skipif(StoragePlugin is None or not hasattr(StoragePlugin, "MCAP"), reason="no mcap writer")
def test_ros2_mcap_bag_and_sync_options(tmp_path: Path) -> None:
    bag = write_ros2(tmp_path / "rec", storage="mcap")
    assert list(bag.glob("*.mcap"))
    out, _ = ingest("rosbag", bag, tmp_path / "store", show=False, topics=TOPICS)
    check_store(out, rgb_t())
    out, summary = ingest(
        "rosbag",
        bag,
        tmp_path / "s2",
        show=False,
        topics=TOPICS,
        sync={"tolerance_ms": 4},
        rebias={"rest_frames": 1},
    )
    rec = open_store(out)
    # nearest-sample errors are 3, 0.33, 3.67, 3, 0.33, 3.67 ms: all kept at 4 ms, frames 2 and 5 dropped at 3.5
    assert len(rec) == N and rec.meta["sync"]["rebias_source"] == "mean of first 1 frames"
    np.testing.assert_allclose(rec.force[0], 0, atol=1e-6)
    with pytest.raises(ValueError, match=r"rebias: give exactly one of"):
        ingest("rosbag", bag, tmp_path / "s3", show=False, topics=TOPICS, rebias={"frames": 1})
    out, summary = ingest(
        "rosbag", bag, tmp_path / "s4", show=False, topics=TOPICS, sync={"tolerance_ms": 3.5}
    )
    assert summary["frames_kept"] == 4 and summary["dropped"]["no_force_within_tolerance"] == 2


def test_ros1_bag_bgr8_and_bag_stamps(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "rec1.bag", rgb="bgr8")
    out, _ = ingest("rosbag", bag, tmp_path / "store", show=False, topics=TOPICS, stamp="bag")
    rec = check_store(out, rgb_t(), shift=BAG_DELAY)
    assert rec.name == "rec1" and rec.meta["stamp"] == "bag"
    out, _ = ingest("rosbag", bag, tmp_path / "store2", show=False, topics=TOPICS)
    check_store(out, rgb_t())


def test_compressed_rgb_and_float_depth(tmp_path: Path) -> None:
    bag = write_ros2(tmp_path / "rec", rgb="compressed", depth="32FC1")
    out, _ = ingest("rosbag", bag, tmp_path / "store", show=False, topics=TOPICS)
    rec = open_store(out)
    np.testing.assert_array_equal(rec.rgb, frames_rgb())  # PNG is lossless
    want = frames_depth().copy()
    want[1, 0, 0] = want[1, 1, 1] = 0  # NaN and inf → 0 (invalid)
    np.testing.assert_array_equal(rec.depth, want)
    assert rec.depth.dtype == np.uint16


def test_intrinsics_from_camera_json_or_option(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "rec.bag", info=False)
    topics = {k: v for k, v in TOPICS.items() if k != "camera_info"}
    with pytest.raises(
        RosbagFormatError, match=r"no intrinsics; give topics.camera_info=TOPIC .*camera.json"
    ):
        ingest("rosbag", bag, tmp_path / "s", show=False, topics=topics)
    out, _ = ingest(
        "rosbag",
        bag,
        tmp_path / "s",
        show=False,
        topics=topics,
        intrinsics={"fx": 1, "fy": 2, "cx": 3, "cy": 4},
    )
    assert open_store(out).intrinsics.fy == 2
    (tmp_path / "camera.json").write_text(json.dumps({"fx": 300.0, "fy": 301.0, "cx": 4.0, "cy": 3.5}))
    out, _ = ingest("rosbag", bag, tmp_path / "s", show=False, topics=topics)
    assert open_store(out).meta["intrinsics_source"] == str(tmp_path / "camera.json")
    check_store(out, rgb_t())


def test_missing_topic_lists_bag_topics(tmp_path: Path) -> None:
    bag = write_ros2(tmp_path / "rec")
    topics = {**TOPICS, "force": "/ft/wrench"}
    with pytest.raises(RosbagFormatError) as exc:
        ingest("rosbag", bag, tmp_path / "s", show=False, topics=topics)
    msg = str(exc.value)
    assert "no topic '/ft/wrench' (topics.force)" in msg and str(bag) in msg
    assert "/force_sensor/wrench (geometry_msgs/msg/WrenchStamped, 22 msgs)" in msg
    assert "/camera/color/image_raw (sensor_msgs/msg/Image, 6 msgs)" in msg
    with pytest.raises(
        RosbagFormatError, match=r"'/force_sensor/wrench' \(topics.depth\) has type geometry_msgs"
    ):
        ingest("rosbag", bag, tmp_path / "s", show=False, topics={**TOPICS, "depth": TOPICS["force"]})
    with pytest.raises(RosbagFormatError, match=r"missing \['force'\]"):
        ingest("rosbag", bag, tmp_path / "s", show=False, topics={"rgb": "/a", "depth": "/b"})
    assert not (tmp_path / "s").exists()


def test_corrupt_bags_name_the_file(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "rec.bag")
    data = bag.read_bytes()
    for n in (len(data) // 2, 100, 10):
        bad = tmp_path / f"cut{n}.bag"
        bad.write_bytes(data[:n])
        with pytest.raises(RosbagFormatError, match=rf"cannot read bag .*cut{n}.bag"):
            ingest("rosbag", bad, tmp_path / "s", show=False, topics=TOPICS)
    bag2 = write_ros2(tmp_path / "rec2")
    db = next(bag2.glob("*.db3"))
    db.write_bytes(b"not a database" * 10)
    with pytest.raises(RosbagFormatError, match=r"cannot read bag .*rec2"):
        ingest("rosbag", bag2, tmp_path / "s2", show=False, topics=TOPICS)
    with pytest.raises(RosbagFormatError, match=r"without metadata.yaml"):
        ingest("rosbag", tmp_path, tmp_path.parent / f"{tmp_path.name}-s", show=False, topics=TOPICS)


def test_pair_frames_one_to_one() -> None:
    rgb = np.array([0, 33, 66, 70, 100]) * MS
    depth = np.array([2, 64, 99, 200]) * MS
    r, d = pair_frames(rgb, depth, 10 * MS)
    assert r.tolist() == [0, 2, 4] and d.tolist() == [0, 1, 2]  # 70 loses depth@64 to 66


def test_cli_rosbag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_ros1(tmp_path / "rec.bag")
    args = [f"topics.{k}={v}" for k, v in TOPICS.items()]
    rc = main(["format=rosbag", f"source={bag}", f"out={tmp_path / 'store'}", "show=false", *args])
    assert rc == 0
    check_store(tmp_path / "store", rgb_t())
    rc = main(["format=rosbag", f"source={bag}", f"out={tmp_path / 's'}", "show=false", "topics.rgb=/x"])
    assert rc == 1 and "topics.depth=TOPIC" in capsys.readouterr().err
