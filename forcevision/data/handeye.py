"""Hand-eye calibration estimated from the recording itself, for labs that have none.

The tool tips located on the depth frames (data/tool_tip.py, camera frame) and the kinematic tip positions
(``state`` columns x{k}, y{k}, z{k}, robot frame) of the same frames are two views of one trajectory; the
rigid transform between them is ``camera_from_robot`` (``p_cam = R · p_robot + t``). It is found by RANSAC
over minimal sets of three correspondences (Kabsch on each, triangles too thin to fix a rotation skipped),
then refitted by Kabsch (SVD) on the inliers until the inlier set settles.

Both sides are registered as the tip sphere's centre, so the tip radius does not bias the translation: the
locator fits the sphere to the depth pixels and returns its centre, and the kinematic point is moved to
the centre too. ``kinematic_point`` says which point the state holds: ``centre`` (the sphere's centre, the
usual tool centre point), ``bottom`` (its lowest point, the robot frame's z up: the centre is a radius above
it, as on the synthetic benchmark) or ``auto`` (``bottom`` where meta.state_frame says so, else ``centre``).

A recording that cannot support an estimate is refused with :class:`HandEyeError` naming it and what is
missing, never answered with a wrong matrix: too few frames with a located tip, tip positions that do not
span two directions (all on one point or nearly on a line: the rotation about that line is free), too few
correspondences that one rigid motion explains, or an inlier residual above ``max_residual_mm``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from forcevision.data.formats.calibration import MAX_TRANSLATION_M, Calibration
from forcevision.data.recording import Recording
from forcevision.data.tool_tip import TipTrack, locate_tool_tips

__all__ = [
    "ESTIMATE_OPTIONS",
    "HandEyeError",
    "HandEyeEstimate",
    "attach_estimated_calibration",
    "calibration_error",
    "estimate_calibration",
    "kabsch",
    "kinematic_tip_centres",
    "ransac_rigid",
    "rotation_error_deg",
]

#: keyword options of :func:`estimate_calibration` (and so of :func:`attach_estimated_calibration`)
ESTIMATE_OPTIONS = (
    "tip_radius",
    "kinematic_point",
    "inlier_mm",
    "iterations",
    "min_frames",
    "min_spread_mm",
    "max_residual_mm",
    "min_inlier_fraction",
    "seed",
    "track",
)
KINEMATIC_POINTS = ("auto", "centre", "bottom")
#: a RANSAC triangle must be at least this tall (m) in the robot frame to fix a rotation
MIN_TRIANGLE_HEIGHT = 0.004


class HandEyeError(ValueError):
    """A recording from which no trustworthy hand-eye calibration can be estimated; says what is missing."""


@dataclass(frozen=True)
class HandEyeEstimate:
    """An estimated ``camera_from_robot`` and the evidence behind it."""

    recording: str
    rotation: np.ndarray  # R [3, 3]: column j is robot axis j in camera coordinates
    translation: np.ndarray  # t [3] m: the robot origin in camera coordinates
    residual_rms_mm: float  # over inliers
    residual_median_mm: float
    inliers: int
    frames_located: int
    frames_used: np.ndarray  # frame indices of the inlier correspondences
    n_frames: int
    spread_mm: tuple[float, float, float]  # std of the inlier robot positions along their principal axes
    tip_radius: float
    kinematic_point: str

    @property
    def camera_from_robot(self) -> np.ndarray:
        """The 4×4 homogeneous robot-to-camera matrix (metres)."""
        mat = np.eye(4)
        mat[:3, :3], mat[:3, 3] = self.rotation, self.translation
        return mat

    def calibration(self) -> Calibration:
        """The estimate as a :class:`Calibration` (no intrinsics: the recording's own are used)."""
        return Calibration(self.camera_from_robot)

    def summary(self) -> dict[str, Any]:
        """JSON-ready evidence, as written to meta.calibration_estimate."""
        return {
            "method": "tool-tip registration (RANSAC + Kabsch)",
            "residual_mm": round(self.residual_rms_mm, 4),
            "residual_median_mm": round(self.residual_median_mm, 4),
            "inliers": self.inliers,
            "frames_located": self.frames_located,
            "frames_used": len(np.unique(self.frames_used)),
            "n_frames": self.n_frames,
            "spread_mm": [round(s, 2) for s in self.spread_mm],
            "tip_radius": self.tip_radius,
            "kinematic_point": self.kinematic_point,
        }


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid motion (R, t) with ``dst ≈ src @ R.T + t`` for point sets [N, 3] (N >= 3), det R = +1."""
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise ValueError(
            f"kabsch: expected two [N, 3] point sets with N >= 3, got {src.shape} and {dst.shape}"
        )
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((src - mu_s).T @ (dst - mu_d))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, mu_d - rot @ mu_s


def _triangle_height(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest height of triangles with corners a, b, c [N, 3]: 2 · area / longest side."""
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=-1)
    longest = np.max(np.stack([np.linalg.norm(x, axis=-1) for x in (b - a, c - b, a - c)]), axis=0)
    return area2 / np.maximum(longest, 1e-12)


