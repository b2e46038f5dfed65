"""Reader for ROS 1 ``.bag`` files and ROS 2 bag folders (via ``rosbags``): RGB, depth, wrench, CameraInfo."""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.data.formats.folder import Progress, synced_recording
from forcevision.data.formats.rosbag_messages import (
    COMPRESSED,
    IMAGE,
    RosbagFormatError,
    decode_depth,
    decode_rgb,
    stamp_ns,
)
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.sync import METHODS, SyncError, synchronise

#: message types accepted per stream (ROS 1 names are normalised to these by rosbags)
WRENCH = "geometry_msgs/msg/WrenchStamped"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TOPIC_TYPES = {
    "rgb": (IMAGE, COMPRESSED),
    "depth": (IMAGE,),
    "force": (WRENCH,),
    "camera_info": (CAMERA_INFO,),
}
REQUIRED_TOPICS = ("rgb", "depth", "force")
STAMPS = ("header", "bag")
ROS2_STORAGE_SUFFIXES = (".db3", ".mcap")
DEPTH_SCALE = 0.001  # depth is stored in millimetres whatever the bag's encoding


def _names_the_bag(read: Callable[..., Recording]) -> Callable[..., Recording]:
    """``read(source, **options)`` whose every RosbagFormatError names ``source`` (prefixed once)."""

    @functools.wraps(read)
    def wrapper(source: str | Path, **options: Any) -> Recording:
        try:
            return read(Path(source), **options)
        except RosbagFormatError as exc:
            if exc.bag is not None:
                raise
            raise RosbagFormatError(f"bag {source}: {exc}", Path(source)) from None

    return wrapper


@dataclass
class _Stream:
    """Per-message stamps (ns) of one topic in bag order, plus force values when it is the wrench topic."""

    topic: str
    msgtype: str
    stamps: list[int] = field(default_factory=list)
    values: list[tuple[float, float, float]] = field(default_factory=list)


def bag_path(source: Path) -> Path:
    """The path rosbags opens: a ``.bag`` file, or a ROS 2 bag folder (also given via its storage file)."""
    if source.is_dir():
        if not (source / "metadata.yaml").is_file():
            raise RosbagFormatError(
                "a folder without metadata.yaml, so not a ROS 2 bag (ROS 1 bags are .bag files)"
            )
        return source
    if source.suffix.lower() in ROS2_STORAGE_SUFFIXES and (source.parent / "metadata.yaml").is_file():
        return source.parent
    if source.suffix != ".bag":
        raise RosbagFormatError("expected a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml)")
    return source


@contextmanager
def open_bag(bag: Path) -> Iterator[Any]:
    """An open AnyReader of ``bag``; a foreign error while reading it becomes a RosbagFormatError naming it.

    Damaged bags surface as many exception types (rosbags' reader errors, apsw/sqlite, struct, Unicode,
    KeyError, AssertionError…), so everything but this module's own errors is caught; only bag reading
    happens inside (synchronisation and option checks run outside).
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        # the default typestore serves ROS 2 bags without embedded message definitions
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            yield reader
    except RosbagFormatError:
        raise
    except Exception as exc:
        text = " ".join(str(exc).split())
        text = text if len(text) <= 200 else text[:200] + "…"
        raise RosbagFormatError(
            f"cannot read bag {bag}: {type(exc).__name__}: {text} (truncated or corrupt?)", bag
        ) from None


def topic_list(reader: Any) -> str:
    """The bag's topics with type and message count, for error messages."""
    return ", ".join(
        f"{name} ({info.msgtype}, {info.msgcount} msgs)" for name, info in sorted(reader.topics.items())
    )


