"""Depth-image geometry: back-projection to point clouds, normalisation and down-sampling (Gao et al. 2018)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from forcevision.data.recording import Intrinsics

try:  # optional cross-check backend for farthest-point sampling (pip install fpsample)
    import fpsample as _fpsample
except ImportError:  # pragma: no cover - depends on the environment
    _fpsample = None

SAMPLING_METHODS = ("stride", "random", "farthest")

#: constant centre (mX, mY, mZ) in metres that the reference code subtracts from every cloud
REFERENCE_CENTRE = (-0.316556731064, -0.222886944433, 0.775189828051)
#: constant scale (metres) the reference code divides by so the cloud fits the unit sphere
REFERENCE_SCALE = 0.40638


def depth_to_points(depth_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Back-project depth in metres, [h, w] or [T, h, w], to camera points [..., h*w, 3].

    X = (u - cx) * Z / fx, Y = (v - cy) * Z / fy, Z = depth (paper eqs. 1-3 and the reference code), with
    u the column and v the row index of the given image; points are flattened row-major. Invalid depth
    (0 or NaN) gives points with Z = 0 or NaN, which :func:`valid_points_mask` flags.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim not in (2, 3):
        raise ValueError(f"depth must be [h, w] or [T, h, w], got shape {depth.shape}")
    h, w = depth.shape[-2:]
    u = (np.arange(w, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(h, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    x = depth * u[None, :]
    y = depth * v[:, None]
    pts = np.stack([x, y, depth], axis=-1)
    return pts.reshape(*depth.shape[:-2], h * w, 3)


def valid_points_mask(points: np.ndarray) -> np.ndarray:
    """True where a point comes from valid depth (finite and Z > 0); shape points.shape[:-1]."""
    pts = np.asarray(points)
    return np.isfinite(pts).all(axis=-1) & (pts[..., 2] > 0)


def normalise_points(
    points: np.ndarray,
    centring: str = "reference",
    centre: Sequence[float] = REFERENCE_CENTRE,
    scale: float = REFERENCE_SCALE,
    valid_mask: np.ndarray | None = None,
) -> np.ndarray:
    """Centre and scale points [..., P, 3] so the cloud fits roughly in the unit sphere.

    ``"reference"`` subtracts the constant ``centre`` and divides by ``scale``, as the reference code does.
    ``"per_frame"`` subtracts each frame's mean of its valid points and divides by ``scale``; this is what
    the paper's equations describe (they subtract the per-frame means of X, Y and Z).
    """
    pts = np.asarray(points, dtype=np.float64)
    if centring == "reference":
        c = np.asarray(centre, dtype=np.float64)
        return (pts - c) / scale
    if centring == "per_frame":
        mask = valid_points_mask(pts) if valid_mask is None else np.asarray(valid_mask, dtype=bool)
        count = mask.sum(axis=-1, keepdims=True)
        if np.any(count == 0):
            raise ValueError("per-frame centring needs at least one valid point in every frame")
        total = np.where(mask[..., None], pts, 0.0).sum(axis=-2)
        mean = total / count
        return (pts - mean[..., None, :]) / scale
    raise ValueError(f"unknown centring {centring!r}; expected 'reference' or 'per_frame'")


def stride_indices(total: int, n: int) -> np.ndarray:
    """Reference down-sampling: indices floor(arange(n) * total / n), a fixed stride of total / n.

    For total < n indices repeat (deterministic sampling with repetition).
    """
    if total <= 0 or n <= 0:
        raise ValueError(f"stride_indices needs total > 0 and n > 0, got total={total}, n={n}")
    return (np.arange(n, dtype=np.int64) * total) // n


def farthest_indices_numpy(points: np.ndarray, n: int, start: int = 0) -> np.ndarray:
    """Exact farthest-point sampling in numpy: n indices of points [P, 3] in pick order, first ``start``.

    O(P·n) float32 work in preallocated buffers, ~60 ms for 22801 → 2048 on one CPU core.
    """
    pts = np.asarray(points, dtype=np.float64)
    x, y, z = (np.ascontiguousarray(pts[:, k] - pts[:, k].mean(), dtype=np.float32) for k in range(3))
    dist = np.full(len(pts), np.inf, dtype=np.float32)
    tmp, sq = np.empty_like(dist), np.empty_like(dist)
    sel = np.empty(n, dtype=np.int64)
    j = int(start)
    for i in range(n):
        sel[i] = j
        np.subtract(x, x[j], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        for c in (y, z):
            np.subtract(c, c[j], out=sq)
            np.multiply(sq, sq, out=sq)
            tmp += sq
        np.minimum(dist, tmp, out=dist)
        j = int(dist.argmax())
    return sel


def farthest_indices(points: np.ndarray, n: int, start: int = 0, backend: str = "numpy") -> np.ndarray:
    """Farthest-point sampling of points [P, 3]: n distinct indices (n <= P), sorted; the first pick is ``start``.

    Each pick is the point farthest from all earlier picks, so the sample covers the surface evenly.
    ``backend`` "numpy" (default, :func:`farthest_indices_numpy`) or "fpsample" (the package's exact
    ``fps_sampling``, ~3x slower here). fpsample's faster bucket/QuickFPS variants are not used: in
    fpsample 1.0.2 they do not start from the given ``start_idx``. Deterministic; exact ties may break
    differently per backend.
    """
    pts = np.asarray(points)
    total = len(pts)
    if not 0 < n <= total:
        raise ValueError(f"farthest_indices needs 0 < n <= number of points, got n={n}, points={total}")
    if not 0 <= start < total:
        raise ValueError(f"farthest-point start index {start} out of range for {total} points")
    if backend == "numpy":
        return np.sort(farthest_indices_numpy(pts, n, start))
    if backend != "fpsample":
        raise ValueError(f"unknown farthest-point backend {backend!r}; expected 'numpy' or 'fpsample'")
    if _fpsample is None:
        raise ImportError(
            "farthest-point backend 'fpsample' needs the fpsample package (pip install fpsample)"
        )
    idx = _fpsample.fps_sampling(np.ascontiguousarray(pts, dtype=np.float32), n, start_idx=int(start))
    return np.sort(np.asarray(idx, dtype=np.int64))


def _sample_one(
    points: np.ndarray, mask: np.ndarray, n: int, method: str, rng: np.random.Generator, start: int
) -> np.ndarray:
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        raise ValueError("cannot sample points: the frame has no valid point")
    if method == "stride":
        sel = idx[stride_indices(len(idx), n)]
    elif method == "farthest":
        if not 0 <= start < len(idx):
            raise ValueError(
                f"farthest-point start {start} out of range: the frame has {len(idx)} valid points"
            )
        if len(idx) <= n:  # fewer valid points than n: all of them, repeated as for stride
            sel = idx[stride_indices(len(idx), n)]
        else:
            sel = idx[farthest_indices(points[idx], n, start)]
    else:
        sel = rng.choice(idx, size=n, replace=len(idx) < n)
        sel.sort()
    return points[sel]


def sample_points(
    points: np.ndarray,
    n: int,
    method: str = "stride",
    valid_mask: np.ndarray | None = None,
    rng: np.random.Generator | int | None = None,
    start: int = 0,
) -> np.ndarray:
    """Down-sample points [P, C] or [T, P, C] (x, y, z first) to [..., n, C], after excluding invalid points.

    ``"stride"`` takes every (valid count / n)-th valid point (the reference scheme; with fewer valid
    points than n some repeat, deterministically); ``"random"`` draws n valid points with a seeded
    generator (``rng`` a Generator or a seed; None means seed 0), without replacement where possible;
    ``"farthest"`` is farthest-point sampling over the valid points, deterministic: the first pick is the
    ``start``-th valid point in row-major order (default 0, the first valid point). Every method returns
    the chosen points in row-major (pixel) order.
    """
    if method not in SAMPLING_METHODS:
        raise ValueError(f"unknown sampling method {method!r}; expected one of {', '.join(SAMPLING_METHODS)}")
    pts = np.asarray(points)
    if pts.ndim not in (2, 3) or pts.shape[-1] < 3:
        raise ValueError(
            f"points must be [P, 3] or [T, P, 3] (extra per-point channels after x, y, z), got shape {pts.shape}"
        )
    mask = valid_points_mask(pts) if valid_mask is None else np.asarray(valid_mask, dtype=bool)
    if mask.shape != pts.shape[:-1]:
        raise ValueError(f"valid_mask shape {mask.shape} does not match points {pts.shape[:-1]}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
    if pts.ndim == 2:
        return _sample_one(pts, mask, n, method, gen, start)
    if method == "stride" and mask.all():
        return pts[:, stride_indices(pts.shape[1], n)]
    return np.stack([_sample_one(p, m, n, method, gen, start) for p, m in zip(pts, mask, strict=True)])


def depth_frames_to_points(
    depth_raw: np.ndarray,
    depth_scale: float,
    intrinsics: Intrinsics,
    n_points: int = 2048,
    sampling: str = "stride",
    centring: str = "reference",
    rng: np.random.Generator | int | None = None,
    rest_depth_raw: np.ndarray | None = None,
) -> np.ndarray:
    """Raw depth frames (e.g. uint16 [T, h, w], 0 = invalid) → normalised, sampled float32 clouds [T, n, 3].

    With ``rest_depth_raw`` ([h, w], same units) each point also carries its displacement along the view
    ray, depth − rest depth in centimetres (0 where the rest depth is invalid): clouds [T, n, 4].
    """
    raw = np.asarray(depth_raw)
    if raw.ndim == 2:
        raw = raw[None]
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
    channels = 3 if rest_depth_raw is None else 4
    out = np.empty((len(raw), n_points, channels), dtype=np.float32)
    chunk = 64  # bounds memory: the full float64 clouds of 700 frames would take ~380 MB
    for start in range(0, len(raw), chunk):
        block = raw[start : start + chunk].astype(np.float64)
        pts = depth_to_points(block * depth_scale, intrinsics)
        mask = valid_points_mask(pts)
        if rest_depth_raw is not None:
            rest = np.asarray(rest_depth_raw, dtype=np.float64)[None]
            disp = np.where((block > 0) & (rest > 0), (block - rest) * depth_scale * 100.0, 0.0)
            pts = np.concatenate([pts, disp.reshape(len(block), -1, 1)], axis=-1)
        if centring == "per_frame":
            # the centre is the mean of all valid points of the frame, not of the sampled subset
            pts[..., :3] = normalise_points(pts[..., :3], centring=centring, valid_mask=mask)
            out[start : start + chunk] = sample_points(pts, n_points, sampling, valid_mask=mask, rng=gen)
        else:
            sampled = sample_points(pts, n_points, sampling, valid_mask=mask, rng=gen)
            sampled[..., :3] = normalise_points(sampled[..., :3], centring=centring)
            out[start : start + chunk] = sampled
    return out