def ransac_rigid(
    src: np.ndarray, dst: np.ndarray, threshold: float, iterations: int = 1000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust rigid motion ``dst ≈ src @ R.T + t``: RANSAC over 3-point sets, Kabsch refits on the inliers.

    Returns (R, t, inlier mask [N]); the mask is all False where no sample triangle is tall enough.
    """
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    n = len(src)
    if n < 3:
        return np.eye(3), np.zeros(3), np.zeros(n, bool)
    rng = np.random.default_rng(seed)
    draws = np.stack([rng.choice(n, 3, replace=False) for _ in range(iterations)])
    ok = _triangle_height(*(src[draws[:, k]] for k in range(3))) >= MIN_TRIANGLE_HEIGHT
    best = np.zeros(n, bool)
    for idx in draws[ok]:
        rot, t = kabsch(src[idx], dst[idx])
        inl = np.linalg.norm(src @ rot.T + t - dst, axis=1) < threshold
        if inl.sum() > best.sum():
            best = inl
    if best.sum() < 3:
        return np.eye(3), np.zeros(3), best
    rot, t = kabsch(src[best], dst[best])
    for _ in range(10):
        inl = np.linalg.norm(src @ rot.T + t - dst, axis=1) < threshold
        if inl.sum() < 3 or np.array_equal(inl, best):
            break
        best = inl
        rot, t = kabsch(src[best], dst[best])
    return rot, t, best


def _kinematic_point(rec: Recording, kinematic_point: str) -> str:
    if kinematic_point not in KINEMATIC_POINTS:
        raise ValueError(
            f"recording '{rec.name}': kinematic_point must be one of {', '.join(KINEMATIC_POINTS)}, "
            f"got {kinematic_point!r}"
        )
    if kinematic_point != "auto":
        return kinematic_point
    return "bottom" if "bottom" in str((rec.meta or {}).get("state_frame", "")).lower() else "centre"


def kinematic_tip_centres(rec: Recording, tip_radius: float, kinematic_point: str = "auto") -> np.ndarray:
    """Tip sphere centres in the robot frame, [T, n_tools, 3] (m), from state columns x{k}, y{k}, z{k}."""
    if rec.state is None:
        raise HandEyeError(
            f"recording '{rec.name}': no robot state, so no kinematic tip positions to register"
        )
    fields = [str(f) for f in ((rec.meta or {}).get("state_fields") or [])]
    if fields:
        tools = sorted({int(f[1:]) for f in fields if f[:1] == "x" and f[1:].isdigit()})
        cols = [
            [fields.index(f"{a}{k}") for a in "xyz"] for k in tools if all(f"{a}{k}" in fields for a in "xyz")
        ]
    else:
        cols = [[0, 1, 2]] if rec.state.shape[1] >= 3 else []
    if not cols:
        raise HandEyeError(
            f"recording '{rec.name}': the state has no tip position columns (meta.state_fields x0, y0, z0, …)"
        )
    tips = np.stack([np.asarray(rec.state[:, c], dtype=np.float64) for c in cols], axis=1)
    if _kinematic_point(rec, kinematic_point) == "bottom":
        tips = tips + np.array([0.0, 0.0, tip_radius])
    return tips


def _spread_mm(points: np.ndarray) -> tuple[float, float, float]:
    """Standard deviation (mm) of points [N, 3] along their three principal axes, largest first."""
    if len(points) < 2:
        return (0.0, 0.0, 0.0)
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False) / np.sqrt(len(points))
    s = np.pad(s, (0, 3 - len(s)))
    return (float(s[0] * 1000), float(s[1] * 1000), float(s[2] * 1000))


def _refuse_spread(name: str, spread: tuple[float, float, float], minimum: float, which: str) -> None:
    if spread[1] < minimum:
        shape = "one point" if spread[0] < minimum else "nearly a line"
        raise HandEyeError(
            f"recording '{name}': the {which} tip positions are {shape} (spread {spread[0]:.1f} × "
            f"{spread[1]:.1f} mm, need >= {minimum:g} mm across two directions): the rotation is not determined"
        )


def estimate_calibration(
    rec: Recording,
    *,
    tip_radius: float | None = None,
    kinematic_point: str = "auto",
    inlier_mm: float = 2.0,
    iterations: int = 1000,
    min_frames: int = 30,
    min_spread_mm: float = 4.0,
    max_residual_mm: float = 2.0,
    min_inlier_fraction: float = 0.5,
    seed: int = 0,
    track: TipTrack | None = None,
) -> HandEyeEstimate:
    """Estimate ``camera_from_robot`` of ``rec`` by registering depth-located tips to the kinematic tips.

    ``tip_radius`` defaults to meta.tool_radius (else the locator's default); ``track`` reuses a locator run.
    Raises :class:`HandEyeError` (naming the recording and what is missing) rather than return a weak fit.
    """
    name = rec.name
    if inlier_mm <= 0 or iterations < 1 or min_frames < 3 or not 0 < min_inlier_fraction <= 1:
        raise ValueError(
            f"recording '{name}': hand-eye needs inlier_mm > 0, iterations >= 1, min_frames >= 3 and "
            f"0 < min_inlier_fraction <= 1 (got {inlier_mm}, {iterations}, {min_frames}, {min_inlier_fraction})"
        )
    if rec.state is None:
        raise HandEyeError(f"recording '{name}': no robot state, so no kinematic tip positions to register")
    depth = np.asarray(rec.depth)
    if depth.ndim != 3 or depth.shape[1] == 0 or depth.shape[2] == 0:
        raise HandEyeError(
            f"recording '{name}': no depth frames (shape {depth.shape}), so no tip can be located"
        )
    if track is None:
        track = locate_tool_tips(rec, tip_radius=tip_radius)
    radius = track.radius
    point = _kinematic_point(rec, kinematic_point)
    robot = kinematic_tip_centres(rec, radius, point)
    if len(robot) != len(track.centres):
        raise ValueError(
            f"recording '{name}': the track has {len(track.centres)} frames, the state {len(robot)}"
        )
    located = track.frames_located
    if located < min_frames:
        raise HandEyeError(
            f"recording '{name}': a tool tip was located in {located} of {len(rec)} depth frames, need >= "
            f"{min_frames}: the tool is not visible enough to estimate the calibration"
        )
    frame, slot = np.nonzero(track.visible)
    finite = np.isfinite(robot).all(axis=-1)
    pairs = [
        (i, j, k) for i, j in zip(frame, slot, strict=True) for k in range(robot.shape[1]) if finite[i, k]
    ]
    if len(pairs) < min_frames:
        raise HandEyeError(
            f"recording '{name}': only {len(pairs)} located tips have finite kinematic positions"
        )
    idx = np.asarray(pairs)
    cam, rob = track.centres[idx[:, 0], idx[:, 1]], robot[idx[:, 0], idx[:, 2]]
    _refuse_spread(name, _spread_mm(rob), min_spread_mm, "kinematic")
    _refuse_spread(name, _spread_mm(cam), min_spread_mm, "located")
    rot, t, inl = ransac_rigid(rob, cam, inlier_mm / 1000.0, iterations, seed)
    tips = int(track.visible.sum())
    n_in, need = int(inl.sum()), max(min_frames, int(np.ceil(min_inlier_fraction * tips)))
    if n_in < need:
        raise HandEyeError(
            f"recording '{name}': one rigid motion explains only {n_in} of {tips} located tips (within "
            f"{inlier_mm:g} mm; need >= {need}): the kinematics and the depth frames do not agree"
        )
    spread = _spread_mm(rob[inl])
    _refuse_spread(name, spread, min_spread_mm, "inlier")
    res = np.linalg.norm(rob[inl] @ rot.T + t - cam[inl], axis=1) * 1000.0
    rms = float(np.sqrt(np.mean(res**2)))
    if rms > max_residual_mm:
        raise HandEyeError(
            f"recording '{name}': the fit's residual is {rms:.2f} mm RMS over {n_in} inliers, above "
            f"max_residual_mm={max_residual_mm:g}: the located tips are too noisy to trust"
        )
    if np.linalg.norm(t) > MAX_TRANSLATION_M:
        raise HandEyeError(
            f"recording '{name}': the estimated camera is {np.linalg.norm(t):.1f} m from the robot"
        )
    return HandEyeEstimate(
        recording=name,
        rotation=rot,
        translation=t,
        residual_rms_mm=rms,
        residual_median_mm=float(np.median(res)),
        inliers=n_in,
        frames_located=located,
        frames_used=idx[inl, 0],
        n_frames=len(rec),
        spread_mm=spread,
        tip_radius=radius,
        kinematic_point=point,
    )


def attach_estimated_calibration(rec: Recording, **options: Any) -> Recording:
    """``rec`` with an estimated calibration in its meta, in place: camera_from_specimen (as
    ``Calibration.to_meta``), calibration_estimate (the evidence) and calibration_source = "estimate"."""
    unknown = sorted(set(options) - set(ESTIMATE_OPTIONS))
    if unknown:
        raise ValueError(
            f"calibration=estimate: unknown option(s) {', '.join(unknown)}; valid: {', '.join(ESTIMATE_OPTIONS)}"
        )
    est = estimate_calibration(rec, **options)
    rec.meta.update(est.calibration().to_meta())
    rec.meta["calibration_estimate"] = est.summary()
    rec.meta["calibration_source"] = "estimate"
    return rec


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (degrees) of the rotation between two rotation matrices, for comparing an estimate to the truth."""
    cos = (np.trace(np.asarray(a).T @ np.asarray(b)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def calibration_error(est: HandEyeEstimate, pose: Mapping[str, Any]) -> dict[str, float]:
    """Rotation (degrees) and translation (mm) error of ``est`` against a meta.camera_from_specimen ``pose``."""
    true_rot = np.asarray(pose["axes"], dtype=np.float64).reshape(3, 3).T
    true_t = np.asarray(pose["origin"], dtype=np.float64).reshape(3)
    return {
        "rotation_deg": rotation_error_deg(est.rotation, true_rot),
        "translation_mm": float(np.linalg.norm(est.translation - true_t) * 1000.0),
    }
