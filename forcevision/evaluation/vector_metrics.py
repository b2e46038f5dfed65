"""Errors of a 3-axis force estimate: per axis, of the force vector's magnitude, and of its direction.

The paper scores one axis. Haptic feedback and excess-force warnings need the vector: how large the force is
(``|F|``, whatever its direction) and where it points. The direction is only defined where there is a force, so
the angle error is scored on frames whose reference ``|F|`` exceeds a threshold (``metrics.angle_above_n``,
10 N by default), and reported with its count. Vectors are the sensor's readings as stored (x, y, z in N).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["AXES", "angle_errors_deg", "vector_report"]

AXES = ("x", "y", "z")


def _pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson r, or None where either side is constant (r is undefined there)."""
    if len(a) < 2 or float(np.std(a)) == 0.0 or float(np.std(b)) == 0.0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def angle_errors_deg(reference: np.ndarray, prediction: np.ndarray) -> np.ndarray:
    """Angle (degrees, 0–180) between each reference and predicted force vector ``[n, 3]``.

    ``atan2(|a × b|, a · b)`` is accurate at small and large angles alike (``arccos`` of the normalised dot
    product loses precision near 0° and 180°).
    """
    a = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(prediction, dtype=np.float64).reshape(-1, 3)
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    dot = np.einsum("ij,ij->i", a, b)
    return np.degrees(np.arctan2(cross, dot))


def vector_report(
    reference: np.ndarray, prediction: np.ndarray, angle_above_n: float = 10.0
) -> dict[str, Any]:
    """Per-axis MAE/RMSE/r, the magnitude's MAE and r, and the angle error above ``angle_above_n`` newtons.

    ``reference`` and ``prediction`` are ``[n, 3]`` forces (x, y, z) in N. ``angle.n`` counts the frames
    whose reference ``|F| > angle_above_n``; with none, the angle statistics are None.
    """
    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    pred = np.asarray(prediction, dtype=np.float64).reshape(-1, 3)
    if ref.shape != pred.shape:
        raise ValueError(f"vector_report: reference {ref.shape} and prediction {pred.shape} differ")
    if not np.isfinite(angle_above_n) or angle_above_n < 0:
        raise ValueError(
            f"metrics.angle_above_n must be a non-negative number of newtons, got {angle_above_n}"
        )
    err = pred - ref
    per_axis = {
        axis: {
            "mae": float(np.abs(err[:, i]).mean()) if len(ref) else None,
            "rmse": float(np.sqrt((err[:, i] ** 2).mean())) if len(ref) else None,
            "pearson_r": _pearson(ref[:, i], pred[:, i]),
        }
        for i, axis in enumerate(AXES)
    }
    mag_ref, mag_pred = np.linalg.norm(ref, axis=1), np.linalg.norm(pred, axis=1)
    above = mag_ref > float(angle_above_n)
    angles = angle_errors_deg(ref[above], pred[above])
    return {
        "n": int(len(ref)),
        "per_axis": per_axis,
        "magnitude": {
            "mae": float(np.abs(mag_pred - mag_ref).mean()) if len(ref) else None,
            "pearson_r": _pearson(mag_ref, mag_pred),
        },
        "angle": {
            "above_n": float(angle_above_n),
            "n": int(above.sum()),
            "median_deg": float(np.median(angles)) if len(angles) else None,
            "p90_deg": float(np.percentile(angles, 90)) if len(angles) else None,
            "mean_deg": float(angles.mean()) if len(angles) else None,
        },
    }
