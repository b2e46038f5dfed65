"""Reader for hand-eye calibration files: the robot frame's pose in camera coordinates, and maybe intrinsics.

A calibration file holds ``camera_from_robot``, the 4×4 homogeneous matrix that maps a point in robot
coordinates to camera coordinates (``p_cam = R · p_robot + t``, metres), and optionally the depth camera's
``intrinsics`` (``{fx, fy, cx, cy}``, or a 3×3 ``K`` / ``camera_matrix``) and ``depth_scale`` (metres per
depth unit). Three encodings are read, told apart by content rather than only by suffix:

* JSON: ``{"camera_from_robot": [[4 rows of 4]], "intrinsics": {...}, "depth_scale": ...}``;
* plain YAML with the same keys (read with ``yaml.safe_load``);
* OpenCV FileStorage YAML (a ``%YAML:1.0`` header, ``%YAML 1.2`` from OpenCV 5, or ``!!opencv-matrix``
  nodes), read with ``cv2.FileStorage``, as ``cv2.FileStorage.write`` and most hand-eye tools produce it.

:meth:`Calibration.to_meta` gives ``meta.camera_from_specimen`` in the form data/contact.py reads:
``origin`` is the translation ``t`` and ``axes`` holds the robot axes as rows in camera coordinates,
which is ``R`` transposed (contact.py maps ``p_robot = (p_cam − origin) @ axes.T``).

Every check raises :class:`CalibrationError` naming the file and the key. A translation longer than
:data:`MAX_TRANSLATION_M` (10 m) is refused as millimetres: the project's unit is metres, a camera sits
within a few metres of the robot base, and a 0.5 m offset written in millimetres reads 500. Millimetre
translations under 10 mm cannot be told from metres and pass.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from forcevision.data.recording import Intrinsics

__all__ = ["MAX_TRANSLATION_M", "ORTHONORMAL_TOL", "Calibration", "CalibrationError", "read_calibration"]

#: largest plausible camera–robot distance (metres); beyond it the file is taken to be in millimetres
MAX_TRANSLATION_M = 10.0
#: largest |RᵀR − I| entry accepted for the rotation part
ORTHONORMAL_TOL = 1e-4
#: keys that may hold a 3×3 camera matrix instead of an ``intrinsics`` mapping
CAMERA_MATRIX_KEYS = ("K", "camera_matrix")


class CalibrationError(ValueError):
    """A calibration file that cannot be read or holds an implausible pose; names the file and the key."""


@dataclass(frozen=True)
class Calibration:
    """A hand-eye calibration: ``camera_from_robot`` [4, 4] float64 (metres), optional intrinsics."""

    camera_from_robot: np.ndarray
    intrinsics: Intrinsics | None = None
    depth_scale: float | None = None
    source: Path | None = None

    @property
    def rotation(self) -> np.ndarray:
        """R [3, 3]: column j is robot axis j in camera coordinates."""
        return self.camera_from_robot[:3, :3]

    @property
    def translation(self) -> np.ndarray:
        """t [3]: the robot origin in camera coordinates (metres)."""
        return self.camera_from_robot[:3, 3]

    def to_meta(self) -> dict[str, Any]:
        """``{"camera_from_specimen": {origin, axes, camera_from_robot}}`` to merge into a recording's meta.

        ``origin`` = t and ``axes`` = Rᵀ (robot axes as rows in camera coordinates), as data/contact.py
        reads them; ``camera_from_robot`` keeps the full matrix as a nested list.
        """
        return {
            "camera_from_specimen": {
                "origin": self.translation.tolist(),
                "axes": self.rotation.T.tolist(),
                "camera_from_robot": self.camera_from_robot.tolist(),
            }
        }


def read_calibration(path: str | Path) -> Calibration:
    """Read and check a hand-eye calibration file (JSON, YAML or OpenCV FileStorage YAML)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read the calibration file ({exc})") from None
    doc = _load_opencv(path) if _is_opencv(text) else _load_json_or_yaml(path, text)
    return _from_document(path, doc)


def _is_opencv(text: str) -> bool:
    head = text.lstrip()
    return head.startswith("%YAML:") or "!!opencv-matrix" in text


def _load_json_or_yaml(path: Path, text: str) -> dict[str, Any]:
    as_json = path.suffix.lower() == ".json" or text.lstrip().startswith("{")
    try:
        doc = json.loads(text) if as_json else yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as exc:
        kind = "JSON" if as_json else "YAML"
        raise CalibrationError(f"{path}: not valid {kind} ({exc})") from None
    if not isinstance(doc, Mapping):
        raise CalibrationError(
            f"{path}: expected a mapping with key 'camera_from_robot', got {type(doc).__name__}"
        )
    return dict(doc)


