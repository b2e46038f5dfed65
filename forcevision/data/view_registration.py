"""Where a depth pixel lands in the RGB image: a scale and a shift, from both intrinsics or given.

The depth and RGB frames of a recording come from two sensors with different fields of view (the shared
real sample's 151² depth crop and 224² RGB crop are not pixel-aligned), so a window around a tip located in
depth must be mapped before the image is read there. A synthetic recording states both intrinsics
(``meta.rgb_intrinsics``), which give the map; a real one needs it given (``meta.depth_to_rgb`` = [scale,
tx, ty], or the caller's). Searching it from the frames was tried on the real sample (the map under which
tool pixels in depth and tool-coloured pixels in RGB co-vary most): the two instruments' V looks alike at
many scales and the correlation's best map was wrong, so no search is offered.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from forcevision.data.recording import Recording

__all__ = ["DepthToRgb", "depth_to_rgb"]


@dataclass(frozen=True)
class DepthToRgb:
    """RGB pixel = ``scale`` · depth pixel + (``tx``, ``ty``)."""

    scale: float
    tx: float
    ty: float

    def __call__(self, uv: np.ndarray) -> np.ndarray:
        """Map depth pixels [..., 2] (u, v) to RGB pixels."""
        return np.asarray(uv, dtype=np.float64) * self.scale + np.array([self.tx, self.ty])


def depth_to_rgb(rec: Recording, given: Sequence[float] | None = None) -> DepthToRgb:
    """The depth → RGB pixel map of ``rec``: ``given`` [scale, tx, ty], else meta.depth_to_rgb, else the
    one that meta.rgb_intrinsics (fx, fy, cx, cy) and the depth intrinsics imply (same optical centre)."""
    meta = rec.meta or {}
    explicit = given if given is not None else meta.get("depth_to_rgb")
    if explicit is not None:
        values = [float(x) for x in explicit]
        if len(values) != 3 or not values[0] > 0:
            raise ValueError(
                f"recording '{rec.name}': a depth → RGB map is [scale > 0, tx, ty], got {list(explicit)}"
            )
        return DepthToRgb(*values)
    rgb_k = meta.get("rgb_intrinsics")
    if rgb_k is None or len(rgb_k) != 4:
        raise ValueError(
            f"recording '{rec.name}': reading the image at a depth pixel needs meta.rgb_intrinsics "
            "(fx, fy, cx, cy) or a depth → RGB map [scale, tx, ty] (meta.depth_to_rgb)"
        )
    fx, _, cx, cy = (float(x) for x in rgb_k)
    k = rec.intrinsics
    scale = fx / k.fx
    return DepthToRgb(scale, cx - scale * k.cx, cy - scale * k.cy)
