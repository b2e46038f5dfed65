"""Tool indentation from depth and kinematics: how far each tool tip sits below the rest surface.

Force in contact follows indentation (Hertz: F ∝ δ^1.5, with viscoelastic relaxation on top), and the tip
height alone does not give it: the surface under the tip is higher or lower from place to place. The rest
depth (data/deformation.py, fitted on training frames without labels) gives that surface. Back-projected
and mapped into the robot's frame with the hand-eye calibration, it is a height map; the indentation of a
tip is the surface height in an annulus around the tip (clear of the tool itself, which occludes the
surface right under it in many frames) minus the tip height. The surface height is the median of the ring's
densest band of heights (:func:`surface_height`): where a tool hovered over a spot in most training frames,
the per-pixel median rest depth holds the tool there, tens of millimetres above the tissue, and a plain median
over the ring then reads the tool as the surface (a tip about 7 mm deep read 34 mm deep on the synthetic
liver, data seed 1). Needs, per recording: robot state holding each tool k's tip position (the columns
``meta.state_fields`` names x{k}, y{k}, z{k}), the pose
``meta.camera_from_specimen`` (``origin`` and ``axes``: the robot frame's axes as rows in camera
coordinates) and the depth intrinsics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forcevision.data.deformation import rest_fingerprint
from forcevision.data.geometry import depth_to_points
from forcevision.data.recording import Recording

__all__ = ["RestSurface", "indentation_inputs", "rest_surface", "surface_height", "tip_columns", "tool_count"]

#: annulus around the tip (robot frame, metres): outside a tool tip's radius, inside a dimple's reach
ANNULUS = (0.007, 0.012)
#: indentation of a tip with no rest surface around it (outside the view): far above the surface
FAR_ABOVE = -0.05
#: height band (m) that holds the tissue around a tip: wider than a ring's spread over tissue tilted ~20°
#: (2 · 12 mm · tan 20° ≈ 9 mm), narrower than a hovering tool's height above it (10–22 mm on the benchmark)
SURFACE_BAND = 0.010


def surface_height(heights: np.ndarray, band: float = SURFACE_BAND) -> float:
    """The tissue's height among a ring's rest heights: the median of the densest ``band``-wide interval.

    A ring whose heights all lie within ``band`` gives its plain median. Where the rest depth holds a tool
    (a spot it hovered over in most training frames), those heights spread far above the tissue and fall
    outside the tissue's dense band, so they no longer pull the median up. A tool parked at one height over
    most of a ring is as dense as tissue there, and this cannot tell the two apart.
    """
    h = np.sort(np.asarray(heights, dtype=np.float64).ravel())
    if len(h) == 0:
        raise ValueError("surface_height: no heights")
    ends = np.searchsorted(h, h + band, side="right")  # [i, ends[i]) lie within band of h[i]
    i = int(np.argmax(ends - np.arange(len(h))))
    return float(np.median(h[i : ends[i]]))


@dataclass(frozen=True)
class RestSurface:
    """The rest surface in the robot frame: x, y and height of every valid rest-depth pixel."""

    xy: np.ndarray  # [M, 2] float32
    height: np.ndarray  # [M] float32
    key: str  # rest-depth fingerprint it was built from


def _calibration(recording: Recording) -> tuple[np.ndarray, np.ndarray]:
    pose = (recording.meta or {}).get("camera_from_specimen")
    if not isinstance(pose, dict) or "origin" not in pose or "axes" not in pose:
        raise ValueError(
            f"recording '{recording.name}': the 'indentation' input needs the hand-eye calibration "
            "meta.camera_from_specimen = {origin: [3], axes: [3 x 3]} (robot frame in camera coordinates)"
        )
    origin = np.asarray(pose["origin"], dtype=np.float64).reshape(3)
    axes = np.asarray(pose["axes"], dtype=np.float64).reshape(3, 3)
    return origin, axes


def tool_count(recording: Recording) -> int:
    """Tools whose tip positions the state holds (three columns each, x y z first)."""
    fields = (recording.meta or {}).get("state_fields")
    if fields:
        return sum(1 for f in fields if str(f)[:1] == "z" and str(f)[1:].isdigit())
    if recording.state is None:
        return 0
    return 1


def tip_columns(recording: Recording, tool: int) -> list[int]:
    """The state columns of tool ``tool``'s tip: fields x{k}, y{k}, z{k} where ``meta.state_fields`` names
    them, else the first three of its equal share of the columns."""
    fields = [str(f) for f in (recording.meta or {}).get("state_fields") or []]
    names = [f"{a}{tool}" for a in "xyz"]
    if fields:
        missing = [n for n in names if n not in fields]
        if missing:
            raise ValueError(
                f"recording '{recording.name}': meta.state_fields has no {', '.join(missing)} (tool {tool}'s "
                f"tip position); it has {fields}"
            )
        return [fields.index(n) for n in names]
    per_tool = recording.state.shape[1] // max(tool_count(recording), 1)
    return [tool * per_tool + i for i in range(3)]


def rest_surface(recording: Recording) -> RestSurface:
    """The recording's rest surface in the robot frame (built once per rest depth, then reused)."""
    key = rest_fingerprint(recording)
    if not key:
        raise ValueError(
            f"recording '{recording.name}' has no rest depth, but an encoder needs 'indentation' "
            "(the data module fits it from the training frames)"
        )
    cached = getattr(recording, "_rest_surface", None)
    if isinstance(cached, RestSurface) and cached.key == key:
        return cached
    origin, axes = _calibration(recording)
    rest = np.asarray(recording.rest_depth, dtype=np.float64) * recording.depth_scale
    cam = depth_to_points(rest[None], recording.intrinsics)[0].reshape(-1, 3)  # [h·w, 3] camera frame
    valid = rest.reshape(-1) > 0
    robot = (cam[valid] - origin) @ axes.T  # axes rows are the robot axes in camera coordinates
    surface = RestSurface(robot[:, :2].astype(np.float32), robot[:, 2].astype(np.float32), key)
    object.__setattr__(recording, "_rest_surface", surface)
    return surface


def indentation_inputs(recording: Recording, frames: np.ndarray) -> np.ndarray:
    """``[n, tools]`` float32 metres: rest-surface height around each tool tip minus the tip height.

    Positive = the tip is below the rest surface (pressing in); negative = above it. A tip with no valid
    rest pixel in its annulus (outside the view) reads ``FAR_ABOVE``.
    """
    if recording.state is None:
        raise ValueError(
            f"recording '{recording.name}' has no robot state, but an encoder needs 'indentation'"
        )
    surface = rest_surface(recording)
    frames = np.asarray(frames, dtype=np.int64)
    n_tools = max(tool_count(recording), 1)
    out = np.full((len(frames), n_tools), FAR_ABOVE, np.float32)
    lo2, hi2 = ANNULUS[0] ** 2, ANNULUS[1] ** 2
    for k in range(n_tools):
        tips = recording.state[np.ix_(frames, tip_columns(recording, k))].astype(np.float32)
        for i, (x, y, z) in enumerate(tips):
            d2 = (surface.xy[:, 0] - x) ** 2 + (surface.xy[:, 1] - y) ** 2
            ring = (d2 >= lo2) & (d2 <= hi2)
            if ring.any():
                out[i, k] = surface_height(surface.height[ring]) - z
    return out
