"""One ROS message to arrays (Image, CompressedImage → RGB / depth; header stamps) and the format's error.

:mod:`forcevision.data.formats.rosbag` reads the bags; errors raised here name the topic and the message
index, and ``read_rosbag`` puts the bag in front.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from forcevision.data.formats.folder import FolderFormatError

__all__ = [
    "COMPRESSED",
    "DEPTH_ENCODINGS",
    "IMAGE",
    "RGB_ENCODINGS",
    "RosbagFormatError",
    "decode_depth",
    "decode_rgb",
    "stamp_ns",
]

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
RGB_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


class RosbagFormatError(FolderFormatError):
    """A bag is unreadable or lacks what ingest needs; the message names the file (and topic).

    The reader's parts raise it with ``bag=None`` and a message about the topic or option at fault; the
    decorator around :func:`forcevision.data.formats.rosbag.read_rosbag` is the one place that puts the bag
    in front (``bag`` is then set, as it is where a message names the bag itself).
    """

    def __init__(self, message: str, bag: Path | None = None) -> None:
        super().__init__(message)
        self.bag = bag


def stamp_ns(msg: Any) -> int:
    """A message's header.stamp in ns."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _rows(msg: Any, bpp: int, topic: str, i: int) -> np.ndarray:
    """The pixel bytes of an Image message as uint8 [h, w*bpp], honouring ``step``."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.frombuffer(memoryview(msg.data), dtype=np.uint8)
    if h * w == 0 or step < w * bpp or data.size < h * step:
        raise RosbagFormatError(
            f"topic '{topic}' message {i}: {data.size} bytes do not hold {h}x{w} pixels "
            f"({msg.encoding}, step {step})"
        )
    return data[: h * step].reshape(h, step)[:, : w * bpp]


def decode_rgb(msg: Any, msgtype: str, topic: str, i: int) -> np.ndarray:
    """An Image (rgb8/bgr8/rgba8/bgra8) or CompressedImage message as RGB uint8 [H,W,3]."""
    if msgtype == COMPRESSED:
        img = cv2.imdecode(np.frombuffer(memoryview(msg.data), np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise RosbagFormatError(f"topic '{topic}' message {i}: cannot decode {msg.format!r} image")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    enc = str(msg.encoding)
    if enc not in RGB_ENCODINGS:
        raise RosbagFormatError(
            f"topic '{topic}' message {i}: encoding '{enc}' is not a colour encoding ({', '.join(RGB_ENCODINGS)})"
        )
    ch = 4 if enc.endswith("a8") else 3
    img = _rows(msg, ch, topic, i).reshape(int(msg.height), int(msg.width), ch)[..., :3]
    return np.ascontiguousarray(img[..., ::-1] if enc.startswith("bgr") else img)


def decode_depth(msg: Any, topic: str, i: int) -> np.ndarray:
    """A depth Image as uint16 mm [h,w]: 16UC1/mono16 as is, 32FC1 metres rounded to mm (NaN/≤0/too far → 0)."""
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise RosbagFormatError(
            f"topic '{topic}' message {i}: encoding '{enc}' is not a depth encoding ({', '.join(DEPTH_ENCODINGS)})"
        )
    h, w = int(msg.height), int(msg.width)
    bpp = 4 if enc == "32FC1" else 2
    order = ">" if msg.is_bigendian else "<"
    raw = np.ascontiguousarray(_rows(msg, bpp, topic, i))
    if enc != "32FC1":
        return raw.view(f"{order}u2").reshape(h, w).astype(np.uint16)
    m = raw.view(f"{order}f4").reshape(h, w).astype(np.float64)
    mm = np.round(np.nan_to_num(m, nan=0.0, posinf=0.0, neginf=0.0) * 1000.0)
    mm[(mm <= 0) | (mm > np.iinfo(np.uint16).max)] = 0
    return mm.astype(np.uint16)