def _node_value(node: Any) -> Any:
    """A FileStorage node as a plain value: matrix → nested list, sequence → list, number → float."""
    if node.isNone():
        return None
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    if node.isMap():
        mat = node.mat()
        if mat is not None:
            return np.asarray(mat, dtype=np.float64).tolist()
        names = node.keys()
        return {key: _node_value(node.getNode(key)) for key in names}
    if node.isString():
        return node.string()
    return node.real()


def _load_opencv(path: Path) -> dict[str, Any]:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file ({exc})") from None
    try:
        if not fs.isOpened():
            raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file")
        root = fs.root()
        names = root.keys()
        return {key: _node_value(root.getNode(key)) for key in names}
    except cv2.error as exc:
        raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file ({exc})") from None
    finally:
        fs.release()


def _matrix(path: Path, key: str, value: Any, shape: tuple[int, int]) -> np.ndarray:
    try:
        mat = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(
            f"{path}: '{key}' must be a {shape[0]}×{shape[1]} matrix of numbers, got {value!r:.80}"
        ) from None
    if mat.shape != shape:
        raise CalibrationError(f"{path}: '{key}' must have shape {shape[0]}×{shape[1]}, got {mat.shape}")
    if not np.isfinite(mat).all():
        raise CalibrationError(f"{path}: '{key}' holds non-finite numbers (NaN or inf)")
    return mat


def _check_pose(path: Path, key: str, mat: np.ndarray) -> None:
    if not np.allclose(mat[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-9):
        raise CalibrationError(f"{path}: '{key}' last row must be [0, 0, 0, 1], got {mat[3].tolist()}")
    rot = mat[:3, :3]
    err = float(np.abs(rot.T @ rot - np.eye(3)).max())
    if err > ORTHONORMAL_TOL:
        raise CalibrationError(
            f"{path}: '{key}' rotation part is not orthonormal (|RᵀR − I| = {err:.2g} > {ORTHONORMAL_TOL:g})"
        )
    if np.linalg.det(rot) < 0:
        raise CalibrationError(
            f"{path}: '{key}' rotation part has determinant −1: a reflection, not a rotation "
            "(a flipped axis or a left-handed frame)"
        )
    dist = float(np.linalg.norm(mat[:3, 3]))
    if dist > MAX_TRANSLATION_M:
        raise CalibrationError(
            f"{path}: '{key}' translation is {dist:g} long: looks like millimetres; give metres "
            f"(the limit is {MAX_TRANSLATION_M:g} m)"
        )


def _number(path: Path, key: str, value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: '{key}' must be a number, got {value!r:.80}") from None
    if not math.isfinite(out):
        raise CalibrationError(f"{path}: '{key}' is not finite ({out})")
    return out


def _intrinsics(path: Path, doc: Mapping[str, Any]) -> Intrinsics | None:
    if doc.get("intrinsics") is not None:
        block = doc["intrinsics"]
        if not isinstance(block, Mapping):
            raise CalibrationError(f"{path}: 'intrinsics' must be a mapping with fx, fy, cx, cy")
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in block]
        if missing:
            raise CalibrationError(f"{path}: 'intrinsics' lacks {', '.join(missing)}")
        vals = {k: _number(path, f"intrinsics.{k}", block[k]) for k in ("fx", "fy", "cx", "cy")}
        where = {k: f"intrinsics.{k}" for k in vals}
    else:
        key = next((k for k in CAMERA_MATRIX_KEYS if doc.get(k) is not None), None)
        if key is None:
            return None
        k_mat = _matrix(path, key, doc[key], (3, 3))
        vals = {"fx": k_mat[0, 0], "fy": k_mat[1, 1], "cx": k_mat[0, 2], "cy": k_mat[1, 2]}
        where = {"fx": f"{key}[0][0]", "fy": f"{key}[1][1]", "cx": f"{key}[0][2]", "cy": f"{key}[1][2]"}
    for name in ("fx", "fy"):
        if vals[name] <= 0:
            raise CalibrationError(
                f"{path}: '{where[name]}' focal length must be positive, got {vals[name]:g}"
            )
    return Intrinsics(float(vals["fx"]), float(vals["fy"]), float(vals["cx"]), float(vals["cy"]))


def _from_document(path: Path, doc: Mapping[str, Any]) -> Calibration:
    key = "camera_from_robot"
    if doc.get(key) is None:
        raise CalibrationError(f"{path}: missing key '{key}' (the 4×4 robot-to-camera matrix, metres)")
    mat = _matrix(path, key, doc[key], (4, 4))
    _check_pose(path, key, mat)
    mat.setflags(write=False)
    depth_scale = None
    if doc.get("depth_scale") is not None:
        depth_scale = _number(path, "depth_scale", doc["depth_scale"])
        if depth_scale <= 0:
            raise CalibrationError(f"{path}: 'depth_scale' must be positive, got {depth_scale:g}")
    return Calibration(mat, _intrinsics(path, doc), depth_scale, path)
