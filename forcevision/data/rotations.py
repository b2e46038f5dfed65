"""Rotation helpers for robot kinematics: rotation matrices to quaternions, sign continuity, slerp, and
the shaft axis a tool's orientation gives (numpy, any batch shape)."""

from __future__ import annotations

import numpy as np

__all__ = ["SHAFT_AXES", "matrix_to_quaternion", "quaternion_axis", "sign_continuous", "slerp"]


def matrix_to_quaternion(r: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] → unit quaternions xyzw [..., 4] (Shepperd's method, stable everywhere)."""
    m = r.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.diagonal(m, axis1=1, axis2=2)
    case = np.argmax(np.concatenate([tr[:, None], diag], axis=1), axis=1)
    q = np.empty((len(m), 4))
    for k in range(4):
        s = case == k
        a = m[s]
        if k == 0:
            w = np.sqrt(1.0 + tr[s]) / 2
            q[s] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / (4 * w), (a[:, 0, 2] - a[:, 2, 0]) / (4 * w),
                             (a[:, 1, 0] - a[:, 0, 1]) / (4 * w), w], axis=1)  # fmt: skip
            continue
        i = k - 1
        j, n = (i + 1) % 3, (i + 2) % 3
        v = np.sqrt(1.0 + a[:, i, i] - a[:, j, j] - a[:, n, n]) / 2
        q[s, i] = v
        q[s, j] = (a[:, j, i] + a[:, i, j]) / (4 * v)
        q[s, n] = (a[:, n, i] + a[:, i, n]) / (4 * v)
        q[s, 3] = (a[:, n, j] - a[:, j, n]) / (4 * v)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*r.shape[:-2], 4)


def sign_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternions [N, 4] so that consecutive ones have a non-negative dot (q and −q are one rotation)."""
    if len(q) < 2:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    signs = np.concatenate([[1.0], np.where(dots < 0, -1.0, 1.0)])
    return q * np.cumprod(signs)[:, None]


def slerp(q0: np.ndarray, q1: np.ndarray, w: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions [..., 4] at fractions ``w`` (0 → q0, 1 → q1), along
    the shorter arc (q1 is negated where its dot with q0 is negative); nearly equal ends fall back to a
    normalised lerp. The result is unit-norm."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-6
    safe = np.where(small, 1.0, sin)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(small, w, np.sin(w * theta) / safe)
    out = a * q0 + b * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


#: the tool-frame axis that points from the tip up the shaft to the handle, per convention: dVRK's tool-tip
#: frame has z along the shaft, out of the tip, so the handle lies along -z
SHAFT_AXES = {"-z": (2, -1.0), "z": (2, 1.0), "-x": (0, -1.0), "x": (0, 1.0), "-y": (1, -1.0), "y": (1, 1.0)}


def quaternion_axis(q: np.ndarray, shaft_axis: str = "-z") -> np.ndarray:
    """The unit shaft axis (tip → handle) [..., 3] of unit quaternions xyzw [..., 4]: a column of their
    rotation matrix, by ``shaft_axis`` (see :data:`SHAFT_AXES`)."""
    if shaft_axis not in SHAFT_AXES:
        raise ValueError(f"shaft_axis: must be one of {', '.join(SHAFT_AXES)}; got '{shaft_axis}'")
    col, sign = SHAFT_AXES[shaft_axis]
    x, y, z, w = (q[..., i] for i in range(4))
    columns = (
        (1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)),
        (2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)),
        (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)),
    )
    return sign * np.stack(columns[col], axis=-1)
