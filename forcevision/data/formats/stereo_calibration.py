"""Reader and writer of stereo calibration files (OpenCV FileStorage YAML, as ``cv2.stereoCalibrate`` users
save them; plain YAML and JSON with the same keys are read too).

Keys (the first name is the one written; the others are accepted):

* ``K1`` / ``M1`` / ``cameraMatrix1``, ``K2`` / ``M2`` / ``cameraMatrix2``: 3×3 camera matrices (pixels);
* ``D1`` / ``distCoeffs1`` / ``dist1``, ``D2`` / …: distortion coefficients (4, 5, 8, 12 or 14; may be absent:
  none);
* ``R`` (3×3 rotation) and ``T`` (3-vector): the right camera's pose, ``p_right = R · p_left + T``;
* ``image_width`` and ``image_height``, or ``image_size`` / ``imageSize`` as [width, height];
* ``T_unit`` (optional): ``m`` or ``mm``. Without it the unit is detected: a baseline ``|T|`` above
  :data:`MM_THRESHOLD` (0.5) is read as millimetres (no stereo endoscope has a 0.5 m baseline; a 4–6 mm one
  written in millimetres reads 4–6), else as metres.

Every problem raises :class:`StereoCalibrationError` naming the file and the key.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from forcevision.data.formats.errors import FolderFormatError
from forcevision.data.stereo_depth import StereoCalibration

__all__ = [
    "MM_THRESHOLD",
    "StereoCalibrationError",
    "read_stereo_calibration",
    "write_stereo_calibration",
]

#: a baseline longer than this (in the file's unit) is taken to be millimetres when no T_unit is given
MM_THRESHOLD = 0.5
KEYS = {
    "K1": ("K1", "M1", "cameraMatrix1", "camera_matrix_1"),
    "K2": ("K2", "M2", "cameraMatrix2", "camera_matrix_2"),
    "D1": ("D1", "distCoeffs1", "dist1", "dist_coeffs_1"),
    "D2": ("D2", "distCoeffs2", "dist2", "dist_coeffs_2"),
    "R": ("R",),
    "T": ("T",),
}
DIST_LENGTHS = (0, 4, 5, 8, 12, 14)


class StereoCalibrationError(FolderFormatError):
    """A stereo calibration file that is missing, unreadable or implausible; names the file and the key."""


def _node(node: Any) -> Any:
    if node.isNone():
        return None
    if node.isSeq():
        return [_node(node.at(i)) for i in range(node.size())]
    if node.isMap():
        mat = node.mat()
        if mat is not None:
            return np.asarray(mat, dtype=np.float64).tolist()
        names = node.keys()  # a FileNode, not a dict
        return {key: _node(node.getNode(key)) for key in names}
    if node.isString():
        return node.string()
    return node.real()


def _load(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise StereoCalibrationError(f"{path}: cannot read the stereo calibration file ({exc})") from None
    if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
            try:
                if not fs.isOpened():
                    raise StereoCalibrationError(f"{path}: not a readable OpenCV FileStorage file")
                root = fs.root()
                names = root.keys()
                return {key: _node(root.getNode(key)) for key in names}
            finally:
                fs.release()
        except cv2.error as exc:
            raise StereoCalibrationError(f"{path}: not a readable OpenCV FileStorage file ({exc})") from None
    try:
        doc = json.loads(text) if text.lstrip().startswith("{") else yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as exc:
        raise StereoCalibrationError(f"{path}: not valid YAML or JSON ({exc})") from None
    if not isinstance(doc, Mapping):
        raise StereoCalibrationError(f"{path}: expected a mapping with keys K1, D1, K2, D2, R, T, image size")
    return dict(doc)


def _find(path: Path, doc: Mapping[str, Any], name: str, required: bool = True) -> tuple[str, Any]:
    for key in KEYS[name]:
        if doc.get(key) is not None:
            return key, doc[key]
    if required:
        also = f" (or {', '.join(KEYS[name][1:])})" if len(KEYS[name]) > 1 else ""
        raise StereoCalibrationError(f"{path}: missing key '{name}'{also}")
    return name, None


def _array(path: Path, key: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise StereoCalibrationError(f"{path}: '{key}' must hold numbers, got {value!r:.80}") from None
    if not np.isfinite(arr).all():
        raise StereoCalibrationError(f"{path}: '{key}' holds non-finite numbers (NaN or inf)")
    return arr


def _camera(path: Path, doc: Mapping[str, Any], name: str) -> np.ndarray:
    key, value = _find(path, doc, name)
    k = _array(path, key, value)
    if k.shape != (3, 3):
        raise StereoCalibrationError(f"{path}: '{key}' must be a 3×3 camera matrix, got shape {k.shape}")
    if k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0, 0, 1]):
        raise StereoCalibrationError(
            f"{path}: '{key}' is not a camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
        )
    return k


def _distortion(path: Path, doc: Mapping[str, Any], name: str) -> np.ndarray:
    key, value = _find(path, doc, name, required=False)
    d = np.zeros(5) if value is None else _array(path, key, value).ravel()
    if d.size not in DIST_LENGTHS:
        raise StereoCalibrationError(
            f"{path}: '{key}' has {d.size} distortion coefficients; OpenCV takes 4, 5, 8, 12 or 14"
        )
    return d if d.size else np.zeros(5)


def _image_size(path: Path, doc: Mapping[str, Any]) -> tuple[int, int]:
    for key in ("image_size", "imageSize"):
        if doc.get(key) is not None:
            size = _array(path, key, doc[key]).ravel()
            if size.size != 2:
                raise StereoCalibrationError(f"{path}: '{key}' must be [width, height], got {doc[key]!r:.80}")
            w, h = size
            break
    else:
        pairs = (("image_width", "image_height"), ("width", "height"))
        found = next((p for p in pairs if doc.get(p[0]) is not None and doc.get(p[1]) is not None), None)
        if found is None:
            raise StereoCalibrationError(
                f"{path}: missing key 'image_size' ([width, height]; or image_width and image_height)"
            )
        w, h = (float(_array(path, k, doc[k]).ravel()[0]) for k in found)
    if w != int(w) or h != int(h) or w < 8 or h < 8:
        raise StereoCalibrationError(f"{path}: image size must be whole pixels ≥ 8, got {w:g}×{h:g}")
    return int(w), int(h)


def read_stereo_calibration(path: str | Path, t_unit: str = "auto") -> tuple[StereoCalibration, str]:
    """Read and check a stereo calibration; also say how ``T``'s unit was found (``t_unit`` m | mm | auto)."""
    path = Path(path)
    if not path.is_file():
        raise StereoCalibrationError(
            f"missing stereo calibration file {path} (needs K1, D1, K2, D2, R, T, image size)"
        )
    doc = _load(path)
    k1, k2 = _camera(path, doc, "K1"), _camera(path, doc, "K2")
    d1, d2 = _distortion(path, doc, "D1"), _distortion(path, doc, "D2")
    r = _array(path, "R", _find(path, doc, "R")[1])
    if r.shape != (3, 3):
        raise StereoCalibrationError(f"{path}: 'R' must be a 3×3 rotation, got shape {r.shape}")
    err = float(np.abs(r.T @ r - np.eye(3)).max())
    if err > 1e-4 or np.linalg.det(r) < 0:
        raise StereoCalibrationError(
            f"{path}: 'R' is not a rotation (|RᵀR − I| = {err:.2g}, det {np.linalg.det(r):.3g})"
        )
    t = _array(path, "T", _find(path, doc, "T")[1]).ravel()
    if t.size != 3 or not np.linalg.norm(t) > 0:
        raise StereoCalibrationError(
            f"{path}: 'T' must be a non-zero 3-vector (the baseline), got {t.tolist()}"
        )
    unit = str(doc.get("T_unit") or t_unit or "auto")
    how = "T_unit in the file" if doc.get("T_unit") else f"t_unit={unit}"
    if unit == "auto":
        unit = "mm" if np.linalg.norm(t) > MM_THRESHOLD else "m"
        how = f"auto: |T| = {np.linalg.norm(t):g} read as {unit} (above {MM_THRESHOLD} → mm)"
    if unit not in ("m", "mm"):
        raise StereoCalibrationError(f"{path}: 'T_unit' must be m or mm, got '{unit}'")
    if unit == "mm":
        t = t / 1000.0
    calib = StereoCalibration(k1, d1, k2, d2, r, t, _image_size(path, doc), str(path))
    return calib, f"T in {unit} ({how}); baseline {calib.baseline * 1000:.4g} mm"


def write_stereo_calibration(calib: StereoCalibration, path: str | Path, t_unit: str = "m") -> Path:
    """Write ``calib`` as OpenCV FileStorage YAML (``T`` in ``t_unit``, m or mm), to a temporary name first."""
    if t_unit not in ("m", "mm"):
        raise ValueError(f"t_unit must be m or mm, got '{t_unit}'")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".yaml", dir=path.parent)
    os.close(fd)
    try:
        fs = cv2.FileStorage(tmp, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        for key in ("K1", "D1", "K2", "D2", "R"):
            fs.write(key, np.asarray(getattr(calib, key), dtype=np.float64))
        fs.write(
            "T", np.asarray(calib.T, dtype=np.float64).reshape(3, 1) * (1000.0 if t_unit == "mm" else 1.0)
        )
        fs.write("T_unit", t_unit)
        fs.write("image_width", int(calib.image_size[0]))
        fs.write("image_height", int(calib.image_size[1]))
        fs.release()
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
