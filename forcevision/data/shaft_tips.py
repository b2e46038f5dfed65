"""Instrument tips found as the free ends of straight shafts in the depth frames: vision only, no kinematics.

data/tool_tip.py fits a sphere to a tool's end, which the synthetic benchmark's probes have and the real
sample's da Vinci instruments (thin shafts ending in jaws, read by a consumer depth camera as dashed streaks
3–5 pixels wide) do not: on the real sample it keeps a tip in 278 of 700 frames, 10 of its 310 tips within
10 px of a shaft end that this module finds (median 61 px away).
This locator asks less of the tool: a straight shaft that enters the image at its border and ends over the
tissue. Per frame, the pixels more than ``min_height`` in front of the rest surface are the tools; straight
lines are fitted to them by RANSAC, one tool after the other, each reaching the image border and ending
away from it; walking along a line from the border, the tip is where the pixels seen so far most exceed
``density`` per pixel of length (a dashed shaft keeps paying its way, specks beyond its end do not), never
past a gap of ``max_gap``. Over time an α-β (constant-velocity) filter tracks each tip in pixels, gates
detections by distance and shaft direction, coasts through ``max_missed`` frames at halved confidence each,
and a lost track takes a shaft of its own direction first, so the two tools keep their identities.

The rest surface is the tissue's: per pixel, the median of the samples within ``band`` of a high quantile of
the frames (the farthest surface, robustly). A plain median holds a tool wherever it hovered in most frames,
a plain high quantile holds the tissue pressed in wherever presses last long (10–15 mm deep on the real
sample); the band keeps the tissue's samples, pressed or not, and drops the tool's.
Confidence: the share of the shaft (border to tip, one-pixel steps) with a detected pixel beside the line.

Known limits: the end found is the tool's far end (on the synthetic probes one tip radius past the sphere's
centre, 4–6 mm); a part of a tool that covers a pixel in nearly every frame is taken for the rest surface
there; where the instruments' jaws meet, a track now and then takes the other tool's end (on the real
sample both tips lie within 6 px of each other in 37 of the 590 frames where both are located).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from forcevision.data.deformation import MAX_REST_FRAMES, valid_depth_stack
from forcevision.data.recording import Recording

__all__ = ["ShaftTips", "locate_shaft_tips", "pressing_tool", "rest_depth_tissue"]

#: RANSAC draws per line; fixed seed per frame, so a frame's detection does not depend on the others
RANSAC_DRAWS = 150


@dataclass(frozen=True)
class ShaftTips:
    """Tracked tips of a recording's instruments, in depth-image pixels; NaN where a tip is not located."""

    pixels: np.ndarray  # [T, n_tools, 2] float64 (u, v) of each tip
    height: np.ndarray  # [T, n_tools] float64 metres the shaft's end is above the rest surface
    direction: np.ndarray  # [T, n_tools, 2] unit image vector from the tip into the shaft
    measured: np.ndarray  # [T, n_tools] bool: detected in this frame (else coasted on its track or lost)
    confidence: np.ndarray  # [T, n_tools] float32 in [0, 1]; 0 where not located
    rest: np.ndarray  # [h, w] float32 rest surface (metres) the heights are measured against

    @property
    def located(self) -> np.ndarray:
        """[T, n_tools] bool: a tip position is known (detected, or coasted through a short miss)."""
        return np.isfinite(self.pixels[..., 0])

    @property
    def frames_located(self) -> int:
        """Frames in which at least one tip is located."""
        return int(self.located.any(axis=1).sum())


def rest_depth_tissue(
    depth: np.ndarray,
    band: float,
    frames: np.ndarray | None = None,
    quantile: float = 0.95,
    max_frames: int = MAX_REST_FRAMES,
) -> np.ndarray:
    """The tissue's rest depth [h, w] float32 (raw units, 0 invalid) from frames ``depth`` [T, h, w].

    Per pixel: the median of the valid samples within ``band`` (raw units) of their ``quantile``, over
    ``frames`` (default all; no label is read); see the module notes for why neither the median nor the
    quantile alone will do. Where a tool stayed over a pixel in nearly every frame, this still holds the
    tool (a grey closing that lifted thin near structures off the rest also lifted the real sample's plate
    rim and made it a tool in every frame, so none is done).
    """
    if band <= 0 or not 0.0 < quantile <= 1.0:
        raise ValueError(f"shaft tips: need band > 0 and quantile in (0, 1], got {band}, {quantile}")
    stack = valid_depth_stack(depth, frames, max_frames, "shaft tips")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-invalid pixels → NaN → 0
        far = np.nanquantile(stack, quantile, axis=0)
        rest = np.nanmedian(np.where(stack >= far[None] - band, stack, np.nan), axis=0)
    return np.nan_to_num(rest, nan=0.0).astype(np.float32)