def _connections(reader: Any, key: str, topic: str) -> list[Any]:
    """The connections of ``topic``, checked to exist and to carry an accepted message type."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        raise RosbagFormatError(
            f"no topic '{topic}' (topics.{key}); its topics: {topic_list(reader) or 'none'}"
        )
    types = sorted({c.msgtype for c in conns})
    if len(types) != 1 or types[0] not in TOPIC_TYPES[key]:
        raise RosbagFormatError(
            f"topic '{topic}' (topics.{key}) has type {', '.join(types)}; "
            f"expected {' or '.join(TOPIC_TYPES[key])}"
        )
    return conns


def conns_of(reader: Any, conns: Mapping[str, list[Any]]) -> dict[str, list[Any]]:
    """The connections of a reopened bag for the same topics as ``conns`` (connection objects are per reader)."""
    return {k: [c for c in reader.connections if c.topic == cs[0].topic] for k, cs in conns.items()}


def _scan(reader: Any, conns: Mapping[str, list[Any]], stamp: str) -> dict[str, _Stream]:
    """First pass: the stamps of every rgb/depth/force message and the force values (images not decoded)."""
    streams = {k: _Stream(c[0].topic, c[0].msgtype) for k, c in conns.items()}
    by_id = {id(c): k for k, cs in conns.items() for c in cs}
    for conn, bag_t, raw in reader.messages(connections=[c for cs in conns.values() for c in cs]):
        key = by_id[id(conn)]
        msg = reader.deserialize(raw, conn.msgtype)
        streams[key].stamps.append(stamp_ns(msg) if stamp == "header" else int(bag_t))
        if key == "force":
            f = msg.wrench.force
            streams[key].values.append((float(f.x), float(f.y), float(f.z)))
    for key, s in streams.items():
        if not s.stamps:
            raise RosbagFormatError(f"topic '{s.topic}' (topics.{key}) has no messages")
        if stamp == "header" and not any(s.stamps):
            raise RosbagFormatError(
                f"topic '{s.topic}' (topics.{key}) has all-zero header stamps; use stamp=bag"
            )
    return streams


def pair_frames(rgb_t: np.ndarray, depth_t: np.ndarray, tolerance_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """RGB and depth message indices paired one-to-one by nearest stamp within ``tolerance_ns``.

    Each rgb frame takes its nearest depth frame; a depth frame claimed by several rgb frames stays with the
    closest (earliest on ties). Pairs come back in rgb (bag) order.
    """
    rgb_t, depth_t = np.asarray(rgb_t, np.int64), np.asarray(depth_t, np.int64)
    order = np.argsort(depth_t, kind="stable")
    st = depth_t[order]
    pos = np.searchsorted(st, rgb_t, side="left")
    hi, lo = np.clip(pos, 0, len(st) - 1), np.clip(pos - 1, 0, len(st) - 1)
    big = np.iinfo(np.int64).max
    d_hi = np.where(pos < len(st), st[hi] - rgb_t, big)
    d_lo = np.where(pos > 0, rgb_t - st[lo], big)
    use_lo = d_lo <= d_hi
    err = np.where(use_lo, d_lo, d_hi)
    match = order[np.where(use_lo, lo, hi)]
    best: dict[int, int] = {}
    for i in np.flatnonzero(err <= tolerance_ns).tolist():
        j = int(match[i])
        if j not in best or err[i] < err[best[j]]:
            best[j] = i
    rgb_idx = np.asarray(sorted(best.values()), dtype=np.int64)
    depth_idx = np.asarray([int(match[i]) for i in rgb_idx], dtype=np.int64)
    return rgb_idx, depth_idx


def _decode(
    reader: Any,
    conns: Mapping[str, list[Any]],
    rgb_type: str,
    keep: Mapping[str, np.ndarray],
    tick: Progress | None,
) -> dict[str, np.ndarray]:
    """Second pass (same message order as :func:`_scan`): decode the rgb/depth messages ``keep``, in order."""
    slot = {key: {int(j): k for k, j in enumerate(idx.tolist())} for key, idx in keep.items()}
    by_id = {id(c): k for k, cs in conns.items() for c in cs}
    count = dict.fromkeys(conns, -1)
    out: dict[str, np.ndarray] = {}
    first: dict[str, int] = {}
    for conn, _, raw in reader.messages(connections=[c for cs in conns.values() for c in cs]):
        key = by_id[id(conn)]
        count[key] += 1
        i = count[key]
        if key not in slot or i not in slot[key]:
            continue
        msg = reader.deserialize(raw, conn.msgtype)
        img = decode_depth(msg, conn.topic, i) if key == "depth" else decode_rgb(msg, rgb_type, conn.topic, i)
        if key not in out:
            out[key], first[key] = np.empty((len(keep[key]), *img.shape), dtype=img.dtype), i
        elif img.shape != out[key].shape[1:]:
            raise RosbagFormatError(
                f"topic '{conn.topic}' message {i} has size {img.shape}, "
                f"but message {first[key]} has {out[key].shape[1:]}"
            )
        out[key][slot[key][i]] = img
        if tick is not None:
            tick(1)
    assert set(out) == set(keep)
    return out


def _camera_info(reader: Any, conns: list[Any]) -> tuple[Intrinsics, tuple[int, int]]:
    """Intrinsics and (height, width) from the first CameraInfo message (K row-major: fx 0 cx 0 fy cy …)."""
    for conn, _, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        k = np.asarray(msg.k if hasattr(msg, "k") else msg.K, dtype=np.float64).reshape(-1)
        fx, cx, fy, cy = (float(k[j]) for j in (0, 2, 4, 5))
        if not (fx > 0 and fy > 0 and all(math.isfinite(v) for v in (fx, fy, cx, cy))):
            raise RosbagFormatError(
                f"topic '{conn.topic}' has an uncalibrated K {k.tolist()} (fx, fy must be > 0)"
            )
        return Intrinsics(fx, fy, cx, cy), (int(msg.height), int(msg.width))
    raise RosbagFormatError(f"topic '{conns[0].topic}' (topics.camera_info) has no messages")


def _camera_json(path: Path) -> Intrinsics:
    """fx, fy, cx, cy from a ``camera.json`` (a depth_scale in it is ignored: bag depth is stored in mm)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        vals = [float(doc[k]) for k in ("fx", "fy", "cx", "cy")]
    except KeyError as exc:
        raise RosbagFormatError(f"{path}: missing key {exc}") from None
    except (TypeError, ValueError) as exc:
        raise RosbagFormatError(f"{path}: not valid JSON with numeric fx, fy, cx, cy ({exc})") from None
    if not all(math.isfinite(v) for v in vals):
        raise RosbagFormatError(f"{path}: values must be finite, got {vals}")
    return Intrinsics(*vals)


