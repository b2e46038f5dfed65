"""Write a dVRK-style ROS 1 ``.bag`` or ROS 2 bag folder: RGB, depth + CameraInfo, wrench and tool kinematics.

The bag is what ``forcevision ingest format=rosbag`` reads (rgb8 Image, 16UC1 depth Image in mm, CameraInfo on
the depth topic, WrenchStamped) plus per tool a pose topic (PoseStamped or TransformStamped), optionally a
TwistStamped velocity, a jaw JointState and the arm's JointState, as
:func:`forcevision.data.formats.rosbag_kinematics.read_kinematics_topics` reads them. Stamps are written as
given (this writer checks shapes, not stamp order, so tests can write bad bags); the receive time of every
message is its header stamp plus ``receive_delay_ns``. Needs the optional ``rosbags`` package.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_TOPICS",
    "POSE_TYPES",
    "dvrk_messages",
    "kinematics_topics",
    "typestore",
    "write_bag_messages",
    "write_dvrk_bag",
]

#: topic names (tests/unit/test_rosbag.py's camera and force topics, dVRK's per-arm ones; {TOOL} = PSM1 …)
DEFAULT_TOPICS = {
    "rgb": "/camera/color/image_raw",
    "depth": "/camera/depth/image_raw",
    "camera_info": "/camera/depth/camera_info",
    "force": "/force_sensor/wrench",
    "pose": "/{TOOL}/measured_cp",
    "velocity": "/{TOOL}/measured_cv",
    "jaw": "/{TOOL}/jaw/measured_js",
    "joints": "/{TOOL}/measured_js",
}
POSE_TYPES = ("PoseStamped", "TransformStamped")
IMAGE = "sensor_msgs/msg/Image"
TWIST = "geometry_msgs/msg/TwistStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
#: a message to write: (topic, message type, receive time ns, message object of the version's typestore)
Message = tuple[str, str, int, Any]


def typestore(version: int) -> Any:
    """The rosbags typestore whose message classes a bag of ROS ``version`` (1 or 2) is written with."""
    from rosbags.typesys import Stores, get_typestore

    if version not in (1, 2):
        raise ValueError(f"version must be 1 or 2, got {version!r}")
    return get_typestore(Stores.ROS1_NOETIC if version == 1 else Stores.ROS2_HUMBLE)


def kinematics_topics(tool: str, topics: Mapping[str, str] | None = None) -> dict[str, str]:
    """The pose/velocity/jaw/joints topic names of ``tool`` (``psm1`` → ``/PSM1/measured_cp`` …)."""
    names = {**DEFAULT_TOPICS, **(topics or {})}
    return {r: names[r].replace("{TOOL}", tool.upper()) for r in ("pose", "velocity", "jaw", "joints")}


class _Builder:
    """Message objects of one typestore (ROS 1 headers carry a seq; CameraInfo field names differ)."""

    def __init__(self, version: int) -> None:
        self.ts, self.ros1 = typestore(version), version == 1

    def t(self, name: str) -> Any:
        return self.ts.types[name]

    def header(self, ns: int, frame: str) -> Any:
        stamp = self.t("builtin_interfaces/msg/Time")(
            sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000)
        )
        return self.t("std_msgs/msg/Header")(stamp=stamp, frame_id=frame, **({"seq": 0} if self.ros1 else {}))

    def vec(self, kind: str, v: Sequence[float]) -> Any:
        return self.t(f"geometry_msgs/msg/{kind}")(*(float(x) for x in v))

    def image(self, ns: int, arr: np.ndarray, enc: str) -> Any:
        data = np.ascontiguousarray(arr).view(np.uint8).reshape(-1)
        return self.t("sensor_msgs/msg/Image")(
            header=self.header(ns, "camera"), height=arr.shape[0], width=arr.shape[1], encoding=enc,
            is_bigendian=0, step=data.size // arr.shape[0], data=data,
        )  # fmt: skip

    def camera_info(self, ns: int, hw: tuple[int, int], fx: float, fy: float, cx: float, cy: float) -> Any:
        k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
        p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        mats = dict(zip(names, (np.zeros(5), k, np.eye(3).reshape(-1), p), strict=True))
        return self.t("sensor_msgs/msg/CameraInfo")(
            header=self.header(ns, "camera"), height=hw[0], width=hw[1], distortion_model="plumb_bob",
            binning_x=0, binning_y=0, roi=self.t("sensor_msgs/msg/RegionOfInterest")(0, 0, 0, 0, False), **mats,
        )  # fmt: skip

    def wrench(self, ns: int, f: Sequence[float]) -> Any:
        w = self.t("geometry_msgs/msg/Wrench")(
            force=self.vec("Vector3", f), torque=self.vec("Vector3", (0, 0, 0))
        )
        return self.t("geometry_msgs/msg/WrenchStamped")(header=self.header(ns, "force_sensor"), wrench=w)

    def pose(self, ns: int, kind: str, p: Sequence[float], q: Sequence[float], tool: str) -> Any:
        head = self.header(ns, f"{tool.upper()}_base")
        if kind == "PoseStamped":
            pose = self.t("geometry_msgs/msg/Pose")(
                position=self.vec("Point", p), orientation=self.vec("Quaternion", q)
            )
            return self.t("geometry_msgs/msg/PoseStamped")(header=head, pose=pose)
        tf = self.t("geometry_msgs/msg/Transform")(
            translation=self.vec("Vector3", p), rotation=self.vec("Quaternion", q)
        )
        return self.t("geometry_msgs/msg/TransformStamped")(
            header=head, child_frame_id=tool.upper(), transform=tf
        )

    def twist(self, ns: int, v: Sequence[float], tool: str) -> Any:
        tw = self.t("geometry_msgs/msg/Twist")(
            linear=self.vec("Vector3", v), angular=self.vec("Vector3", (0, 0, 0))
        )
        return self.t("geometry_msgs/msg/TwistStamped")(
            header=self.header(ns, f"{tool.upper()}_base"), twist=tw
        )

    def joints(self, ns: int, names: list[str], pos: Sequence[float]) -> Any:
        empty = np.zeros(0, dtype=np.float64)
        return self.t("sensor_msgs/msg/JointState")(
            header=self.header(ns, ""), name=names, position=np.asarray(pos, dtype=np.float64), velocity=empty,
            effort=empty,
        )  # fmt: skip


def _array(name: str, value: Any, shape: tuple[int | None, ...], dtype: Any = np.float64) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape, strict=True)):
        want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        raise ValueError(f"{name}: expected shape {want}, got {list(arr.shape)}")
    if dtype is not None and arr.dtype != dtype:
        if np.dtype(dtype).kind in "ui" or not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{name}: expected dtype {np.dtype(dtype)}, got {arr.dtype}")
        arr = arr.astype(dtype)
    return arr


def _stamps(name: str, value: Any, n: int) -> np.ndarray:
    t = np.asarray(value)
    if t.shape != (n,) or t.dtype.kind not in "iu":
        raise ValueError(f"{name}: expected {n} integer ns stamps, got shape {list(t.shape)} dtype {t.dtype}")
    return t.astype(np.int64)


def _series(topic: str, typ: str, stamps: np.ndarray, rows: Any, make: Any) -> list[Message]:
    """One topic's messages: ``make(stamp, row)`` for each stamp and row."""
    return [(topic, typ, s, make(s, row)) for s, row in zip(stamps.tolist(), rows, strict=True)]


