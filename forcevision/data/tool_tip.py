"""Tool tips located on depth frames alone: no kinematics, no calibration.

Per frame, the tools are the structures much nearer the camera than the rest surface: pixels more than
``min_height`` in front of the rest depth, closed over one-pixel holes and split into connected components
(``cv2.connectedComponentsWithStats``); the largest ``n_tools`` of them are the tools. A tool is a shaft
ending in a spherical tip; along the component's principal axis, the tip is the end where the shaft does
not leave the image, or, where neither or both ends touch the border, the end nearest the tissue (lowest
above the rest depth). The sphere (radius ``tip_radius``) is then fitted to the depth pixels of that end:
a grid search over sub-pixel centres, then Gauss-Newton with Tukey weights (shaft pixels in front of the
sphere fall out), on the depth profile ``z = zc − sqrt(r² − ρ²)`` about the centre's pixel, with ρ the
pixel distance in metres at the centre's depth. That profile is what the synthetic renderer draws; for a
true sphere seen θ off the optical axis it is off by about (1 − cos θ)·r in depth (0.3 mm for 6 mm at 20°).

The rest depth is a high per-pixel quantile of the frames (``rest_quantile``, 0.9), not the median that
data/deformation.py fits for the models: the tissue is the farthest surface at every pixel, and where a
tool's shaft stays over a spot in most frames, the median holds the shaft and the tool falls apart.

Over time the tips are tracked: a detection farther than ``gate`` (plus ``gate`` per missed frame) from a
track's constant-velocity prediction is dropped, unless the track has been lost for ``max_missed`` frames,
and the accepted centres are median-smoothed over ``smooth`` frames. Per frame and tool the result holds the
sphere centre, the visible front point (the centre moved ``tip_radius`` towards the camera along its ray,
what the camera sees of the sphere), a visibility flag and a confidence (the share of the fitted disc's
pixels the sphere model explains). Known limits: a tip pressed deeper than its diameter is hidden in the
tissue, and the shaft's end is then taken for it (10–20 mm up the shaft, with normal confidence); tools whose
images cross form one component, and their tips are then lost or misplaced in those frames.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from forcevision.data.recording import Recording
from forcevision.data.windows import evenly_spaced

__all__ = [
    "DEFAULT_TIP_RADIUS",
    "TipTrack",
    "fit_tip_sphere",
    "locate_tool_tips",
    "locator_error_mm",
    "rest_depth_far",
    "synthetic_tip_truth",
]

#: tip radius (m) assumed when neither the caller nor meta.tool_radius gives one
DEFAULT_TIP_RADIUS = 0.005
#: per-pixel quantile of the frames' depth taken as the rest surface (the farthest surface, robustly)
REST_QUANTILE = 0.9
#: frames read for the rest depth at most (evenly spaced)
MAX_REST_FRAMES = 256
#: Tukey cut-off (m) of the sphere fit's depth residuals
TUKEY_M = 0.002
#: sub-pixel grid searched around the first guess of the tip centre: ± this many pixels
GRID_PX = 2.5


@dataclass(frozen=True)
class TipTrack:
    """Located tool tips of a recording, camera frame (metres); NaN where a tip is not visible."""

    centres: np.ndarray  # [T, n_tools, 3] float64 sphere centres
    points: np.ndarray  # [T, n_tools, 3] float64 visible front points (centre − radius along its ray)
    visible: np.ndarray  # [T, n_tools] bool
    confidence: np.ndarray  # [T, n_tools] float32 in [0, 1], 0 where not visible
    radius: float  # tip radius (m) the fit used

    @property
    def frames_located(self) -> int:
        """Frames in which at least one tip is visible."""
        return int(self.visible.any(axis=1).sum())


def rest_depth_far(
    depth: np.ndarray, quantile: float = REST_QUANTILE, max_frames: int = MAX_REST_FRAMES
) -> np.ndarray:
    """Rest depth as the per-pixel ``quantile`` of valid samples of ``depth`` [T, h, w] (raw units, 0 invalid).

    Tools are always in front of the tissue, so a high quantile is the tissue even where a tool covers a
    pixel in most frames. Returns float32 [h, w] in the raw units, 0 where no frame is valid.
    """
    depth = np.asarray(depth)
    if depth.ndim != 3 or depth.shape[1] == 0 or depth.shape[2] == 0:
        raise ValueError(f"tool tips: expected depth frames [T, h, w], got shape {depth.shape}")
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"tool tips: rest_quantile must be in (0, 1], got {quantile}")
    stack = depth[evenly_spaced(np.arange(len(depth)), max_frames)].astype(np.float32)
    stack[stack <= 0] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-invalid pixels → NaN → 0
        rest = np.nanquantile(stack, quantile, axis=0)
    return np.nan_to_num(rest, nan=0.0).astype(np.float32)


def _components(near: np.ndarray, min_area: int, n: int) -> list[np.ndarray]:
    """Pixel masks of the ``n`` largest connected components of ``near`` (after closing one-pixel holes)."""
    closed = cv2.morphologyEx(near.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
    order = 1 + np.argsort(-stats[1:, cv2.CC_STAT_AREA], kind="stable")
    return [(labels == k) & near for k in order[:n] if stats[k, cv2.CC_STAT_AREA] >= min_area]


def _tip_end(us: np.ndarray, vs: np.ndarray, height: np.ndarray, shape: tuple[int, int]):
    """(pixel of the tip end, unit image axis pointing from the tip into the shaft, axis coordinates)."""
    pts = np.stack([us, vs], axis=1).astype(np.float64)
    mu = pts.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((pts - mu).T))
    axis = vecs[:, -1]
    s = (pts - mu) @ axis
    lo, hi = s <= np.quantile(s, 0.1), s >= np.quantile(s, 0.9)
    h, w = shape
    border = (us == 0) | (vs == 0) | (us == w - 1) | (vs == h - 1)
    lo_out, hi_out = bool((border & lo).any()), bool((border & hi).any())
    flip = (not hi_out) if lo_out != hi_out else float(height[lo].mean()) > float(height[hi].mean())
    if flip:  # the tip is at the high end: make it the low one
        axis, s = -axis, -s
    end = s <= s.min() + 2.0
    return pts[end].mean(axis=0), axis, s


def fit_tip_sphere(
    u: np.ndarray, v: np.ndarray, z: np.ndarray, guess: tuple[float, float], radius: float, focal: float
) -> tuple[float, float, float, float] | None:
    """Fit a sphere of ``radius`` to depth pixels (u, v, z metres): (uc, vc, zc, confidence) or None.

    The sphere's depth profile about its centre pixel (uc, vc) is ``zc − sqrt(r² − ρ²)``; a grid search
    around ``guess`` gives a start that Gauss-Newton with Tukey weights refines. Confidence is the share of
    the fitted disc's area whose pixels the model explains, so missing or shaft-covered parts lower it.
    """
    u, v, z = (np.asarray(a, dtype=np.float64) for a in (u, v, z))
    if len(z) < 5:
        return None
    r2 = radius * radius
    z0 = float(np.median(z))
    offs = np.arange(-GRID_PX, GRID_PX + 1e-9, 0.5)
    gu, gv = (a.ravel() for a in np.meshgrid(guess[0] + offs, guess[1] + offs))
    rho2 = ((u[None] - gu[:, None]) ** 2 + (v[None] - gv[:, None]) ** 2) * (z0 / focal) ** 2
    inside = rho2 < 0.81 * r2
    zc_i = np.where(inside, z[None] + np.sqrt(np.maximum(r2 - rho2, 0.0)), np.nan)
    n_in = inside.sum(axis=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # candidates with no pixel inside: NaN, dropped
        zc0 = np.nanmedian(zc_i, axis=1)
        cost = np.nanmean(np.minimum(np.abs(zc_i - zc0[:, None]), TUKEY_M), axis=1) + TUKEY_M * (
            1.0 - n_in / len(z)
        )
    cost[n_in < 5] = np.inf
    best = int(np.argmin(cost))
    if not np.isfinite(cost[best]):
        return None
    uc, vc, zc = float(gu[best]), float(gv[best]), float(zc0[best])
    weights = np.zeros_like(z)
    for _ in range(20):
        du, dv = u - uc, v - vc
        k = (zc / focal) ** 2
        rho2 = (du * du + dv * dv) * k
        root = np.sqrt(np.maximum(r2 - rho2, 0.0025 * r2))
        err = z - (zc - root)
        weights = np.where(
            (rho2 < 0.9025 * r2) & (np.abs(err) < TUKEY_M), (1 - (err / TUKEY_M) ** 2) ** 2, 0.0
        )
        if weights.sum() < 3:
            return None
        jac = np.stack(
            [-du * k / root, -dv * k / root, 1 + (du * du + dv * dv) * zc / (focal * focal * root)], 1
        )
        hess = (jac * weights[:, None]).T @ jac
        try:
            step = np.linalg.solve(hess + 1e-12 * np.eye(3), (jac * weights[:, None]).T @ err)
        except np.linalg.LinAlgError:
            return None
        step[:2] = np.clip(step[:2], -1.0, 1.0)
        uc, vc, zc = uc + step[0], vc + step[1], zc + step[2]
        if max(abs(step[0]), abs(step[1])) < 1e-3 and abs(step[2]) < 1e-6:
            break
    if np.hypot(uc - guess[0], vc - guess[1]) > 2 * GRID_PX or not zc > radius:
        return None
    disc_px = np.pi * 0.81 * r2 * (focal / zc) ** 2
    return uc, vc, zc, float(min(1.0, (weights > 0).sum() / max(disc_px, 1.0)))


def _detect(depth_m: np.ndarray, rest_m: np.ndarray, rec: Recording, radius: float, options: dict) -> list:
    """Sphere centres (camera frame) and confidences of the tips in one frame: [(xyz [3], conf)]."""
    k = rec.intrinsics
    focal = 0.5 * (k.fx + k.fy)
    valid = (depth_m > 0) & (rest_m > 0)
    near = valid & (rest_m - depth_m > options["min_height"])
    found = []
    for mask in _components(near, options["min_area"], options["n_tools"]):
        vs, us = np.nonzero(mask)
        if len(us) < options["min_area"]:
            continue
        zs = depth_m[vs, us]
        end, axis, s = _tip_end(us, vs, rest_m[vs, us] - zs, depth_m.shape)
        z_end = float(np.median(zs[s <= s.min() + 2.0]))
        r_px = radius * focal / z_end
        near_end = s <= s.min() + 3.0 * r_px + 1.0
        guess = end + axis * max(r_px - 1.0, 0.0)
        fit = fit_tip_sphere(us[near_end], vs[near_end], zs[near_end], (guess[0], guess[1]), radius, focal)
        if fit is None or fit[3] < options["min_confidence"]:
            continue
        uc, vc, zc, conf = fit
        found.append((np.array([(uc - k.cx) / k.fx * zc, (vc - k.cy) / k.fy * zc, zc]), conf))
    return found


def _track(detections: list[list], n_tools: int, gate: float, max_missed: int):
    """Assign per-frame detections to ``n_tools`` tracks (greedy, nearest constant-velocity prediction)."""
    n = len(detections)
    centres = np.full((n, n_tools, 3), np.nan)
    conf = np.zeros((n, n_tools), np.float32)
    last: list[tuple[int, np.ndarray, np.ndarray] | None] = [None] * n_tools  # (frame, position, velocity)
    for i, dets in enumerate(detections):
        pairs = []
        for j, state in enumerate(last):
            for d, (xyz, _) in enumerate(dets):
                if state is None or i - state[0] > max_missed:
                    pairs.append((np.inf, j, d))  # free or lost track: takes any detection
                    continue
                gap = i - state[0]
                dist = float(np.linalg.norm(xyz - (state[1] + gap * state[2])))
                if dist <= gate * (1 + gap):
                    pairs.append((dist, j, d))
        taken_t: set[int] = set()
        taken_d: set[int] = set()
        for _, j, d in sorted(pairs, key=lambda p: (p[0], p[1], p[2])):
            if j in taken_t or d in taken_d:
                continue
            taken_t.add(j)
            taken_d.add(d)
            xyz, c = dets[d]
            state = last[j]
            fresh = state is None or i - state[0] > max_missed
            vel = np.zeros(3) if fresh else 0.5 * state[2] + 0.5 * (xyz - state[1]) / (i - state[0])
            last[j] = (i, xyz, vel)
            centres[i, j], conf[i, j] = xyz, c
    return centres, conf


def _median_smooth(centres: np.ndarray, window: int) -> np.ndarray:
    """Centred median over ``window`` frames of each track's visible centres (NaN frames stay NaN)."""
    if window <= 1:
        return centres
    half = window // 2
    out = centres.copy()
    seen = np.isfinite(centres[..., 0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for i in range(len(centres)):
            block = centres[max(0, i - half) : i + half + 1]
            out[i] = np.where(seen[i][:, None], np.nanmedian(block, axis=0), np.nan)
    return out


def locate_tool_tips(
    rec: Recording,
    tip_radius: float | None = None,
    n_tools: int | None = None,
    min_height: float = 0.004,
    min_area: int = 15,
    min_confidence: float = 0.25,
    rest_quantile: float = REST_QUANTILE,
    gate: float = 0.015,
    max_missed: int = 5,
    smooth: int = 3,
) -> TipTrack:
    """Locate each tool's spherical tip in every depth frame of ``rec`` (camera frame, metres), tracked.

    ``tip_radius`` defaults to meta.tool_radius (else 5 mm), ``n_tools`` to meta.n_tools (else 1). Reads
    no state and no calibration, so a vision-only model can use it; see the module notes for the method.
    """
    meta = rec.meta or {}
    depth = np.asarray(rec.depth)
    if depth.ndim != 3 or depth.shape[1] == 0 or depth.shape[2] == 0:
        raise ValueError(
            f"recording '{rec.name}': tool tips need depth frames, got depth of shape {depth.shape}"
        )
    radius = float(tip_radius if tip_radius is not None else meta.get("tool_radius") or DEFAULT_TIP_RADIUS)
    tools = int(n_tools if n_tools is not None else meta.get("n_tools") or 1)
    if not 0.0005 <= radius <= 0.05:
        raise ValueError(f"recording '{rec.name}': tip_radius must be 0.5–50 mm in metres, got {radius:g}")
    if tools < 1:
        raise ValueError(f"recording '{rec.name}': n_tools must be >= 1, got {tools}")
    if min_height <= 0 or min_area < 5 or gate <= 0 or max_missed < 0 or smooth < 1:
        raise ValueError(
            f"recording '{rec.name}': tool tips need min_height > 0, min_area >= 5, gate > 0, max_missed >= 0 "
            f"and smooth >= 1 (got {min_height}, {min_area}, {gate}, {max_missed}, {smooth})"
        )
    scale = np.float32(rec.depth_scale)
    rest = rest_depth_far(depth, rest_quantile) * scale
    options = {
        "min_height": min_height,
        "min_area": min_area,
        "n_tools": tools,
        "min_confidence": min_confidence,
    }
    dets = [
        _detect(depth[i].astype(np.float32) * scale, rest, rec, radius, options) for i in range(len(depth))
    ]
    centres, conf = _track(dets, tools, gate, max_missed)
    centres = _median_smooth(centres, smooth)
    visible = np.isfinite(centres[..., 0])
    ray = centres / np.linalg.norm(np.where(visible[..., None], centres, 1.0), axis=-1, keepdims=True)
    return TipTrack(
        centres, centres - radius * ray, visible, np.where(visible, conf, 0).astype(np.float32), radius
    )


def synthetic_tip_truth(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """(centres, visible points) [T, n_tools, 3] of a synthetic recording's tips in camera coordinates.

    The state holds the bottom point of each tip sphere in the plate frame; its centre is a radius above
    it, mapped through meta.camera_from_specimen; the visible point is the centre moved a radius along its
    ray towards the camera. For scoring the locator on the benchmark, where the truth is known.
    """
    meta = rec.meta or {}
    pose, radius = meta.get("camera_from_specimen"), meta.get("tool_radius")
    if rec.state is None or not isinstance(pose, dict) or radius is None:
        raise ValueError(
            f"recording '{rec.name}': the tip truth needs state, meta.camera_from_specimen and meta.tool_radius "
            "(a synthetic recording)"
        )
    origin = np.asarray(pose["origin"], dtype=np.float64).reshape(3)
    axes = np.asarray(pose["axes"], dtype=np.float64).reshape(3, 3)
    tools = int(meta.get("n_tools") or 1)
    per_tool = rec.state.shape[1] // tools
    bottom = np.stack([rec.state[:, k * per_tool : k * per_tool + 3] for k in range(tools)], axis=1)
    centres = origin + (bottom.astype(np.float64) + [0.0, 0.0, float(radius)]) @ axes
    ray = centres / np.linalg.norm(centres, axis=-1, keepdims=True)
    return centres, centres - float(radius) * ray


def locator_error_mm(rec: Recording, track: TipTrack) -> dict[str, float | int]:
    """Locator error on a synthetic recording: median, p90 and max mm of the visible points vs the truth.

    With several tools each located tip is scored against the nearest true tip of its frame.
    """
    _, truth = synthetic_tip_truth(rec)
    dist = np.linalg.norm(track.points[:, :, None, :] - truth[:, None, :, :], axis=-1).min(axis=2) * 1000.0
    err = dist[track.visible]
    if len(err) == 0:
        return {
            "frames": len(rec),
            "located": 0,
            "median_mm": float("nan"),
            "p90_mm": float("nan"),
            "max_mm": float("nan"),
        }
    return {
        "frames": len(rec),
        "located": int(track.visible.any(axis=1).sum()),
        "median_mm": float(np.median(err)),
        "p90_mm": float(np.percentile(err, 90)),
        "max_mm": float(err.max()),
    }