def _intrinsics_option(given: Mapping[str, Any]) -> Intrinsics:
    """Intrinsics from the ``intrinsics.fx/fy/cx/cy`` ingest options."""
    missing = [k for k in ("fx", "fy", "cx", "cy") if k not in given]
    extra = sorted(set(given) - {"fx", "fy", "cx", "cy"})
    if missing or extra:
        raise RosbagFormatError(
            f"intrinsics: need exactly fx, fy, cx, cy; missing {missing}, unknown {extra}"
        )
    try:
        vals = [float(given[k]) for k in ("fx", "fy", "cx", "cy")]
    except (TypeError, ValueError) as exc:
        raise RosbagFormatError(f"intrinsics: non-numeric value ({exc})") from None
    return Intrinsics(*vals)


def camera_json_paths(bag: Path) -> list[Path]:
    """Where a ``camera.json`` for a bag is looked for: inside a ROS 2 bag folder, then next to the bag."""
    return ([bag / "camera.json"] if bag.is_dir() else []) + [bag.parent / "camera.json"]


@_names_the_bag
def read_rosbag(
    source: str | Path,
    *,
    topics: Mapping[str, Any] | None = None,
    stamp: str = "header",
    intrinsics: Mapping[str, Any] | None = None,
    sync: Mapping[str, Any] | None = None,
    on_error: str = "raise",
    rebias: Mapping[str, Any] | None = None,
    name: str | None = None,
    progress: Callable[[int], Progress] | None = None,
) -> Recording:
    """Read a ROS 1/2 bag: pair rgb↔depth by nearest stamp, sync force, decode only the kept frames.

    ``topics`` maps rgb, depth, force (and optionally camera_info) to topic names. ``stamp=header`` uses each
    message's header.stamp, ``stamp=bag`` the bag receive time (for all topics alike). Every error is a
    RosbagFormatError that names ``source`` (and the topic where one is at fault).
    """
    try:
        import rosbags.highlevel  # noqa: F401
    except ImportError:  # pragma: no cover - exercised only without the optional dependency
        raise RosbagFormatError(
            "format=rosbag needs the 'rosbags' package: pip install 'forcevision[ros]'"
        ) from None
    source = Path(source)
    if not source.exists():
        raise RosbagFormatError("no such file or folder")
    bag = bag_path(source)
    topics = dict(topics or {})
    unknown = sorted(set(topics) - set(TOPIC_TYPES))
    missing = [k for k in REQUIRED_TOPICS if not topics.get(k)]
    if unknown or missing:
        raise RosbagFormatError(
            f"topics: need {', '.join(f'topics.{k}=TOPIC' for k in REQUIRED_TOPICS)} "
            f"[topics.camera_info=TOPIC]; missing {missing}, unknown {unknown}"
        )
    if stamp not in STAMPS:
        raise RosbagFormatError(f"stamp: must be one of {', '.join(STAMPS)}, got '{stamp}'")
    sync = dict(sync or {})
    method, tol_ms = str(sync.get("method", "nearest")), float(sync.get("tolerance_ms", 10.0))
    if method not in METHODS or not tol_ms > 0:
        raise RosbagFormatError(f"sync: method must be one of {', '.join(METHODS)} and tolerance_ms > 0")
    with open_bag(bag) as reader:
        conns = {k: _connections(reader, k, str(topics[k])) for k in REQUIRED_TOPICS}
        info_conns = (
            _connections(reader, "camera_info", str(topics["camera_info"]))
            if topics.get("camera_info")
            else None
        )
        streams = _scan(reader, conns, stamp)
        info = _camera_info(reader, info_conns) if info_conns is not None else None
        cams = sorted(n for n, t in reader.topics.items() if t.msgtype == CAMERA_INFO)
    rgb_t, depth_t = np.asarray(streams["rgb"].stamps), np.asarray(streams["depth"].stamps)
    rgb_idx, depth_idx = pair_frames(rgb_t, depth_t, int(round(tol_ms * 1e6)))
    if len(rgb_idx) == 0:
        raise RosbagFormatError(
            f"no rgb frame of '{streams['rgb'].topic}' has a depth frame of "
            f"'{streams['depth'].topic}' within {tol_ms} ms (rgb stamps {rgb_t.min()}..{rgb_t.max()}, "
            f"depth stamps {depth_t.min()}..{depth_t.max()} ns)"
        )
    frame_t = rgb_t[rgb_idx]
    force = streams["force"]
    try:
        res = synchronise(
            frame_t,
            np.asarray(force.stamps, dtype=np.int64),
            np.asarray(force.values, dtype=np.float64),
            method=method,
            tolerance_ms=tol_ms,
            on_error=on_error,
            rebias=rebias,
            frame_label=f"'{streams['rgb'].topic}' paired frames",
            force_label=f"'{force.topic}' messages",
        )
    except SyncError as exc:
        raise RosbagFormatError(str(exc)) from None
    info_hw: tuple[int, int] | None = None
    if info is not None:
        (intr, info_hw), intr_source = info, f"topic {topics['camera_info']}"
    elif intrinsics:
        intr, intr_source = _intrinsics_option(intrinsics), "intrinsics option"
    else:
        places = camera_json_paths(bag)
        found = [p for p in places if p.is_file()]
        if not found:
            raise RosbagFormatError(
                f"no intrinsics; give topics.camera_info=TOPIC (CameraInfo topics in the bag: "
                f"{', '.join(cams) or 'none'}), intrinsics.fx/fy/cx/cy=…, or a camera.json at "
                f"{' or '.join(str(p) for p in places)}"
            )
        intr, intr_source = _camera_json(found[0]), str(found[0])
    keep = res.indices
    tick = progress(2 * len(keep)) if progress else None
    with open_bag(bag) as reader:
        images = _decode(
            reader,
            conns_of(reader, conns),
            streams["rgb"].msgtype,
            {"rgb": rgb_idx[keep], "depth": depth_idx[keep]},
            tick,
        )
    rgb, depth = images["rgb"], images["depth"]
    if info_hw is not None and all(info_hw) and info_hw != depth.shape[1:]:
        raise RosbagFormatError(
            f"CameraInfo '{topics['camera_info']}' is for {info_hw[0]}x{info_hw[1]} images but the "
            f"depth frames are {depth.shape[1]}x{depth.shape[2]} (intrinsics must describe the depth grid)"
        )
    res.report.notes.append(
        f"rosbag: {len(rgb_idx)} rgb/depth pairs by nearest stamp within {tol_ms} ms from {len(rgb_t)} rgb "
        f"and {len(depth_t)} depth messages; stamps from {stamp}"
    )
    return synced_recording(
        bag,
        name or (bag.stem if bag.is_file() else bag.name),
        "rosbag",
        rgb,
        depth,
        frame_t,
        res,
        intr,
        DEPTH_SCALE,
        topics={k: str(v) for k, v in topics.items() if v},
        stamp=stamp,
        intrinsics_source=intr_source,
        pairing={
            "rgb_messages": len(rgb_t),
            "depth_messages": len(depth_t),
            "pairs": len(rgb_idx),
            "unpaired_rgb": len(rgb_t) - len(rgb_idx),
            "unpaired_depth": len(depth_t) - len(rgb_idx),
        },
    )