def _tool_pixels(height: np.ndarray, options: dict) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) float [N, 2] and heights [N] of the pixels in front of the rest surface, specks removed."""
    near = (height > options["min_height"]) & (height < options["max_height"])
    count, labels, stats, _ = cv2.connectedComponentsWithStats(near.astype(np.uint8), connectivity=8)
    keep = np.zeros(count, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= options["min_speck"]
    vs, us = np.nonzero(keep[labels])
    return np.stack([us, vs], axis=1).astype(np.float64), height[vs, us]


def _best_line(pts: np.ndarray, shape: tuple[int, int], rng: np.random.Generator, options: dict):
    """The RANSAC line with the most inliers that reaches the image border: (point, unit direction) or None."""
    h, w = shape
    tol, border = options["tolerance"], options["border"]
    at_border = (pts[:, 0] < border) | (pts[:, 1] < border) | (pts[:, 0] > w - 1 - border)
    at_border |= pts[:, 1] > h - 1 - border
    if not at_border.any():
        return None
    anchors = rng.choice(np.flatnonzero(at_border), RANSAC_DRAWS)  # one point of the line on the border
    others = rng.integers(0, len(pts), RANSAC_DRAWS)
    best, best_count = None, options["min_inliers"] - 1
    for a, b in zip(anchors, others, strict=True):
        d = pts[b] - pts[a]
        norm = float(np.hypot(*d))
        if norm < 5.0:
            continue
        normal = np.array([-d[1], d[0]]) / norm
        count = int((np.abs((pts - pts[a]) @ normal) <= tol).sum())
        if count > best_count:
            best, best_count = (pts[a], d / norm), count
    return best


def _refine(pts: np.ndarray, line: tuple[np.ndarray, np.ndarray], tol: float):
    """Least-squares line (point, direction) through the inliers of ``line`` and their mask."""
    origin, direction = line
    normal = np.array([-direction[1], direction[0]])
    inl = np.abs((pts - origin) @ normal) <= tol
    sel = pts[inl]
    mu = sel.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((sel - mu).T))
    direction = vecs[:, -1]
    normal = np.array([-direction[1], direction[0]])
    return mu, direction, np.abs((pts - mu) @ normal) <= tol


def _walk_to_tip(s: np.ndarray, shape: tuple[int, int], mu: np.ndarray, direction: np.ndarray, options: dict):
    """Along-line coordinates (border end, tip) of the shaft among its inliers' coordinates ``s``.

    Walking from the end nearer the border, the tip is where the inliers seen so far most exceed
    ``density`` per pixel of length (a dashed shaft keeps paying its way, sparse specks beyond its end do
    not), and never past a gap longer than ``max_gap``.
    """
    lo, hi = float(s.min()), float(s.max())
    h, w = shape

    def edge_distance(t: float) -> float:
        u, v = mu + t * direction
        return min(u, v, w - 1 - u, h - 1 - v)

    sign = 1.0 if edge_distance(lo) <= edge_distance(hi) else -1.0  # walk from the end nearer the border
    walk = np.sort(sign * s)
    breaks = np.flatnonzero(np.diff(walk) > options["max_gap"])
    if len(breaks):
        walk = walk[: breaks[0] + 1]
    score = np.arange(1, len(walk) + 1) - options["density"] * (walk - walk[0])
    return sign * walk[0], sign * walk[int(np.argmax(score))]


def _shaft(pts: np.ndarray, heights: np.ndarray, shape: tuple[int, int], rng, options: dict):
    """One shaft among ``pts``: (detection or None, mask of the points it explains) or None if none is left.

    A detection is (tip pixel (u, v), the shaft end's height m, unit direction tip → shaft, coverage).
    """
    line = _best_line(pts, shape, rng, options)
    if line is None:
        return None
    mu, direction, inl = _refine(pts, line, options["tolerance"])
    if inl.sum() < options["min_inliers"]:
        return None
    s = (pts - mu) @ direction
    start, tip = _walk_to_tip(s[inl], shape, mu, direction, options)
    lo, hi = min(start, tip), max(start, tip)
    near_line = np.abs((pts - mu) @ np.array([-direction[1], direction[0]])) <= 2 * options["tolerance"]
    explained = near_line & (s >= lo - 2) & (s <= hi + 2)
    end_u, end_v = mu + tip * direction
    inside = min(end_u, end_v, shape[1] - 1 - end_u, shape[0] - 1 - end_v)
    if hi - lo < options["min_length"] or inside < options["min_length"]:  # short, or along the border
        return None, explained
    on_shaft = inl & (s >= lo - 1) & (s <= hi + 1)
    steps = np.unique(np.round(s[on_shaft] - lo).astype(np.int64))
    coverage = min(1.0, len(steps) / (hi - lo + 1.0))
    end_h = heights[on_shaft & (np.abs(s - tip) <= options["end_px"])]
    into_shaft = direction if start > tip else -direction
    return (mu + tip * direction, float(np.median(end_h)), into_shaft, coverage), explained


def _same_shaft(a: tuple, b: tuple) -> bool:
    """Whether detection ``a`` lies along detection ``b``'s shaft (a fragment of one tool, found twice)."""
    turn = float(np.degrees(np.arccos(np.clip(abs(a[2] @ b[2]), 0.0, 1.0))))
    offset = a[0] - b[0]
    return turn < 15.0 and abs(float(offset @ np.array([-b[2][1], b[2][0]]))) < 5.0


def _detect(
    height: np.ndarray, frame: int, options: dict
) -> list[tuple[np.ndarray, float, np.ndarray, float]]:
    """Tips in one frame: [(pixel (u, v), height m, direction tip → shaft, coverage)] for up to n_tools."""
    pts, heights = _tool_pixels(height, options)
    rng = np.random.default_rng(frame)
    found: list[tuple[np.ndarray, float, np.ndarray, float]] = []
    for _ in range(options["n_tools"] + 2):  # a short or duplicate line costs a try
        if len(found) == options["n_tools"] or len(pts) < options["min_inliers"]:
            break
        shaft = _shaft(pts, heights, height.shape, rng, options)
        if shaft is None:
            break
        det, explained = shaft
        if det is not None and not any(_same_shaft(det, other) for other in found):
            found.append(det)
        pts, heights = pts[~explained], heights[~explained]
    return found


def _assign(tracks: list[dict | None], dets: list, i: int, options: dict) -> list[tuple[int, int]]:
    """Greedy (track, detection) pairs by distance to the track's prediction, within the gate."""
    pairs = []
    for j, tr in enumerate(tracks):
        for d, (px, _, direction, _) in enumerate(dets):
            if tr is None:
                pairs.append((np.inf, j, d))  # a free track takes any detection
                continue
            gap = i - tr["frame"]
            turn = float(np.degrees(np.arccos(np.clip(direction @ tr["dir"], -1.0, 1.0))))
            if gap > options["max_missed"]:  # lost: a shaft of its direction (the tool's identity) …
                if turn <= options["max_turn"]:
                    pairs.append((1e6 + turn, j, d))
                elif gap > options["forget"]:  # … or, lost for long, any shaft
                    pairs.append((2e6 + turn, j, d))
                continue
            dist = float(np.hypot(*(px - (tr["pos"] + gap * tr["vel"]))))
            if dist <= options["gate"] * (1 + gap) and turn <= options["max_turn"]:
                pairs.append((dist + 0.2 * turn, j, d))
    chosen, used_t, used_d = [], set(), set()
    for _, j, d in sorted(pairs, key=lambda p: (p[0], p[1], p[2])):
        if j not in used_t and d not in used_d:
            used_t.add(j)
            used_d.add(d)
            chosen.append((j, d))
    return chosen


def _track(detections: list[list], n_tools: int, options: dict) -> tuple[np.ndarray, ...]:
    """α-β filtered tip tracks: pixels, heights, directions, measured flags, confidences."""
    n = len(detections)
    pixels = np.full((n, n_tools, 2), np.nan)
    heights = np.full((n, n_tools), np.nan)
    dirs = np.full((n, n_tools, 2), np.nan)
    measured = np.zeros((n, n_tools), bool)
    conf = np.zeros((n, n_tools), np.float32)
    alpha, beta = options["alpha"], options["beta"]
    tracks: list[dict | None] = [None] * n_tools
    for i, dets in enumerate(detections):
        for j, d in _assign(tracks, dets, i, options):
            px, hgt, direction, cover = dets[d]
            tr = tracks[j]
            if tr is None or i - tr["frame"] > options["max_missed"]:
                tracks[j] = {"frame": i, "pos": px, "vel": np.zeros(2), "dir": direction}
            else:
                gap = i - tr["frame"]
                pred = tr["pos"] + gap * tr["vel"]
                resid = px - pred
                tracks[j] = {
                    "frame": i,
                    "pos": pred + alpha * resid,
                    "vel": np.clip(
                        tr["vel"] + beta * resid / gap, -options["max_speed"], options["max_speed"]
                    ),
                    "dir": direction,
                }
            pixels[i, j], heights[i, j], dirs[i, j] = tracks[j]["pos"], hgt, direction
            measured[i, j], conf[i, j] = True, cover
        for j, tr in enumerate(tracks):  # coast through short misses on the last velocity
            gap = i - tr["frame"] if tr is not None else 0
            if tr is not None and 0 < gap <= options["max_missed"]:
                pixels[i, j] = tr["pos"] + gap * tr["vel"]
                heights[i, j], dirs[i, j] = heights[tr["frame"], j], tr["dir"]
                conf[i, j] = conf[tr["frame"], j] * 0.5**gap
    return pixels, heights, dirs, measured, conf


def locate_shaft_tips(
    rec: Recording,
    n_tools: int | None = None,
    min_height: float = 0.004,
    max_height: float = 0.25,
    band: float = 0.015,
    tolerance: float = 1.5,
    max_gap: float = 15.0,
    density: float = 0.5,
    min_inliers: int = 12,
    min_length: float = 10.0,
    gate: float = 12.0,
    max_missed: int = 3,
    alpha: float = 0.6,
    beta: float = 0.1,
    rest_frames: np.ndarray | None = None,
) -> ShaftTips:
    """Locate and track the tip of every instrument shaft in the depth frames of ``rec`` (image pixels).

    ``n_tools`` defaults to meta.n_tools (else 1); lengths in metres (``min_height``, ``max_height``,
    ``band``) or pixels (``tolerance``, ``max_gap``, ``min_length``, ``gate``); the rest surface is fitted
    on ``rest_frames`` (default all). Reads no state, no label and no calibration, so a vision-only model
    can use it; the module notes give the method.
    """
    depth = np.asarray(rec.depth)
    if depth.ndim != 3 or min(depth.shape[1:], default=0) < 8:
        raise ValueError(
            f"recording '{rec.name}': shaft tips need depth frames [T, h, w] of at least 8×8 pixels, "
            f"got depth of shape {depth.shape}"
        )
    tools = int(n_tools if n_tools is not None else (rec.meta or {}).get("n_tools") or 1)
    if tools < 1:
        raise ValueError(f"recording '{rec.name}': n_tools must be >= 1, got {tools}")
    if not 0 < min_height < max_height or band <= 0 or tolerance <= 0 or max_gap <= 0 or gate <= 0:
        raise ValueError(
            f"recording '{rec.name}': shaft tips need 0 < min_height < max_height and band, tolerance, "
            f"max_gap, gate > 0 (got {min_height}, {max_height}, {band}, {tolerance}, {max_gap}, {gate})"
        )
    scale = float(rec.depth_scale)
    rest = rest_depth_tissue(depth, band / scale, rest_frames) * np.float32(scale)
    options = {
        "n_tools": tools, "min_height": min_height, "max_height": max_height, "tolerance": tolerance,
        "max_gap": max_gap, "density": density, "min_inliers": min_inliers, "min_length": min_length, "border": 3.0,
        "min_speck": 3, "end_px": 3.0, "gate": gate, "max_missed": max_missed, "max_turn": 25.0,
        "max_speed": 3.0, "forget": 30, "alpha": alpha, "beta": beta,
    }  # fmt: skip
    dets = []
    for i in range(len(depth)):
        frame = depth[i].astype(np.float32) * np.float32(scale)
        height = np.where((frame > 0) & (rest > 0), rest - frame, 0.0)
        dets.append(_detect(height, i, options))
    pixels, heights, dirs, measured, conf = _track(dets, tools, options)
    return ShaftTips(pixels, heights, dirs, measured, conf, rest)


def pressing_tool(tips: ShaftTips) -> np.ndarray:
    """[T] int: per frame the located tool whose shaft ends lowest over the rest surface (−1 if none)."""
    heights = np.where(tips.located, tips.height, np.inf)
    out = np.argmin(heights, axis=1)
    return np.where(np.isfinite(heights.min(axis=1)), out, -1)