def dvrk_messages(
    version: int,
    *,
    rgb: np.ndarray,
    rgb_t: np.ndarray,
    depth: np.ndarray,
    depth_t: np.ndarray,
    intrinsics: Any,
    force: np.ndarray,
    force_t: np.ndarray,
    kinematics: Mapping[str, Mapping[str, Any]],
    topics: Mapping[str, str] | None = None,
    pose_type: str = "PoseStamped",
    receive_delay_ns: int = 0,
) -> list[Message]:
    """The messages of :func:`write_dvrk_bag`, in receive order (a test may edit them before writing)."""
    if pose_type not in POSE_TYPES:
        raise ValueError(f"pose_type must be one of {', '.join(POSE_TYPES)}, got {pose_type!r}")
    b = _Builder(version)
    names = {**DEFAULT_TOPICS, **(topics or {})}
    rgb = _array("rgb", rgb, (None, None, None, 3), np.uint8)
    depth = _array("depth", depth, (None, None, None), np.uint16)
    force = _array("force", force, (None, 3))
    rgb_t, depth_t = _stamps("rgb_t", rgb_t, len(rgb)), _stamps("depth_t", depth_t, len(depth))
    force_t = _stamps("force_t", force_t, len(force))
    fx, fy, cx, cy = (
        (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
        if hasattr(intrinsics, "fx")
        else intrinsics
    )
    out: list[Message] = []
    if len(depth):
        t0 = int(min(depth_t[0], rgb_t[0] if len(rgb_t) else depth_t[0]))
        msg = b.camera_info(t0, depth.shape[1:3], float(fx), float(fy), float(cx), float(cy))
        out.append((names["camera_info"], "sensor_msgs/msg/CameraInfo", t0, msg))
    out += _series(names["rgb"], IMAGE, rgb_t, rgb, lambda s, im: b.image(s, im, "rgb8"))
    out += _series(names["depth"], IMAGE, depth_t, depth, lambda s, d: b.image(s, d, "16UC1"))
    out += _series(names["force"], "geometry_msgs/msg/WrenchStamped", force_t, force, b.wrench)
    for tool, kin in kinematics.items():
        tt, key = kinematics_topics(tool, topics), f"kinematics[{tool}]"
        t = _stamps(f"{key}.t", kin["t"], len(np.asarray(kin["t"])))
        pose = np.concatenate(
            [_array(f"{key}.position", kin["position"], (len(t), 3)),
             _array(f"{key}.orientation", kin["orientation"], (len(t), 4))], axis=1,
        )  # fmt: skip
        typ = f"geometry_msgs/msg/{pose_type}"
        out += _series(
            tt["pose"], typ, t, pose, lambda s, r, tool=tool: b.pose(s, pose_type, r[:3], r[3:], tool)
        )
        if kin.get("velocity") is not None:
            vel = _array(f"{key}.velocity", kin["velocity"], (len(t), 3))
            out += _series(tt["velocity"], TWIST, t, vel, lambda s, v, tool=tool: b.twist(s, v, tool))
        if kin.get("jaw") is not None:
            jaw = _array(f"{key}.jaw", kin["jaw"], (len(t),))
            out += _series(tt["jaw"], JOINT_STATE, t, jaw, lambda s, j: b.joints(s, ["jaw"], [j]))
        if kin.get("joints") is not None:
            q = _array(f"{key}.joints", kin["joints"], (len(t), None))
            jn = [f"joint_{k}" for k in range(q.shape[1])]
            out += _series(tt["joints"], JOINT_STATE, t, q, lambda s, r, jn=jn: b.joints(s, jn, r))
    out = [(topic, typ, s + int(receive_delay_ns), msg) for topic, typ, s, msg in out]
    return sorted(out, key=lambda m: m[2])  # stable: CameraInfo first, then in the order built


def write_bag_messages(
    path: str | Path,
    version: int,
    messages: Iterable[Message],
    *,
    storage: str = "sqlite3",
    overwrite: bool = False,
) -> Path:
    """Write ``messages`` (in the order given, receive times as given) to a ROS 1 ``.bag`` or ROS 2 bag folder.

    Written under a temporary name beside ``path`` and renamed into place, so a reader never sees half a
    bag; an existing ``path`` is replaced only with ``overwrite``. ``storage`` is sqlite3 or mcap (ROS 2).
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    path = Path(path)
    ts = typestore(version)
    if version == 1 and path.suffix != ".bag":
        raise ValueError(f"{path}: a ROS 1 bag is a .bag file")
    if storage not in ("sqlite3", "mcap"):
        raise ValueError(f"storage must be sqlite3 or mcap, got {storage!r}")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists (overwrite=True replaces it)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        staged = tmp / path.name
        writer = (
            Writer1(staged)
            if version == 1
            else Writer2(staged, version=8, storage_plugin=getattr(StoragePlugin, storage.upper()))
        )
        with writer as w:
            conns: dict[tuple[str, str], Any] = {}
            for topic, typ, t, msg in messages:
                if (topic, typ) not in conns:
                    conns[topic, typ] = w.add_connection(topic, typ, typestore=ts)
                raw = ts.serialize_ros1(msg, typ) if version == 1 else ts.serialize_cdr(msg, typ)
                w.write(conns[topic, typ], int(t), raw)
        if path.exists():
            os.replace(path, tmp / ".old")
        os.replace(staged, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def write_dvrk_bag(
    path: str | Path,
    *,
    version: int,
    rgb: np.ndarray,
    rgb_t: np.ndarray,
    depth: np.ndarray,
    depth_t: np.ndarray,
    intrinsics: Any,
    force: np.ndarray,
    force_t: np.ndarray,
    kinematics: Mapping[str, Mapping[str, Any]],
    topics: Mapping[str, str] | None = None,
    pose_type: str = "PoseStamped",
    receive_delay_ns: int = 0,
    storage: str = "sqlite3",
    overwrite: bool = False,
) -> Path:
    """Write a dVRK-style bag (ROS ``version`` 1 or 2) that ingest format=rosbag and the kinematics reader read.

    rgb uint8 [N,H,W,3] at rgb_t ns, depth uint16 mm [N',h,w] at depth_t with a CameraInfo of ``intrinsics``
    (fx, fy, cx, cy or an Intrinsics) on ``topics['camera_info']``, force [M,3] N at force_t; ``kinematics``
    maps a tool (psm1 …) to {"t": ns [K], "position": [K,3] m, "orientation": [K,4] xyzw, "velocity": [K,3]
    or None, "jaw": [K] or None, "joints": [K,J] (optional)}. ``topics`` overrides :data:`DEFAULT_TOPICS`.
    """
    messages = dvrk_messages(
        version, rgb=rgb, rgb_t=rgb_t, depth=depth, depth_t=depth_t, intrinsics=intrinsics, force=force,
        force_t=force_t, kinematics=kinematics, topics=topics, pose_type=pose_type,
        receive_delay_ns=receive_delay_ns,
    )  # fmt: skip
    return write_bag_messages(path, version, messages, storage=storage, overwrite=overwrite)
