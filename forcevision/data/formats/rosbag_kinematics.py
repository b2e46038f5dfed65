"""Reader for dVRK-style robot kinematics topics in ROS 1 ``.bag`` files and ROS 2 bag folders.

Per tool (the topic's first path segment, lower-cased: ``/PSM1/measured_cp`` → ``psm1``) a pose topic
(geometry_msgs PoseStamped or TransformStamped: tip position in metres and orientation) is required; a
TwistStamped topic (``measured_cv``: tip linear velocity) and a JointState topic with ``jaw`` in its path
(``/PSM1/jaw/measured_js``: the jaw angle is ``position[0]``) are optional. A JointState without ``jaw`` in
its path (the arm's ``measured_js``) is counted in the notes but not used: it is not the tip.

Time base: the union of the stamps of every stream read (all tools' pose, velocity and jaw topics). Each
stream keeps its own samples exactly at its own stamps and is interpolated (linearly; orientations by slerp)
at the others' stamps, so resampling the log to frame times gives what resampling each stream on its own
would. A stamp before a stream's first or after its last sample, or strictly inside a hole of that stream
longer than ``max_gap_ms``, is NaN for that stream. When all topics publish at the same stamps (the synthetic
writer does) the union is those stamps and nothing is interpolated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.data.formats.kinematics import DEFAULT_MAX_GAP_MS, MIN_QUAT_NORM, KinematicsLog
from forcevision.data.formats.rosbag import STAMPS, bag_path, open_bag, topic_list
from forcevision.data.formats.rosbag_messages import RosbagFormatError, stamp_ns
from forcevision.data.rotations import sign_continuous, slerp

__all__ = [
    "JOINT_STATE",
    "KINEMATICS_TYPES",
    "POSE_TYPES",
    "TWIST",
    "read_kinematics_topics",
    "tool_of_topic",
]

POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped")
TWIST = "geometry_msgs/msg/TwistStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
KINEMATICS_TYPES = (*POSE_TYPES, TWIST, JOINT_STATE)
#: the streams of a tool, in the order the notes list them; "joints" is recorded, not used
ROLES = ("pose", "velocity", "jaw", "joints")


@dataclass
class _Topic:
    """One kinematics topic: its tool and role, and per message the stamp (ns) and the values read."""

    name: str
    tool: str
    role: str
    msgtype: str
    stamps: list[int] = field(default_factory=list)
    values: list[list[float]] = field(default_factory=list)
    joint_names: list[str] = field(default_factory=list)


def tool_of_topic(topic: str) -> str:
    """The tool a topic belongs to: its first path segment lower-cased (``/PSM2/measured_cp`` → ``psm2``)."""
    parts = [p for p in topic.split("/") if p]
    return parts[0].lower() if len(parts) > 1 else "tool"


def _role(topic: str, msgtype: str) -> str:
    if msgtype in POSE_TYPES:
        return "pose"
    if msgtype == TWIST:
        return "velocity"
    parts = [p.lower() for p in topic.split("/") if p][1:]
    return "jaw" if any("jaw" in p or "gripper" in p for p in parts) else "joints"


def _values(t: _Topic, msg: Any, i: int) -> list[float]:
    """The numbers one message gives: x y z qx qy qz qw (pose), vx vy vz (velocity), the angle (jaw)."""
    if t.role == "pose":
        if t.msgtype == POSE_TYPES[0]:
            p, q = msg.pose.position, msg.pose.orientation
        else:
            p, q = msg.transform.translation, msg.transform.rotation
        out = [float(p.x), float(p.y), float(p.z), float(q.x), float(q.y), float(q.z), float(q.w)]
    elif t.role == "velocity":
        v = msg.twist.linear
        out = [float(v.x), float(v.y), float(v.z)]
    else:
        pos = np.asarray(msg.position, dtype=np.float64).reshape(-1)
        if t.role == "joints":
            if not t.joint_names:
                t.joint_names = [str(n) for n in msg.name] or [f"joint {k}" for k in range(len(pos))]
            return []
        if pos.size == 0:
            raise RosbagFormatError(
                f"topic '{t.name}' message {i}: JointState has no position (the jaw angle)"
            )
        out = [float(pos[0])]
    if not all(np.isfinite(out)):
        raise RosbagFormatError(f"topic '{t.name}' message {i}: non-finite value(s) {out}")
    return out


def _check_stamps(t: _Topic, stamp: str) -> np.ndarray:
    s = np.asarray(t.stamps, dtype=np.int64)
    if len(s) == 0:
        raise RosbagFormatError(f"topic '{t.name}' ({t.tool} {t.role}) has no messages")
    if stamp == "header" and not s.any():
        raise RosbagFormatError(f"topic '{t.name}' has all-zero header stamps; use stamp=bag")
    bad = np.flatnonzero(np.diff(s) <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise RosbagFormatError(
            f"topic '{t.name}' message {i}: stamp {s[i]} ns is not after message {i - 1}'s {s[i - 1]} ns "
            f"(stamps from {stamp}); stamps must increase"
        )
    return s


def _unit_quaternions(t: _Topic, q: np.ndarray) -> np.ndarray:
    """Normalised, sign-continuous quaternions [K, 4]; a zero one is an error naming its message."""
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(norm < MIN_QUAT_NORM)
    if len(bad):
        raise RosbagFormatError(
            f"topic '{t.name}' message {int(bad[0])}: the orientation quaternion has zero norm"
        )
    return sign_continuous(q / norm[:, None])


def _onto(s: np.ndarray, v: np.ndarray, u: np.ndarray, max_gap_ns: int, quaternion: bool) -> np.ndarray:
    """Values ``v`` [K, D] sampled at ``s`` onto stamps ``u``: exact at s, lerp/slerp between, NaN outside."""
    out = np.full((len(u), v.shape[1]), np.nan)
    i = np.searchsorted(s, u, side="right") - 1  # s[i] <= u
    inside = (i >= 0) & (u <= s[-1])
    j = np.clip(i, 0, len(s) - 1)
    exact = inside & (s[j] == u)
    out[exact] = v[j[exact]]
    mid = np.flatnonzero(inside & ~exact)  # s[i] < u < s[i + 1]
    i0 = i[mid]
    span = s[i0 + 1] - s[i0]
    keep = span <= max_gap_ns
    mid, i0, span = mid[keep], i0[keep], span[keep]
    w = (u[mid] - s[i0]) / span
    a, b = v[i0], v[i0 + 1]
    out[mid] = slerp(a, b, w) if quaternion else a + w[:, None] * (b - a)
    return out


def _select(
    bag_topics: list[_Topic], tools: list[str] | None
) -> tuple[list[str], dict[str, dict[str, _Topic]]]:
    """Tool names in order and tool → role → topic; one topic per role, a pose topic per tool."""
    by_tool: dict[str, dict[str, _Topic]] = {}
    for t in bag_topics:
        roles = by_tool.setdefault(t.tool, {})
        if t.role in roles:
            raise RosbagFormatError(
                f"topics '{roles[t.role].name}' and '{t.name}' both give tool {t.tool}'s {t.role}; keep one"
            )
        roles[t.role] = t
    names = list(by_tool)
    if tools is not None:
        missing = [n for n in tools if n.lower() not in by_tool]
        if len({n.lower() for n in tools}) != len(tools):
            raise RosbagFormatError(f"tools: {tools} names a tool twice")
        if missing:
            raise RosbagFormatError(
                f"no topics for tool(s) {missing} (tools=); the topics give tools {names}"
            )
        names = [n.lower() for n in tools]
    for n in names:
        if "pose" not in by_tool[n]:
            given = ", ".join(f"'{t.name}' ({t.msgtype})" for t in by_tool[n].values())
            raise RosbagFormatError(
                f"tool {n} has no pose topic ({' or '.join(POSE_TYPES)}, e.g. /{n.upper()}/measured_cp); "
                f"its topics: {given}"
            )
    return names, {n: by_tool[n] for n in names}


def _columns(roles: dict[str, _Topic]) -> dict[str, list[str]]:
    """What each field of a tool was read from: position and orientation from the pose topic, and so on."""
    out = {"position": [roles["pose"].name], "orientation": [roles["pose"].name]}
    return out | {r: [roles[r].name] for r in ROLES[1:] if r in roles}


def _topics_of(reader: Any, topics: list[str]) -> tuple[list[_Topic], dict[int, _Topic]]:
    """The topics asked for, checked to exist with a kinematics type, and connection id → topic."""
    found: list[_Topic] = []
    conns: dict[int, _Topic] = {}
    for name in topics:
        cs = [c for c in reader.connections if c.topic == name]
        if not cs:
            raise RosbagFormatError(
                f"no topic '{name}' (topics.kinematics); its topics: {topic_list(reader) or 'none'}"
            )
        types = sorted({c.msgtype for c in cs})
        if len(types) != 1 or types[0] not in KINEMATICS_TYPES:
            raise RosbagFormatError(
                f"topic '{name}' (topics.kinematics) has type {', '.join(types)}; expected "
                f"{', '.join(POSE_TYPES)} (pose), {TWIST} (velocity) or {JOINT_STATE} (jaw)"
            )
        t = _Topic(name, tool_of_topic(name), _role(name, types[0]), types[0])
        found.append(t)
        conns.update({id(c): t for c in cs})
    return found, conns


def _read(
    bag: Path, topics: list[str], stamp: str, tools: list[str] | None, max_gap_ms: float
) -> KinematicsLog:
    if not topics or len(set(topics)) != len(topics):
        raise RosbagFormatError(f"topics.kinematics: need distinct topic names, got {topics}")
    if stamp not in STAMPS:
        raise RosbagFormatError(f"stamp: must be one of {', '.join(STAMPS)}, got '{stamp}'")
    if not max_gap_ms > 0:
        raise RosbagFormatError(f"max_gap_ms must be > 0, got {max_gap_ms}")
    with open_bag(bag) as reader:
        found, conns = _topics_of(reader, topics)
        names, by_tool = _select(found, tools)
        use = [c for c in reader.connections if (t := conns.get(id(c))) is not None and t.tool in by_tool]
        for conn, bag_t, raw in reader.messages(connections=use):
            t = conns[id(conn)]
            msg = reader.deserialize(raw, conn.msgtype)
            t.values.append(_values(t, msg, len(t.stamps)))
            t.stamps.append(stamp_ns(msg) if stamp == "header" else int(bag_t))
    streams = [t for n in names for r, t in by_tool[n].items() if r != "joints"]
    own = {id(t): _check_stamps(t, stamp) for t in streams}
    u = np.unique(np.concatenate([own[id(t)] for t in streams]))
    gap_ns = int(round(max_gap_ms * 1e6))
    n_t, n_k = len(u), len(names)
    positions = np.empty((n_t, n_k, 3))
    orientations = np.empty((n_t, n_k, 4))
    jaw = np.full((n_t, n_k), np.nan) if any("jaw" in by_tool[n] for n in names) else None
    vel = np.full((n_t, n_k, 3), np.nan) if any("velocity" in by_tool[n] for n in names) else None
    notes: list[str] = []
    for k, n in enumerate(names):
        roles = by_tool[n]
        pose = roles["pose"]
        v = np.asarray(pose.values, dtype=np.float64)
        s = own[id(pose)]
        positions[:, k] = _onto(s, v[:, :3], u, gap_ns, False)
        orientations[:, k] = _onto(s, _unit_quaternions(pose, v[:, 3:]), u, gap_ns, True)
        for role, arr in (("jaw", jaw), ("velocity", vel)):
            if arr is None:
                continue
            if role not in roles:
                notes.append(f"tool {n} has no {role} topic: its {role} is NaN")
                continue
            t = roles[role]
            vals = _onto(own[id(t)], np.asarray(t.values, dtype=np.float64), u, gap_ns, False)
            arr[:, k] = vals[:, 0] if role == "jaw" else vals
        used = "; ".join(
            f"{r} '{roles[r].name}' ({roles[r].msgtype.rsplit('/', 1)[-1]}, {len(roles[r].stamps)} msgs)"
            for r in ROLES[:3]
            if r in roles
        )
        notes.append(f"tool {n}: {used}")
        if "joints" in roles:
            notes.append(
                f"tool {n}: '{roles['joints'].name}' holds the arm's joints ({', '.join(roles['joints'].joint_names)}); "
                "recorded, not used (the tip comes from the pose topic)"
            )
    skipped = [t.name for t in found if t.tool not in by_tool]
    if skipped:
        notes.append(f"topics of tools not in tools={names} skipped: {skipped}")
    notes.append(
        f"time base: the union of {n_t} stamps of {len(streams)} streams; each exact at its own stamps, "
        f"interpolated (orientations slerped) between them, NaN outside it or inside a hole > {max_gap_ms} ms"
    )
    first = own[id(by_tool[names[0]]["pose"])]
    return KinematicsLog(
        path=bag,
        t_ns=u.astype(np.int64),
        tools=names,
        positions=positions,
        orientations=orientations,
        jaw=jaw,
        time_column="header.stamp" if stamp == "header" else "bag receive time",
        time_unit="ns",
        time_unit_reason="ROS stamps (sec + nanosec)",
        position_unit="m",
        position_unit_reason="ROS geometry_msgs are SI (REP 103)",
        columns={n: _columns(by_tool[n]) for n in names},
        lines=np.maximum(np.searchsorted(first, u, side="right") - 1, 0).tolist(),
        notes=notes,
        velocities=vel,
    )


def read_kinematics_topics(
    bag: Path,
    topics: list[str],
    *,
    stamp: str = "header",
    tools: list[str] | None = None,
    max_gap_ms: float = DEFAULT_MAX_GAP_MS,
) -> KinematicsLog:
    """Read per-tool tip pose (and velocity, jaw) topics of a ROS 1/2 bag onto one time base (see module doc).

    ``stamp=header`` uses header.stamp, ``stamp=bag`` the receive time; ``tools`` picks and orders tools
    (default: as the topics list them). ``lines`` holds, per stamp, the index of tool 0's latest pose message
    at or before it. Every error is a RosbagFormatError naming the bag (and the topic and message at fault).
    """
    source = Path(bag)
    try:
        try:
            import rosbags.highlevel  # noqa: F401
        except ImportError:  # pragma: no cover - exercised only without the optional dependency
            raise RosbagFormatError(
                "kinematics topics need the 'rosbags' package: pip install 'forcevision[ros]'"
            ) from None
        if not source.exists():
            raise RosbagFormatError("no such file or folder")
        return _read(bag_path(source), [str(t) for t in topics], stamp, tools, max_gap_ms)
    except RosbagFormatError as exc:
        if exc.bag is not None:
            raise
        raise RosbagFormatError(f"bag {source}: {exc}", source) from None
