"""Depth from a calibrated stereo pair: rectify, match (OpenCV semi-global block matching), triangulate, and
register the depth to the left camera.

Clinical stereo endoscopes (da Vinci) have no depth sensor; the depth comes from the two views. The steps:

1. ``cv2.stereoRectify`` → ``cv2.initUndistortRectifyMap`` → ``cv2.remap`` of both images (rows become
   epipolar lines; ``CALIB_ZERO_DISPARITY`` gives both rectified cameras the same principal point).
2. ``cv2.StereoSGBM`` disparity (1/16 px) of the rectified left image.
   Both images are padded on the left by the search range first: SGBM gives no disparity to the first
   ``min_disparity + num_disparities`` columns, and a pixel there is matchable wherever its disparity is
   smaller than its column.
3. A confidence mask: a pixel is invalid (depth 0 in the store) where its disparity is ≤ 0 or below
   ``min_disparity``, where SGBM's uniqueness test or speckle filter rejected it, where its match falls
   outside the right image (the right eye does not see it), and where the left-right consistency check fails
   (``lr_check="full"``: the right image matched against the left, on the flipped pair, and the two
   disparities must agree within ``lr_max_diff`` px; ``"sgbm"``: SGBM's own cheaper check; ``"off"``).
4. depth = f · B / d in the rectified left camera (f: its focal length, B: the baseline).
5. Registration to the **left camera**: the rectified left camera is rotated (``R1``) from the real one and
   has other intrinsics; tool kinematics and hand-eye calibrations refer to the real left camera. So each
   pixel of the left camera's undistorted grid (intrinsics ``K1``, no distortion) is looked up in the
   rectified depth along its own ray (nearest rectified pixel) and its depth converted to the left camera's
   z. The store then holds the undistorted left image (the image itself where ``D1`` is zero), the depth on
   the same pixels, and ``K1`` as the intrinsics: exact for the pinhole back-projection every model uses.

:func:`stereo_depth` is the whole pipeline as one pure function; :class:`StereoRig` computes the rectification
maps and the matcher once and is what a reader uses frame by frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from forcevision.data.recording import Intrinsics

__all__ = [
    "DEFAULT_PARAMS",
    "LR_CHECKS",
    "SGBM_MODES",
    "StereoCalibration",
    "StereoRig",
    "depth_to_mm",
    "stereo_depth",
]

#: cv2.StereoSGBM modes by name
SGBM_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}
LR_CHECKS = ("full", "sgbm", "off")
#: the matcher's options and their defaults (ingest's ``stereo:`` block, conf/ingest.yaml)
DEFAULT_PARAMS: dict[str, Any] = {
    "min_disparity": 0,  # px, smallest disparity searched (the farthest depth: f·B / min_disparity)
    "num_disparities": 64,  # px searched above min_disparity (a multiple of 16)
    "depth_range": None,  # [near, far] in metres → min_disparity and num_disparities from f·B / depth
    "block_size": 5,  # px, odd: the matched block's side
    "uniqueness_ratio": 10,  # %: the best match must beat the second best by this margin
    "lr_check": "full",  # full | sgbm | off: the left-right consistency check (module docstring)
    "lr_max_diff": 1,  # px: largest left-right disagreement accepted
    "speckle_window": 100,  # px: disparity blobs smaller than this are invalid (0: no speckle filter)
    "speckle_range": 2,  # px: the disparity variation allowed inside a blob
    "pre_filter_cap": 31,  # SGBM's clip of the prefiltered image's derivative
    "mode": "hh",  # hh (8 directions, full-image cost volume) | sgbm (5 directions) | 3way | hh4
    "alpha": -1.0,  # cv2.stereoRectify's free scaling: -1 its default, 0 valid pixels only, 1 all pixels
}


@dataclass(frozen=True)
class StereoCalibration:
    """A calibrated stereo pair: intrinsics and distortion of both cameras and the right camera's pose.

    ``R``, ``T`` map a point from the left camera's frame into the right camera's (``p_r = R p_l + T``, as
    ``cv2.stereoCalibrate`` gives them), ``T`` in metres; ``image_size`` is (width, height) in pixels.
    """

    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int]
    source: str | None = None

    @property
    def baseline(self) -> float:
        """The distance between the two optical centres, metres."""
        return float(np.linalg.norm(self.T))

    @property
    def left_intrinsics(self) -> Intrinsics:
        """The left camera's pinhole intrinsics (those of the registered depth grid)."""
        k = self.K1
        return Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))


def _given(params: dict[str, Any], key: str) -> Any:
    """``params[key]``, or its default where it is absent or None."""
    value = params.get(key)
    return DEFAULT_PARAMS[key] if value is None else value


