"""The tissue read where the tool presses it: depth − rest depth around a located instrument tip.

A whole-frame measure of deformation mixes the dimple with everything else that moved (a lobe that tilts,
a tool's shadow), and on the real sample none orders the presses by force (scripts/real_presses.py). Here
the measures are taken around the tip (data/shaft_tips.py, vision only), in millimetres of the tissue,
never on the tool: the pixels in front of the rest surface now (the tool occludes the spot under it) and
those where the rest depth itself holds a tool (a spot it hovered over in most training frames) are left out.
Per tip: the median displacement in rings of growing radius (a radial profile), in the annulus that
data/contact.py reads (clear of the tool, inside the dimple's reach), the displaced volume and a high
percentile of the displacement in a disc, and the shares of the disc's pixels that are usable; beside them,
the image's change against its rest image in the same disc, mapped into the RGB frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from forcevision.data.contact import ANNULUS

__all__ = [
    "LOCAL_FEATURES",
    "RING_EDGES_MM",
    "WINDOW_MM",
    "LocalView",
    "frame_view",
    "image_change",
    "local_measures",
    "tissue_mask",
]

#: ring edges (mm from the tip, in the tissue's plane) of the radial profile
RING_EDGES_MM = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0)
#: radius (mm) of the disc whose displaced volume and high percentile are measured
WINDOW_MM = 25.0
#: displacement (mm) under which a pixel does not count towards the displaced volume (depth noise)
VOLUME_FLOOR_MM = 1.0
#: the feature vector per tip, in this order (mm, mm³ / 1000, shares)
LOCAL_FEATURES = (
    *(f"ring_{a:g}_{b:g}_mm" for a, b in zip(RING_EDGES_MM[:-1], RING_EDGES_MM[1:], strict=True)),
    "annulus_mm",
    "p90_mm",
    "volume_cm3",
    "tissue_share",
)


@dataclass(frozen=True)
class LocalView:
    """One frame's displacement (mm), which pixels are tissue, and what sets the pixel size there."""

    disp_mm: np.ndarray  # [h, w] float32 depth − rest depth, positive = pushed away from the camera
    tissue: np.ndarray  # [h, w] bool: valid, not the tool now, not a tool in the rest depth
    surface_m: np.ndarray  # [h, w] float32 the tissue's rest depth (metres, 0 invalid)
    focal: float  # pixels

    def mm_per_px(self, tip_px: tuple[float, float] | np.ndarray) -> float:
        """Pixel size (mm) on the rest surface about the tip (median depth of a 5×5 patch, else of all)."""
        h, w = self.surface_m.shape
        u, v = (int(np.clip(round(float(x)), 0, n - 1)) for x, n in zip(tip_px, (w, h), strict=True))
        patch = self.surface_m[max(0, v - 2) : v + 3, max(0, u - 2) : u + 3]
        z = patch[patch > 0] if (patch > 0).any() else self.surface_m[self.surface_m > 0]
        return 1000.0 * float(np.median(z)) / self.focal if len(z) else float("nan")


def frame_view(
    depth_m: np.ndarray, rest_m: np.ndarray, surface_m: np.ndarray, focal: float, min_height: float = 0.004
) -> LocalView:
    """The :class:`LocalView` of one depth frame against the rest depth ``rest_m`` (what the models read)
    and the tissue's rest surface ``surface_m`` (data/shaft_tips.py), all in metres."""
    tissue = tissue_mask(depth_m, rest_m, surface_m, min_height)
    disp = np.where(tissue, (depth_m - rest_m) * 1000.0, 0.0).astype(np.float32)
    return LocalView(disp, tissue, np.asarray(surface_m, dtype=np.float32), float(focal))


def tissue_mask(
    depth_m: np.ndarray,
    rest_m: np.ndarray,
    tissue_rest_m: np.ndarray,
    min_height: float = 0.004,
    grow_px: int = 2,
) -> np.ndarray:
    """[h, w] bool: pixels showing tissue in the frame and in the rest depth (all in metres, 0 invalid).

    Left out: invalid pixels; the tool now (more than ``min_height`` in front of the tissue's rest surface
    ``tissue_rest_m``, grown by ``grow_px`` for its blurred rim); pixels where ``rest_m`` (the models' rest
    depth, a median) is more than ``min_height`` in front of the tissue's rest surface (it holds a tool).
    """
    valid = (depth_m > 0) & (rest_m > 0) & (tissue_rest_m > 0)
    tool = valid & (tissue_rest_m - depth_m > min_height)
    if grow_px > 0:
        size = 2 * grow_px + 1
        tool = cv2.dilate(tool.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)
    rest_tool = tissue_rest_m - rest_m > min_height
    return valid & ~tool & ~rest_tool


def local_measures(view: LocalView, tip_px: tuple[float, float] | np.ndarray) -> np.ndarray:
    """The :data:`LOCAL_FEATURES` [F] float64 of ``view`` around the tip at pixel (u, v); NaN where empty.

    Rings and the annulus give the median displacement of their tissue pixels; ``p90_mm`` and
    ``volume_cm3`` (Σ displacement over ``VOLUME_FLOOR_MM`` × pixel area) read the disc of ``WINDOW_MM``;
    ``tissue_share`` is the share of that disc's pixels that are tissue.
    """
    h, w = view.disp_mm.shape
    vs, us = np.mgrid[0:h, 0:w]
    mm_per_px = view.mm_per_px(tip_px)
    r_mm = np.hypot(us - float(tip_px[0]), vs - float(tip_px[1])) * mm_per_px
    out = []

    def median_in(lo: float, hi: float) -> float:
        sel = view.tissue & (r_mm >= lo) & (r_mm < hi)
        return float(np.median(view.disp_mm[sel])) if sel.any() else float("nan")

    for lo, hi in zip(RING_EDGES_MM[:-1], RING_EDGES_MM[1:], strict=True):
        out.append(median_in(lo, hi))
    out.append(median_in(1000.0 * ANNULUS[0], 1000.0 * ANNULUS[1]))
    disc = r_mm < WINDOW_MM
    sel = disc & view.tissue
    if sel.any():
        d = view.disp_mm[sel]
        out.append(float(np.percentile(d, 90)))
        pushed = np.clip(d - VOLUME_FLOOR_MM, 0.0, None)
        out.append(float(pushed.sum()) * mm_per_px**2 / 1000.0)
    else:
        out.extend([float("nan"), float("nan")])
    out.append(float(sel.sum()) / max(int(disc.sum()), 1))
    return np.asarray(out, dtype=np.float64)


def image_change(rgb: np.ndarray, rest_rgb: np.ndarray, centre: np.ndarray, radius_px: float) -> float:
    """Mean |frame − rest image| (grey levels, over channels) in the disc of ``radius_px`` about ``centre``
    (RGB pixels, u v); NaN when the disc misses the image."""
    h, w = rgb.shape[:2]
    vs, us = np.mgrid[0:h, 0:w]
    disc = np.hypot(us - float(centre[0]), vs - float(centre[1])) < radius_px
    if not disc.any():
        return float("nan")
    diff = np.abs(rgb.astype(np.float32) - np.asarray(rest_rgb, dtype=np.float32))
    return float(diff[disc].mean())