def _params(calib: StereoCalibration, focal_baseline: float, **params: Any) -> dict[str, Any]:
    """The matcher options with defaults filled in and checked; a bad one is named."""
    unknown = sorted(set(params) - set(DEFAULT_PARAMS))
    if unknown:
        raise ValueError(
            f"stereo: unknown option(s) {', '.join(unknown)}; valid: {', '.join(DEFAULT_PARAMS)}"
        )
    p = {**DEFAULT_PARAMS, **{k: v for k, v in params.items() if v is not None}}
    if p["depth_range"] is not None:
        near, far = (float(x) for x in p["depth_range"])
        if not 0 < near < far:
            raise ValueError(f"stereo.depth_range: need 0 < near < far (metres), got {p['depth_range']}")
        lo = max(int(np.floor(focal_baseline / far)) - 1, 0)
        hi = int(np.ceil(focal_baseline / near)) + 1
        p["min_disparity"], p["num_disparities"] = lo, max(16, -(-(hi - lo) // 16) * 16)
    for key in ("min_disparity", "num_disparities", "block_size", "uniqueness_ratio", "lr_max_diff"):
        try:
            p[key] = int(p[key])
        except (TypeError, ValueError):
            raise ValueError(f"stereo.{key} must be a whole number, got {p[key]!r}") from None
        if p[key] < 0:
            raise ValueError(f"stereo.{key} must not be negative, got {p[key]}")
    if p["num_disparities"] <= 0 or p["num_disparities"] % 16:
        raise ValueError(
            f"stereo.num_disparities must be a positive multiple of 16, got {p['num_disparities']}"
        )
    if p["block_size"] < 1 or p["block_size"] % 2 == 0:
        raise ValueError(f"stereo.block_size must be odd and positive, got {p['block_size']}")
    if p["mode"] not in SGBM_MODES:
        raise ValueError(f"stereo.mode: unknown '{p['mode']}'; valid: {', '.join(SGBM_MODES)}")
    if p["lr_check"] not in LR_CHECKS:
        raise ValueError(f"stereo.lr_check: unknown '{p['lr_check']}'; valid: {', '.join(LR_CHECKS)}")
    width = calib.image_size[0]
    if p["min_disparity"] + p["num_disparities"] >= width:
        raise ValueError(
            f"stereo: min_disparity + num_disparities = {p['min_disparity'] + p['num_disparities']} px "
            f"leaves no column of the {width} px wide image to match; lower them (or narrow depth_range)"
        )
    return p


def _matcher(p: dict[str, Any], min_disparity: int) -> Any:
    area = p["block_size"] ** 2
    return cv2.StereoSGBM.create(
        minDisparity=min_disparity,
        numDisparities=p["num_disparities"],
        blockSize=p["block_size"],
        P1=8 * area,
        P2=32 * area,
        disp12MaxDiff=p["lr_max_diff"] if p["lr_check"] == "sgbm" else -1,
        preFilterCap=p["pre_filter_cap"],
        uniquenessRatio=p["uniqueness_ratio"],
        speckleWindowSize=int(p["speckle_window"]),
        speckleRange=int(p["speckle_range"]),
        mode=SGBM_MODES[p["mode"]],
    )


class StereoRig:
    """Rectification maps, the matcher and the left-camera registration of one calibration, built once."""

    def __init__(self, calib: StereoCalibration, **params: Any):
        self.calib = calib
        size = tuple(int(x) for x in calib.image_size)
        d1, d2 = (np.asarray(d, dtype=np.float64).reshape(1, -1) for d in (calib.D1, calib.D2))
        t = np.asarray(calib.T, dtype=np.float64).reshape(3, 1)
        alpha = float(_given(params, "alpha"))
        r1, r2, p1, p2, *_ = cv2.stereoRectify(
            calib.K1, d1, calib.K2, d2, size, calib.R, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha
        )
        if abs(p2[1, 3]) > 1e-9 * abs(p2[0, 3]) + 1e-12 or p2[0, 3] == 0:
            raise ValueError(
                f"{calib.source or 'stereo calibration'}: the cameras are not side by side (T = "
                f"{np.asarray(calib.T).ravel().tolist()}); only horizontal stereo pairs are supported"
            )
        self.focal = float(p1[0, 0])
        self.baseline = float(abs(p2[0, 3]) / p2[0, 0])
        self.params = _params(calib, self.focal * self.baseline, **params)
        self.maps = [
            cv2.initUndistortRectifyMap(k, d, r, p, size, cv2.CV_32FC1)
            for k, d, r, p in ((calib.K1, calib.D1, r1, p1), (calib.K2, calib.D2, r2, p2))
        ]
        self.rectified = {"R1": r1, "P1": p1, "R2": r2, "P2": p2}
        p = self.params
        self.sgbm = _matcher(p, p["min_disparity"])
        # the right image's disparity, matched on the flipped pair (right as left): same search range
        self.sgbm_right = _matcher(p, p["min_disparity"]) if p["lr_check"] == "full" else None
        # each left pixel (undistorted grid, K1) → its rectified pixel and the depth conversion along its ray
        w, h = size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(calib.K1).T @ r1.T
        proj = rays @ p1[:, :3].T
        self.to_rect = (
            (proj[..., 0] / proj[..., 2]).astype(np.float32),
            (proj[..., 1] / proj[..., 2]).astype(np.float32),
        )
        self.ray_z = rays[..., 2].astype(np.float32)  # left-camera depth = rectified depth / ray_z
        self.undistort = (
            None
            if not np.any(calib.D1)
            else cv2.initUndistortRectifyMap(calib.K1, calib.D1, None, calib.K1, size, cv2.CV_32FC1)
        )

    @property
    def intrinsics(self) -> Intrinsics:
        """Intrinsics of the registered depth and the stored left image (the left camera's ``K1``)."""
        return self.calib.left_intrinsics

    def left_image(self, left: np.ndarray) -> np.ndarray:
        """The left image on the registered grid: itself when ``D1`` is zero, else undistorted (K1 kept)."""
        if self.undistort is None:
            return left
        return cv2.remap(left, *self.undistort, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def disparity(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Disparity (px, float32) of the rectified left image and its confidence mask (module docstring)."""
        self._check(left, "left")
        self._check(right, "right")
        gl, gr = (cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) if x.ndim == 3 else x for x in (left, right))
        rl, rr = (
            cv2.remap(g, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            for g, (mx, my) in zip((gl, gr), self.maps, strict=True)
        )
        p = self.params
        disp = self._match(self.sgbm, rl, rr)
        h, w = disp.shape
        cols = np.rint(np.arange(w, dtype=np.float32)[None, :] - disp).astype(np.int64)  # the right pixel
        valid = (disp > 0) & (disp >= p["min_disparity"]) & (cols >= 0)  # seen by the right eye too
        if self.sgbm_right is not None:
            right_disp = self._match(self.sgbm_right, rr[:, ::-1], rl[:, ::-1])[:, ::-1]
            back = np.take_along_axis(right_disp, np.clip(cols, 0, w - 1), axis=1)
            valid &= (back > 0) & (np.abs(back - disp) <= p["lr_max_diff"])
        return disp, valid

    def _match(self, sgbm: Any, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """``sgbm``'s disparity (px) of ``first`` against ``second``; both are padded on the left by the search
        range first, since SGBM leaves the first min_disparity + num_disparities columns without a disparity."""
        pad = self.params["min_disparity"] + self.params["num_disparities"]
        a, b = (cv2.copyMakeBorder(x, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0) for x in (first, second))
        return sgbm.compute(a, b)[:, pad:].astype(np.float32) / 16.0

    def depth(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Depth in metres (float32, 0 where invalid) on the left camera's grid and its validity mask."""
        return self.to_left(*self.disparity(left, right))

    def to_left(self, disp: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rectified left disparity (px) as depth in metres on the left camera's grid, and its mask: each
        left pixel takes the nearest rectified pixel on its ray, its depth converted to the left camera's z."""
        rect = np.zeros(disp.shape, np.float32)
        rect[valid] = np.float32(self.focal * self.baseline) / disp[valid]
        mx, my = self.to_rect
        depth = cv2.remap(rect, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        depth = depth / self.ray_z
        ok = depth > 0
        depth[~ok] = 0.0
        return depth, ok

    def report(self) -> dict[str, Any]:
        """What the matcher did, for a recording's meta: baseline, rectified camera, options."""
        r = self.rectified
        return {
            "baseline_m": self.baseline,
            "rectified_focal_px": self.focal,
            "rectified_P1": np.asarray(r["P1"]).tolist(),
            "rectified_R1": np.asarray(r["R1"]).tolist(),
            "depth_registered_to": "left camera (undistorted grid, intrinsics K1)",
            "depth_range_m": [
                self.focal * self.baseline / (self.params["min_disparity"] + self.params["num_disparities"]),
                None
                if self.params["min_disparity"] <= 0
                else self.focal * self.baseline / self.params["min_disparity"],
            ],
            "params": {k: v for k, v in self.params.items() if k != "depth_range"},
        }

    def _check(self, img: np.ndarray, which: str) -> None:
        w, h = self.calib.image_size
        if img.shape[:2] != (h, w):
            raise ValueError(
                f"{which} image is {img.shape[1]}×{img.shape[0]} px but {self.calib.source or 'the calibration'} "
                f"is for {w}×{h} (image_size)"
            )


def stereo_depth(
    left: np.ndarray, right: np.ndarray, calib: StereoCalibration, **params: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (metres, float32 [H, W]) registered to the left image, and its validity mask, from one pair."""
    return StereoRig(calib, **params).depth(left, right)


def depth_to_mm(depth_m: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Depth in metres → the store's uint16 millimetres (0 = invalid; beyond 65.535 m is invalid too)."""
    mm = np.rint(np.asarray(depth_m, dtype=np.float64) * 1000.0)
    ok = (mm >= 1) & (mm <= 65535) & np.isfinite(mm)
    if valid is not None:
        ok &= valid
    return np.where(ok, mm, 0).astype(np.uint16)
